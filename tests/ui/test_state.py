"""The page's frozen state and its transitions (:mod:`sketchfit.ui.state`), called directly:
no database, no Gradio, no fit. Records are made by hand; every transition is checked to
leave the state it was given as it was."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sketchfit.core import skeleton as sk
from sketchfit.errors import SketchfitError
from sketchfit.formats.records import Candidate, DepthAlternative, FitResult, PoseRecord
from sketchfit.ui.presets import default_presets
from sketchfit.ui.state import (
    DOWNLOAD_KINDS,
    MAX_UNDO_STEPS,
    AlternativesFound,
    CharacterChosen,
    Downloaded,
    FitDone,
    NewCanvas,
    PageState,
    PickAlternative,
    PoseDragged,
    RedoPose,
    Strokes,
    ToggleLock,
    UndoPose,
    apply,
    fit_verdict,
    readings,
    relabel,
)


def _stroke(k: int, shift: float = 0.0) -> np.ndarray:
    return np.array([[100.0 + 30 * k + shift, 100.0], [110.0 + 30 * k + shift, 200.0], [120.0 + 30 * k, 300.0]])


def _cand(entry: int, score: float) -> Candidate:
    return Candidate(entry, entry, "clip", entry, False, 0.0, 0.0, score, 1.0, (360.0, 400.0))


def _strokes(n: int, redrawn: int | None = None) -> Strokes:
    """The page's first ``n`` strokes (stroke ``redrawn`` drawn elsewhere)."""
    pts = tuple(_stroke(k, 40.0 if k == redrawn else 0.0) for k in range(n))
    return Strokes(pts, tuple((_cand(k, 0.9 - 0.01 * k),) for k in range(n)), tuple(sk.PART_NAMES[:n]), 12.0)


def _pose(x: float) -> PoseRecord:
    j = np.full((sk.NUM_JOINTS, 2), x)
    return PoseRecord(np.zeros((sk.NUM_JOINTS, 3)), j, np.zeros((sk.NUM_JOINTS, 3)), np.zeros((sk.NUM_JOINTS, 3)))


def _fit(fitness: float, method: str = "pso+grad", alternatives: int = 2) -> FitResult:
    alts = tuple(DepthAlternative((("arm_l", "arm_r", "leg_l")[a],), 0.5 - 0.1 * a, _pose(50.0 + a))
                 for a in range(alternatives))
    return FitResult("sketchfit-ui", (_cand(0, 0.9),), _pose(fitness), fitness + 0.01, method, 1.0, 2.0,
                     history=(fitness - 0.1, fitness), alternatives=alts)


def _files(tag: str) -> dict[str, str]:
    return {k: f"/tmp/{tag}/{k}" for k in DOWNLOAD_KINDS}


def _drawn(n: int = 7) -> PageState:
    return apply(PageState(default_presets()), _strokes(n))


def _fitted(fitness: float = 0.8, **kw) -> PageState:
    st = _drawn()
    r = _fit(fitness, **kw)
    st = apply(st, FitDone.started(st, r))
    return apply(st, Downloaded(r, _files("fit")))


def _frozen(st: PageState) -> tuple:
    return tuple(getattr(st, f.name) for f in dataclasses.fields(st))


def _same_as_before(st: PageState, before: tuple) -> bool:
    return all(a is b for a, b in zip(_frozen(st), before))


# ----------------------------------------------------------------------------- strokes


def test_a_stroke_more_is_a_new_sketch_and_the_same_strokes_change_nothing_else():
    empty = PageState(default_presets())
    before = _frozen(empty)
    st = apply(empty, _strokes(1))
    assert _same_as_before(empty, before)  # the transition made a new state
    assert len(st.strokes) == 1 and st.parts == ("trunk",) and st.version == 1 and st.hints_ms == 12.0
    assert st.next_part == "shoulder_l"
    st = apply(st, _strokes(2))
    assert st.version == 2 and st.next_part == "shoulder_r" and [t[0].entry for t in st.tops] == [0, 1]
    fitted = _fitted()
    again = apply(fitted, _strokes(7))  # the page sent the same list (a refused stroke reverted)
    assert again.fit is fitted.fit and again.result is fitted.result and again.version == fitted.version
    assert again.files == fitted.files


