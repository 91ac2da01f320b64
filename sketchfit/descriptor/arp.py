"""The angular-radial partition (ARP) descriptor with Gaussian soft binning.

M radial x A angular sectors (the paper's M x N) around a centre, out to the radius R of
the outermost circle (Chalechale et al. 2005); ring i spans ``[i R/M, (i+1) R/M)``, sector
j spans the angles ``[2 pi j/A, 2 pi (j+1)/A)`` counter-clockwise from the image's +x axis (as seen,
i.e. with y up). Each sector sums the ink of a stick drawing after a Gaussian blur,
which is the paper's soft binning: a window of 17 taps (the paper's 16x16, made odd to
stay centred) and sigma 8 at R = 240 px (a 480 px image), both scaled with R, so a
720 px canvas with R = 360 uses sigma 12.

Two ways to compute it, which agree (tests):

* :func:`arp_from_image`: blur a raster (hard or soft) with ``kornia.filters.gaussian_blur2d``
  and add up each sector's pixels;
* :func:`~sketchfit.descriptor.softbin.arp_from_segments` /
  :func:`~sketchfit.descriptor.softbin.arp_from_polylines` (:mod:`sketchfit.descriptor.softbin`): no raster at all. Ink is sampled
  densely along the segments (``max(|cos|, |sin|)`` ink per unit length, as a one-pixel
  line has) and each sample's blur by the window is split between the bins in polar
  coordinates (:func:`~sketchfit.descriptor.softbin.soft_bin`). Smooth in the sample positions, so it is the
  differentiable path that refinement uses.

Descriptors are compared by the correlation coefficient :func:`dist2` (1 = same shape,
0 = unrelated); :func:`normalize` makes ``a @ b == dist2(a, b)`` and
``|a - b|^2 == 2 - 2 dist2`` for nearest-neighbour search.

Glossary: B batch, S segments, K parts, M x A bins (rings x sectors), D = M A.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import torch
from kornia.filters import gaussian_blur2d

_REF_RADIUS_PX = 240.0


_BLUR_CHUNK = 32


@dataclass(frozen=True)
class ARPConfig:
    """ARP settings.

    Attributes:
        radial: M, rings.
        angular: A, sectors.
        sigma_ref_px: blur sigma at R = 240 px (scaled with R).
        window_ref_px: blur window (odd taps) at R = 240 px (scaled with R, kept odd).
        samples_per_segment: K, ink samples per segment in the raster-free path; None
            picks K so that samples lie at most ``sample_spacing`` sigmas apart on the
            longest segment of the batch: 1 sigma keeps database descriptors within
            dist2 0.9998 of dense sampling; 0.5 smooths the ripple of the window's sharp
            edges along long segments.
        sample_spacing: in sigmas, for the automatic K.
    """

    radial: int = 18
    angular: int = 30
    sigma_ref_px: float = 8.0
    window_ref_px: int = 17
    samples_per_segment: int | None = None
    sample_spacing: float = 1.0

    def __post_init__(self) -> None:
        if self.radial < 1 or self.angular < 1:
            raise ValueError(f"ARP needs at least 1x1 bins, got {self.radial}x{self.angular}")
        if not self.sigma_ref_px > 0 or self.window_ref_px < 1 or self.window_ref_px % 2 == 0:
            raise ValueError("ARP blur needs sigma > 0 and an odd window")
        if self.samples_per_segment is not None and self.samples_per_segment < 1:
            raise ValueError("samples_per_segment must be at least 1")
        if not self.sample_spacing > 0:
            raise ValueError("sample_spacing must be positive")

    def soft_sigma_px(self, radius_px: float) -> float:
        """Width of the isotropic Gaussian with the blur window's variance (for soft rasters)."""
        half = (self.window_ref_px - 1) // 2
        taps = [math.exp(-t * t / (2 * self.sigma_ref_px ** 2)) for t in range(-half, half + 1)]
        var = sum(t * t * g for t, g in zip(range(-half, half + 1), taps)) / sum(taps)
        return math.sqrt(var) * radius_px / _REF_RADIUS_PX

    @property
    def size(self) -> int:
        """D, the descriptor length."""
        return self.radial * self.angular

    def sigma_px(self, radius_px: float) -> float:
        return self.sigma_ref_px * radius_px / _REF_RADIUS_PX

    def window_px(self, radius_px: float) -> int:
        """Odd number of blur taps at this radius."""
        half = round((self.window_ref_px - 1) / 2 * radius_px / _REF_RADIUS_PX)
        return 2 * max(half, 0) + 1


