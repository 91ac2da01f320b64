"""Bounded work for any input (issue 16): random and adversarial strokes thrown at the
retrieval session, the CLI's sketch reader and fit, and the UI's stroke handler. Each call
either succeeds within a fixed time and memory bound or raises the documented error.

The fuzzing runs in a subprocess so that its peak resident memory can be measured."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest


FUZZ = r'''
import json, math, resource, sys, time
import numpy as np, torch
torch.set_num_threads(1)
sys.path.insert(0, sys.argv[1])
from conftest import SMALL
from sketchfit.database import build_database
from sketchfit.errors import SketchfitError
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.formats.sketchfile import parse_sketch
from sketchfit.core import skeleton as sk
from sketchfit.retrieval import RetrievalSession
from sketchfit.ui import handlers as H

db = build_database(SMALL)  # its own build, not the session's: this script runs in a fresh interpreter (run_measured)
from sketchfit.refine import warm_up
warm_up()  # torch's one-time import (1 s) is the process's, not a call's
W = 720
rng = np.random.default_rng(int(sys.argv[2]))
TRUNK = np.array([[360.0, 200.0], [360.0, 420.0]])

def zigzag():
    n = int(rng.integers(3, 5000))
    x = np.linspace(rng.uniform(-W, 0), rng.uniform(W, 2 * W), n)
    y = 360 + rng.uniform(1, 1000) * (np.arange(n) % 2 - 0.5)
    return np.stack([x, y], 1)

def edges():  # huge coordinates, still within one canvas size of it
    n = int(rng.integers(2, 50))
    return rng.choice([-W + 1e-6, 2 * W - 1e-6], size=(n, 2))

def repeated():
    return np.full((int(rng.integers(2, 20000)), 2), rng.uniform(0, W))

def many():  # 100,000 points: a scribble (short) or spread out (far too long)
    if rng.random() < 0.5:
        return 360 + np.cumsum(rng.normal(0, 0.02, (100_000, 2)), 0)
    return rng.uniform(0, W, (100_000, 2))

def too_many():
    return rng.uniform(0, W, (100_001, 2))

def uniform():
    return rng.uniform(-W, 2 * W, (int(rng.integers(2, 3000)), 2))

def nan():
    p = uniform()
    p[int(rng.integers(len(p)))] = rng.choice([np.nan, np.inf, -np.inf])
    return p

def tiny():
    return rng.uniform(0, W, (int(rng.integers(0, 2)), 2))

def plausible():  # a mouse stroke: a few hundred points, a few px apart, on the canvas
    n = int(rng.integers(2, 400))
    return np.clip(rng.uniform(150, 570, 2) + np.cumsum(rng.normal(0, 3, (n, 2)), 0), 0, W)

KINDS = [zigzag, edges, repeated, many, uniform, nan, tiny, too_many] + [plausible] * 8
DOCUMENTED = (ValueError, SketchfitError)  # FormatError is a SketchfitError

def sketch_strokes():
    k = int(rng.integers(1, 8))
    out = [TRUNK if rng.random() < 0.5 else KINDS[int(rng.integers(len(KINDS)))]()]
    out += [KINDS[int(rng.integers(len(KINDS)))]() for _ in range(k - 1)]
    return out

worst, calls, outcome = {}, 0, {"ok": 0, "refused": 0}
def timed(where, fn):
    global calls
    t = time.perf_counter()
    try:
        fn()
        outcome["ok"] += 1
    except DOCUMENTED:
        outcome["refused"] += 1
    dt = time.perf_counter() - t
    worst[where] = max(worst.get(where, 0.0), dt)
    calls += 1

for case in range(int(sys.argv[3])):
    strokes = sketch_strokes()
    def session():
        s = RetrievalSession(db, index="exact", canvas_px=W)
        for p in strokes:
            s.add_stroke(p)
    def cli():
        doc = {"canvas": {"width": W, "height": W},
               "strokes": [{"part": sk.PART_NAMES[i], "points": p.tolist()} for i, p in enumerate(strokes)]}
        sketch = parse_sketch(json.loads(json.dumps(doc, allow_nan=True)), "fuzz.json")
        Fitter(db, FitSettings(method="none" if case % 4 else "pso+grad", time_budget_s=0.5)).fit(sketch)
    def ui():
        H.update_strokes(db, None, H.parse_strokes([{"points": p.tolist()} for p in strokes], W))
    timed("session", session)
    timed("cli", cli)
    timed("ui", ui)
for bad in (torch.zeros(5, 2, dtype=torch.bool), torch.zeros(5, 2, dtype=torch.complex64), np.array([["1", "2"]] * 3)):
    timed("session", lambda: RetrievalSession(db, index="exact").add_stroke(bad))
def peak_rss_mb():
    # VmHWM: this process's own peak (ru_maxrss keeps the forking parent's peak across exec)
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"worst_s": worst, "calls": calls, **outcome, "peak_rss_mb": peak_rss_mb()}))
'''


@pytest.mark.slow
def test_any_stroke_is_described_within_fixed_time_and_memory_or_refused(tmp_path):
    from conftest import run_measured

    out = run_measured(tmp_path, FUZZ, "16", "40")
    assert out["calls"] == 3 * 40 + 3 and out["ok"] > 10 and out["refused"] > 10
    assert max(out["worst_s"].values()) < 2.0, out  # a 0.5 s fit, or a describe of a bounded stroke
    assert out["peak_rss_mb"] < 1500, out  # the process with torch and a small database: ~400 MB


# ----------------------------------------------------------------------------- the defects, one by one

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from sketchfit.errors import SketchfitError  # noqa: E402
from sketchfit.formats.sketchfile import parse_sketch  # noqa: E402
from sketchfit.retrieval import RetrievalSession  # noqa: E402
from sketchfit.ui import handlers as H  # noqa: E402


def zigzag(n: int, amplitude: float = 600.0) -> np.ndarray:
    x = np.linspace(60, 660, n)
    return np.stack([x, 360 + amplitude / 2 * (np.arange(n) % 2 * 2 - 1)], 1)


TRUNK = np.array([[360.0, 200.0], [360.0, 300.0], [360.0, 420.0]])


def test_the_17_kb_zigzag_sketch_is_refused_naming_the_stroke_in_library_cli_and_ui(small_db):
    """Before: retrieval tried to allocate 7.2 GB in one tensor (and a 10,000-point zigzag trunk
    ran 26 s in 3 GB)."""
    s = RetrievalSession(small_db, index="exact")
    s.add_stroke(TRUNK)
    with pytest.raises(ValueError, match=r"stroke 2: the stroke is \d+ px long"):
        s.add_stroke(zigzag(1000))
    with pytest.raises(ValueError, match="stroke 1: .* times the canvas"):
        RetrievalSession(small_db, index="exact").add_stroke(zigzag(10_000))
    doc = {"canvas": {"width": 720, "height": 720}, "strokes": [
        {"part": "trunk", "points": TRUNK.tolist()}, {"part": "shoulder_l", "points": zigzag(1000).round(1).tolist()}]}
    assert 15_000 < len(json.dumps(doc)) < 20_000  # the 17 KB
    with pytest.raises(SketchfitError, match=r"zig.json: strokes\[1\].points: the stroke is"):
        parse_sketch(doc, "zig.json")
    with pytest.raises(SketchfitError, match="stroke 2: the stroke is"):
        H.parse_strokes([{"points": TRUNK.tolist()}, {"points": zigzag(1000).tolist()}], 720)


def test_a_long_stroke_within_the_budget_is_described_from_a_bounded_number_of_samples(small_db):
    """A 20,000-point stroke drawn back and forth within the length budget: described from at
    most MAX_DESCRIBE_POINTS points and MAX_INK_SAMPLES ink samples, like its resampled self."""
    from sketchfit.descriptor import softbin
    from sketchfit.render.polylines import resample

    pts = torch.from_numpy(zigzag(20_000, amplitude=0.3))
    cfg = small_db.arp
    whole = softbin.arp_from_polylines([pts], cfg, (360.0, 360.0), 200.0, canvas_px=720)
    short = softbin.arp_from_polylines([resample(pts, softbin.MAX_DESCRIBE_POINTS)], cfg, (360.0, 360.0), 200.0,
                                       canvas_px=720)
    assert torch.allclose(whole, short)


def test_stroke_points_must_be_real_numbers(small_db):
    """Before: bool and complex tensors were accepted as points."""
    s = RetrievalSession(small_db, index="exact")
    for bad in (torch.ones(5, 2, dtype=torch.bool), torch.ones(5, 2, dtype=torch.complex64),
                np.array([[True, False]] * 4)):
        with pytest.raises(ValueError, match="stroke 1: points must be real numbers"):
            s.add_stroke(bad)
    s.add_stroke(torch.tensor(TRUNK, dtype=torch.float32))  # any real dtype is fine


def test_a_stroke_with_nan_is_refused_in_the_ui_not_dropped(small_db):
    """Before: dropped silently, which shifted the later strokes onto the wrong parts."""
    bad = TRUNK.copy()
    bad[1, 0] = np.nan
    with pytest.raises(SketchfitError, match="stroke 2: NaN"):
        H.parse_strokes([{"points": TRUNK.tolist()}, {"points": bad.tolist()}, {"points": TRUNK.tolist()}], 720)
    with pytest.raises(SketchfitError, match="stroke 1: 100001 points"):
        H.parse_strokes([{"points": [[1.0, 1.0]] * 100_001}], 720)
    assert len(H.parse_strokes([{"points": TRUNK.tolist()}, {"points": [[1.0, 2.0]]}], 720)) == 1  # a click


def test_leftovers_of_killed_writes_are_removed_by_the_next_write_to_the_folder(tmp_path):
    """Before: a kill during a write left a hidden .tmp file that was never cleaned up."""
    import time as _time

    from sketchfit.formats import atomic

    old = tmp_path / ".walk.result.json.0123456789ab.tmp"
    young = tmp_path / ".walk.png.ba9876543210.tmp"  # a write in progress elsewhere
    mine = tmp_path / ".notes.tmp"  # not ours: kept
    for f in (old, young, mine):
        f.write_bytes(b"partial")
    past = _time.time() - 2 * atomic.STALE_TMP_S
    os.utime(old, (past, past))
    os.utime(mine, (past, past))
    atomic.write_json(tmp_path / "walk.result.json", {"ok": 1})
    assert not old.exists() and young.exists() and mine.exists()
    assert json.loads((tmp_path / "walk.result.json").read_text()) == {"ok": 1}


def test_the_app_removes_its_download_folders(small_db):
    """Before: every fit in the app left a sketchfit-* temporary folder behind."""
    from conftest import draw_entry

    from sketchfit.ui import live as L

    def fitted(page):
        *_, last = L.fit_stream(small_db, page, "none", None)  # the page's fit
        assert last.result is not None, last.error
        return page

    st = fitted(H.update_strokes(small_db, None, [s.numpy() for s in draw_entry(small_db, 300)]))
    first = Path(st.download_dir)
    assert first.is_dir() and Path(st.state.files["bvh"]).parent == first
    fitted(st)  # the next fit's downloads replace them
    assert not first.exists() and Path(st.download_dir).is_dir()
    st = H.choose_alternative(st, 0)
    second = Path(st.download_dir)
    H.update_strokes(small_db, st, [s.numpy() for s in draw_entry(small_db, 300)], category="walk")  # replaced
    assert not second.exists()
    st = fitted(H.update_strokes(small_db, None, [s.numpy() for s in draw_entry(small_db, 300)]))
    third = Path(st.download_dir)
    st.release()  # the session ended (gr.State's delete callback: PageStore.forget)
    assert not third.exists() and st.download_dir is None
