"""Synthetic sketches with ground truth (sketchfit.fitting.synth) and scoring results against it
(sketchfit.fitting.evaluate)."""

from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.core.pose import heading
from sketchfit.errors import FormatError, MotionFormatError, SketchfitError
from sketchfit.fitting.evaluate import CSV_COLUMNS, load_result, score_results
from sketchfit.fitting.noise import NO_NOISE
from sketchfit.fitting.synth import TRUTH_KEYS, ViewSampling, synthesize
from sketchfit.formats.sketchfile import load_sketch
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.render.views import camera_rotation

SHARED = Path(__file__).resolve().parents[3] / "shared"
DATA = SHARED / "data"
CANVAS = 720


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def shared(rel: str) -> Path:
    p = DATA / rel
    if not p.is_file():
        pytest.skip(f"shared test data not available: {p} (the ../shared folder beside the checkout)")
    return p


def clip(name: str) -> Path:
    return next(p for p in default_clip_paths() if p.stem == f"humanoid3d_{name}")


@pytest.fixture(scope="module")
def dm_run(tmp_path_factory):
    """Six sketches from two DeepMimic clips."""
    out = tmp_path_factory.mktemp("synth_dm")
    files = synthesize([clip("walk"), clip("cartwheel")], out, count=6, seed=1)
    return out, files


def truth_of(sketch_file: Path) -> dict:
    return json.loads((sketch_file.parent / "truth" / sketch_file.name).read_text())


REST_BONE_M = {c: float(np.linalg.norm(sk.REST_OFFSETS_M[c])) for _, c in sk.bones()}


def check_sketch_and_truth(f: Path, sources: dict[str, int]) -> dict:
    """The sketch loads, holds the 7 strokes in order; its truth is consistent. Returns the truth."""
    assert f.is_file() and (f.parent / "truth" / f.name).is_file()
    s = load_sketch(f)
    assert (s.canvas_width, s.canvas_height) == (CANVAS, CANVAS)
    assert s.parts == sk.PART_NAMES and not s.free_order and s.category is None
    t = truth_of(f)
    assert tuple(t) == TRUTH_KEYS
    assert t["source"] in sources and 0 <= t["frame"] < sources[t["source"]]
    assert f.stem == f"{t['clip']}_{t['frame']:05d}_{f.stem[-3:]}"
    assert t["joint_names"] == list(sk.JOINT_NAMES)
    assert 0.0 <= t["yaw_deg"] < 360.0 and -10.0 <= t["pitch_deg"] <= 30.0
    assert 0.0 < t["body_height_px"] <= 0.75 * CANVAS + 1e-9
    cam = np.array(t["joints_camera"])
    px = np.array(t["joints_canvas"])
    assert cam.shape == (16, 3) and px.shape == (16, 2)
    assert np.all(px >= 0) and np.all(px <= CANVAS)
    # the stated projection: a similarity, scale body_height_px / body height, y flipped
    scale = t["body_height_px"] / sk.body_height_m()
    assert np.abs(cam[0]).max() == 0.0
    expect = px[0] + scale * cam[:, :2] * np.array([1.0, -1.0])
    assert np.abs(px - expect).max() < 1e-6
    # camera joints are the canonical skeleton, rigidly moved
    for p, c in sk.bones():
        assert abs(np.linalg.norm(cam[c] - cam[p]) - REST_BONE_M[c]) < 1e-9
    # turned back out of the camera, the pose faces +z: yaw and pitch are relative to its front
    rot = camera_rotation(torch.tensor([t["yaw_deg"]], dtype=torch.float64),
                          torch.tensor([t["pitch_deg"]], dtype=torch.float64))[0].numpy()
    world = torch.from_numpy(cam @ rot)[None]
    assert abs(float(heading(world)[0])) < 1e-6
    return t


def test_deepmimic_sketches(dm_run):
    out, files = dm_run
    assert len(files) == 6 and all(f.parent == out for f in files)
    sources = {str(clip(n)): load_motion(clip(n)).num_frames for n in ("walk", "cartwheel")}
    truths = [check_sketch_and_truth(f, sources) for f in files]
    assert {t["clip"] for t in truths} <= {"walk", "cartwheel"}
    assert [f.stem[-3:] for f in files] == [f"{i:03d}" for i in range(6)]
    assert len({round(t["yaw_deg"], 6) for t in truths}) == 6
    assert sorted(p.name for p in (out / "truth").iterdir()) == sorted(f.name for f in files)


