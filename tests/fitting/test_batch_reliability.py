"""Batch fitting that never loses or silently replaces work (issue 16): output collisions,
resume that trusts only real results, Ctrl-C and kills with worker processes, errors that
name their file."""

from __future__ import annotations

import csv
import io
import json
import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from sketchfit.cli import main
from sketchfit.database.store import load_database, sign_arrays
from sketchfit.database.table import DatabaseError
from sketchfit.fitting.synth import synthesize
from sketchfit.mocap.deepmimic import default_clip_paths

ROOT = Path(__file__).resolve().parents[2]
# db_file: the session's database file (conftest); what these runs check does not depend on its entries


@pytest.fixture(scope="module")
def sketches(tmp_path_factory):
    out = tmp_path_factory.mktemp("sketches")
    synthesize(default_clip_paths()[:2], out, count=4, seed=5)
    return sorted(out.glob("*.json"))


def cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "sketchfit.cli", *args], env=env, capture_output=True, text=True,
                          timeout=timeout)


def rows(summary: Path) -> list[dict]:
    with open(summary, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_two_inputs_with_the_same_name_are_refused_before_any_work(db_file, sketches, tmp_path, capsys):
    """Before: the second result overwrote the first and the summary listed both as ok."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir(), b.mkdir()
    (a / "take.json").write_bytes(sketches[0].read_bytes())
    (b / "take.json").write_bytes(sketches[1].read_bytes())
    out = tmp_path / "out"
    assert main(["fit", str(a / "take.json"), str(b / "take.json"), "--database", db_file, "--out", str(out),
                 "--method", "none", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(a / "take.json") in err and str(b / "take.json") in err and "take.result.json" in err
    assert not out.exists()  # nothing written


def test_resume_refits_a_result_file_that_is_json_but_not_a_result(db_file, sketches, tmp_path, capsys):
    """Before: ``{}`` or a list counted as done and the summary failed."""
    out = tmp_path / "out"
    args = ["fit", *map(str, sketches[:3]), "--database", db_file, "--out", str(out), "--method", "none", "--quiet"]
    assert main(args) == 0
    first = rows(out / "summary.csv")
    (out / f"{sketches[0].stem}.result.json").write_text("{}")
    (out / f"{sketches[1].stem}.result.json").write_text("[1, 2]")
    capsys.readouterr()
    assert main(args) == 0
    io_ = capsys.readouterr()
    for s in sketches[:2]:
        assert f"{s}: the earlier result does not read back" in io_.err and "fitting it again" in io_.err
    assert "1 already done" in io_.out
    again = rows(out / "summary.csv")
    assert [(r["file"], r["status"], r["score"]) for r in again] == [(r["file"], r["status"], r["score"]) for r in first]
    json.loads((out / f"{sketches[0].stem}.result.json").read_text())["pose"]  # a real result again


def test_resume_refits_what_was_fitted_with_other_settings_and_names_the_difference(db_file, sketches, tmp_path,
                                                                                    capsys):
    """Before: ``--method none`` then ``--method pso --seed 7`` said "0 fitted (3 already done)"
    and the summary still said ``none``."""
    out = tmp_path / "out"
    base = ["fit", *map(str, sketches[:3]), "--database", db_file, "--out", str(out), "--quiet"]
    assert main(base + ["--method", "none"]) == 0
    capsys.readouterr()
    assert main(base + ["--method", "pso", "--seed", "7"]) == 0
    io_ = capsys.readouterr()
    assert "3 fitted" in io_.out.replace("fitted:   3", "3 fitted") and "0 already done" in io_.out
    assert io_.err.count("fitted before with other settings (method: none -> pso; seed: 0 -> 7)") == 3
    assert {r["method"] for r in rows(out / "summary.csv")} == {"pso"}
    doc = json.loads((out / f"{sketches[0].stem}.result.json").read_text())
    assert doc["settings"]["method"] == "pso" and doc["settings"]["refine"]["pso"]["particles"] > 0
    assert main(base + ["--method", "pso", "--seed", "7"]) == 0  # the same settings: resumed, nothing to do
    assert "3 already done" in capsys.readouterr().out
    other = tmp_path / "other.npz"
    other.write_bytes(Path(db_file).read_bytes())
    assert main([*base[:4], "--database", str(other), "--out", str(out), "--quiet", "--method", "pso",
                 "--seed", "7"]) == 0  # another database file: fitted again
    io_ = capsys.readouterr()
    assert "0 already done" in io_.out and "database:" in io_.err


@pytest.mark.slow
def test_a_file_name_that_is_not_utf8_is_fitted_and_summarised_on_every_run(db_file, sketches, tmp_path):
    """Before: the summary could not be written (every rerun failed)."""
    folder = tmp_path / "in"
    folder.mkdir()
    name = os.fsdecode(b"caf\xe9.json")
    (folder / name).write_bytes(sketches[0].read_bytes())
    out = tmp_path / "out"
    for _ in range(2):
        r = cli("fit", str(folder / "*.json"), "--database", db_file, "--out", str(out), "--method", "none", "--quiet")
        assert r.returncode == 0, r.stderr
        (row,) = rows(out / "summary.csv")
        assert row["status"] == "ok" and row["file"].endswith("caf\\xe9.json")


@pytest.mark.slow
def test_a_bad_database_with_jobs_is_one_line_and_exit_2(sketches, tmp_path):
    """Before: one traceback per worker (the pool initializer)."""
    for bad in (tmp_path / "missing.npz", tmp_path / "junk.npz"):
        if bad.name == "junk.npz":
            bad.write_bytes(b"not a database")
        r = cli("fit", *map(str, sketches), "--database", str(bad), "--out", str(tmp_path / "out"), "--jobs", "2",
                "--method", "none", "--quiet")
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and r.stderr.count("\n") == 1 and str(bad) in r.stderr, r.stderr


def crafted(db_file: str, path: Path, change) -> Path:
    """A copy of the database whose metadata ``change(meta)`` altered, with a valid checksum."""
    with np.load(db_file, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes().decode())
    meta = change(meta)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    arrays = sign_arrays(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())
    assert zipfile.is_zipfile(path)
    return path


@pytest.mark.parametrize("change", [
    lambda m: [m],
    lambda m: {**m, "clip_names": "walk"},
    lambda m: {**m, "clip_names": []},
    lambda m: {**m, "categories": [1, 2]},
    lambda m: {k: v for k, v in m.items() if k != "config"},
    lambda m: {**m, "info": 3},
], ids=["a-list", "names-a-string", "no-clip-names", "numbers", "no-config", "info-a-number"])
def test_a_database_with_a_valid_checksum_but_malformed_metadata_is_an_error_naming_it(db_file, tmp_path, change):
    """Before: a traceback."""
    bad = crafted(db_file, tmp_path / "crafted.npz", change)
    with pytest.raises(DatabaseError, match="crafted.npz"):
        load_database(bad)


def test_the_crafted_database_check_is_what_catches_it(db_file, tmp_path):
    """The probe: the same crafting with no change loads (so the test above tests the metadata)."""
    assert load_database(crafted(db_file, tmp_path / "same.npz", lambda m: m)).num_entries > 0


def children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                stat = Path(f"/proc/{d}/stat").read_text()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                out.append(int(d))
    return out


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def start_jobs_run(db_file: str, tmp_path: Path, n: int = 16) -> tuple[subprocess.Popen, Path]:
    src = tmp_path / "many"
    synthesize(default_clip_paths()[:2], src, count=n, seed=9)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    proc = subprocess.Popen([sys.executable, "-m", "sketchfit.cli", "fit", str(src / "*.json"), "--database", db_file,
                             "--out", str(out), "--jobs", "2", "--method", "pso", "--particles", "12",
                             "--iterations", "10", "--quiet"], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            # as from a terminal: a shell's background job (CI) inherits SIGINT ignored
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 180
    while len(list(out.glob("*.result.json"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    return proc, out


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ctrl_c_stops_a_jobs_run_within_5_s_with_a_summary_of_what_finished(db_file, tmp_path):
    """Before: all 16 were fitted over the next 13 s, then exit 130 with no summary."""
    proc, out = start_jobs_run(db_file, tmp_path)
    workers = children(proc.pid)
    assert proc.poll() is None and workers, "the run ended before the test could interrupt it"
    t0 = time.monotonic()
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=30)
    took = time.monotonic() - t0
    print(f"SIGINT -> exit in {took:.2f} s")
    assert proc.returncode == 130 and took < 5.0, (proc.returncode, took, stderr)
    assert "Traceback" not in stderr
    summary = rows(out / "summary.csv")
    done = {r["file"] for r in summary if r["status"] == "ok"}
    assert len(summary) == 16 and 2 <= len(done) < 16
    assert {r["status"] for r in summary} == {"ok", "interrupted"}
    assert len(list(out.glob("*.result.json"))) == len(done)  # the summary tells the truth
    time.sleep(1.0)
    assert not [w for w in workers if alive(w)], "workers outlived the interrupted run"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_their_parent(db_file, tmp_path):
    """Before: after the parent was killed, the workers went on and then sat idle (~620 MB each)."""
    proc, _ = start_jobs_run(db_file, tmp_path)
    workers = children(proc.pid)
    assert proc.poll() is None and workers
    os.kill(proc.pid, signal.SIGKILL)  # the parent alone
    proc.wait()
    deadline = time.monotonic() + 10
    while [w for w in workers if alive(w)] and time.monotonic() < deadline:
        time.sleep(0.1)
    left = [w for w in workers if alive(w)]
    for w in left:
        os.kill(w, signal.SIGKILL)
    assert not left, f"workers {left} still alive 10 s after their parent was killed"


def test_score_goes_past_a_bad_result_file_and_names_it(db_file, tmp_path, capsys):
    """Before: `score` stopped at the first bad result file."""
    src = tmp_path / "sk"
    synthesize(default_clip_paths()[:1], src, count=3, seed=2)
    out = tmp_path / "out"
    assert main(["fit", str(src / "*.json"), "--database", db_file, "--out", str(out), "--method", "none",
                 "--quiet"]) == 0
    first = sorted(out.glob("*.result.json"))[0]
    first.write_text("[]")
    capsys.readouterr()
    assert main(["score", str(out), str(src), "--no-decomposition", "--csv", str(tmp_path / "s.csv")]) == 1
    io_ = capsys.readouterr()
    assert f"{first}:" in io_.err and "| none | 2 |" in io_.out
    statuses = [r["status"] for r in rows(tmp_path / "s.csv")]
    assert statuses.count("ok") == 2 and statuses.count("unreadable") == 1


BVH = """HIERARCHY
ROOT Foo
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Bar
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 10 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 0 0 0 0 0 0 0 0
0 0 0 0 0 0 0 0 0
"""


@pytest.mark.slow
def test_build_db_names_the_clip_it_cannot_map_and_says_how_to_map_it(tmp_path):
    """Before: it did not say which file, and suggested --map / --asf, which build-db lacks."""
    clips = tmp_path / "clips"
    clips.mkdir()
    (clips / "robot.bvh").write_text(BVH)
    cfg = tmp_path / "db.yaml"
    cfg.write_text(f"sources:\n  - path: {clips}\n")
    r = cli("build-db", "--config", str(cfg), "--out", str(tmp_path / "x.npz"), "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert str(clips / "robot.bvh") in r.stderr and "`map:`" in r.stderr, r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_a_config_that_is_not_utf8_is_named(tmp_path, capsys):
    """Before: the error did not name the file."""
    cfg = tmp_path / "fit.yaml"
    cfg.write_bytes("method: none\n# caf\xe9\n".encode("latin-1"))
    assert main(["fit", "--config", str(cfg)]) == 2
    err = capsys.readouterr().err
    assert str(cfg) in err and "UTF-8" in err and err.count("\n") == 1
