"""Joint evidence from strokes: corners, the corner-snapped cuts and the direction share."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.fitting.noise import NoiseConfig, draw_polyline
from sketchfit.refine import RefineConfig, SketchObjective
from sketchfit.refine.objective import Fitness, joint_evidence
from sketchfit.render.frames import CanvasFrame
from sketchfit.render.polylines import corners

ARM = sk.PART_NAMES.index("arm_l")


def drawn(points, seed=0, **noise) -> torch.Tensor:
    """A hand-drawn (wobble, uneven sampling, tremor) polyline through ``points``."""
    cfg = NoiseConfig(**noise)
    return torch.from_numpy(draw_polyline(np.asarray(points, np.float64), np.random.default_rng(seed), cfg))


@pytest.mark.parametrize("seed", range(5))
def test_a_bent_hand_drawn_stroke_has_one_corner_at_its_bend(seed):
    s = drawn([[100, 100], [220, 130], [250, 250]], seed)
    c = corners(s)
    assert c.shape == (1, 4)
    assert math.dist(c[0, 1:3].tolist(), (220, 130)) < 4.0  # px, on a 270 px stroke
    assert 0.4 < float(c[0, 0]) < 0.55 and float(c[0, 3]) == 1.0  # ~60 deg turn: full confidence


@pytest.mark.parametrize("seed", range(5))
def test_a_straight_hand_drawn_stroke_has_no_corner(seed):
    assert corners(drawn([[100, 100], [200, 140], [300, 180]], seed)).shape[0] == 0


def test_corners_of_a_zigzag_are_each_turn_and_a_slight_bend_is_uncertain():
    zig = torch.tensor([[0.0, 0.0], [50, 50], [100, 0], [150, 50], [200, 0]]).double()
    c = corners(zig)
    assert c.shape[0] == 3 and torch.allclose(c[:, 1], torch.tensor([50.0, 100, 150]).double(), atol=2.0)
    slight = torch.tensor([[0.0, 0.0], [100, 0], [200, 50]]).double()  # 26.6 deg
    (conf,) = corners(slight)[:, 3].tolist()
    assert 0.1 < conf < 0.6
    assert corners(torch.tensor([[0.0, 0.0], [1.0, 1.0]])).shape[0] == 0  # too short to turn
    assert corners(torch.zeros(5, 2)).shape[0] == 0  # a dot


def test_a_bent_elbow_is_where_the_stroke_turns_whatever_the_bone_ratio():
    """The upper arm drawn 30 % longer than the pose's: the arc-length cut misses the elbow, the
    corner finds it."""
    s = drawn([[300, 200], [404, 200], [404, 280]], 3)  # upper arm 104 px, forearm 80 (pose: 80 / 80)
    chain = torch.tensor([[[300.0, 200.0], [380.0, 200.0], [380.0, 280.0]]]).double()
    cut = joint_evidence(s, chain)[0, 1]
    snapped = joint_evidence(s, chain, corners(s))[0, 1]
    assert math.dist(cut.tolist(), (404, 200)) > 10.0
    assert math.dist(snapped.tolist(), (404, 200)) < 4.0
    # the ends stay the stroke's ends
    ends = joint_evidence(s, chain, corners(s))[0, [0, 2]]
    assert torch.allclose(ends, s[[0, -1]].to(ends), atol=1e-9)
    # a corner far from every cut (reach) is not taken
    far = joint_evidence(s, chain, corners(s), reach=0.01)[0, 1]
    assert torch.allclose(far, cut)


def test_the_direction_share_forgives_a_bone_drawn_too_long_but_not_a_turned_one():
    """An arm stroke drawn along the pose's arm, forearm 40 % longer: with the whole term on
    directions the pose's evidence is ~0; the same pose with its forearm turned is far off
    either way."""
    frame = CanvasFrame()
    arm = sk.PARTS[ARM][1]
    shoulder, elbow, wrist = (np.array(p) for p in ([300.0, 300.0], [300.0, 380.0], [300.0, 460.0]))
    stroke = torch.from_numpy(np.stack([shoulder, elbow, elbow + 1.4 * (wrist - elbow)]))
    obj = SketchObjective({ARM: stroke}, frame)

    def evidence(joints_px: torch.Tensor, share: float) -> float:
        px = torch.zeros(1, sk.NUM_JOINTS, 2, dtype=torch.float64)
        for name, p in zip(arm, joints_px):
            px[0, sk.JOINT_INDEX[name]] = torch.as_tensor(p)
        original = SketchObjective.pixels
        try:
            SketchObjective.pixels = lambda self, x, placement=None: px
            return float(obj.evidence(torch.zeros(1, 16, 3), direction_share=share)[0])
        finally:
            SketchObjective.pixels = original

    straight = [shoulder, elbow, wrist]
    turned = [shoulder, elbow, elbow + np.array([80.0, 0.0])]
    assert evidence(straight, 1.0) < 1e-3 < evidence(straight, 0.0)
    assert evidence(turned, 1.0) > 0.1 and evidence(turned, 0.0) > 0.1


def test_direction_share_is_checked_and_reaches_the_fitness():
    with pytest.raises(ValueError, match="direction_share"):
        RefineConfig(direction_share=1.5)
    with pytest.raises(ValueError, match="direction_share"):
        RefineConfig(direction_share="half")
    assert RefineConfig().direction_share == 0.5
    obj = SketchObjective({ARM: torch.tensor([[300.0, 300.0], [300.0, 380.0], [310.0, 470.0]])}, CanvasFrame())
    x = torch.zeros(1, 16, 3, dtype=torch.float64)
    a, b = Fitness(obj, 30.0, 0.0)(x), Fitness(obj, 30.0, 1.0)(x)
    assert float(a) != pytest.approx(float(b))
