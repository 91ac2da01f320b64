"""Free hand: a whole sketch's parts from how its strokes join, the mirror twin, and the fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import clamp_pose, pose_limits
from sketchfit.errors import SketchfitError
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig, draw_sketch
from sketchfit.formats import Sketch, Stroke
from sketchfit.refine.depth import mirror_twin
from sketchfit.render.frames import CanvasFrame
from sketchfit.retrieval.labels import label_strokes, mirror_choices

HABITS = dataclasses.replace(NoiseConfig(), reverse=0.5, overshoot=0.15)


def hand_drawn(db, entry: int, seed: int, noise: NoiseConfig = HABITS) -> list[np.ndarray]:
    """Entry ``entry`` drawn by hand, in the fixed order (strokes from either end)."""
    px = CanvasFrame(image=db.frame).place(db.entry_pixels(entry)[0]).numpy()
    strokes, _ = draw_sketch(px, np.random.default_rng(seed), noise)
    return strokes


def structure(parts) -> tuple[int, ...]:
    """Parts up to left and right."""
    return tuple(min(p, sk.PART_MIRROR[p]) for p in parts)


def test_the_joins_name_every_stroke_up_to_left_and_right(small_db):
    """30 hand-drawn entries (default noise, each stroke from its other end with probability 1/2,
    ends overshot or stopped short), strokes shuffled: the joins give every stroke its part, or
    its mirror twin's, in at least 29 sketches; a sketch and any shuffle of it are read alike."""
    rng = np.random.default_rng(3)
    entries = rng.choice(small_db.num_entries, 30, replace=False)
    good = 0
    for i, e in enumerate(entries):
        strokes = hand_drawn(small_db, int(e), i)
        order = rng.permutation(sk.NUM_PARTS)
        got = label_strokes([torch.from_numpy(strokes[k]) for k in order]).parts
        good += structure(got) == structure(tuple(int(k) for k in order))
        again = rng.permutation(sk.NUM_PARTS)  # the same strokes in another order
        other = label_strokes([torch.from_numpy(strokes[order[k]]) for k in again]).parts
        assert other == tuple(got[k] for k in again)
    assert good >= 29, f"{good} of 30 sketches read right up to left and right"


def test_a_labelling_has_its_twin_and_needs_seven_strokes():
    parts = (3, 0, 6, 1, 2, 5, 4)
    assert mirror_choices(parts) == [parts, tuple(sk.PART_MIRROR[p] for p in parts)]
    with pytest.raises(SketchfitError, match="7 strokes"):
        label_strokes([torch.zeros(2, 2)] * 6)


def test_the_mirror_twin_draws_the_same_lines_seen_from_behind():
    """Random poses within the joint limits: the twin's joints are the pose's reflected through
    the canvas plane with left and right swapped, within the limits; the twin's twin is the pose."""
    g = torch.Generator().manual_seed(0)
    lo, hi = pose_limits(torch.float64, "cpu")
    for _ in range(50):
        x = clamp_pose(lo + (hi - lo) * torch.rand(16, 3, generator=g, dtype=torch.float64))
        twin = mirror_twin(x)
        assert bool(((twin >= lo - 1e-12) & (twin <= hi + 1e-12)).all())
        want = forward_kinematics_euler(x[None])[0][list(sk.MIRROR)]
        want[:, 2] *= -1
        assert torch.allclose(forward_kinematics_euler(twin[None])[0], want, atol=1e-12)
        back = forward_kinematics_euler(mirror_twin(twin)[None])[0]
        assert torch.allclose(back, forward_kinematics_euler(x[None])[0], atol=1e-12)


@pytest.mark.slow
def test_a_free_hand_fit_is_the_fixed_order_fit_or_its_first_alternative(small_db):
    """The same strokes as a fixed-order sketch and shuffled without parts (6 hand-drawn
    entries): the free-hand fit names each stroke's part, or its twin's, and in at least 5 of
    the 6 the fixed-order fit is the free-hand fit or its first depth alternative (the figure
    seen from behind), the same pose to rounding (the misses: a labelling whose legs' sides
    disagree with its arms', measured in 7 % of development sketches)."""
    fitter = Fitter(small_db, FitSettings(alternatives=1))
    rng = np.random.default_rng(5)
    same = 0
    for i, e in enumerate((100, 700, 1300, 2300, 3100, 4100)):
        strokes = hand_drawn(small_db, e, 10 + i)
        fixed = Sketch(720, 720, [Stroke(name, s) for name, s in zip(sk.PART_NAMES, strokes)])
        order = rng.permutation(sk.NUM_PARTS)
        free = Sketch(720, 720, [Stroke(None, strokes[k]) for k in order], free_order=True)
        a, b = fitter.fit(fixed), fitter.fit(free)
        assert structure(sk.PART_NAMES.index(p) for p in b.parts) == structure(int(k) for k in order)
        twin = b.alternatives[0]
        assert twin.flipped == ("arm_l", "arm_r", "leg_l", "leg_r")
        same += min(float(np.abs(p.joints_camera - a.pose.joints_camera).max()) for p in (b.pose, twin.pose)) < 1e-6
    assert same >= 5, f"the fixed-order fit is the free-hand fit or its twin in {same} of 6"
