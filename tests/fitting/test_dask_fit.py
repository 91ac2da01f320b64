"""Batch fitting on a Dask ``LocalCluster`` of 2 workers (issue 15, item 1): the same result
files as a serial run, resume, a worker killed during a task. Skipped with the reason
without the ``dask`` extra (``.ci/run`` installs it)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from sketchfit.cli import main
from sketchfit.fitting.synth import synthesize
from sketchfit.mocap.deepmimic import default_clip_paths

pytest.importorskip("distributed", reason="the dask extra (pip install -e '.[dask]') runs these")

COUNTS = ["--method", "pso+grad", "--particles", "6", "--iterations", "4", "--quiet"]  # no budget: deterministic


@pytest.fixture(scope="module")
def sketches(tmp_path_factory):
    return sorted(synthesize(default_clip_paths()[:2], tmp_path_factory.mktemp("sketches"), count=8, seed=7))


def rows(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def poses(out: Path) -> dict[str, np.ndarray]:
    return {p.name: np.asarray(json.loads(p.read_text())["pose"]["euler_xzy_rad"]) for p in out.glob("*.result.json")}


@pytest.mark.slow
def test_a_dask_fit_gives_the_serial_fits_results_and_resumes(db_file, sketches, tmp_path):
    assert len(sketches) == 8
    files = [str(s) for s in sketches]
    assert main(["fit", *files, "--database", db_file, "--out", str(tmp_path / "serial"), *COUNTS]) == 0
    assert main(["fit", *files, "--database", db_file, "--out", str(tmp_path / "dask"), "--scheduler", "local:2",
                 *COUNTS]) == 0
    serial, dask = poses(tmp_path / "serial"), poses(tmp_path / "dask")
    assert sorted(serial) == sorted(dask) and len(dask) == 8
    for name in serial:
        assert np.abs(serial[name] - dask[name]).max() < 1e-6, name
    for ext in (".bvh", ".glb", ".png"):
        assert len(list((tmp_path / "dask").glob(f"*{ext}"))) == 8
    key = lambda r: (r["file"], r["status"], r["score"])  # noqa: E731 (timings differ)
    assert sorted(map(key, rows(tmp_path / "serial"))) == sorted(map(key, rows(tmp_path / "dask")))
    # resume: half the results gone; a second Dask run fits only those and ends with the same summary
    for p in sorted((tmp_path / "dask").glob("*.result.json"))[:4]:
        p.unlink()
    assert main(["fit", *files, "--database", db_file, "--out", str(tmp_path / "dask"), "--scheduler", "local:2",
                 *COUNTS]) == 0
    assert sorted(map(key, rows(tmp_path / "dask"))) == sorted(map(key, rows(tmp_path / "serial")))


@pytest.mark.slow
def test_a_worker_killed_during_a_task_does_not_lose_the_sketch(db_file, sketches, tmp_path):
    """One worker process is killed while the tasks run: the scheduler runs its task again on the other."""
    import distributed

    from sketchfit import cluster as cluster_mod

    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       host="127.0.0.1")
    killed = []
    real = cluster_mod.connect

    def connect(scheduler):
        client = distributed.Client(cluster)

        def kill_one():  # as soon as a task runs, kill the process of a worker that has one
            while not killed:
                busy = [w for w, tasks in client.processing().items() if tasks]
                if busy:
                    pid = client.run(os.getpid, workers=[busy[0]])[busy[0]]
                    os.kill(pid, 9)
                    killed.append(pid)
                time.sleep(0.05)

        threading.Thread(target=kill_one, daemon=True).start()
        return client, None

    cluster_mod.connect = connect
    try:
        out = tmp_path / "out"
        slow = ["--method", "pso", "--particles", "30", "--iterations", "60", "--quiet"]
        assert main(["fit", *map(str, sketches), "--database", db_file, "--out", str(out), "--scheduler", "local:2",
                     *slow]) == 0
    finally:
        cluster_mod.connect = real
        cluster.close()
    assert killed, "no worker was killed"
    assert [r["status"] for r in rows(out)] == ["ok"] * 8 and len(list(out.glob("*.result.json"))) == 8


def test_a_bad_scheduler_is_one_clear_line(db_file, sketches, tmp_path, capsys):
    rc = main(["fit", str(sketches[0]), "--database", db_file, "--out", str(tmp_path / "o"), "--scheduler", "local:x",
               "--quiet"])
    assert rc != 0 and "local:N" in capsys.readouterr().err


def _stable(summary: list[dict]) -> list[tuple]:
    """Summary rows without the timings (which differ between runs)."""
    return sorted((r["file"], r["status"], r["score"], r["start_score"], r["top1_clip"], r["top1_frame"])
                  for r in summary)


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="signals a process group")
def test_ctrl_c_mid_way_then_resume_gives_the_uninterrupted_summary(db_file, sketches, tmp_path):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) while the Dask run
    fits: exit 130, a summary of what finished, only complete files; resumed, the summary of
    an uninterrupted run."""
    files = [str(s) for s in sketches]
    slow = ["--method", "pso", "--particles", "16", "--iterations", "30", "--quiet"]
    whole = tmp_path / "whole"
    assert main(["fit", *files, "--database", db_file, "--out", str(whole), *slow]) == 0
    out = tmp_path / "cut"
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[2]))
    cmd = [sys.executable, "-m", "sketchfit.cli", "fit", *files, "--database", db_file, "--out", str(out),
           "--scheduler", "local:2", *slow]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.monotonic() + 180
    while len(list(out.glob("*.result.json"))) < 2 and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before the test could interrupt it"
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert "Traceback" not in stderr
    summary = rows(out)
    done = {r["file"] for r in summary if r["status"] == "ok"}
    assert len(summary) == 8 and 2 <= len(done) < 8, [r["status"] for r in summary]
    assert {r["status"] for r in summary} == {"ok", "interrupted"}
    results = list(out.glob("*.result.json"))
    assert len(results) == len(done)
    for f in results:
        json.loads(f.read_text())  # complete
    assert not [p for p in out.iterdir() if p.name.startswith(".")], "a temporary file was left behind"
    rc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert rc.returncode == 0, rc.stderr[-2000:]
    assert f"{len(done)} already done" in rc.stdout
    assert _stable(rows(out)) == _stable(rows(whole))


