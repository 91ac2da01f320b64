"""2D polylines on a canvas (strokes, projected body parts): length, even resampling, chamfer
distance, corners.

Glossary: N points, n resampled points.
"""

from __future__ import annotations

import torch


def stroke_length(points: torch.Tensor) -> float:
    """Length of a polyline ``(N, 2)``, pixels."""
    return float((points[1:] - points[:-1]).norm(dim=-1).sum())


def resample(polylines: torch.Tensor, n: int) -> torch.Tensor:
    """Polylines ``(..., N, 2)`` -> ``n`` points each, evenly spaced along their length."""
    seg = (polylines[..., 1:, :] - polylines[..., :-1, :]).norm(dim=-1)  # (..., N-1)
    cum = torch.cat([torch.zeros_like(seg[..., :1]), seg.cumsum(-1)], dim=-1)  # (..., N)
    total = cum[..., -1:].clamp_min(1e-12)
    t = torch.linspace(0, 1, n, dtype=polylines.dtype, device=polylines.device) * total  # (..., n)
    i = torch.searchsorted(cum.contiguous(), t.contiguous(), right=True).clamp(1, polylines.shape[-2] - 1)
    c0, c1 = cum.gather(-1, i - 1), cum.gather(-1, i)
    w = ((t - c0) / (c1 - c0).clamp_min(1e-12)).clamp(0, 1)[..., None]
    idx = i[..., None].expand(*i.shape, 2)
    p0, p1 = polylines.gather(-2, idx - 1), polylines.gather(-2, idx)
    return p0 + w * (p1 - p0)


def chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric mean closest-point distance between point sets ``(..., n, 2)`` and ``(..., m, 2)``."""
    d = torch.cdist(a, b)
    return 0.5 * (d.min(-1).values.mean(-1) + d.min(-2).values.mean(-1))


def corners(points: torch.Tensor, samples: int = 200, window: float = 0.03, min_turn_deg: float = 20.0,
            full_turn_deg: float = 40.0) -> torch.Tensor:
    """Where a drawn polyline ``(N, 2)`` turns: ``(C, 4)`` rows ``(arc fraction, x, y, confidence)``.

    The polyline is resampled to ``samples`` points evenly along its length; the turn at a
    point is the angle between the chords to the points ``window`` (a share of the length)
    before and after it, and the same with chords twice as long; the smaller counts (a real
    corner turns at both scales, wobble and tremor at one). Corners are the points whose turn
    is the largest within a window and at least ``min_turn_deg``; the confidence rises
    linearly from 0 there to 1 at ``full_turn_deg``. Nothing within two windows of an end is
    a corner.
    """
    pts = torch.as_tensor(points, dtype=torch.float64)
    if pts.shape[0] < 3 or stroke_length(pts) <= 1e-9:
        return pts.new_zeros(0, 4)
    r = resample(pts, samples)
    k = max(1, round(window * (samples - 1)))
    if samples <= 4 * k:
        return pts.new_zeros(0, 4)

    def turn_at(h: int) -> torch.Tensor:  # the turn at points 2k .. samples-2k-1 over chords of h samples
        c = r[2 * k:samples - 2 * k]
        a, b = c - r[2 * k - h:samples - 2 * k - h], r[2 * k + h:samples - 2 * k + h] - c
        cross = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
        return torch.rad2deg(torch.atan2(cross.abs(), (a * b).sum(-1)))

    # a corner turns at two scales; wobble and tremor turn at one
    turn = torch.minimum(turn_at(k), turn_at(2 * k))
    pooled = torch.nn.functional.max_pool1d(turn[None, None], 2 * k + 1, stride=1, padding=k)[0, 0]
    at = torch.nonzero((turn >= pooled) & (turn >= min_turn_deg)).flatten()
    out = []
    for i in at.tolist():
        if out and i + 2 * k - out[-1][0] <= k:  # a plateau: keep its first point
            continue
        conf = min(1.0, (float(turn[i]) - min_turn_deg) / max(full_turn_deg - min_turn_deg, 1e-9))
        out.append((i + 2 * k, conf))
    if not out:
        return pts.new_zeros(0, 4)
    idx = torch.tensor([i for i, _ in out])
    frac = idx.double() / (samples - 1)
    return torch.cat([frac[:, None], r[idx], torch.tensor([c for _, c in out], dtype=torch.float64)[:, None]], 1)