def test_bvh_and_asf_amc_sketches(tmp_path):
    bvh, amc = shared("cmu_bvh/131_01.bvh"), shared("cmu_asf_amc/lambada.amc")
    for path, name in ((bvh, "131_01"), (amc, "lambada")):
        files = synthesize([path], tmp_path / name, count=2, seed=4)
        sources = {str(path): load_motion(path).num_frames}
        for f in files:
            assert check_sketch_and_truth(f, sources)["clip"] == name


def test_same_seed_same_bytes_other_seed_differs(tmp_path, dm_run):
    src = [clip("walk"), clip("cartwheel")]
    _, first = dm_run
    again = synthesize(src, tmp_path / "a", count=6, seed=1)
    other = synthesize(src, tmp_path / "b", count=6, seed=2)
    for f, g in zip(first, again):
        assert f.name == g.name and f.read_bytes() == g.read_bytes()
        assert (f.parent / "truth" / f.name).read_bytes() == (g.parent / "truth" / g.name).read_bytes()
    assert [f.name for f in first] != [g.name for g in other] or \
        any(f.read_bytes() != g.read_bytes() for f, g in zip(first, other))
    # the noise has its own random stream: switching it off keeps poses, views and sizes
    clean = synthesize(src, tmp_path / "c", count=6, seed=1, noise=NO_NOISE)
    for f, g in zip(first, clean):
        noisy, exact = (json.loads((h.parent / "truth" / h.name).read_text()) for h in (f, g))
        assert noisy.pop("joints_drawn") != exact["joints_drawn"]  # the joints the strokes went through
        assert exact.pop("joints_drawn") == exact["joints_canvas"]  # no noise: the true joints
        assert noisy == exact
        assert f.read_bytes() != g.read_bytes()


def test_noise_free_strokes_run_through_the_true_joints(tmp_path):
    files = synthesize([clip("punch")], tmp_path, count=3, seed=7, noise=NO_NOISE,
                       views=ViewSampling(pitch_deg=(0.0, 0.0)))
    for f in files:
        t = truth_of(f)
        assert t["pitch_deg"] == 0.0
        px = np.array(t["joints_canvas"])
        for stroke, (_, chain) in zip(load_sketch(f).strokes, sk.PARTS):
            ends = px[[sk.JOINT_INDEX[n] for n in chain]]
            pts = stroke.points
            assert np.abs(pts[0] - ends[0]).max() < 1e-9 and np.abs(pts[-1] - ends[-1]).max() < 1e-9
            for j in ends:  # every joint of the chain is drawn exactly
                assert np.linalg.norm(pts - j, axis=1).min() < 1e-9
            # and every sample lies on the polyline through them
            d = []
            for a, b in zip(ends[:-1], ends[1:], strict=True):
                u = b - a
                w = np.clip(((pts - a) @ u) / max(u @ u, 1e-18), 0.0, 1.0)
                d.append(np.linalg.norm(a + w[:, None] * u - pts, axis=1))
            assert np.min(d, axis=0).max() < 1e-9


def test_bad_input(tmp_path):
    walk = clip("walk")
    with pytest.raises(SketchfitError, match="count must be at least 1"):
        synthesize([walk], tmp_path, count=0)
    with pytest.raises(SketchfitError, match="no motion files"):
        synthesize([], tmp_path)
    missing = tmp_path / "nope.bvh"
    with pytest.raises(MotionFormatError, match="nope.bvh: no such file"):
        synthesize([walk, missing], tmp_path)
    broken = tmp_path / "broken.bvh"
    broken.write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(MotionFormatError, match="broken.bvh"):
        synthesize([broken], tmp_path)
    odd = tmp_path / "clip.fbx"
    odd.write_text("x")
    with pytest.raises(MotionFormatError, match="clip.fbx: unknown motion format"):
        synthesize([odd], tmp_path)
    with pytest.raises(SketchfitError, match="body_height_frac"):
        synthesize([walk], tmp_path, body_height_frac=(0.8, 0.5))
    with pytest.raises(SketchfitError, match="pitch_deg"):
        ViewSampling(pitch_deg=(-100.0, 0.0))
    assert not any(tmp_path.glob("*.json"))  # nothing written on an error


# ----------------------------------------------------------------------------- scoring

S_PX = 300.0 / sk.body_height_m()  # px per metre of the hand-made truths
PELVIS = np.array([360.0, 380.0])


def project(cam: np.ndarray) -> np.ndarray:
    return PELVIS + S_PX * cam[:, :2] * np.array([1.0, -1.0])