@pytest.mark.parametrize("scheduler, says", [
    ("local:100000", "at most"),
    ("tcp://127.0.0.1:1", "cannot reach the Dask scheduler at tcp://127.0.0.1:1: Connection refused"),
    ("", "is empty"),
    ("  ", "is empty"),
    ("local:zero", "whole number"),
    ("ftp://127.0.0.1:21", "expected local:N or tcp://host:port"),
    ("tcp://127.0.0.1", "expected local:N or tcp://host:port"),
], ids=["too-many-workers", "refused-port", "empty", "blank", "not-a-count", "other-scheme", "no-port"])
def test_a_scheduler_that_cannot_work_is_one_line_exit_2_and_leaves_no_folder(sketches, tmp_path, capsys,
                                                                              scheduler, says):
    """Before: local:100000 started no worker in 200 s and grew past 1 GiB, a refused port waited
    the whole 20 s timeout, an empty one fitted here silently, and an empty --out stayed behind."""
    out = tmp_path / "out"
    code = main(["fit", str(sketches[0]), "--out", str(out), "--scheduler", scheduler, "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and says in err and len(err.strip().splitlines()) == 1, err
    assert not out.exists()
    cfg = tmp_path / "fit.yaml"  # a config's scheduler: key is checked the same way
    cfg.write_text(f"sketches: [{sketches[0]}]\nout: {out}\nscheduler: '{scheduler}'\n")
    assert main(["fit", "--config", str(cfg), "--quiet"]) == 2 and says in capsys.readouterr().err
    assert not out.exists()


def test_the_local_worker_limit_is_the_machines_cores():
    from sketchfit.cluster import check_scheduler, max_local_workers

    n = max_local_workers()
    assert check_scheduler(f"local:{n}") == n and check_scheduler("tcp://10.0.0.1:8786") == ("10.0.0.1", 8786)