@pytest.mark.parametrize("event, n", [
    (_strokes(6), 6),  # undo
    (_strokes(7, redrawn=3), 7),  # stroke 4 redrawn
    (_strokes(0), 0),  # Clear
], ids=["undo", "redraw", "clear"])
def test_any_change_of_the_strokes_forgets_the_fit_and_what_hangs_on_it(event, n):
    st = apply(apply(_fitted(), ToggleLock(3)), PoseDragged(_fit(0.7), first=True))
    assert st.locked and st.undo_poses and st.files
    after = apply(st, event)
    assert len(after.strokes) == len(after.tops) == len(after.parts) == n
    assert after.version == st.version + 1
    assert after.fit is None and after.result is None and after.locked == frozenset()
    assert after.undo_poses == () and after.redo_poses == () and dict(after.files) == {}
    if n == 7:
        assert np.array_equal(after.strokes[3], _stroke(3, 40.0))


def test_a_redo_is_a_stroke_more():
    st = apply(apply(_drawn(7), _strokes(6)), _strokes(7))
    assert len(st.strokes) == 7 and st.version == 3 and st.next_part is None


def test_a_strokes_event_has_one_top_list_and_one_part_per_stroke():
    with pytest.raises(ValueError, match="one of each per stroke"):
        Strokes((_stroke(0),), (), ("trunk",))


def test_a_new_canvas_is_clean_and_a_new_version():
    st = _fitted()
    free = apply(st, NewCanvas("walk", True, st.presets))
    assert free.category == "walk" and free.free and free.strokes == () and free.fit is None
    assert free.version == st.version + 1 and free.next_part is None
    assert apply(st, NewCanvas("", False, st.presets)).category == "any"


def test_the_sketch_of_the_state():
    with pytest.raises(SketchfitError, match="draw at least one stroke"):
        PageState(default_presets()).sketch()
    st = apply(apply(PageState(default_presets()), NewCanvas("walk", True, default_presets())), _strokes(3))
    sketch = st.sketch()
    assert [s.part for s in sketch.strokes] == list(sk.PART_NAMES[:3]) and sketch.category == "walk"
    assert sketch.free_order and sketch.canvas_width == default_presets().canvas_px


# ----------------------------------------------------------------------------- accepting a fit


def test_a_fit_of_the_strokes_drawn_is_accepted_with_its_locks_and_no_undo_steps():
    st = apply(apply(_fitted(0.8), ToggleLock(5)), PoseDragged(_fit(0.6), first=True))
    started = st  # a fit again with joint 5 held
    r = _fit(0.3)  # worse, but it held a joint: the page takes it
    assert fit_verdict(st, FitDone.started(started, r)) == "accepted"
    after = apply(st, FitDone.started(started, r))
    assert after.fit is r and after.result is r and after.locked == frozenset({5})
    assert after.undo_poses == () and after.redo_poses == ()
    assert after.files is st.files  # the downloads of the pose before, until Downloaded
    after = apply(after, Downloaded(r, _files("new")))
    assert after.files["bvh"] == "/tmp/new/bvh"


def test_the_locks_kept_are_those_the_fit_held():
    st = _fitted()
    started = apply(st, ToggleLock(2))
    during = apply(started, ToggleLock(9))  # locked while the fit ran: not held in it
    after = apply(during, FitDone.started(started, _fit(0.9)))
    assert after.locked == frozenset({2})


def test_a_fit_of_strokes_that_changed_meanwhile_is_refused():
    st = _drawn()
    started = st
    now = apply(st, _strokes(5))  # undone twice while it ran
    ev = FitDone.started(started, _fit(0.9))
    assert fit_verdict(now, ev) == "stale"
    assert apply(now, ev) is now
    cleared = apply(st, NewCanvas("any", True, st.presets))  # another mode meanwhile
    assert apply(cleared, ev) is cleared and cleared.fit is None


def test_fit_again_never_gives_a_worse_pose_of_the_same_strokes():
    st = _fitted(0.8)
    worse = FitDone.started(st, _fit(0.5))
    assert fit_verdict(st, worse) == "kept"
    assert apply(st, worse) is st  # the earlier fit stays, with its downloads
    better = FitDone.started(st, _fit(0.85))
    assert fit_verdict(st, better) == "accepted" and apply(st, better).fit is better.result
    equal = FitDone.started(st, _fit(0.8))
    assert fit_verdict(st, equal) == "accepted"  # the same fitness: the new one (a fit run again)


@pytest.mark.parametrize("why", ["another method", "a pose shown other than the fit", "joints held"])
def test_a_worse_fit_is_accepted_when_it_is_not_the_same_fit_again(why):
    st = _fitted(0.8)
    r = _fit(0.5, method="grad" if why == "another method" else "pso+grad")
    if why == "a pose shown other than the fit":
        st = apply(st, PoseDragged(_fit(0.7), first=True))
    if why == "joints held":
        st = apply(st, ToggleLock(4))
    assert fit_verdict(st, FitDone.started(st, r)) == "accepted"
    assert apply(st, FitDone.started(st, r)).result is r