def rest_truth() -> dict:
    """A hand-made truth: the rest pose seen from the front (world = camera frame)."""
    cam = forward_kinematics(torch.zeros(1, 16, 3, dtype=torch.float64))[0].numpy()
    return {"clip": "rest", "frame": 0, "yaw_deg": 0.0, "pitch_deg": 0.0, "body_height_px": 300.0,
            "joint_names": list(sk.JOINT_NAMES), "joints_camera": cam.tolist(),
            "joints_canvas": project(cam).tolist(), "source": "hand-made"}


def result_doc(cam, canvas, method="none", score=0.9, timing=(4.0, 600.0)) -> dict:
    return {"sketch": "x.json", "candidates": [],
            "pose": {"joint_names": list(sk.JOINT_NAMES), "joints_camera": np.asarray(cam).tolist(),
                     "joints_canvas": np.asarray(canvas).tolist(), "root_orientation": [0.0, 0.0, 0.0],
                     "joint_rotations": [[0.0, 0.0, 0.0]] * 16},
            "score": score, "method": method, "timing_ms": {"retrieval": timing[0], "refinement": timing[1]}}


def write(path: Path, doc) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc))


def arm_forward(cam: np.ndarray) -> np.ndarray:
    """The left arm (hanging straight down in the rest pose) turned 90 degrees to point at the viewer."""
    out = cam.copy()
    sh, el, wr = (sk.JOINT_INDEX[n] for n in ("shoulder_l", "elbow_l", "wrist_l"))
    l1, l2 = REST_BONE_M[el], REST_BONE_M[wr]
    out[el] = cam[sh] + [0.0, 0.0, l1]
    out[wr] = cam[sh] + [0.0, 0.0, l1 + l2]
    return out


def test_scores_zero_for_the_truth_and_by_hand_for_a_turned_arm(tmp_path):
    truth = rest_truth()
    cam = np.array(truth["joints_camera"])
    write(tmp_path / "truth" / "a.json", truth)
    write(tmp_path / "truth" / "b.json", truth)
    write(tmp_path / "truth" / "c.json", truth)
    write(tmp_path / "truth" / "d.json", truth)  # no result
    res = tmp_path / "res"
    write(res / "a.result.json", result_doc(cam, truth["joints_canvas"]))
    turned = arm_forward(cam)
    write(res / "b.result.json", result_doc(turned, project(turned), score=0.5))
    write(res / "c.result.json", result_doc(cam, truth["joints_canvas"], method="pso", timing=(1.0, 2.5)))
    write(res / "e.result.json", result_doc(cam, truth["joints_canvas"]))  # no truth
    (res / "b.bvh").write_text("ignored")
    (res / "summary.csv").write_text("ignored")

    rep = score_results(res, tmp_path)  # the folder holding truth/ is accepted as well
    assert rep.truth_dir == str(tmp_path / "truth")
    assert [r.stem for r in rep.rows] == ["a", "b", "c"]
    assert rep.missing_truth == ("e",) and rep.missing_results == ("d",)
    a, b, c = rep.rows
    assert a.err2d_px == 0.0 and a.err3d_deg == 0.0 and a.err2d_pct == 0.0
    assert a.timing_ms == 604.0 and a.method == "none" and a.score == 0.9
    # by hand: the elbow moves S*l1 px and the wrist S*(l1+l2) px on the canvas; two of
    # the 15 bones turn by 90 degrees
    l1, l2 = REST_BONE_M[sk.JOINT_INDEX["elbow_l"]], REST_BONE_M[sk.JOINT_INDEX["wrist_l"]]
    assert b.err2d_px == pytest.approx(S_PX * (2 * l1 + l2) / 16, rel=1e-12)
    assert b.err2d_pct == pytest.approx(100 * S_PX * (2 * l1 + l2) / 16 / 300.0, rel=1e-12)
    assert b.err3d_deg == pytest.approx(2 * 90.0 / 15, rel=1e-12)
    assert b.err3d_flip_deg <= b.err3d_deg and b.score == 0.5
    assert c.method == "pso" and c.timing_ms == 3.5

    s = rep.summary
    assert list(s) == ["none", "pso"] and s["none"]["count"] == 2 and s["pso"]["count"] == 1
    assert s["none"]["err3d_deg"] == {"mean": pytest.approx(6.0), "median": pytest.approx(6.0)}
    assert s["none"]["score"] == {"mean": pytest.approx(0.7), "median": pytest.approx(0.7)}
    md = rep.markdown()
    assert "| none | 2 |" in md and "| pso | 1 |" in md
    assert "results without truth: e" in md and "truths without a result: d" in md

    out = rep.to_csv(tmp_path / "scores.csv")
    with out.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert [(r["stem"], r["status"]) for r in rows] == [("a", "ok"), ("b", "ok"), ("c", "ok"), ("e", "no_truth"),
                                                        ("d", "no_result")]
    assert float(rows[1]["err3d_deg"]) == pytest.approx(12.0) and rows[3]["err2d_px"] == ""


