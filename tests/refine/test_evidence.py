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


def reference_evidence(obj: SketchObjective, px: torch.Tensor, share: float, eps: float = 2.0) -> torch.Tensor:
    """The evidence term by its definition, one chain at a time (no padding)."""
    place, turn = [], []
    for k in obj.parts:
        chain = px[:, [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]]
        target = joint_evidence(obj.samples[k], chain, obj.corners[k])
        place.append((torch.sqrt(((chain - target) ** 2).sum(-1) + eps ** 2) - eps).mean(-1))
        u = (target[:, 1:] - target[:, :-1]).detach()  # directions pull the pose, not the cut
        length = u.norm(dim=-1)
        u = u / length[..., None].clamp_min(1e-9)
        v = chain[:, 1:] - chain[:, :-1]
        off = v - (v * u).sum(-1, keepdim=True).clamp_min(0) * u
        w = (length / (2 * eps)).clamp(max=1.0)
        turn.append(((torch.sqrt((off ** 2).sum(-1) + eps ** 2) - eps) * w).mean(-1))
    out = (1 - share) * torch.stack(place, -1).mean(-1) + share * torch.stack(turn, -1).mean(-1)
    return out / obj.frame.radius_px


@pytest.mark.parametrize("drawn_parts", [tuple(range(sk.NUM_PARTS)), (1,), (0, 3), (2, 5, 6)])
def test_the_batched_evidence_of_padded_chains_is_each_chains_own(drawn_parts):
    """All drawn chains are cut in one padded call: chains of 2, 3 and 4 joints side by side,
    strokes with and without corners. The padding changes nothing: the same numbers as each
    chain cut alone, for random poses (float64 rounding), and the same gradients."""
    gen = torch.Generator().manual_seed(len(drawn_parts))
    frame = CanvasFrame()
    pose = torch.zeros(1, 16, 3, dtype=torch.float64)
    pose[0, 11, 0], pose[0, 5, 2], pose[0, 8, 2] = 1.2, -1.0, 0.9  # a bent knee and elbows: corners
    px = SketchObjective({0: torch.tensor([[0.0, 0.0], [1.0, 1.0]])}, frame).pixels(pose)[0]
    strokes = {}
    for i, k in enumerate(drawn_parts):
        chain = px[[sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]].numpy()
        strokes[k] = drawn(chain, seed=i)
    obj = SketchObjective(strokes, frame)
    assert any(obj.corners[k].shape[0] for k in obj.parts) or len(drawn_parts) < 3
    x = (pose + 0.3 * torch.randn(6, 16, 3, generator=gen, dtype=torch.float64)).requires_grad_(True)
    for share in (0.0, 0.5, 1.0):
        got = obj.evidence(x, direction_share=share)
        want = reference_evidence(obj, obj.pixels(x), share)
        assert torch.allclose(got, want, rtol=1e-12, atol=1e-14)
        (g1,) = torch.autograd.grad(got.sum(), x)
        (g2,) = torch.autograd.grad(want.sum(), x)
        assert torch.allclose(g1, g2, rtol=1e-9, atol=1e-12)


def test_the_ends_and_the_padding_of_a_chain_never_move_to_a_corner():
    """An arm drawn with its bend near the wrist (a corner within reach of the chain's end) and
    a shoulder beside it (padded to the arm's three joints): every chain's last joint and its
    padding stay on the stroke's last point."""
    from sketchfit.refine.objective import chain_evidence

    arm = torch.tensor([[300.0, 200.0], [392.0, 200.0], [392.0, 208.0]]).double()  # the bend at 0.92
    strokes = {ARM: arm, 1: torch.tensor([[300.0, 180.0], [260.0, 190.0]]).double()}
    obj = SketchObjective(strokes, CanvasFrame())
    assert obj.corners[ARM].shape[0] == 1 and float(obj.corners[ARM][0, 0]) > 0.88
    t = obj._chains
    chains = torch.stack([torch.tensor([[300.0, 180.0], [260.0, 190.0], [260.0, 190.0]]),
                          torch.tensor([[300.0, 200.0], [380.0, 200.0], [380.0, 208.0]])]).double()[None]
    target = chain_evidence(t.samples, chains, t.corners, interior=t.interior)[0]
    assert torch.allclose(target[0, 1:], strokes[1][-1].expand(2, 2), atol=1e-9)  # the shoulder's padding
    assert torch.allclose(target[1, -1], arm[-1], atol=1e-9)  # the wrist
    assert math.dist(target[1, 1].tolist(), (392, 200)) < 3.0  # the elbow did move to the corner
