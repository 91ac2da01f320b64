"""The live side of the sketching page: what the page calls directly, a stroke or a drag at
a time, and the fit that streams its best pose while it runs. Free of Gradio.

The page's script calls :func:`stroke`, :func:`drag`, :func:`lock`, :func:`undo_pose` and
:func:`redo_pose` as ``gr.HTML`` server functions: one HTTP round trip each, no event
queue (a stroke's hints come back in one round trip instead of the queue's several). Those
calls carry no Gradio session, so every page sends the id it made for itself; a
:class:`~sketchfit.ui.pages.PageStore` keeps each :class:`~sketchfit.ui.pages.Page` by that id
(the page's ``gr.State`` holds the same object, so the queued events, fitting and
downloads, see the same page). Every call locks its page, so one user's calls never
interleave; different users' calls run side by side. Each call is an adapter: it checks the
payload, computes what the event needs (the hints, a drag's pose) and applies the event to
the page's frozen state (:mod:`sketchfit.ui.state`).

:func:`fit_stream` runs the one :class:`~sketchfit.fitting.fitter.Fitter` in a thread with a
:class:`~sketchfit.refine.watch.FitWatch` and yields the best pose so far as it improves;
:func:`cancel` stops it, keeping that pose. Whether the finished fit becomes the page's is
:func:`~sketchfit.ui.state.fit_verdict`'s rule (:meth:`~sketchfit.ui.pages.Page.accept_fit`).

A drag moves one joint of the fitted pose to the pointer (:func:`~sketchfit.refine.drag.drag_joint`:
inverse kinematics through the same kinematics); locked joints stay put in drags and are
held in later fits. Each drag is one undo step. The drag's steps carry no depth
alternatives (the fit's were readings of another drawing); when the drag ends,
:func:`find_alternatives` finds those of the pose it left, the way the fit finds its own
(:func:`~sketchfit.refine.depth.depth_alternatives`, its flips: the polish's other hypotheses
were of the fit's drawing). Measured on the default database (one thread, a busy 2-core
machine): 0.43-0.64 s, against 8-10 ms a drag step: once per drag, not once per step.
"""

from __future__ import annotations

import dataclasses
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
from ..formats.records import DepthAlternative, FitResult
from ..formats.sketchfile import dumps_sketch
from ..refine.depth import depth_alternatives
from ..refine.drag import drag_joint, held_rows, moves_figure
from ..refine.pipeline import Hold
from ..refine.watch import FitWatch, Progress
from . import handlers as H
from .calls import FOREGROUND, answered
from .pages import Page, PageStore
from .state import AlternativesFound, PageState, PoseDragged, RedoPose, ToggleLock, UndoPose, apply


def _payload(payload) -> dict:
    if not isinstance(payload, dict):
        raise SketchfitError("expected an object")
    return payload


def fit_doc(state: PageState) -> dict | None:
    """The shown pose for the page: its seven lines, its joints and the locked ones."""
    r = state.result
    if r is None:
        return None
    j = np.asarray(r.pose.joints_canvas)
    return {"lines": H.part_lines(j), "joints": np.round(j, 2).tolist(), "locked": sorted(state.locked),
            "score": round(float(r.score), 4), "undo": len(state.undo_poses), "redo": len(state.redo_poses)}


@answered
def stroke(db: PoseDatabase, store: PageStore, payload) -> dict:
    """The page's strokes after a stroke (or undo, redo, clear): ``{"page", "serial",
    "strokes": [{"points": [[x, y], ...]}, ...]}`` -> ``{"serial", "hints": {...}}`` (the
    hint layer of :func:`~sketchfit.ui.handlers.hint_doc`, with the fit when the strokes
    are those it was fitted to), or ``{"serial", "error"}`` (the strokes stay as they were)."""
    t0 = time.perf_counter()
    p = _payload(payload)
    serial = p.get("serial")
    page = store.get(p.get("page"))
    with FOREGROUND.call(), page.lock:
        st = page.state
        try:
            strokes = H.parse_strokes(p.get("strokes"), st.presets.canvas_px)
            H.update_strokes(db, page, strokes, st.category, st.free, st.presets)
        except SketchfitError as e:
            return {"serial": serial, "error": str(e)}
        st = page.state
        doc = H.hint_doc(db, st, st.category, presets=st.presets)
        doc["fit_pose"] = fit_doc(st)
        return {"serial": serial, "hints": doc, "ms": round(1e3 * (time.perf_counter() - t0), 1)}


def _objective(db: PoseDatabase, st: Page):
    """The fitted pose's objective, built once per fit in the frame the fit kept
    (:attr:`~sketchfit.formats.records.FitResult.frame`), and the placement of the pose shown
    (kept in its record: the fit's, an alternative's or the last drag's)."""
    if st.objective is None:
        st.objective = objective_in_frame(db, dict(st.session.drawn_strokes()), st.fit.frame)
    placement = st.result.pose.placement
    if placement is None:  # every pose the app shows comes from a fit or a drag, which keep it
        raise SketchfitError("the pose shown has no placement on the canvas: fit again")
    return st.objective, torch.tensor(placement, dtype=torch.float64)


