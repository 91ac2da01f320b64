"""Batch fitting end to end: synth-sketches -> fit -> score, resume after a kill, config errors, BVH export."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from sketchfit.cli import main
from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, LSHConfig, ViewConfig
from sketchfit.database.selection import SelectionConfig
from sketchfit.database.store import save_database
from sketchfit.fitting.evaluate import score_results
from sketchfit.fitting.synth import synthesize
from sketchfit.mocap.bvh import bvh_text, write_bvh
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared" / "data"
#: its own database, not the session's: the end-to-end fit's claims (refinement beats the top
#: retrieval in 3D) are about a denser database with pitched views, as the synthetic sketches have
SMALL = DatabaseConfig(selection=SelectionConfig(threshold_m2=0.004), views=ViewConfig(yaws=8, pitches=(0.0, 20.0)),
                       lsh=LSHConfig(enabled=False))


@pytest.fixture(scope="module")
def db_file(tmp_path_factory):
    return str(save_database(build_database(SMALL), tmp_path_factory.mktemp("db") / "small.npz"))


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _rows(summary: Path) -> list[dict]:
    with open(summary, newline="") as fh:
        return list(csv.DictReader(fh))


def _stable(rows: list[dict]) -> list[tuple]:
    """Summary rows without the timings (which differ between runs)."""
    return [(r["file"], r["status"], r["score"], r["start_score"], r["method"], r["top1_clip"], r["top1_frame"])
            for r in rows]


@pytest.mark.slow
@pytest.mark.skipif(not SHARED.is_dir(), reason="../shared/data is not here: the end-to-end fit uses its clips")
def test_synth_fit_score_end_to_end(db_file, tmp_path, capsys):
    clips = [str(SHARED / "cmu_bvh" / n) for n in sorted(os.listdir(SHARED / "cmu_bvh")) if n.endswith(".bvh")]
    sketches = tmp_path / "sketches"
    assert main(["synth-sketches", *clips, "--out", str(sketches), "--count", "20", "--seed", "3"]) == 0
    assert len(list(sketches.glob("*.json"))) == 20 and len(list((sketches / "truth").glob("*.json"))) == 20
    for method in ("none", "pso+grad"):
        out = tmp_path / method
        rc = main(["fit", str(sketches / "*.json"), "--database", db_file, "--out", str(out), "--method", method,
                   "--quiet"])
        assert rc == 0
        for stem in (p.stem for p in sketches.glob("*.json")):
            assert (out / f"{stem}.result.json").is_file() and (out / f"{stem}.bvh").is_file()
            assert (out / f"{stem}.png").stat().st_size > 1000
        assert len(_rows(out / "summary.csv")) == 20
    capsys.readouterr()
    assert main(["score", str(tmp_path / "pso+grad"), str(sketches), "--csv", str(tmp_path / "score.csv")]) == 0
    table = capsys.readouterr().out
    assert "pso+grad" in table
    top1 = score_results(tmp_path / "none", sketches)
    refined = score_results(tmp_path / "pso+grad", sketches)
    for rep in (top1, refined):
        assert len(rep.rows) == 20 and not rep.missing_truth and not rep.missing_results
        for r in rep.rows:
            for k in ("err2d_px", "err2d_pct", "err3d_deg", "score"):
                assert np.isfinite(getattr(r, k)), (r.stem, k)
    e_top1 = np.mean([r.err3d_deg for r in top1.rows])
    e_ref = np.mean([r.err3d_deg for r in refined.rows])
    s_top1 = np.mean([r.score for r in top1.rows])
    s_ref = np.mean([r.score for r in refined.rows])
    assert s_ref > s_top1  # refinement fits the drawing better ...
    assert e_ref < e_top1  # ... and the 3D pose gets closer to the truth on average
    # a result re-imports: its BVH gives the result's own joints (pelvis at the origin)
    res = json.loads(next((tmp_path / "pso+grad").glob("*.result.json")).read_text())
    stem = next((tmp_path / "pso+grad").glob("*.result.json")).name[:-len(".result.json")]
    back = load_motion(tmp_path / "pso+grad" / f"{stem}.bvh")
    names = back.skeleton.joint_names
    pos = back.joint_positions()[0][[names.index(n) for n in sk.JOINT_NAMES]]
    assert np.allclose(pos, np.asarray(res["pose"]["joints_camera"]), atol=1e-5)


@pytest.mark.slow
def test_a_killed_run_resumes_to_the_same_summary(db_file, tmp_path):
    sketches = tmp_path / "sketches"
    synthesize(default_clip_paths()[:3], sketches, count=8, seed=11)
    (sketches / "broken.json").write_text('{"canvas": {"width": 720, "height": 720}, "strokes": [')
    args = ["fit", str(sketches / "*.json"), "--database", db_file, "--method", "pso", "--particles", "12",
            "--iterations", "10", "--quiet"]
    whole = tmp_path / "whole"
    assert main([*args, "--out", str(whole)]) == 1  # the broken sketch fails, the rest are done
    killed = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "sketchfit.cli", *args, "--out", str(killed)], env=_env(),
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    deadline = time.monotonic() + 120
    while len(list(killed.glob("*.result.json"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = len(list(killed.glob("*.result.json")))
    assert 2 <= done < 8, f"the kill came too late ({done} done): the test needs a slower run"
    for f in killed.glob("*.result.json"):
        json.loads(f.read_text())  # every result file there is complete
    rc = subprocess.run([sys.executable, "-m", "sketchfit.cli", *args, "--out", str(killed)], env=_env(),
                        capture_output=True, text=True)
    assert rc.returncode == 1 and "broken.json" in rc.stderr and "Traceback" not in rc.stderr
    assert f"{done} already done" in rc.stdout
    assert _stable(_rows(killed / "summary.csv")) == _stable(_rows(whole / "summary.csv"))
    assert [r["status"] for r in _rows(whole / "summary.csv")].count("failed") == 1


def test_fit_config_errors_name_the_key_or_file(tmp_path, capsys):
    bad = tmp_path / "run.yaml"
    bad.write_text("sketches: [a.json]\nmethd: pso\n")
    assert main(["fit", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "methd" in err and "Traceback" not in err
    bad.write_text("sketches: [a.json]\nrefine: {particles: many}\n")
    assert main(["fit", "--config", str(bad)]) == 2
    assert "refine.particles" in capsys.readouterr().err
    assert main(["fit", "--config", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err
    assert main(["fit", str(tmp_path / "nothing-*.json"), "--out", str(tmp_path / "o")]) == 2
    assert "nothing-" in capsys.readouterr().err
    bad.write_text("sketches: [a.json]\nmethod: annealing\n")
    assert main(["fit", "--config", str(bad)]) == 2
    assert "method" in capsys.readouterr().err


def test_the_shipped_fit_config_loads():
    from sketchfit.fitting.batch import load_fit_config

    cfg = load_fit_config(ROOT / "configs" / "fit_default.yaml")
    assert cfg.method == "pso+grad" and cfg.sketches[0].endswith("examples/*.json")
    assert len(list((ROOT / "examples").glob("*.json"))) >= 3


def test_bvh_export_round_trips_through_two_readers(tmp_path):
    m = retarget(load_motion(default_clip_paths()[0]))
    path = write_bvh(tmp_path / "walk.bvh", m.local_rotations_aa, m.root_translation_m, m.fps)
    fk = forward_kinematics(torch.from_numpy(m.local_rotations_aa),
                            root_translation=torch.from_numpy(m.root_translation_m)).numpy()
    back = load_motion(path)
    assert back.num_frames == m.num_frames and abs(back.fps - m.fps) < 1e-6
    names = back.skeleton.joint_names
    pos = back.joint_positions()[:, [names.index(n) for n in sk.JOINT_NAMES]]
    assert np.abs(pos - fk).max() < 1e-6  # metres
    bvhio = pytest.importorskip("bvhio", reason="the independent BVH reader (test extra)")
    root = bvhio.readAsHierarchy(str(path))
    for f in (0, m.num_frames // 2):
        root.loadPose(f)
        got = {j.Name: np.asarray(j.PositionWorld) for j, _, _ in root.layout()}
        ours = np.stack([got[n] for n in sk.JOINT_NAMES]) * 0.01  # the file is in centimetres
        assert np.abs(ours - fk[f]).max() < 1e-5
    with pytest.raises(ValueError):
        bvh_text(np.full((1, 16, 3), np.nan))


@pytest.mark.slow
def test_jobs_and_noise_options(db_file, tmp_path, capsys):
    sketches = tmp_path / "sketches"
    noise = tmp_path / "noise.yaml"
    noise.write_text("wobble: 0.0\njitter: 0.0\n")
    clip = str(default_clip_paths()[1])
    assert main(["synth-sketches", clip, "--out", str(sketches), "--count", "3", "--noise", str(noise)]) == 0
    noise.write_text("wobbel: 0.1\n")
    assert main(["synth-sketches", clip, "--out", str(tmp_path / "x"), "--noise", str(noise)]) == 2
    assert "wobbel" in capsys.readouterr().err
    args = ["fit", str(sketches / "*.json"), "--database", db_file, "--method", "pso", "--particles", "8",
            "--iterations", "5", "--quiet"]
    assert main([*args, "--out", str(tmp_path / "one")]) == 0
    assert main([*args, "--out", str(tmp_path / "two"), "--jobs", "2"]) == 0
    one, two = _rows(tmp_path / "one" / "summary.csv"), _rows(tmp_path / "two" / "summary.csv")
    assert [r["file"] for r in one] == [r["file"] for r in two]
    for a, b in zip(one, two):  # worker processes (one thread each) find the same poses
        assert a["top1_clip"] == b["top1_clip"] and abs(float(a["score"]) - float(b["score"])) < 1e-3
