"""Strokes drawn from either end (issue 22, item 2): the orientation is recovered from how the
chains join, and a sketch drawn with every stroke reversed fits the same pose."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import figure

from sketchfit.core import skeleton as sk
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig, draw_sketch
from sketchfit.formats import Sketch, Stroke
from sketchfit.refine import Polish, RefineConfig
from sketchfit.retrieval import RetrievalSession
from sketchfit.retrieval.orient import NECK_FRACTION, orient, orientations
from sketchfit.retrieval.rerank import split_at

T, SL, SR, AL, AR, LL, LR = range(7)


def hand_drawn(db, e: int, seed: int, noise=NoiseConfig()) -> list[np.ndarray]:
    """Entry ``e`` of the middle of the database drawn by hand (the synthesiser's noise)."""
    parts = figure(db, e)
    joints = np.zeros((sk.NUM_JOINTS, 2))
    for (_, chain), pts in zip(sk.PARTS, parts):
        joints[[sk.JOINT_INDEX[c] for c in chain]] = pts
    return draw_sketch(joints, np.random.default_rng(seed), noise)[0]


def test_neck_fraction_is_the_rest_trunks():
    trunk = torch.tensor([[0.0, 0.0], [0.0, 10.0]], dtype=torch.float64)
    assert 0.3 < NECK_FRACTION < 0.45
    assert torch.allclose(split_at(trunk, trunk.new_tensor([[NECK_FRACTION]]))[0, 0], torch.tensor([0.0, 10.0 * NECK_FRACTION], dtype=torch.float64))


@pytest.mark.parametrize("e", [0, 137, 1201, -1900])
def test_every_subset_of_reversed_strokes_is_found(small_db, e):
    strokes = [torch.from_numpy(s) for s in hand_drawn(small_db, e, seed=abs(e))]
    rng = np.random.default_rng(abs(e))
    for _ in range(12):
        flip = rng.uniform(size=7) < 0.5
        drawn = {k: s.flip(0) if f else s for k, (s, f) in enumerate(zip(strokes, flip))}
        found = orientations(drawn)
        # a shoulder seen end-on is a dot: either reading is the same drawing
        assert [found[k] for k in range(7) if float((strokes[k][0] - strokes[k][-1]).norm()) > 8] == \
            [bool(flip[k]) for k in range(7) if float((strokes[k][0] - strokes[k][-1]).norm()) > 8]


@pytest.mark.parametrize("e", [0, 137, -1900])
def test_the_pen_direction_never_matters(small_db, e):
    """Whatever subset of strokes is drawn reversed, the strokes in chain order are the same,
    also for a shoulder seen end-on (a few pixels long, its gaps nearly equal either way)."""
    strokes = [torch.from_numpy(s) for s in hand_drawn(small_db, e, seed=abs(e))]
    neck = split_at(strokes[T], strokes[T].new_tensor([[NECK_FRACTION]]))[0, 0]
    strokes[SL] = torch.stack([neck + torch.tensor([1.5, 0.5], dtype=torch.float64),
                               neck + torch.tensor([3.0, 1.5], dtype=torch.float64)])
    ref = orient(dict(enumerate(strokes)))
    rng = np.random.default_rng(abs(e) + 1)
    for flip in [np.ones(7, bool)] + [rng.uniform(size=7) < 0.5 for _ in range(10)]:
        turned = orient({k: s.flip(0) if f else s for k, (s, f) in enumerate(zip(strokes, flip))})
        assert all(torch.equal(turned[k], ref[k]) for k in range(7)), flip


def test_a_lone_trunk_keeps_its_direction_and_later_strokes_overrule_it():
    trunk = torch.tensor([[360.0, 200.0], [360.0, 300.0], [360.0, 400.0]], dtype=torch.float64)
    assert orientations({T: trunk}) == {T: False}
    assert orientations({T: trunk.flip(0)}) == {T: False}
    # a handstand drawn head first: the legs start at the upper end, so that is the pelvis
    legs = {LL: torch.tensor([[360.0, 200.0], [380.0, 120.0], [390.0, 40.0]], dtype=torch.float64),
            LR: torch.tensor([[360.0, 200.0], [340.0, 120.0], [330.0, 40.0]], dtype=torch.float64)}
    hand = {T: trunk.flip(0), **legs}
    assert orientations(hand) == {T: False, LL: False, LR: False}
    assert orientations({T: trunk, **{k: v.flip(0) for k, v in legs.items()}}) == {T: True, LL: True, LR: True}


def test_the_session_turns_a_trunk_drawn_from_the_pelvis(small_db):
    strokes = [torch.from_numpy(s) for s in hand_drawn(small_db, 300, seed=1)]
    forward, backward = RetrievalSession(small_db, index="exact"), RetrievalSession(small_db, index="exact")
    for k, s in enumerate(strokes):
        a = forward.add_stroke(s)
        b = backward.add_stroke(s.flip(0))
        if k == 0:  # a trunk alone is read head first
            assert forward.centre != backward.centre
            continue
        assert forward.centre == backward.centre  # from the first shoulder on, the trunk is turned round
        assert [c.entry for c in a] == [c.entry for c in b]
    for (pa, sa), (pb, sb) in zip(forward.drawn_strokes(), backward.drawn_strokes()):
        assert pa == pb and torch.equal(sa, sb)


def test_a_sketch_drawn_backwards_fits_the_same_pose(small_db):
    """The same strokes drawn forwards and with every stroke reversed: poses within 1 degree
    (here: the same, since the turned strokes are the same numbers)."""
    fitter = Fitter(small_db, FitSettings(method="grad", refine=RefineConfig(polish=Polish(steps=15))))
    for e in (40, 900, -1700):
        strokes = hand_drawn(small_db, e, seed=abs(e))
        a = fitter.fit(Sketch(720, 720, [Stroke(n, s) for (n, _), s in zip(sk.PARTS, strokes)]))
        b = fitter.fit(Sketch(720, 720, [Stroke(n, s[::-1].copy()) for (n, _), s in zip(sk.PARTS, strokes)]))
        ja, jb = a.pose.joints_camera, b.pose.joints_camera
        bones = [(j, p) for j, p in enumerate(sk.PARENTS) if p >= 0]
        angle = [np.degrees(np.arccos(np.clip(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)), -1, 1)))
                 for u, v in ((ja[j] - ja[p], jb[j] - jb[p]) for j, p in bones)]
        assert max(angle) < 1.0, (e, max(angle))
        assert np.abs(a.pose.joints_canvas - b.pose.joints_canvas).max() < 0.5


def test_reverse_and_overshoot_habits():
    joints = np.stack([np.linspace(100, 400, 16), np.linspace(50, 600, 16)], 1)
    plain = draw_sketch(joints, np.random.default_rng(4), NoiseConfig())[0]
    turned = draw_sketch(joints, np.random.default_rng(4), NoiseConfig(reverse=1.0))[0]
    assert all(np.array_equal(a[::-1], b) for a, b in zip(plain, turned))
    over = draw_sketch(joints, np.random.default_rng(4), NoiseConfig(overshoot=0.2))[0]
    assert any(not np.allclose(a[[0, -1]], b[[0, -1]]) for a, b in zip(plain, over))
    with pytest.raises(ValueError, match="probability"):
        NoiseConfig(reverse=1.5)
    twice = NoiseConfig().scaled(2.0)
    assert twice.jitter == pytest.approx(0.024) and twice.proportion == pytest.approx(0.16)
