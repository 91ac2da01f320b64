"""The one worker (issue 24, item 3): the batch pool, the Dask task and the app's fitting
process all start, fit and fail through :mod:`sketchfit.fitting.worker`, in one wording."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest
from conftest import densify, figure

from sketchfit.database.store import save_database
from sketchfit.errors import SketchfitError
from sketchfit.fitting import batch, dask_fit, worker
from sketchfit.fitting.fitter import FitSettings
from sketchfit.formats.sketch import Sketch, Stroke
from sketchfit.formats.sketchfile import save_sketch
from sketchfit.refine import PSO, RefineConfig
from sketchfit.refine.registry import load_plugins

FAILING = str(Path(__file__).resolve().parents[1] / "plugins" / "failing_stage.py")
SAID = "the fit failed: RuntimeError: kaboom in a researcher's stage"


def test_a_failure_is_worded_once():
    assert worker.failure_reason(SketchfitError("walk.json: strokes[2]: NaN")) == "walk.json: strokes[2]: NaN"
    assert worker.failure_reason(ValueError("top_k must be >= 1")) == "top_k must be >= 1"
    assert worker.failure_reason(RuntimeError("boom")) == "the fit failed: RuntimeError: boom"
    assert worker.failure_reason(KeyError()) == "the fit failed: KeyError"
    assert worker.failure_reason(ValueError()) == "the fit failed: ValueError"  # no message: its type
    # the three workers say it with the same function
    assert batch.failure_reason is dask_fit.failure_reason is worker.failure_reason


@pytest.fixture(scope="module")
def sketch(small_db):
    from sketchfit.core import skeleton as sk

    return Sketch(720, 720, tuple(Stroke(part, densify(p)) for part, p in zip(sk.PART_NAMES, figure(small_db, 20))))


@pytest.fixture(scope="module")
def failing():
    load_plugins([FAILING])
    return FitSettings(method="pso+explode", plugins=(FAILING,), refine=RefineConfig(pso=PSO(particles=6, iterations=3)))


def test_fit_one_gives_a_result_or_the_reason(small_db, sketch, failing):
    ok = worker.fit_one(small_db, sketch, dataclasses.replace(failing, method="pso"), "probe")
    assert ok.error is None and ok.result.method == "pso" and ok.result.sketch == "probe"
    bad = worker.fit_one(small_db, sketch, failing, "probe")
    assert bad.result is None and bad.error == SAID


def test_every_worker_reports_a_failing_stage_in_the_same_words(small_db, sketch, failing, tmp_path):
    # the batch run (one process), its summary row
    f = tmp_path / "s.json"
    save_sketch(sketch, f)
    db_file = str(save_database(small_db, tmp_path / "small.npz"))
    cfg = batch.FitConfig(**{k.name: getattr(failing, k.name) for k in dataclasses.fields(FitSettings)},
                          sketches=(str(f),), database=db_file, out=str(tmp_path / "out"))
    report = batch.run_fit(cfg)
    assert report.failed == ((str(f), SAID),)
    with open(tmp_path / "out" / "summary.csv", newline="") as fh:
        assert [r["error"] for r in csv.DictReader(fh)] == [SAID]
    # the Dask task, run here as a worker would run it
    assert dask_fit.fit_task("s.json", sketch, failing, db_file) == ("error", SAID)
    # the app's fit (in a thread here; tests/ui/test_live.py runs it in the fitting process too)
    from sketchfit.ui import live as L

    store = L.PageStore()
    L.stroke(small_db, store, {"page": "page-aaaaaaaa", "serial": 1,
                               "strokes": [{"points": np.asarray(s.points).tolist()} for s in sketch.strokes]})
    *_, last = L.fit_stream(small_db, store.get("page-aaaaaaaa"), "pso+explode", 1.0)
    assert last.done and last.error == SAID


def test_a_worker_database_loads_once_per_path(small_db, tmp_path):
    path = str(save_database(small_db, tmp_path / "small.npz"))
    first = worker.process_database(path)
    assert worker.process_database(path) is first
    assert first.num_entries == small_db.num_entries
    with pytest.raises(SketchfitError):
        worker.process_database(str(tmp_path / "missing.npz"))
    assert worker.process_database(path) is first  # a load that failed changed nothing
    other = str(save_database(small_db, tmp_path / "other.npz"))
    assert worker.process_database(other) is not first  # another database: that one is loaded
