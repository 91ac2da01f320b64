"""A differentiable soft line rasterizer: stick figures drawn already blurred.

Each pixel's value falls off with its distance to the segment as a Gaussian of width
sigma, with ``max(|cos|, |sin|)`` ink per unit length so that, like a one-pixel line, a
diagonal carries ``1/sqrt 2`` of the ink of a horizontal one. Differentiable in the
endpoints.

Glossary: B images, S segments, K parts, H x W image.
"""

from __future__ import annotations

import math

import torch

from .sticks import _check_segments, part_table, pixel_ink


def render_segments_soft(seg: torch.Tensor, size: int, parts: tuple[int, ...], num_parts: int,
                         sigma_px: float, spacing: float = 0.8) -> torch.Tensor:
    """Soft lines: one-pixel lines blurred by an isotropic Gaussian, one image per part.

    Each segment is sampled at most ``spacing * sigma_px`` apart and every sample is
    splatted as a normal density of width ``sigma_px``, weighted by its share of the
    line's ink (``max(|cos|, |sin|)`` per unit length). Because a Gaussian is separable,
    an image is one small matrix product ``G_y^T diag(w) G_x`` per part: fast, and smooth
    in the segment endpoints. The value at a pixel falls off with its distance to the
    segment as a Gaussian, like the exact blur of the line, which the tests check.

    Args:
        seg: ``(B, S, 2, 2)`` segments in pixels of this image.
        size: image size (square).
        parts: part index of each segment.
        num_parts: number of part images.
        sigma_px: blur width in pixels of this image (e.g. ``ARPConfig.soft_sigma_px``).
        spacing: sample spacing as a share of sigma.

    Returns:
        ``(B, K, H, W)``, ink density per pixel (an image's sum is its ink).
    """
    _check_segments(seg)
    if size <= 0:
        raise ValueError(f"image size must be positive, got {size}")
    if len(parts) != seg.shape[1]:
        raise ValueError(f"{len(parts)} part indices for {seg.shape[1]} segments")
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be positive, got {sigma_px}")
    b, s = seg.shape[:2]
    dev, dt = seg.device, seg.dtype
    table, live = part_table(parts, num_parts, dt, dev)  # padding carries no ink
    width = table.shape[1]
    d = seg[:, :, 1] - seg[:, :, 0]
    length = d.norm(dim=-1)  # (B, S)
    k = max(1, int(torch.ceil(length.detach().max() / (spacing * sigma_px)).item()) if length.numel() else 1)
    t = (torch.arange(k, device=dev, dtype=dt) + 0.5) / k
    pts = seg[:, :, None, 0] + t[:, None] * d[:, :, None]  # (B, S, K, 2)
    w = length * pixel_ink(seg) / k  # (B, S)
    n = width * k
    pts_p = pts[:, table].reshape(b, num_parts, n, 2)
    w_p = (w[:, table] * live).repeat_interleave(k, dim=-1)  # (B, K, n)
    coords = torch.arange(size, device=dev, dtype=dt)
    norm = 1.0 / (sigma_px * math.sqrt(2.0 * math.pi))
    gx = torch.exp(-((coords - pts_p[..., 0:1]) ** 2) / (2 * sigma_px ** 2)) * norm  # (B, K, n, W)
    gy = torch.exp(-((coords - pts_p[..., 1:2]) ** 2) / (2 * sigma_px ** 2)) * norm  # (B, K, n, H)
    # image[y, x] = sum_n w_n gy[n, y] gx[n, x]
    img = (gy * w_p[..., None]).transpose(-1, -2) @ gx
    return img