def test_the_fitness_compared_is_the_history_s_last_else_the_score():
    st = _fitted(0.8)
    no_history = dataclasses.replace(_fit(0.1), history=(), score=0.95)  # score 0.95 > fitness 0.8
    assert fit_verdict(st, FitDone.started(st, no_history)) == "accepted"


def test_downloads_of_a_pose_no_longer_shown_are_ignored_and_all_kinds_are_needed():
    st = _fitted()
    old = st.result
    dragged = apply(st, PoseDragged(_fit(0.6), first=True))
    assert apply(dragged, Downloaded(old, _files("late"))) is dragged
    with pytest.raises(ValueError, match="glb"):
        apply(dragged, Downloaded(dragged.result, {"bvh": "x", "view": "v", "result": "r", "sketch": "s"}))


# ----------------------------------------------------------------------------- pose edits


def test_a_drag_makes_one_undo_step_and_undo_redo_walk_it():
    st = _fitted()
    fit = st.result
    a, b = _fit(0.6), _fit(0.65)
    st = apply(st, PoseDragged(a, first=True))
    st = apply(st, PoseDragged(b))  # a later step of the same drag
    assert st.result is b and st.undo_poses == (fit,) and st.redo_poses == ()
    back = apply(st, UndoPose())
    assert back.result is fit and back.undo_poses == () and back.redo_poses == (b,)
    fwd = apply(back, RedoPose())
    assert fwd.result is b and fwd.undo_poses == (fit,) and fwd.redo_poses == ()
    with pytest.raises(SketchfitError, match="nothing to redo"):
        apply(fwd, RedoPose())
    with pytest.raises(SketchfitError, match="nothing to undo"):
        apply(back, UndoPose())
    c = _fit(0.7)
    again = apply(back, PoseDragged(c, first=True))  # a new drag after an undo: the redo steps go
    assert again.redo_poses == () and again.undo_poses == (fit,) and again.result is c
    assert again.fit is fit  # pose edits never change the fit


def test_the_undo_steps_are_capped():
    st = _fitted()
    poses = [_fit(0.5 + k / 1000) for k in range(MAX_UNDO_STEPS + 5)]
    for p in poses:
        st = apply(st, PoseDragged(p, first=True))
    assert len(st.undo_poses) == MAX_UNDO_STEPS and st.undo_poses[-1] is poses[-2]


def test_pose_edits_need_a_fit():
    empty = _drawn()
    for ev in (PoseDragged(_fit(0.5)), ToggleLock(3), PickAlternative(1)):
        with pytest.raises(SketchfitError, match="fit a pose first"):
            apply(empty, ev)
    for ev, says in ((UndoPose(), "nothing to undo"), (RedoPose(), "nothing to redo")):
        with pytest.raises(SketchfitError, match=says):
            apply(empty, ev)


def test_a_lock_toggles_and_a_joint_must_exist():
    st = _fitted()
    on = apply(st, ToggleLock(3))
    assert on.locked == frozenset({3}) and st.locked == frozenset()
    assert apply(on, ToggleLock(3)).locked == frozenset()
    for bad in (-1, sk.NUM_JOINTS):
        with pytest.raises(SketchfitError, match="no such joint"):
            apply(st, ToggleLock(bad))


def test_picking_an_alternative_shows_it_as_one_undo_step():
    st = _fitted()
    fit = st.fit
    one = apply(st, PickAlternative(2))
    assert one.result.chosen_alternative == 2 and one.result.score == fit.alternatives[1].score
    assert np.array_equal(one.result.pose.joints_canvas, fit.alternatives[1].pose.joints_canvas)
    assert one.undo_poses == (fit,) and one.fit is fit
    back = apply(one, PickAlternative(0))
    assert back.result is fit and back.undo_poses == (fit, one.result)
    assert apply(back, UndoPose()).result is one.result
    same = apply(st, PickAlternative(0))  # the fit is shown already: no undo step
    assert same.result is fit and same.undo_poses == ()
    for bad in (-1, 3):
        with pytest.raises(SketchfitError, match=f"no alternative {bad}"):
            apply(st, PickAlternative(bad))


