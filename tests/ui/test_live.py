"""The page's live calls (strokes, drags, locks, pose undo) and the streamed, cancellable fit,
through :mod:`sketchfit.ui.live` directly (the browser tests drive the same calls from the page)."""

from __future__ import annotations

import dataclasses
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import densify, figure

from sketchfit.core import skeleton as sk
from sketchfit.errors import SketchfitError
from sketchfit.fitting.fitter import Fitter
from sketchfit.refine import PSO, Polish, RefineConfig
from sketchfit.refine.drag import ancestors, drag_joint, drag_rows
from sketchfit.ui import handlers as H
from sketchfit.ui import live as L

PAGE, OTHER = "page-aaaaaaaa", "page-bbbbbbbb"


def _strokes(db, e: int, offset=(0.0, 0.0)) -> list[list[list[float]]]:
    return [{"points": densify(s + np.asarray(offset)).tolist()} for s in figure(db, e)]


def _fitted(db, store, page=PAGE, e=25, budget=0.4):
    L.stroke(db, store, {"page": page, "serial": 1, "strokes": _strokes(db, e, (6.0, -4.0))})
    st = store.get(page)
    *_, last = L.fit_stream(db, st, "grad", budget)
    assert last.done and last.result is not None, last.error
    return st


def test_strokes_come_back_as_hints_and_pages_stay_apart(db):
    store = L.PageStore()
    strokes = _strokes(db, 40)
    r = L.stroke(db, store, {"page": PAGE, "serial": 3, "strokes": strokes[:3]})
    assert r["serial"] == 3 and len(r["hints"]["poses"]) == 20 and r["hints"]["next"] == 3
    assert r["hints"]["fit_pose"] is None and r["hints"]["parts"] == [0, 1, 2]
    other = L.stroke(db, store, {"page": OTHER, "serial": 1, "strokes": strokes[:1]})
    assert other["hints"]["next"] == 1 and len(store) == 2
    assert store.get(PAGE).session.num_strokes == 3  # the other page's stroke went to its own state
    bad = L.stroke(db, store, {"page": PAGE, "serial": 4, "strokes": strokes[:2] + [{"points": [[1, 2], [float("nan"), 3]]}]})
    assert "NaN" in bad["error"] and store.get(PAGE).session.num_strokes == 3  # refused: nothing changed
    for page in (None, "short", "x" * 65, "../../etc", 5):
        assert L.stroke(db, store, {"page": page, "strokes": []}) == {"error": "not a page id"}
        with pytest.raises(SketchfitError):
            store.get(page)
    small = L.PageStore(max_pages=2)
    for k in range(3):
        small.get(f"page-{k:08d}")
    assert len(small) == 2  # the least recently used page is forgotten


@pytest.mark.slow
def test_the_fit_streams_its_best_pose_and_ends_with_the_fitters_result(db):
    store = L.PageStore(H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=12, iterations=40),
                                                                        polish=Polish(steps=200))))
    L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 12, (8.0, 5.0))})
    st = store.get(PAGE)
    ups = list(L.fit_stream(db, st, "pso+grad", None, every_s=0.05))
    progress = [u for u in ups if not u.done and u.best is not None]
    assert len(progress) >= 2 and ups[-1].done and ups[-1].result is not None
    assert all(u.best.joints_canvas.shape == (16, 2) for u in progress)
    fit = [u.best.fitness for u in progress]
    assert fit == sorted(fit)  # the best so far never gets worse
    ref = Fitter(db, st.state.presets.fit_settings("pso+grad", None)).fit(st.state.sketch(), "sketchfit-ui")
    assert np.array_equal(ref.pose.euler_xzy_rad, ups[-1].result.pose.euler_xzy_rad)  # watching changes nothing
    assert st.state.result is ups[-1].result and set(st.state.files) >= {"bvh", "glb", "view", "result", "sketch"}


