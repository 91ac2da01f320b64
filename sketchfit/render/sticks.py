"""Stick-figure images: the paper's hard renderer (the soft one is :mod:`sketchfit.render.soft`).

Both draw segments given in image pixels (x right, y down, pixel centres at integers).

* :func:`render_segments_hard` draws one-pixel lines (DDA: ``max(|dx|, |dy|) + 1``
  pixels per segment, each rounded to the nearest pixel centre), black (1) on white
  (0) in the returned mask, as the paper's 480x480 stick images.
* :func:`render_segments_soft` draws the same lines already blurred: each pixel's value
  falls off with its distance to the segment as a Gaussian of width sigma, with
  ``max(|cos|, |sin|)`` ink per unit length so that, like a one-pixel line, a diagonal
  carries ``1/sqrt 2`` of the ink of a horizontal one. Differentiable in the endpoints.

:func:`stick_segments` turns 2D joints into the 15 part segments of the seven strokes;
the whole-body image is the union of the parts (DESIGN.md).

Glossary: B images, S segments, K parts, H x W image.
"""

from __future__ import annotations

import torch

from ..core import skeleton as sk


def _check_segments(seg: torch.Tensor) -> None:
    if seg.dim() < 3 or seg.shape[-2:] != (2, 2):
        raise ValueError(f"segments must be (..., S, 2, 2) (two xy endpoints), got {tuple(seg.shape)}")
    if not torch.isfinite(seg).all():
        raise ValueError("segments hold NaN or infinite coordinates")


def stick_segments(joints_px: torch.Tensor) -> torch.Tensor:
    """The 15 segments of the seven parts, ``(B, 15, 2, 2)``, in :func:`sketchfit.core.skeleton.part_segments` order.

    Args:
        joints_px: ``(B, 16, 2)`` joints in pixels.
    """
    if joints_px.dim() != 3 or joints_px.shape[1:] != (sk.NUM_JOINTS, 2):
        raise ValueError(f"joints_px must be (B, 16, 2), got {tuple(joints_px.shape)}")
    segs = sk.part_segments()
    a = torch.tensor([s[1] for s in segs], device=joints_px.device)
    b = torch.tensor([s[2] for s in segs], device=joints_px.device)
    return torch.stack([joints_px[:, a], joints_px[:, b]], dim=2)


def segment_parts() -> tuple[int, ...]:
    """The part index of each of the 15 stick segments."""
    return tuple(s[0] for s in sk.part_segments())


def render_segments_hard(seg: torch.Tensor, size: int | tuple[int, int], parts: tuple[int, ...] | None = None,
                         num_parts: int | None = None) -> torch.Tensor:
    """One-pixel lines.

    Args:
        seg: ``(B, S, 2, 2)`` segments in pixels.
        size: image size ``H = W`` or ``(H, W)``.
        parts: optional part index of each segment; then one image per part.
        num_parts: number of part images (default ``max(parts) + 1``).

    Returns:
        ``(B, H, W)`` (or ``(B, K, H, W)`` with ``parts``) float masks, 1 on the lines.
        Pixels outside the image are dropped.
    """
    _check_segments(seg)
    h, w = (size, size) if isinstance(size, int) else size
    if h <= 0 or w <= 0:
        raise ValueError(f"image size must be positive, got {(h, w)}")
    b, s = seg.shape[:2]
    seg = seg.detach().double()
    d = seg[:, :, 1] - seg[:, :, 0]
    n = torch.ceil(d.abs().amax(-1)).clamp_min(0).long()  # steps per segment
    nmax = int(n.max()) + 1 if n.numel() else 1
    k = torch.arange(nmax, device=seg.device)
    t = k.to(seg.dtype) / n.clamp_min(1)[..., None].to(seg.dtype)  # (B, S, K), float64
    valid = k <= n[..., None]
    pts = seg[:, :, None, 0] + t[..., None] * d[:, :, None]
    # round half up, with a bias above rounding noise: half-even (or noise) would merge pixels at .5 positions
    px = torch.floor(pts + (0.5 + 1e-7)).long()
    inside = valid & (px[..., 0] >= 0) & (px[..., 0] < w) & (px[..., 1] >= 0) & (px[..., 1] < h)
    if parts is None:
        p = 1
        part_of = torch.zeros(b, s, dtype=torch.long, device=seg.device)
    else:
        if len(parts) != s:
            raise ValueError(f"{len(parts)} part indices for {s} segments")
        p = num_parts or (max(parts) + 1)
        part_of = torch.tensor(parts, device=seg.device).expand(b, s)
    bi = torch.arange(b, device=seg.device)[:, None, None].expand_as(inside)
    pi = part_of[..., None].expand_as(inside)
    flat = ((bi * p + pi) * h + px[..., 1]) * w + px[..., 0]
    img = torch.zeros(b * p * h * w, dtype=torch.float32, device=seg.device)
    img[flat[inside]] = 1.0
    img = img.view(b, p, h, w)
    return img[:, 0] if parts is None else img


def part_table(parts: tuple[int, ...], num_parts: int, dtype: torch.dtype = torch.float32,
               device: torch.device | str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The segments of each part, padded to the part with most segments.

    Returns:
        ``(K, W)`` segment indices (padding points at segment 0) and ``(K, W)`` 1/0
        weights that switch the padding off.
    """
    members = [[i for i, q in enumerate(parts) if q == p] for p in range(num_parts)]
    width = max(1, max(len(m) for m in members))
    table = torch.tensor([m + [0] * (width - len(m)) for m in members], device=device)
    live = torch.tensor([[1.0] * len(m) + [0.0] * (width - len(m)) for m in members], device=device, dtype=dtype)
    return table, live


def pixel_ink(seg: torch.Tensor) -> torch.Tensor:
    """Ink per unit length of a one-pixel line along each segment: ``max(|cos|, |sin|)``, ``(..., S)``."""
    d = seg[..., 1, :] - seg[..., 0, :]
    length = d.norm(dim=-1)
    return torch.where(length > 1e-9, d.abs().amax(-1) / length.clamp_min(1e-9), torch.ones_like(length))


def polyline_segments(points: torch.Tensor) -> torch.Tensor:
    """Consecutive point pairs of a polyline ``(N, 2)`` as ``(N - 1, 2, 2)`` segments."""
    if points.dim() != 2 or points.shape[-1] != 2:
        raise ValueError(f"a polyline must be (N, 2) points, got {tuple(points.shape)}")
    if points.shape[0] < 2:
        raise ValueError(f"a polyline needs at least 2 points, got {points.shape[0]}")
    return torch.stack([points[:-1], points[1:]], dim=1)


def render_polylines_hard(polylines: list[torch.Tensor], size: int) -> torch.Tensor:
    """A user's strokes (canvas polylines, pixels) as one-pixel lines, ``(H, W)``."""
    if not polylines:
        raise ValueError("no polylines to draw")
    seg = torch.cat([polyline_segments(torch.as_tensor(p, dtype=torch.float64)) for p in polylines])
    return render_segments_hard(seg[None], size)[0]
