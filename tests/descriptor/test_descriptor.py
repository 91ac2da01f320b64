"""ARP descriptor: golden bins, rotation, scale, raster vs raster-free, hard vs soft, gradients, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.descriptor.arp import ARPConfig, arp_from_image, dist2, normalize
from sketchfit.descriptor.describe import WHOLE, descriptors_from_pixels, stick_pixels
from sketchfit.descriptor.softbin import arp_from_polylines, arp_from_segments
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.render.frames import ImageFrame
from sketchfit.render.soft import render_segments_soft
from sketchfit.render.sticks import render_polylines_hard, render_segments_hard, segment_parts, stick_segments
from sketchfit.render.views import fixed_views

CFG = ARPConfig()
FRAME = ImageFrame()
C = FRAME.centre_px


def polar_point(r: float, theta: float, centre=C) -> tuple[float, float]:
    """Pixel position at radius r and angle theta (counter-clockwise as seen, y down)."""
    return (centre[0] + r * math.cos(theta), centre[1] - r * math.sin(theta))


@pytest.fixture(scope="module")
def real_pixels() -> torch.Tensor:
    """100 random real poses, each in a random one of 24 views: (100, 16, 2) pixels."""
    g = torch.Generator().manual_seed(0)
    joints = torch.cat([torch.from_numpy(retarget(load_motion(p)).joint_positions()) for p in default_clip_paths()])
    joints = joints[torch.randperm(len(joints), generator=g)[:100]]
    px = stick_pixels(joints, fixed_views(12, (0.0, 20.0)), FRAME)
    return px[torch.arange(100), torch.randint(0, 24, (100,), generator=g)]


@pytest.fixture(scope="module")
def hard_descriptors(real_pixels) -> torch.Tensor:
    """The paper's path for those poses: one-pixel 480 px images, blurred, binned: (100, 8, D)
    (the slow reference both raster-free and soft paths are compared with; computed once)."""
    return descriptors_from_pixels(real_pixels, CFG, FRAME, "hard")


# ----------------------------------------------------------------------------- golden


@pytest.mark.parametrize("path", ["segments", "raster"])
def test_radial_segment_fills_one_sector(path):
    """A segment from the centre out to R/2 along the middle of sector 7 of 30."""
    j = 7
    theta = (j + 0.5) * 2 * math.pi / CFG.angular
    a, b = polar_point(0.0, theta), polar_point(120.0, theta)
    if path == "segments":
        fine = ARPConfig(sample_spacing=0.5)  # dense enough for the window's sharp edges
        d = arp_from_segments(torch.tensor([[[a, b]]], dtype=torch.float64), fine, C, 240.0)[0]
    else:
        img = render_segments_hard(torch.tensor([[[a, b]]], dtype=torch.float64), 480)
        d = arp_from_image(img, CFG)[0]
    grid = d.reshape(CFG.radial, CFG.angular)
    per_px = max(abs(math.cos(theta)), abs(math.sin(theta)))  # a one-pixel line's ink per unit length
    # all the ink is inside R: 120 px of line
    assert math.isclose(grid.sum().item(), 120.0 * per_px, rel_tol=0.02)  # (121 pixels for the raster)
    # away from the centre (rings 4+, r > 53 px > the blur window) the ink stays in the
    # segment's sector and its two neighbours, most of it in the sector itself
    for i in range(4, 9):
        assert grid[i, j - 1:j + 2].sum() / grid[i].sum() > 0.99
        assert grid[i, j] / grid[i].sum() > 0.75
    assert int(grid.sum(0).argmax()) == j
    # rings: the segment covers rings 0..8 (R/2 = 9 of 18 rings of 13.3 px); each inner
    # ring holds one ring-width of ink, and nothing lands beyond the window past ring 9
    rows = grid.sum(1)
    ring_px = 240.0 / CFG.radial
    assert torch.all(rows[10:] < 1e-6 * rows.sum())
    assert torch.allclose(rows[2:8], torch.full((6,), ring_px * per_px, dtype=rows.dtype), rtol=0.05)


def test_quarter_turn_rolls_the_sectors():
    """With N = 4, turning a drawing by 2 pi / N moves every bin one sector on, exactly."""
    cfg = ARPConfig(radial=6, angular=4)
    g = torch.Generator().manual_seed(1)
    seg = torch.rand(1, 9, 2, 2, dtype=torch.float64, generator=g) * 300 + 90
    rel = seg - torch.tensor(C, dtype=torch.float64)
    # counter-clockwise as seen: (x, -y) turns by +90 degrees -> (y', x') in pixel terms
    turned = torch.stack([rel[..., 1], -rel[..., 0]], -1) + torch.tensor(C, dtype=torch.float64)
    a = arp_from_segments(seg, cfg, C, 240.0).reshape(6, 4)
    b = arp_from_segments(turned, cfg, C, 240.0).reshape(6, 4)
    assert torch.allclose(torch.roll(a, 1, dims=1), b, atol=1e-9)
    ia = arp_from_image(render_segments_hard(seg, 480), cfg).reshape(6, 4)
    ib = arp_from_image(render_segments_hard(turned, 480), cfg).reshape(6, 4)
    assert dist2(torch.roll(ia, 1, dims=1).flatten(), ib.flatten()) > 0.995


def test_any_rotation_by_one_sector_rolls_uniform_ink():
    """Without the one-pixel ink factor the raster-free ARP is exactly rotation covariant."""
    g = torch.Generator().manual_seed(2)
    seg = torch.rand(1, 12, 2, 2, dtype=torch.float64, generator=g) * 300 + 90
    ang = 2 * math.pi / CFG.angular
    rel = seg - torch.tensor(C, dtype=torch.float64)
    x, y = rel[..., 0], -rel[..., 1]
    turned = torch.stack([x * math.cos(ang) - y * math.sin(ang), -(x * math.sin(ang) + y * math.cos(ang))], -1)
    turned = turned + torch.tensor(C, dtype=torch.float64)
    a = arp_from_segments(seg, CFG, C, 240.0, ink=False).reshape(CFG.radial, CFG.angular)
    b = arp_from_segments(turned, CFG, C, 240.0, ink=False).reshape(CFG.radial, CFG.angular)
    assert torch.allclose(torch.roll(a, 1, dims=1), b, atol=1e-9 * a.abs().max())


def test_empty_image_is_a_zero_descriptor_and_dist2_is_zero_not_nan():
    z = arp_from_image(torch.zeros(2, 480, 480))
    assert torch.equal(z, torch.zeros(2, CFG.size))
    other = torch.rand(CFG.size)
    assert dist2(z[0], other).item() == 0.0 and dist2(z[0], z[1]).item() == 0.0
    assert torch.equal(normalize(z), z)
    # a segment of zero length carries no ink either
    p = torch.tensor([[[[100.0, 100.0], [100.0, 100.0]]]])
    assert torch.equal(arp_from_segments(p, CFG, C, 240.0), torch.zeros(1, CFG.size))


def test_dist2_is_the_correlation_coefficient():
    g = torch.Generator().manual_seed(3)
    a, b = torch.rand(2, 40, dtype=torch.float64, generator=g)
    assert math.isclose(dist2(a, b).item(), np.corrcoef(a.numpy(), b.numpy())[0, 1], rel_tol=1e-12)
    assert math.isclose(dist2(a, 3 * a + 1).item(), 1.0, rel_tol=1e-12)
    na, nb = normalize(a), normalize(b)
    assert math.isclose(((na - nb) ** 2).sum().item(), 2 - 2 * dist2(a, b).item(), rel_tol=1e-9)


# ----------------------------------------------------------------------------- agreement


def _canvas_strokes(px480: torch.Tensor) -> list[torch.Tensor]:
    """The seven part polylines of one pose, on the 720 canvas (x 1.5), densely sampled like a mouse."""
    out = []
    for _, chain in sk.PARTS:
        pts = px480[[sk.JOINT_INDEX[j] for j in chain]] * 1.5
        dense = [pts[i] + (pts[i + 1] - pts[i]) * t for i in range(len(pts) - 1)
                 for t in torch.linspace(0, 1, 30, dtype=pts.dtype)[:-1]]
        out.append(torch.stack(dense + [pts[-1]]))
    return out


def test_720_canvas_and_480_image_agree(real_pixels):
    for k in range(5):
        strokes720 = _canvas_strokes(real_pixels[k])
        strokes480 = [s / 1.5 for s in strokes720]
        d720 = arp_from_polylines(strokes720, CFG, (359.5 * 1.0 + 0.25, 359.5 + 0.25), 360.0, canvas_px=720)
        d480 = arp_from_polylines(strokes480, CFG, ((359.5 + 0.25) / 1.5, (359.5 + 0.25) / 1.5), 240.0)
        assert dist2(d720, d480) > 0.9999  # the raster-free path is scale invariant
        img720 = render_polylines_hard(strokes720, 720)
        img480 = render_polylines_hard(strokes480, 480)
        r720 = arp_from_image(img720, CFG, (359.75, 359.75), 360.0)
        r480 = arp_from_image(img480, CFG, (239.83, 239.83), 240.0)
        assert dist2(r720, r480) >= 0.99
        assert CFG.window_px(360.0) == 25 and CFG.sigma_px(360.0) == 12.0


@pytest.mark.slow
def test_raster_free_path_agrees_with_the_raster_path(real_pixels, hard_descriptors):
    hard = hard_descriptors
    seg = descriptors_from_pixels(real_pixels, CFG, FRAME, "segments")
    d = dist2(hard, seg)  # (100, 8): whole body and every part of every pose
    assert d.min() >= 0.99, d.min()
    # strokes as free-hand polylines give the same as the stick segments
    strokes = [s / 1.5 for s in _canvas_strokes(real_pixels[0])]
    poly = arp_from_polylines(strokes, CFG, C, 240.0)
    assert dist2(poly, seg[0, WHOLE]) > 0.999


@pytest.mark.slow
def test_soft_raster_agrees_with_the_hard_raster(real_pixels, hard_descriptors):
    hard = hard_descriptors
    soft = descriptors_from_pixels(real_pixels, CFG, FRAME, "soft")
    d = dist2(hard, soft)
    assert d.min() >= 0.98, d.min()
    assert d.mean() >= 0.995


def _exact_blurred_line(seg: torch.Tensor, size: int, sigma: float) -> torch.Tensor:
    """Slow reference: the closed-form Gaussian blur of one segment, pixel by pixel."""
    img = torch.zeros(size, size, dtype=torch.float64)
    a, b = seg[0].double(), seg[1].double()
    d = b - a
    length = d.norm()
    u = d / length
    ink = d.abs().max() / length
    for y in range(size):
        for x in range(size):
            rel = torch.tensor([x, y], dtype=torch.float64) - a
            t = rel @ u
            n = rel[0] * u[1] - rel[1] * u[0]
            g = math.exp(-n.item() ** 2 / (2 * sigma ** 2)) / (sigma * math.sqrt(2 * math.pi))
            along = 0.5 * (math.erf((length - t).item() / (sigma * math.sqrt(2))) + math.erf(t.item() / (sigma * math.sqrt(2))))
            img[y, x] = ink * g * along
    return img


def test_soft_raster_is_the_blurred_line():
    seg = torch.tensor([[[[5.3, 7.1], [30.2, 21.7]]]], dtype=torch.float64)
    fast = render_segments_soft(seg, 40, (0,), 1, sigma_px=1.5)[0, 0]
    slow = _exact_blurred_line(seg[0, 0], 40, 1.5)
    assert torch.allclose(fast, slow, atol=1e-2 * slow.max())  # samples 0.8 sigma apart: <1% ripple
    assert math.isclose(fast.sum().item(), slow.sum().item(), rel_tol=1e-3)


# ----------------------------------------------------------------------------- gradients


def test_gradcheck_through_soft_raster_and_descriptor():
    cfg = ARPConfig(radial=4, angular=6)
    seg = torch.tensor([[[[6.0, 7.0], [20.0, 15.0]], [[20.0, 15.0], [12.0, 24.0]]]],
                       dtype=torch.float64, requires_grad=True)

    def f(s):
        img = render_segments_soft(s, 32, (0, 0), 1, sigma_px=cfg.soft_sigma_px(16.0))
        return arp_from_image(img, cfg, (15.5, 15.5), 16.0, blur=False)

    assert torch.autograd.gradcheck(f, (seg,), eps=1e-6, atol=1e-6)


def test_gradcheck_through_the_raster_free_descriptor():
    cfg = ARPConfig(radial=4, angular=6, samples_per_segment=5)
    seg = torch.tensor([[[[200.0, 230.0], [320.0, 150.0]], [[320.0, 150.0], [300.0, 330.0]]]],
                       dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda s: arp_from_segments(s, cfg, C, 240.0, (0, 1), 2), (seg,),
                                    eps=1e-6, atol=1e-6)


@pytest.mark.parametrize("method", ["segments", "soft"])
def test_gradient_step_on_joint_angles_moves_towards_a_target(method):
    """From a walk frame, gradient ascent on dist2 towards another frame's drawing must raise it."""
    cm = retarget(load_motion(default_clip_paths()[0]))
    views = fixed_views(1, (0.0,))
    rot = torch.from_numpy(cm.local_rotations_aa[[0, 20]])
    with torch.no_grad():
        target = descriptors_from_pixels(stick_pixels(forward_kinematics(rot[1:]), views, FRAME)[:, 0],
                                         CFG, FRAME, method)
    x = rot[:1].clone().requires_grad_(True)

    def score(r):
        px = stick_pixels(forward_kinematics(r), views, FRAME)[:, 0]
        return dist2(descriptors_from_pixels(px, CFG, FRAME, method), target).mean()

    start = score(x)
    start.backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    best = start.item()
    with torch.no_grad():
        for lr in (0.3, 0.1, 0.03, 0.01):
            best = max(best, score(x + lr * x.grad / x.grad.norm()).item())
    assert best > start.item() + 1e-4
    # and a step the wrong way lowers it
    with torch.no_grad():
        assert score(x - 0.03 * x.grad / x.grad.norm()).item() < start.item()