def _drag_target(p: dict) -> tuple[int, torch.Tensor]:
    """A drag payload's joint and point.

    Raises:
        SketchfitError: no joint or point, no such joint, not a finite point.
    """
    try:
        joint = int(p.get("joint"))
        target = torch.tensor([float(p.get("x")), float(p.get("y"))], dtype=torch.float64)
    except (TypeError, ValueError):
        raise SketchfitError("a drag needs a joint and a point") from None
    if not 0 <= joint < sk.NUM_JOINTS or not torch.isfinite(target).all():
        raise SketchfitError("no such joint, or not a point")
    return joint, target


def _dragged_pose(db: PoseDatabase, page: Page, joint: int, target: torch.Tensor) -> FitResult:
    """The pose shown with ``joint`` moved to ``target`` (inverse kinematics; a joint that moves
    the whole figure moves its placement), the locked joints staying put.

    Raises:
        SketchfitError: the joint cannot move (locked, or hanging from locked joints only).
    """
    st = page.state
    obj, placement = _objective(db, page)
    pose = torch.from_numpy(np.asarray(st.result.pose.euler_xzy_rad, dtype=np.float64))
    if moves_figure(joint):
        if st.locked:
            raise SketchfitError("unlock the joints first to move the whole figure")
        at = obj.pixels(pose[None], placement)[0, joint]
        placement = placement.clone()
        placement[1:] += target - at
    else:
        pose = drag_joint(lambda x: obj.pixels(x, placement), pose, joint, target, st.locked)
    with torch.no_grad():
        score = float(obj(pose[None], placement)[0])
    # another drawing: the readings of the pose before are not this one's (find_alternatives)
    return dataclasses.replace(st.result, pose=pose_record(obj, pose, placement), score=score, alternatives=(),
                               chosen_alternative=None)


@answered
def drag(db: PoseDatabase, store: PageStore, payload) -> dict:
    """One step of dragging a joint of the shown pose: ``{"page", "joint", "x", "y", "phase":
    "start" | "move" | "end"}`` -> ``{"fit": {...}}`` (the pose after the step) or ``{"error"}``.
    ``start`` makes the pose before the drag one undo step; a joint that moves the whole
    figure (pelvis, chest, hips) moves its placement."""
    p = _payload(payload)
    page = store.get(p.get("page"))
    with FOREGROUND.call(), page.lock:
        st = page.state
        if st.result is None or st.result.pose.euler_xzy_rad is None:
            return {"error": "fit a pose first"}
        joint, target = _drag_target(p)
        size = float(st.presets.canvas_px)
        if bool(((target < -size) | (target > 2.0 * size)).any()):  # where strokes may be drawn, no further
            return {"error": f"a joint may be dragged at most one canvas ({size:g} px) outside the canvas",
                    "fit": fit_doc(st)}
        first = p.get("phase") == "start"
        try:
            moved = _dragged_pose(db, page, joint, target)
        except SketchfitError as e:  # a first step still makes its undo step (the pose before, unmoved)
            if first:
                page.state = apply(st, PoseDragged(st.result, first=True))
            return {"error": str(e), "fit": fit_doc(page.state)}
        page.state = apply(st, PoseDragged(moved, first=first))
        return {"fit": fit_doc(page.state)}


@answered
def lock(store: PageStore, payload) -> dict:
    """Lock or unlock a joint: ``{"page", "joint"}`` -> ``{"fit": {...}}``; locked joints
    stay put in drags and are held in later fits."""
    p = _payload(payload)
    page = store.get(p.get("page"))
    with page.lock:
        try:
            joint = int(p.get("joint"))
        except (TypeError, ValueError):
            joint = -1  # no such joint (ToggleLock says "fit a pose first" before that)
        page.state = apply(page.state, ToggleLock(joint))
        return {"fit": fit_doc(page.state)}


@answered
def undo_pose(store: PageStore, payload, redo: bool = False) -> dict:
    """Undo (or redo) the last drag or pick: ``{"page"}`` -> ``{"fit": {...}}``."""
    p = _payload(payload)
    page = store.get(p.get("page"))
    with page.lock:
        try:
            page.state = apply(page.state, RedoPose() if redo else UndoPose())
        except SketchfitError as e:
            return {"error": str(e), "fit": fit_doc(page.state)}
        return {"fit": fit_doc(page.state)}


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


def fit_stream(db: PoseDatabase, page: Page, method: str | None = None, budget_s: float | None = 1.0,
               every_s: float = 0.12, out_dir: str | None = None, procs=None) -> Iterator[FitUpdate]:
    """Fit the page's sketch, yielding the best pose so far at least every ``every_s`` seconds
    and the result at the end (see the module docstring). The result becomes the page's, with
    its downloads, as :meth:`~sketchfit.ui.pages.Page.accept_fit` decides.

    Args:
        procs: :class:`~sketchfit.ui.fitproc.FitProcesses` to fit in (a process of its own, at
            a low priority: the app's way), or None: a thread of this process.

    Raises:
        SketchfitError: no stroke is drawn (before anything is yielded).
    """
    t0 = time.perf_counter()
    with page.lock:
        started = page.state
        sketch = started.sketch()
        settings = started.presets.fit_settings(method or started.presets.method, budget_s)
        hold = _hold(db, page)
        watch = page.watch = FitWatch(on_best=None, every_s=every_s * 0.8, pause=FOREGROUND.wait_idle)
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
    best = _retrieved(db, started)  # the best hint, on the canvas at once: the fit starts from there
    for best in _progress(news, worker, best, every_s):
        yield FitUpdate(False, time.perf_counter() - t0, best)
    worker.join()
    yield _finished(page, started, watch, out, out_dir, FitUpdate(True, time.perf_counter() - t0, best))


