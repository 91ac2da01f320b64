"""The live side of the sketching page: what the page calls directly, a stroke or a drag at
a time, and the fit that streams its best pose while it runs. Free of Gradio.

The page's script calls :func:`stroke`, :func:`drag`, :func:`lock`, :func:`undo_pose` and
:func:`redo_pose` as ``gr.HTML`` server functions: one HTTP round trip each, no event
queue (a stroke's hints come back in one round trip instead of the queue's several). Those
calls carry no Gradio session, so every page sends the id it made for itself; a
:class:`~sketchfit.ui.pages.PageStore` keeps each page's :class:`~sketchfit.ui.handlers.UIState` by that id
(the page's ``gr.State`` holds the same object, so the queued events, fitting and
downloads, see the same state). Every call locks its page's state, so one user's calls
never interleave; different users' calls run side by side.

:func:`fit_stream` runs the one :class:`~sketchfit.fitting.fitter.Fitter` in a thread with a
:class:`~sketchfit.refine.watch.FitWatch` and yields the best pose so far as it improves;
:func:`cancel` stops it, keeping that pose. A fit is accepted only if the strokes did not
change while it ran.

A drag moves one joint of the fitted pose to the pointer (:func:`~sketchfit.refine.drag.drag_joint`:
inverse kinematics through the same kinematics); locked joints stay put in drags and are
held in later fits. Each drag is one undo step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import logging
import math
import queue
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..fitting.fitter import Fitter, objective_in_frame, pose_record
from ..fitting.worker import failure_reason
from ..formats.records import FitResult
from ..formats.sketchfile import dumps_sketch
from ..refine.drag import drag_joint, held_rows, moves_figure
from ..refine.pipeline import Hold
from ..refine.watch import FitWatch, Progress
from . import handlers as H
from .pages import PageStore

class Foreground:
    """The page calls running now (strokes, drags): fits pause while there are any.

    Fits run in threads of the same process; a Python-heavy fit thread would otherwise
    share the interpreter with every other user's stroke and slow their hints several
    times over. So a fit waits, before each batch it scores, until no page call runs, at
    most ``max_wait_s`` at a time (a steady stream of strokes cannot stall a fit for good;
    its budget keeps running meanwhile).
    """

    def __init__(self, max_wait_s: float = 0.25):
        self.max_wait_s = max_wait_s
        self._n = 0
        self._cv = threading.Condition()

    @contextlib.contextmanager
    def call(self):
        with self._cv:
            self._n += 1
        try:
            yield
        finally:
            with self._cv:
                self._n -= 1
                self._cv.notify_all()

    def wait_idle(self) -> None:
        with self._cv:
            self._cv.wait_for(lambda: self._n == 0, timeout=self.max_wait_s)


#: the one of this process (the page calls of every app in it count)
FOREGROUND = Foreground()


_LOG = logging.getLogger(__name__)


def answered(fn):
    """A page call that always answers: what it refuses (a :class:`SketchfitError`) as
    ``{"error": why}`` (with the payload's ``serial``), and any other failure as ``{"error"}``
    too, logged with its traceback once: never an HTTP 500 the page cannot read."""

    @functools.wraps(fn)
    def call(*args, **kwargs):
        payload = args[-1]
        serial = payload.get("serial") if isinstance(payload, dict) else None
        try:
            return fn(*args, **kwargs)
        except SketchfitError as e:
            out = {"error": str(e)}
        except Exception as e:  # a bug: the page still gets an answer, the log the traceback
            _LOG.exception("%s failed", fn.__name__)
            out = {"error": f"the server failed ({type(e).__name__}); the request was not applied"}
        if serial is not None:
            out["serial"] = serial
        return out

    return call


def _payload(payload) -> dict:
    if not isinstance(payload, dict):
        raise SketchfitError("expected an object")
    return payload


def fit_doc(st: H.UIState) -> dict | None:
    """The shown pose for the page: its seven lines, its joints and the locked ones."""
    r = st.result
    if r is None:
        return None
    j = np.asarray(r.pose.joints_canvas)
    return {"lines": H.part_lines(j), "joints": np.round(j, 2).tolist(), "locked": sorted(st.locked),
            "score": round(float(r.score), 4), "undo": len(st.undo_poses), "redo": len(st.redo_poses)}


@answered
def stroke(db: PoseDatabase, store: PageStore, payload) -> dict:
    """The page's strokes after a stroke (or undo, redo, clear): ``{"page", "serial",
    "strokes": [{"points": [[x, y], ...]}, ...]}`` -> ``{"serial", "hints": {...}}`` (the
    hint layer of :func:`~sketchfit.ui.handlers.hint_doc`, with the fit when the strokes
    are those it was fitted to), or ``{"serial", "error"}`` (the strokes stay as they were)."""
    t0 = time.perf_counter()
    p = _payload(payload)
    serial = p.get("serial")
    st = store.get(p.get("page"))
    with FOREGROUND.call(), st.lock:
        pre = st.presets
        try:
            strokes = H.parse_strokes(p.get("strokes"), pre.canvas_px)
            H.update_strokes(db, st, strokes, st.category, st.free, pre)
        except SketchfitError as e:
            return {"serial": serial, "error": str(e)}
        doc = H.hint_doc(db, st, st.category, presets=pre)
        doc["fit_pose"] = fit_doc(st)
        return {"serial": serial, "hints": doc, "ms": round(1e3 * (time.perf_counter() - t0), 1)}


def _objective(db: PoseDatabase, st: H.UIState):
    """The fitted pose's objective, built once per fit in the frame the fit kept
    (:attr:`~sketchfit.formats.records.FitResult.frame`), and the placement of the pose shown
    (kept in its record: the fit's, an alternative's or the last drag's)."""
    if st.objective is None:
        st.objective = objective_in_frame(db, dict(st.session.drawn_strokes()), st.fit.frame)
    placement = st.result.pose.placement
    if placement is None:  # every pose the app shows comes from a fit or a drag, which keep it
        raise SketchfitError("the pose shown has no placement on the canvas: fit again")
    return st.objective, torch.tensor(placement, dtype=torch.float64)


@answered
def drag(db: PoseDatabase, store: PageStore, payload) -> dict:
    """One step of dragging a joint of the shown pose: ``{"page", "joint", "x", "y", "phase":
    "start" | "move" | "end"}`` -> ``{"fit": {...}}`` (the pose after the step) or ``{"error"}``.
    ``start`` makes the pose before the drag one undo step; a joint that moves the whole
    figure (pelvis, chest, hips) moves its placement."""
    p = _payload(payload)
    st = store.get(p.get("page"))
    with FOREGROUND.call(), st.lock:
        if st.result is None or st.result.pose.euler_xzy_rad is None:
            return {"error": "fit a pose first"}
        try:
            joint = int(p.get("joint"))
            target = torch.tensor([float(p.get("x")), float(p.get("y"))], dtype=torch.float64)
        except (TypeError, ValueError):
            return {"error": "a drag needs a joint and a point"}
        if not 0 <= joint < sk.NUM_JOINTS or not torch.isfinite(target).all():
            return {"error": "no such joint, or not a point"}
        size = float(st.presets.canvas_px)
        if bool(((target < -size) | (target > 2.0 * size)).any()):  # where strokes may be drawn, no further
            return {"error": f"a joint may be dragged at most one canvas ({size:g} px) outside the canvas",
                    "fit": fit_doc(st)}
        obj, placement = _objective(db, st)
        if p.get("phase") == "start":
            H.push_undo(st, st.result)
        pose = torch.from_numpy(np.asarray(st.result.pose.euler_xzy_rad, dtype=np.float64))
        try:
            if moves_figure(joint):
                if st.locked:
                    raise SketchfitError("unlock the joints first to move the whole figure")
                at = obj.pixels(pose[None], placement)[0, joint]
                placement = placement.clone()
                placement[1:] += target - at
            else:
                pose = drag_joint(lambda x: obj.pixels(x, placement), pose, joint, target, st.locked)
        except SketchfitError as e:
            return {"error": str(e), "fit": fit_doc(st)}
        with torch.no_grad():
            score = float(obj(pose[None], placement)[0])
        st.result = dataclasses.replace(st.result, pose=pose_record(obj, pose, placement), score=score)
        return {"fit": fit_doc(st)}


@answered
def lock(store: PageStore, payload) -> dict:
    """Lock or unlock a joint: ``{"page", "joint"}`` -> ``{"fit": {...}}``; locked joints
    stay put in drags and are held in later fits."""
    p = _payload(payload)
    st = store.get(p.get("page"))
    with st.lock:
        if st.result is None:
            return {"error": "fit a pose first"}
        try:
            joint = int(p.get("joint"))
        except (TypeError, ValueError):
            return {"error": "no such joint"}
        if not 0 <= joint < sk.NUM_JOINTS:
            return {"error": "no such joint"}
        st.locked ^= {joint}
        return {"fit": fit_doc(st)}


@answered
def undo_pose(store: PageStore, payload, redo: bool = False) -> dict:
    """Undo (or redo) the last drag: ``{"page"}`` -> ``{"fit": {...}}``."""
    p = _payload(payload)
    st = store.get(p.get("page"))
    with st.lock:
        src, dst = (st.redo_poses, st.undo_poses) if redo else (st.undo_poses, st.redo_poses)
        if st.result is None or not src:
            return {"error": "nothing to " + ("redo" if redo else "undo"), "fit": fit_doc(st)}
        dst.append(st.result)
        st.result = src.pop()
        return {"fit": fit_doc(st)}


def redo_pose(store: PageStore, payload) -> dict:
    return undo_pose(store, payload, redo=True)


@dataclass(frozen=True)
class FitUpdate:
    """What :func:`fit_stream` yields.

    Attributes:
        done: the fit ended (``result`` set, or ``error``).
        elapsed_s: seconds since the fit began; best: the best pose so far (progress), or None.
        result: the final result (done; ``stopped`` when cancelled); error: why it failed.
        kept: set when an earlier fit of the same strokes scored better than this one (a fit
            cut short by its budget on a busy machine) and was kept as ``result``: this fit's
            own score.
    """

    done: bool
    elapsed_s: float
    best: Progress | None = None
    result: FitResult | None = None
    error: str | None = None
    kept: float | None = None


def fit_stream(db: PoseDatabase, st: H.UIState, method: str | None = None, budget_s: float | None = 1.0,
               every_s: float = 0.12, out_dir: str | None = None, procs=None) -> Iterator[FitUpdate]:
    """Fit the page's sketch, yielding the best pose so far at least every ``every_s`` seconds
    and the result at the end (see the module docstring). The result becomes the page's
    (with its downloads) only if the strokes are still those it was fitted to.

    Args:
        procs: :class:`~sketchfit.ui.fitproc.FitProcesses` to fit in (a process of its own, at
            a low priority: the app's way), or None: a thread of this process.
    """
    t0 = time.perf_counter()
    with st.lock:
        sketch = H.current_sketch(st)
        pre = st.presets
        settings = pre.fit_settings(method or pre.method, budget_s)
        version = st.version
        hold = None
        if st.locked and st.result is not None and st.result.pose.euler_xzy_rad is not None:
            _, placement = _objective(db, st)
            hold = Hold(torch.from_numpy(np.asarray(st.result.pose.euler_xzy_rad, dtype=np.float64)),
                        held_rows(st.locked), placement)
        locked = set(st.locked)
        watch = FitWatch(on_best=None, every_s=every_s * 0.8, pause=FOREGROUND.wait_idle)
        st.watch = watch
    news: queue.Queue = queue.Queue()
    watch.on_best = news.put
    out: dict = {}

    def run() -> None:
        try:
            if procs is not None:
                out["result"] = procs.fit(dumps_sketch(sketch), settings, hold, news.put, watch.stop_event,
                                          watch.every_s)
            else:
                out["result"] = Fitter(db, settings).fit(sketch, "sketchfit-ui", watch=watch, hold=hold)
        except Exception as e:  # reported to the page, not raised in a thread nobody joins
            out["error"] = failure_reason(e)  # worded as every fitting worker words it
        finally:
            news.put(None)

    worker = threading.Thread(target=run, name="sketchfit-fit", daemon=True)
    worker.start()
    best = _retrieved(db, st)  # the best hint, on the canvas at once: the fit starts from there
    if best is not None:
        yield FitUpdate(False, time.perf_counter() - t0, best)
    while True:
        try:
            item = news.get(timeout=every_s)
        except queue.Empty:
            item = best
        if item is None and not worker.is_alive():
            break
        if item is not None:
            best = item
        yield FitUpdate(False, time.perf_counter() - t0, best)
    worker.join()
    if "error" in out:
        yield FitUpdate(True, time.perf_counter() - t0, best, error=str(out["error"]))
        return
    r = out["result"]
    with st.lock:
        if st.watch is watch:
            st.watch = None
        if st.version != version:
            yield FitUpdate(True, time.perf_counter() - t0, best, error="the strokes changed while fitting: fit again")
            return
        prev = st.fit
        if (prev is not None and st.result is prev and not locked and hold is None and prev.method == r.method
                and _fitness(prev) > _fitness(r)):  # Fit again never gives a worse pose of the same strokes
            yield FitUpdate(True, time.perf_counter() - t0, best, result=prev, kept=float(r.score))
            return
        st.fit = st.result = r
        st.objective = None
        st.undo_poses, st.redo_poses = [], []
        st.locked = locked
        st.files = H.write_downloads(sketch, r, H.downloads_folder(st, out_dir))
    yield FitUpdate(True, time.perf_counter() - t0, best, result=r)


def _fitness(r: FitResult) -> float:
    """What the fit maximised (the score less the weighted 2D evidence: its history's last), or the score."""
    return float(r.history[-1]) if r.history else float(r.score)


def _retrieved(db: PoseDatabase, st: H.UIState) -> Progress | None:
    """The page's top retrieved pose as a :class:`Progress` (what the fit starts from)."""
    from ..database.poses import entry_poses
    from ..retrieval import placed_joints

    with st.lock:
        top = st.tops[-1][:1] if st.tops and st.tops[-1] else []
    if not top:
        return None
    return Progress(entry_poses(db, [top[0].entry])[0], None, math.nan, 0.0, 0,
                    placed_joints(db, top)[0].numpy(), float(top[0].score))


def cancel(st: H.UIState | None) -> bool:
    """Stop the page's running fit (it keeps its best pose so far); False if none runs."""
    if st is None:
        return False
    with st.lock:
        w = st.watch
    if w is None:
        return False
    w.stop()
    return True


def refresh_downloads(st: H.UIState, out_dir: str | None = None) -> H.UIState:
    """Rewrite the downloads for the shown pose (after drags)."""
    with st.lock:
        if st.result is None:
            raise SketchfitError("fit a pose first")
        st.files = H.write_downloads(H.current_sketch(st), st.result, H.downloads_folder(st, out_dir))
    return st