def test_cancel_stops_the_fit_and_keeps_its_best_pose(db):
    store = L.PageStore(H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=30, iterations=10_000))))
    L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 70, (10.0, 0.0))})
    st = store.get(PAGE)
    seen, t_cancel, cancelled, ended = [], [], [], threading.Event()

    def cancel_after_first():  # no asserts here: a failure in a thread would not fail the test
        while not seen and not ended.is_set():
            time.sleep(0.01)
        if seen:
            t_cancel.append(time.perf_counter())
            cancelled.append(L.cancel(st))

    th = threading.Thread(target=cancel_after_first, daemon=True)
    th.start()
    try:
        for u in L.fit_stream(db, st, "pso", 30.0, every_s=0.05):
            if u.best is not None:
                seen.append(u)
            last = u
    finally:
        ended.set()
        th.join(5.0)
    assert not th.is_alive()
    assert seen and cancelled == [True], (len(seen), cancelled)  # a best pose came, and cancel() found the fit running
    assert time.perf_counter() - t_cancel[0] < 1.0  # it stopped, long before its 30 s budget
    r = last.result
    assert r is not None and r.stopped and r.to_json()["stopped"] is True, last.error
    assert r.score >= r.start_score - 1e-9 and st.state.result is r and "bvh" in st.state.files
    assert not L.cancel(st)  # nothing runs now


def test_a_fit_of_strokes_that_changed_meanwhile_is_not_kept(db):
    store = L.PageStore()
    L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 33)})
    st = store.get(PAGE)
    stream = L.fit_stream(db, st, "grad", 0.5)
    next(stream)
    L.stroke(db, store, {"page": PAGE, "serial": 2, "strokes": _strokes(db, 33)[:5]})  # undo twice meanwhile
    *_, last = stream
    assert last.done and "changed" in last.error and st.state.result is None


def test_dragging_the_wrist_moves_only_its_arm(db):
    store = L.PageStore()
    st = _fitted(db, store)
    before = np.asarray(st.state.result.pose.joints_canvas)
    w = sk.JOINT_INDEX["wrist_l"]
    target = before[w] + [25.0, -18.0]
    L.drag(db, store, {"page": PAGE, "joint": w, "x": before[w][0] + 5, "y": before[w][1], "phase": "start"})
    r = L.drag(db, store, {"page": PAGE, "joint": w, "x": target[0], "y": target[1], "phase": "move"})
    after = np.asarray(r["fit"]["joints"])
    assert np.linalg.norm(after[w] - target) < 0.1
    moved = {w, sk.JOINT_INDEX["elbow_l"]}
    still = [j for j in range(16) if j not in moved]
    assert np.abs(after[still] - before[still]).max() < 0.01  # (rounded to 0.01 px for the page)
    assert not sk.limit_violations(st.state.result.pose.joint_rotations).any()
    assert r["fit"]["undo"] == 1
    back = L.undo_pose(store, {"page": PAGE})
    assert np.allclose(back["fit"]["joints"], before, atol=0.01)
    again = L.redo_pose(store, {"page": PAGE})
    assert np.allclose(again["fit"]["joints"], after, atol=0.01)
    assert "error" in L.undo_pose(store, {"page": OTHER})  # a page without a fit