def _hold(db: PoseDatabase, page: Page) -> Hold | None:
    """The page's locked joints held where the pose shown has them, or None (none locked)."""
    st = page.state
    if not st.locked or st.result is None or st.result.pose.euler_xzy_rad is None:
        return None
    _, placement = _objective(db, page)
    return Hold(torch.from_numpy(np.asarray(st.result.pose.euler_xzy_rad, dtype=np.float64)),
                held_rows(st.locked), placement)


def _progress(news: queue.Queue, worker: threading.Thread, best: Progress | None,
              every_s: float) -> Iterator[Progress | None]:
    """The best pose so far (``best`` first, if any), at least every ``every_s`` seconds until
    the fit's thread ends."""
    if best is not None:
        yield best
    while True:
        try:
            item = news.get(timeout=every_s)
        except queue.Empty:
            item = best
        if item is None and not worker.is_alive():
            return
        if item is not None:
            best = item
        yield best


def _finished(page: Page, started: PageState, watch: FitWatch, out: dict, out_dir: str | None,
              done: FitUpdate) -> FitUpdate:
    """The last update of a fit begun on ``started`` (``out``: its result or error), the
    result offered to the page."""
    with page.lock:
        if page.watch is watch:
            page.watch = None
        if "error" in out:
            return dataclasses.replace(done, error=str(out["error"]))
        r = out["result"]
        verdict = page.accept_fit(r, started, out_dir)
        if verdict == "stale":
            return dataclasses.replace(done, error="the strokes changed while fitting: fit again")
        if verdict == "kept":
            return dataclasses.replace(done, result=page.state.fit, kept=float(r.score))
        return dataclasses.replace(done, result=r)


def _retrieved(db: PoseDatabase, state: PageState) -> Progress | None:
    """The page's top retrieved pose as a :class:`Progress` (what the fit starts from)."""
    from ..database.poses import entry_poses
    from ..retrieval import placed_joints

    top = list(state.tops[-1][:1]) if state.tops and state.tops[-1] else []
    if not top:
        return None
    return Progress(entry_poses(db, [top[0].entry])[0], None, math.nan, 0.0, 0,
                    placed_joints(db, top)[0].numpy(), float(top[0].score))


def cancel(page: Page | None) -> bool:
    """Stop the page's running fit (it keeps its best pose so far); False if none runs."""
    if page is None:
        return False
    with page.lock:
        w = page.watch
    if w is None:
        return False
    w.stop()
    return True


def refresh_downloads(page: Page, out_dir: str | None = None) -> Page:
    """Rewrite the downloads for the shown pose (after drags).

    Raises:
        SketchfitError: no pose is shown.
    """
    with page.lock:
        page.write_downloads(out_dir)
    return page


#: the most seconds :func:`find_alternatives` spends on its inverse kinematics (it measured
#: 0.4-0.8 s: room for a machine several times as busy before flips go unsolved)
ALTERNATIVES_BUDGET_S = 3.0


def needs_alternatives(state: PageState) -> bool:
    """Whether the pose shown is a dragged pose whose alternatives are not found yet (no
    alternatives, not the fit, not a pick: a pick has the pose it replaced among its own)."""
    r = state.result
    return (r is not None and r is not state.fit and not r.alternatives and r.chosen_alternative is None
            and r.pose.euler_xzy_rad is not None and state.presets.alternatives > 1)


def find_alternatives(db: PoseDatabase, page: Page) -> Page:
    """Find the depth alternatives of the pose shown when it is a drag's (:func:`needs_alternatives`;
    see the module docstring): solved outside the page's lock, so the next drag need not wait,
    and kept if that pose is still the one shown (:class:`~sketchfit.ui.state.AlternativesFound`).

    Raises:
        SketchfitError: no pose is shown.
    """
    with page.lock:
        st = page.state
        if st.result is None:
            raise SketchfitError("fit a pose first")
        if not needs_alternatives(st):
            return page
        shown = st.result
        obj, placement = _objective(db, page)
        k = st.presets.alternatives
    pose = torch.from_numpy(np.asarray(shown.pose.euler_xzy_rad, dtype=np.float64))
    alts = depth_alternatives(obj, pose, k, placement=placement, budget_s=ALTERNATIVES_BUDGET_S)[1:]
    found = tuple(DepthAlternative(a.flipped, a.score, pose_record(obj, a.pose, placement if a.placement is None
                                                                   else a.placement)) for a in alts)
    with page.lock:
        page.state = apply(page.state, AlternativesFound(shown, found))
    return page