def test_a_character_stays_over_sketches_and_canvases_and_its_download_is_then_needed():
    st = _fitted()
    mine = apply(st, CharacterChosen("/tmp/hero/hero.glb"))
    assert mine.character == "/tmp/hero/hero.glb" and mine.result is st.result and mine.version == st.version
    assert apply(mine, CharacterChosen("/tmp/hero/hero.glb")) is mine  # the same one again: nothing changes
    with pytest.raises(ValueError, match="character"):  # the pose shown must be written onto it
        apply(mine, Downloaded(mine.result, _files("fit")))
    written = apply(mine, Downloaded(mine.result, {**_files("fit"), "character": "/tmp/fit/hero.posed.glb"}))
    assert written.files["character"].endswith("hero.posed.glb")
    assert apply(written, _strokes(3)).character == mine.character  # a new sketch: the same character
    assert apply(written, NewCanvas("any", True, st.presets)).character == mine.character
    assert apply(written, CharacterChosen(None)).character is None


def _limbs(st: PageState) -> list[tuple[str, ...]]:
    """The gallery's captions of a state: each reading's limbs that differ from the pose shown."""
    return [a.flipped for a in readings(st.result)]


def test_the_gallery_keeps_its_order_and_says_what_differs_from_the_pose_shown():
    """The readings of a fit (the fit, then its alternatives with arm_l and arm_r flipped): a pick
    shows another slot, the others relabelled relative to it, each pose staying in its slot."""
    st = _fitted()
    fit = st.fit
    slots = [a.pose for a in readings(fit)]
    assert _limbs(st) == [(), ("arm_l",), ("arm_r",)]
    two = apply(st, PickAlternative(2))
    assert [a.pose for a in readings(two.result)] == slots  # the same poses in the same slots
    assert _limbs(two) == [("arm_r",), ("arm_l", "arm_r"), ()]  # the fit: arm_r back; slot 1: both arms
    assert [a.score for a in readings(two.result)] == [a.score for a in readings(fit)]
    one = apply(two, PickAlternative(1))  # from slot 2 to slot 1: what slot 1 showed from the fit
    assert _limbs(one) == [("arm_l",), (), ("arm_l", "arm_r")] and one.result.chosen_alternative == 1
    assert one.result.pose is fit.alternatives[0].pose and one.undo_poses == (fit, two.result)
    back = apply(one, PickAlternative(0))
    assert back.result is fit and _limbs(back) == _limbs(st)  # the fit itself, its own alternatives
    assert relabel(("leg_r", "arm_l"), ("arm_l", "leg_l")) == ("leg_l", "leg_r")  # skeleton order


def test_a_dragged_pose_offers_its_own_alternatives_once_found():
    st = _fitted()
    dragged = dataclasses.replace(_fit(0.6, alternatives=0), pose=_pose(7.0))
    moved = apply(st, PoseDragged(dragged, first=True))
    assert [a.pose for a in readings(moved.result)] == [dragged.pose]
    with pytest.raises(SketchfitError, match="no alternative 1"):  # the fit's are not this drawing's
        apply(moved, PickAlternative(1))
    found = (DepthAlternative(("leg_l",), 0.58, _pose(8.0)),)
    late = apply(moved, AlternativesFound(st.result, found))  # of a pose no longer shown: nothing
    assert late is moved
    now = apply(moved, AlternativesFound(dragged, found))
    assert now.result.pose is dragged.pose and now.result.alternatives == found and now.undo_poses == moved.undo_poses
    picked = apply(now, PickAlternative(1))
    assert picked.result.pose is found[0].pose and _limbs(picked) == [("leg_l",), ()]
    assert apply(picked, PickAlternative(0)).result.pose is dragged.pose  # back to the dragged pose


def test_apply_refuses_what_is_not_an_event():
    with pytest.raises(TypeError, match="not a page event"):
        apply(PageState(default_presets()), "stroke")


def test_no_transition_changes_the_state_it_is_given():
    st = apply(_fitted(), ToggleLock(1))
    before = _frozen(st)
    events = [_strokes(7), _strokes(3), NewCanvas("any", True, st.presets), FitDone.started(st, _fit(0.9)),
              Downloaded(st.result, _files("x")), PoseDragged(_fit(0.4), first=True), ToggleLock(2),
              PickAlternative(1), CharacterChosen("/tmp/c.bvh"), AlternativesFound(st.result, ())]
    for ev in events:
        apply(st, ev)
    dragged = apply(st, PoseDragged(_fit(0.4), first=True))
    mid = _frozen(dragged)
    apply(apply(dragged, UndoPose()), RedoPose())
    assert _same_as_before(st, before) and _same_as_before(dragged, mid)
    with pytest.raises(dataclasses.FrozenInstanceError):
        st.version = 5