def test_a_dragged_pose_gets_its_own_depth_alternatives_and_the_gallery_follows(db):
    """Before: after a drag the gallery still showed the fit's alternatives, readings of the
    drawing before the drag. Now the drag's steps carry none; when it ends they are found for
    the dragged pose (the fit's way): each draws the dragged pose's lines, and a pick picks
    among them."""
    from sketchfit.ui.state import readings

    store = L.PageStore(H.default_presets())
    st = _fitted(db, store, e=60, budget=None)  # no budget: the counts decide, whatever the machine's load
    fit = st.state.fit
    j = np.asarray(fit.pose.joints_canvas)
    w = sk.JOINT_INDEX["wrist_r"]
    for phase, dx in (("start", 4.0), ("move", 30.0)):
        L.drag(db, store, {"page": PAGE, "joint": w, "x": j[w][0] + dx, "y": j[w][1] - 20.0, "phase": phase})
    dragged = st.state.result
    assert dragged.alternatives == () and L.needs_alternatives(st.state)
    t0 = time.perf_counter()
    L.find_alternatives(db, st)
    took = time.perf_counter() - t0
    shown = st.state.result
    assert shown.pose is dragged.pose and not L.needs_alternatives(st.state)
    assert 1 <= len(shown.alternatives) <= st.state.presets.alternatives - 1, took
    drawn = np.asarray(shown.pose.joints_canvas)
    for a in shown.alternatives:  # the same drawing, some limb elsewhere in depth
        assert a.flipped and np.abs(np.asarray(a.pose.joints_canvas) - drawn).max() <= 3.0
        assert np.abs(np.asarray(a.pose.joints_camera)[:, 2] - np.asarray(shown.pose.joints_camera)[:, 2]).max() > 0.01
    assert not any(a.pose is b.pose for a in shown.alternatives for b in fit.alternatives)
    assert len(H.thumbnails(st.state)) == len(readings(shown))
    pick = H.choose_alternative(st, 1).state.result
    assert pick.pose is shown.alternatives[0].pose and readings(pick)[0].pose is shown.pose
    L.find_alternatives(db, st)  # a pick is no drag: nothing to find
    assert st.state.result is pick
    print(f"alternatives of a dragged pose: {1e3 * took:.0f} ms")


def test_locked_joints_stay_in_drags_and_fits(db):
    store = L.PageStore()
    st = _fitted(db, store, e=44)
    e_l, w_l = sk.JOINT_INDEX["elbow_l"], sk.JOINT_INDEX["wrist_l"]
    assert L.lock(store, {"page": PAGE, "joint": e_l})["fit"]["locked"] == [e_l]
    before = np.asarray(st.state.result.pose.joints_canvas)
    L.drag(db, store, {"page": PAGE, "joint": w_l, "x": before[w_l][0] + 15, "y": before[w_l][1] + 10, "phase": "start"})
    after = np.asarray(st.state.result.pose.joints_canvas)
    assert np.abs(after[e_l] - before[e_l]).max() < 1e-9 and np.abs(after[w_l] - before[w_l]).max() > 1.0
    r = L.drag(db, store, {"page": PAGE, "joint": e_l, "x": 10.0, "y": 10.0, "phase": "move"})
    assert "locked" in r["error"]  # the elbow hangs from nothing free: it cannot move
    assert "unlock" in L.drag(db, store, {"page": PAGE, "joint": 0, "x": 5.0, "y": 5.0, "phase": "move"})["error"]
    # lock the wrist too and fit again: both stay where they are on the canvas
    L.lock(store, {"page": PAGE, "joint": w_l})
    held = np.asarray(st.state.result.pose.joints_canvas)
    *_, last = L.fit_stream(db, st, "pso+grad", 0.5)
    assert last.result is not None and st.state.locked == {e_l, w_l}
    now = np.asarray(st.state.result.pose.joints_canvas)
    assert np.abs(now[[e_l, w_l]] - held[[e_l, w_l]]).max() < 1e-6
    L.lock(store, {"page": PAGE, "joint": e_l})  # unlocking: a click again
    assert st.state.locked == {w_l}


def test_dragging_the_pelvis_moves_the_whole_figure(db):
    store = L.PageStore()
    st = _fitted(db, store, e=51)
    before = np.asarray(st.state.result.pose.joints_canvas)
    r = L.drag(db, store, {"page": PAGE, "joint": 0, "x": before[0][0] + 30, "y": before[0][1] - 12, "phase": "start"})
    assert np.allclose(np.asarray(r["fit"]["joints"]) - before, [30.0, -12.0], atol=0.01)
    for bad in ({"joint": 99, "x": 1, "y": 1}, {"joint": 3, "x": "nan", "y": 1}, {"joint": None}):
        assert "error" in L.drag(db, store, {"page": PAGE, **bad})