@lru_cache(maxsize=16)
def _sector_matrix(h: int, w: int, cx: float, cy: float, radius: float, m: int, n: int) -> torch.Tensor:
    # each pixel split between the bins its ss x ss sub-pixels fall in (anti-aliased sectors:
    # near the centre a sector is narrower than a pixel)
    ss = 4 if h * w <= 256 * 256 else 2
    off = (torch.arange(ss, dtype=torch.float64) + 0.5) / ss - 0.5
    ys, xs = torch.meshgrid(torch.arange(h, dtype=torch.float64), torch.arange(w, dtype=torch.float64),
                            indexing="ij")
    sx = (xs[..., None, None] + off[None, None, None, :]).expand(h, w, ss, ss)
    sy = (ys[..., None, None] + off[None, None, :, None]).expand(h, w, ss, ss)
    dx, dy = sx - cx, -(sy - cy)
    r = torch.sqrt(dx * dx + dy * dy)
    theta = torch.remainder(torch.atan2(dy, dx), 2 * math.pi)
    ring = torch.floor(r / radius * m).long()
    sector = torch.floor(theta / (2 * math.pi) * n).long().clamp(max=n - 1)
    idx = torch.where(ring < m, ring * n + sector, torch.full_like(ring, m * n)).reshape(-1)
    pix = torch.arange(h * w).repeat_interleave(ss * ss)
    vals = torch.full((idx.numel(),), 1.0 / (ss * ss), dtype=torch.float64)
    return torch.sparse_coo_tensor(torch.stack([idx, pix]), vals, (m * n + 1, h * w),
                                   check_invariants=True).coalesce()


def sector_matrix(h: int, w: int, centre: tuple[float, float], radius: float, cfg: ARPConfig,
                  dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> torch.Tensor:
    """Sparse ``(D + 1, H W)`` share of each pixel in each bin (row D: outside R). Cached."""
    mat = _sector_matrix(h, w, float(centre[0]), float(centre[1]), float(radius), cfg.radial, cfg.angular)
    return mat.to(dtype=dtype, device=device)


def arp_from_image(img: torch.Tensor, cfg: ARPConfig = ARPConfig(), centre: tuple[float, float] | None = None,
                   radius: float | None = None, *, blur: bool = True) -> torch.Tensor:
    """ARP of raster images (ink > 0 on 0 background).

    Args:
        img: ``(*, H, W)``.
        centre: ARP centre in pixels ``(x, y)``; default the image centre ``((W-1)/2, (H-1)/2)``.
        radius: R in pixels; default ``min(H, W) / 2``.
        blur: apply the soft-binning blur (False for images that carry it already,
            such as :func:`sketchfit.render.soft.render_segments_soft`'s).

    Returns:
        ``(*, D)``; an empty image gives zeros. Differentiable in the image.
    """
    if img.dim() < 2:
        raise ValueError(f"image must be (*, H, W), got {tuple(img.shape)}")
    h, w = img.shape[-2:]
    if h == 0 or w == 0:
        raise ValueError(f"image has zero size {(h, w)}")
    if not torch.isfinite(img).all():
        raise ValueError("image holds NaN or infinite values")
    centre = centre if centre is not None else ((w - 1) / 2.0, (h - 1) / 2.0)
    radius = float(radius if radius is not None else min(h, w) / 2.0)
    if not radius > 0:
        raise ValueError(f"ARP radius must be positive, got {radius}")
    lead = img.shape[:-2]
    x = img.reshape(-1, 1, h, w)
    if not x.is_floating_point():
        x = x.float()
    k = cfg.window_px(radius)
    mat = sector_matrix(h, w, centre, radius, cfg, x.dtype, x.device)
    outs = []
    for chunk in torch.split(x, _BLUR_CHUNK):  # large batches of big images thrash the cache
        if blur and k > 1:
            s = cfg.sigma_px(radius)
            chunk = gaussian_blur2d(chunk, (k, k), (s, s), border_type="constant")
        outs.append(torch.sparse.mm(mat, chunk.reshape(chunk.shape[0], h * w).t()).t())
    out = torch.cat(outs)
    return out[:, : cfg.size].reshape(*lead, cfg.size)


def normalize(desc: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Centre and scale to unit length along the last axis; a constant descriptor becomes zero."""
    c = desc - desc.mean(-1, keepdim=True)
    n = c.norm(dim=-1, keepdim=True)
    return torch.where(n > eps, c / n.clamp_min(eps), torch.zeros_like(c))


def dist2(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Correlation coefficient of descriptors along the last axis (broadcasting); 0 if either is constant."""
    return (normalize(a) * normalize(b)).sum(-1)