def test_result_equal_to_synthetic_truth_scores_zero(tmp_path, dm_run):
    out, files = dm_run
    for f in files[:3]:
        t = truth_of(f)
        write(tmp_path / f"{f.stem}.result.json", result_doc(t["joints_camera"], t["joints_canvas"]))
    rep = score_results(tmp_path, out / "truth")
    assert len(rep.rows) == 3 and set(rep.missing_results) == {f.stem for f in files[3:]}
    assert all(r.err2d_px == 0.0 and r.err3d_deg == 0.0 and r.err3d_flip_deg == 0.0 for r in rep.rows)
    assert math.isclose(rep.summary["none"]["err2d_pct"]["median"], 0.0)


@pytest.mark.parametrize("breakage, key", [
    (lambda d: "{not json", "not valid JSON"),
    (lambda d: {k: v for k, v in d.items() if k != "timing_ms"}, "missing key 'timing_ms'"),
    (lambda d: {**d, "pose": {k: v for k, v in d["pose"].items() if k != "joints_canvas"}},
     "pose: missing key 'joints_canvas'"),
    (lambda d: {**d, "pose": {**d["pose"], "joints_camera": d["pose"]["joints_camera"][:15]}},
     r"pose.joints_camera: expected 16 \[x, y, z\] lists"),
    (lambda d: {**d, "pose": {**d["pose"], "joints_canvas": [[1.0, 2.0, 3.0]] * 16}},
     r"pose.joints_canvas\[0\]: expected \[x, y\]"),
    (lambda d: {**d, "score": "high"}, "score: expected a number"),
    (lambda d: {**d, "timing_ms": {"retrieval": 1.0}}, "timing_ms: missing key 'refinement'"),
])
def test_broken_result_file_is_named(tmp_path, breakage, key):
    truth = rest_truth()
    write(tmp_path / "truth" / "a.json", truth)
    doc = breakage(result_doc(truth["joints_camera"], truth["joints_canvas"]))
    p = tmp_path / "res" / "a.result.json"
    p.parent.mkdir()
    p.write_text(doc if isinstance(doc, str) else json.dumps(doc))
    with pytest.raises(FormatError, match=r"a\.result\.json: " + key) as e:
        load_result(p)
    assert isinstance(e.value, SketchfitError)
    # scoring a folder goes on past it: the file is listed with the same reason, not scored
    write(tmp_path / "truth" / "b.json", truth)
    write(p.parent / "b.result.json", result_doc(truth["joints_camera"], truth["joints_canvas"]))
    rep = score_results(p.parent, tmp_path / "truth")
    assert [r.stem for r in rep.rows] == ["b"] and not rep.missing_results and not rep.missing_truth
    ((file, reason),) = rep.unreadable
    assert file == str(p) and re.search(r"a\.result\.json: " + key, reason)
    assert "1 files could not be read" in rep.markdown() and "a,unreadable" in rep.csv_text()


def test_broken_truth_and_missing_folders(tmp_path):
    truth = rest_truth()
    del truth["body_height_px"]
    write(tmp_path / "truth" / "a.json", truth)
    (tmp_path / "res").mkdir()
    ((_, reason),) = score_results(tmp_path / "res", tmp_path / "truth").unreadable
    assert re.search(r"a\.json: missing key 'body_height_px'", reason)
    with pytest.raises(SketchfitError, match="no such results folder"):
        score_results(tmp_path / "nope", tmp_path / "truth")


def test_fixed_views_and_a_body_too_big_for_the_canvas(tmp_path):
    from sketchfit.render.views import ViewSet

    files = synthesize([clip("walk")], tmp_path, count=3, seed=3, views=ViewSet((90.0, 270.0), (0.0, 15.0)),
                       body_height_frac=(1.0, 1.0), margin_frac=0.05)
    for f in files:
        t = truth_of(f)
        assert (t["yaw_deg"], t["pitch_deg"]) in ((90.0, 0.0), (270.0, 15.0))
        px = np.array(t["joints_canvas"])
        # a standing body 720 px tall does not fit inside the margins: shrunk, and the truth says by how much
        assert t["body_height_px"] < CANVAS
        assert px.min() >= 0.05 * CANVAS - 1e-9 and px.max() <= 0.95 * CANVAS + 1e-9
        assert np.isclose(np.ptp(px, axis=0).max(), 0.9 * CANVAS)