def test_drag_rows_follow_the_skeleton():
    w = sk.JOINT_INDEX["wrist_r"]
    assert drag_rows(w) == (sk.JOINT_INDEX["shoulder_r"], sk.JOINT_INDEX["elbow_r"])
    assert drag_rows(w, locked=[sk.JOINT_INDEX["elbow_r"]]) == (sk.JOINT_INDEX["elbow_r"],)
    assert ancestors(w) == (0, 1, sk.JOINT_INDEX["shoulder_r"], sk.JOINT_INDEX["elbow_r"])
    # an unreachable point: the wrist gets as near as the arm allows, inside its limits
    project = lambda x: x.new_zeros(x.shape[0], 16, 2) + x[:, :, :2].sum(1, keepdim=True)  # noqa: E731
    out = drag_joint(project, torch.zeros(16, 3, dtype=torch.float64), w, [1e6, 1e6])
    assert torch.isfinite(out).all()


def test_fits_wait_while_a_page_call_runs():
    from sketchfit.ui.calls import Foreground

    fg = Foreground(max_wait_s=0.3)
    t = time.perf_counter()
    fg.wait_idle()
    assert time.perf_counter() - t < 0.05  # nobody drawing: no wait
    done = []

    def call():
        with fg.call():
            time.sleep(0.15)
        done.append(time.perf_counter())

    th = threading.Thread(target=call)
    th.start()
    time.sleep(0.02)
    fg.wait_idle()  # returns when the call ends, not before
    assert done and time.perf_counter() - done[0] < 0.05
    th.join()
    with fg.call():
        t = time.perf_counter()
        fg.wait_idle()  # a call that never ends stalls a fit at most max_wait_s
        assert 0.25 < time.perf_counter() - t < 0.6


@pytest.mark.slow
def test_a_fit_in_its_own_process_streams_stops_and_matches_the_thread(db, db_file):
    """The app's way: a spawned fitting process (its own interpreter, the database from its
    file, a lower priority). The same sketch and settings give the same pose as in a thread."""
    from sketchfit.ui.fitproc import FitProcesses

    procs = FitProcesses(db_file, size=1)
    try:
        store = L.PageStore(H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=8, iterations=12),
                                                                            polish=Polish(steps=20))))
        L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 18, (4.0, 9.0))})
        st = store.get(PAGE)
        there = list(L.fit_stream(db, st, "pso+grad", None, every_s=0.02, procs=procs))
        here = list(L.fit_stream(db, st, "pso+grad", None, every_s=0.02))
        assert there[-1].result is not None, there[-1].error
        assert np.array_equal(there[-1].result.pose.euler_xzy_rad, here[-1].result.pose.euler_xzy_rad)
        assert any(u.best is not None and u.best.joints_canvas is not None for u in there[:-1])
        # a long fit there stops when asked, with its best pose
        long = L.PageStore(H.default_presets().replace(refine=RefineConfig(pso=PSO(iterations=100_000))))
        L.stroke(db, long, {"page": OTHER, "serial": 1, "strokes": _strokes(db, 18)})
        lst = long.get(OTHER)
        threading.Timer(0.8, lambda: L.cancel(lst)).start()
        t = time.perf_counter()
        *_, last = L.fit_stream(db, lst, "pso", 20.0, procs=procs)
        assert last.result is not None and last.result.stopped and time.perf_counter() - t < 2.0
        assert len(procs._procs) == 1 and procs._procs[0].alive()  # the same process did both fits
    finally:
        procs.close()


@pytest.mark.slow
def test_a_fitting_process_that_dies_mid_fit_says_so_and_the_next_fit_works(db, db_file):
    """Before: "the fit failed: " and nothing more (an EOFError from the broken pipe)."""
    import os
    import signal

    from sketchfit.ui.fitproc import FitProcesses

    procs = FitProcesses(db_file, size=1)
    try:
        procs.start()
        store = L.PageStore(H.default_presets().replace(refine=RefineConfig(pso=PSO(iterations=100_000))))
        L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 18)})
        st = store.get(PAGE)
        victim = procs._procs[0].proc.pid
        updates = L.fit_stream(db, st, "pso", 60.0, every_s=0.05, procs=procs)
        for u in updates:  # the fit runs there: kill it
            if u.best is not None and u.best.pose is not None and u.elapsed_s > 0.3:
                os.kill(victim, signal.SIGKILL)
                break
        *_, last = updates
        assert last.done and last.result is None
        assert "fitting process ended during the fit" in last.error and "SIGKILL" in last.error, last.error
        *_, again = L.fit_stream(db, st, "none", 1.0, procs=procs)
        assert again.result is not None, again.error
        assert procs._procs[0].proc.pid != victim  # a new process
    finally:
        procs.close()


