"""2D polylines on a canvas (strokes, projected body parts): length, even resampling, chamfer distance.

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