# ----------------------------------------------------------------------------- bad input


def test_polyline_with_fewer_than_two_points():
    with pytest.raises(ValueError, match="at least 2 points"):
        arp_from_polylines([torch.tensor([[1.0, 2.0]])], CFG, (359.5, 359.5), 360.0)
    with pytest.raises(ValueError, match="no polylines"):
        arp_from_polylines([], CFG, (359.5, 359.5), 360.0)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_nan_or_inf_coordinates(bad):
    stroke = torch.tensor([[10.0, 20.0], [bad, 40.0], [50.0, 60.0]])
    with pytest.raises(ValueError, match="NaN or infinite"):
        arp_from_polylines([stroke], CFG, (359.5, 359.5), 360.0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        arp_from_segments(torch.tensor([[[[0.0, 0.0], [bad, 1.0]]]]), CFG, C, 240.0)
    with pytest.raises(ValueError, match="NaN or infinite"):
        render_segments_hard(torch.tensor([[[[0.0, 0.0], [bad, 1.0]]]]), 64)


def test_points_far_outside_the_canvas():
    stroke = torch.tensor([[10.0, 20.0], [5000.0, 40.0]])
    with pytest.raises(ValueError, match="far outside"):
        arp_from_polylines([stroke], CFG, (359.5, 359.5), 360.0, canvas_px=720)
    # a little outside is a drawing that ran off the edge: fine
    ok = torch.tensor([[10.0, 20.0], [760.0, -30.0]])
    assert torch.isfinite(arp_from_polylines([ok], CFG, (359.5, 359.5), 360.0, canvas_px=720)).all()


def test_zero_size_canvas_or_radius():
    with pytest.raises(ValueError, match="canvas size"):
        arp_from_polylines([torch.tensor([[0.0, 0.0], [1.0, 1.0]])], CFG, (0.0, 0.0), 1.0, canvas_px=0)
    with pytest.raises(ValueError, match="radius"):
        arp_from_polylines([torch.tensor([[0.0, 0.0], [1.0, 1.0]])], CFG, (0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="zero size"):
        arp_from_image(torch.zeros(3, 0, 0))
    with pytest.raises(ValueError, match="positive"):
        render_segments_hard(torch.zeros(1, 1, 2, 2), 0)
    with pytest.raises(ValueError, match="positive"):
        ImageFrame(size_px=0)


def test_descriptor_shapes_and_parts(real_pixels):
    d = descriptors_from_pixels(real_pixels[:3], CFG, FRAME)
    assert d.shape == (3, 8, CFG.size)
    assert torch.allclose(d[:, WHOLE], d[:, :WHOLE].sum(1))
    seg = stick_segments(real_pixels[:3])
    assert seg.shape == (3, 15, 2, 2) and len(segment_parts()) == 15
    # every part has ink in a real pose
    assert (d[:, :WHOLE].sum(-1) > 0).all()