@pytest.mark.slow
def test_fitting_the_same_strokes_again_never_shows_a_worse_pose(db):
    """Before: the same sketch fitted four times at 1 s on a busy machine scored 0.556, 0.928,
    0.818, 0.955. A fit that ends worse than the one shown (here: cut to one step) keeps it."""
    full = H.default_presets().replace(refine=RefineConfig(pso=PSO(particles=8, iterations=12), polish=Polish(steps=20)))
    store = L.PageStore(full)
    rng = np.random.default_rng(0)  # a hand's wobble: the database pose is a start, not the answer
    strokes = [{"points": (np.asarray(s["points"]) + rng.normal(0, 6.0, (len(s["points"]), 2))).tolist()}
               for s in _strokes(db, 25)]
    L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": strokes})
    st = store.get(PAGE)
    *_, first = L.fit_stream(db, st, "pso+grad", None)
    assert first.result is not None and first.kept is None
    assert first.result.history[-1] > first.result.history[0]  # the fit improved on its start
    one_step = RefineConfig(pso=PSO(particles=2, iterations=1), polish=Polish(steps=1))
    st.state = dataclasses.replace(st.state, presets=full.replace(refine=one_step))
    *_, again = L.fit_stream(db, st, "pso+grad", None)
    assert again.kept is not None and again.kept <= first.result.score + 1e-9
    assert again.result is first.result and st.state.fit is first.result  # the better fit stays, with its downloads
    st.state = dataclasses.replace(st.state, presets=full)
    *_, third = L.fit_stream(db, st, "pso+grad", None)  # the same counts as the first: the same pose, replaced
    assert third.kept is None and np.array_equal(third.result.pose.euler_xzy_rad, first.result.pose.euler_xzy_rad)


@pytest.mark.slow
def test_presets_name_a_plugin_stage_and_the_fitting_process_runs_it(db, db_file, tmp_path):
    """Issue 24, item 2: a stage registered outside the package is offered by the page's presets
    (``plugins:``, a file relative to the presets) and runs in the app's fitting process, which
    imports the plugin itself (it is spawned: nothing of the server's imports carries over)."""
    import os

    from sketchfit.ui.fitproc import FitProcesses
    from sketchfit.ui.presets import load_presets

    toy = Path(__file__).resolve().parents[1] / "plugins" / "toy_stage.py"
    presets = tmp_path / "lab" / "presets.yaml"
    presets.parent.mkdir()
    presets.write_text(f"plugins: [{os.path.relpath(toy, presets.parent)}]\nmethods: [pso+hillclimb, grad]\n"
                       "method: pso+hillclimb\nrefine: {pso: {particles: 6, iterations: 3}}\n")
    pre = load_presets(presets)
    assert pre.plugins == (str(toy),) and pre.fit_settings(pre.method, None).plugins == (str(toy),)
    procs = FitProcesses(db_file, size=1)
    try:
        store = L.PageStore(pre)
        L.stroke(db, store, {"page": PAGE, "serial": 1, "strokes": _strokes(db, 18, (4.0, 9.0))})
        *_, swarm = L.fit_stream(db, store.get(PAGE), "pso", None, procs=procs)
        *_, last = L.fit_stream(db, store.get(PAGE), "pso+hillclimb", None, procs=procs)
        assert last.result is not None, last.error
        r = last.result
        # the toy stage ran there with its defaults: its start and 5 rounds of 8 moves after the swarm
        assert r.method == "pso+hillclimb" and r.evaluations == swarm.result.evaluations + 1 + 5 * 8
    finally:
        procs.close()
