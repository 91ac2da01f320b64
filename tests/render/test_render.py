"""The hard renderer draws one-pixel lines exactly; the soft one is smooth and carries the same ink."""

from __future__ import annotations

import torch

from sketchfit.render.soft import render_segments_soft
from sketchfit.render.sticks import pixel_ink, polyline_segments, render_polylines_hard, render_segments_hard


def test_horizontal_vertical_and_diagonal_lines():
    seg = torch.tensor([[[[2.0, 3.0], [7.0, 3.0]], [[1.0, 1.0], [1.0, 6.0]], [[3.0, 4.0], [7.0, 8.0]]]])
    img = render_segments_hard(seg, 10)
    expected = torch.zeros(10, 10)
    expected[3, 2:8] = 1
    expected[1:7, 1] = 1
    for k in range(5):
        expected[4 + k, 3 + k] = 1
    assert torch.equal(img[0], expected)


def test_half_pixel_endpoints_give_one_pixel_per_step():
    """Lines between pixel corners must not merge neighbouring pixels (no round-half-even)."""
    seg = torch.tensor([[[[239.5, 239.5], [239.5, 119.5]], [[10.5, 20.5], [110.5, 20.5]]]])
    img = render_segments_hard(seg, 480)
    assert img.sum() == 121 + 101
    assert img[0, :, 240].sum() == 121


def test_parts_go_to_their_own_images_and_outside_pixels_are_dropped():
    seg = torch.tensor([[[[0.0, 0.0], [3.0, 0.0]], [[-5.0, 2.0], [2.0, 2.0]]]])
    img = render_segments_hard(seg, 4, parts=(1, 0), num_parts=3)
    assert img.shape == (1, 3, 4, 4)
    assert img[0, 1, 0].tolist() == [1, 1, 1, 1] and img[0, 1].sum() == 4
    assert img[0, 0, 2].tolist() == [1, 1, 1, 0] and img[0, 0].sum() == 3
    assert img[0, 2].sum() == 0


def test_polylines():
    pl = [torch.tensor([[1.0, 1.0], [5.0, 1.0], [5.0, 4.0]])]
    img = render_polylines_hard(pl, 8)
    assert img.sum() == 5 + 4 - 1
    assert polyline_segments(pl[0]).shape == (2, 2, 2)


def test_soft_ink_matches_the_one_pixel_line():
    """A soft line carries as much ink as the hard one (the diagonal's 1/sqrt(2) included)."""
    seg = torch.tensor([[[[10.0, 10.0], [50.0, 10.0]], [[10.0, 20.0], [40.0, 50.0]]]], dtype=torch.float64)
    soft = render_segments_soft(seg, 64, (0, 1), 2, sigma_px=1.2)
    hard = render_segments_hard(seg, 64, (0, 1), 2)
    assert torch.allclose(soft.sum((-1, -2)), torch.tensor([[40.0, 30.0]], dtype=torch.float64), rtol=1e-3)
    assert torch.allclose(hard.sum((-1, -2)).double(), torch.tensor([[41.0, 31.0]], dtype=torch.float64))
    assert torch.allclose(pixel_ink(seg), torch.tensor([[1.0, 2 ** -0.5]], dtype=torch.float64))
    # it peaks on the line and falls off across it
    assert soft[0, 0, 10, 30] > soft[0, 0, 11, 30] > soft[0, 0, 13, 30] > 0
