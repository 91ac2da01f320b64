"""The ARP descriptor without a raster: Gaussian soft binning of ink samples in closed form.

Ink is sampled densely along line segments (``max(|cos|, |sin|)`` ink per unit length, as
a one-pixel line has) and each sample's blur by the paper's window is split between the
bins in polar coordinates (:func:`bin_weights`). Smooth in the sample positions, so it is
the differentiable path that refinement uses, and about 300 times faster than blurring
480 px rasters; it agrees with :func:`sketchfit.descriptor.arp.arp_from_image` (tests).

Glossary: B batch, S segments, n samples, K parts, M x A bins (rings x sectors), D = M A, G radii.
"""

from __future__ import annotations

import math

import torch

from ..render.polylines import resample
from ..render.sticks import part_table, pixel_ink
from .arp import ARPConfig


def bin_weights(xy: torch.Tensor, centre: torch.Tensor, radius: torch.Tensor,
                cfg: ARPConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Each ink sample's share of every ring and every sector.

    Each sample is blurred by the paper's window: a Gaussian of width sigma truncated to
    the window's half-width h (``window / 2`` taps). In polar coordinates around the
    centre, its mass in ring i is the window profile's CDF between the ring's edges,
    with the mass that crosses the centre folded back; its mass in sector j is the same
    CDF over the sector's arc at the sample's radius, renormalised over the full circle.
    A sample's share of bin (i, j) is the product of the two.

    Args:
        xy: ``(*, n, 2)`` sample positions in pixels (x right, y down).
        centre: ``(*, 2)`` or broadcastable ARP centre, pixels.
        radius: ``(*)`` or broadcastable R, pixels.

    Returns:
        ring shares ``(*, n, 2, M)`` (row 0 on the sample's side of the centre, row 1 the
        ink blurred across it, which lands in the opposite sectors: see :func:`combine`)
        and sector shares ``(*, n, A)``.
    """
    m, n = cfg.radial, cfg.angular
    radius = torch.as_tensor(radius, dtype=xy.dtype, device=xy.device)
    centre = torch.as_tensor(centre, dtype=xy.dtype, device=xy.device)
    rad = radius[..., None, None]  # (*, 1, 1)
    inv = 1.0 / (math.sqrt(2.0) * cfg.sigma_px(1.0) * rad)  # 1 / (sigma sqrt 2), pixels^-1
    cut = (cfg.window_ref_px / 2.0) / (math.sqrt(2.0) * cfg.sigma_ref_px)  # h / (sigma sqrt 2)
    norm = 1.0 / math.erf(cut)

    def cdf2(u: torch.Tensor) -> torch.Tensor:  # 2 F - 1 of the truncated profile, u in units of sigma sqrt 2
        return torch.erf(u.clamp(-cut, cut)) * norm

    dx = xy[..., 0] - centre[..., None, 0] + 1e-9  # the offset keeps atan2 differentiable at the centre
    dy = centre[..., None, 1] - xy[..., 1]
    r = torch.sqrt(dx * dx + dy * dy)[..., None]  # (*, n, 1)
    theta = torch.atan2(dy, dx)[..., None]

    # the blur's spread across the radius also pushes ink outwards (|p + u| >= r + u_r):
    # centring the radial profile at sqrt(r^2 + var) keeps E|p + u|^2 exact
    var = (cfg.soft_sigma_px(1.0) * rad) ** 2
    r_eff = torch.sqrt(r * r + var)
    edges = torch.arange(m + 1, dtype=xy.dtype, device=xy.device) / m * rad  # (*, 1, M+1)
    near = cdf2((edges - r_eff) * inv)
    far = cdf2((edges + r_eff) * inv)  # the ink that crosses the centre, to the opposite side
    w_r = 0.5 * torch.stack([near[..., 1:] - near[..., :-1], far[..., 1:] - far[..., :-1]], dim=-2)

    # angular: the CDF at the N sector edges, differenced; the sector holding the point
    # opposite the sample (where the offsets wrap from +pi to -pi) gets both tails
    width = 2 * math.pi / n
    starts = torch.arange(n, dtype=xy.dtype, device=xy.device) * width
    delta = torch.remainder(starts - theta + math.pi, 2 * math.pi) - math.pi  # (*, n, A) in [-pi, pi)
    a = r * inv
    e = cdf2(a * delta)
    wrap = torch.roll(delta, -1, dims=-1) < delta
    full = cdf2(a * math.pi)
    w_a = (torch.roll(e, -1, dims=-1) - e + wrap * (2.0 * full)) / (2.0 * full.clamp_min(1e-6))
    return w_r, w_a


def combine(weight: torch.Tensor, w_r: torch.Tensor, w_a: torch.Tensor) -> torch.Tensor:
    """Sum samples' ink into bins: ``(*, n)``, ``(*, n, 2, M)``, ``(*, n, A)`` -> ``(*, M, A)``.

    The ink blurred across the centre goes to the sectors opposite the sample (half a
    turn on: exact for an even N).
    """
    opposite = torch.roll(w_a, w_a.shape[-1] // 2, dims=-1)
    # both halves in one product: (*, M, 2n) @ (*, 2n, A)
    rings = (weight[..., None, None] * w_r).transpose(-3, -2).flatten(-3, -2)  # (*, 2n, M): near then far
    sectors = torch.cat([w_a, opposite], dim=-2)  # (*, 2n, A)
    return rings.transpose(-1, -2) @ sectors


def soft_bin(xy: torch.Tensor, weight: torch.Tensor, centre: torch.Tensor, radius: torch.Tensor,
             cfg: ARPConfig) -> torch.Tensor:
    """Split blurred ink samples between the ARP bins (see :func:`bin_weights`).

    Args:
        xy: ``(*, n, 2)`` sample positions in pixels; weight: ``(*, n)`` their ink.

    Returns:
        ``(*, M, A)``.
    """
    w_r, w_a = bin_weights(xy, centre, radius, cfg)
    return combine(weight, w_r, w_a)


def sample_segments(seg: torch.Tensor, k: int, ink: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """``k`` ink samples at the midpoints of ``k`` equal pieces of each segment.

    Args:
        seg: ``(*, S, 2, 2)``.

    Returns:
        positions ``(*, S, k, 2)`` and weights ``(*, S, k)`` (length / k, times the one-pixel ink).
    """
    t = (torch.arange(k, dtype=seg.dtype, device=seg.device) + 0.5) / k
    a, b = seg[..., 0, :], seg[..., 1, :]
    pts = a[..., None, :] + t[:, None] * (b - a)[..., None, :]
    length = (b - a).norm(dim=-1)
    w = length / k
    if ink:
        w = w * pixel_ink(seg)
    return pts, w[..., None].expand(*w.shape, k)


def _check_frame(centre, radius) -> None:
    c = torch.as_tensor(centre)
    r = torch.as_tensor(radius)
    if not torch.isfinite(c).all() or not torch.isfinite(r).all():
        raise ValueError("ARP centre and radius must be finite")
    if (r <= 0).any():
        raise ValueError(f"ARP radius must be positive, got {r.tolist()}")


def arp_from_segments(seg: torch.Tensor, cfg: ARPConfig, centre, radius, parts: tuple[int, ...] | None = None,
                      num_parts: int | None = None, *, ink: bool = True) -> torch.Tensor:
    """ARP straight from line segments, without a raster.

    Args:
        seg: ``(B, S, 2, 2)`` segments in pixels.
        centre: ``(2,)`` or ``(B, 2)`` ARP centre, pixels.
        radius: scalar or ``(B,)`` R, pixels.
        parts: optional part index of each segment: then one descriptor per part.
        ink: weight by a one-pixel line's ink per length (``max(|cos|, |sin|)``), as the
            paper's rasters have; False for uniform ink (rotation invariant).

    Returns:
        ``(B, D)``, or ``(B, K, D)`` with parts.
    """
    if seg.dim() != 4 or seg.shape[-2:] != (2, 2):
        raise ValueError(f"segments must be (B, S, 2, 2), got {tuple(seg.shape)}")
    if not torch.isfinite(seg).all():
        raise ValueError("segments hold NaN or infinite coordinates")
    _check_frame(centre, radius)
    b, s = seg.shape[:2]
    centre = torch.as_tensor(centre, dtype=seg.dtype, device=seg.device).expand(b, 2)
    radius = torch.as_tensor(radius, dtype=seg.dtype, device=seg.device).expand(b)
    k = cfg.samples_per_segment
    if k is None:
        longest = ((seg[..., 1, :] - seg[..., 0, :]).norm(dim=-1) / radius[:, None]).max().item() if seg.numel() else 0
        k = int(min(256, max(1, math.ceil(longest / (cfg.sample_spacing * cfg.sigma_px(1.0))))))
    pts, w = sample_segments(seg, k, ink)  # (B, S, K, 2), (B, S, K)
    with_parts = parts is not None
    if not with_parts:
        parts, p = (0,) * s, 1
    else:
        if len(parts) != s:
            raise ValueError(f"{len(parts)} part indices for {s} segments")
        p = num_parts or (max(parts) + 1)
    # the samples of each part side by side, padded to the part with most segments
    table, live = part_table(parts, p, seg.dtype, seg.device)
    width = table.shape[1]
    w_r, w_a = bin_weights(pts.reshape(b, s * k, 2), centre, radius, cfg)
    flat = table.flatten()  # index_select: its backward is a cheap index_add
    w_r = w_r.reshape(b, s, k, 2, cfg.radial).index_select(1, flat).reshape(b, p, width * k, 2, cfg.radial)
    w_a = w_a.reshape(b, s, k, cfg.angular).index_select(1, flat).reshape(b, p, width * k, cfg.angular)
    w_p = (w.index_select(1, flat).reshape(b, p, width, k) * live[None, :, :, None]).reshape(b, p, width * k)
    out = combine(w_p, w_r, w_a).reshape(b, p, cfg.size)
    return out if with_parts else out[:, 0]


def check_polyline(points: torch.Tensor, where: str = "stroke", canvas_px: float | None = None) -> None:
    """Validate one polyline ``(N, 2)``: at least 2 points, finite, and (given the canvas
    size) no point a whole canvas or more outside the canvas ``[0, canvas_px]^2``."""
    if points.dim() != 2 or points.shape[-1] != 2:
        raise ValueError(f"{where}: points must be (N, 2), got {tuple(points.shape)}")
    if points.shape[0] < 2:
        raise ValueError(f"{where}: a stroke needs at least 2 points, got {points.shape[0]}")
    if not torch.isfinite(points).all():
        raise ValueError(f"{where}: points hold NaN or infinite coordinates")
    if canvas_px is not None and ((points < -canvas_px) | (points > 2.0 * canvas_px)).any():
        raise ValueError(f"{where}: points lie far outside the {canvas_px:g} px canvas")


#: a polyline with more points is resampled to this many, evenly along its length, before description
MAX_DESCRIBE_POINTS = 2048
#: ink samples of one polyline at most (a longer polyline gets a longer step): with the points
#: above, the work of describing any polyline is bounded by a constant
MAX_INK_SAMPLES = 4096


def arp_from_polylines(polylines: list[torch.Tensor], cfg: ARPConfig, centre, radius,
                       step_px: float | None = None, canvas_px: float | None = None) -> torch.Tensor:
    """ARP of free-hand polylines (mouse samples), without a raster.

    Each polyline is cut into pieces of at most ``step_px`` (default sigma / 3) and
    each piece contributes one ink sample. Bounded work for any input: a polyline of more
    than :data:`MAX_DESCRIBE_POINTS` points is first resampled to that many (evenly along
    its length), and a polyline longer than :data:`MAX_INK_SAMPLES` steps gets a longer step,
    so at most ``MAX_INK_SAMPLES + MAX_DESCRIBE_POINTS`` ink samples per polyline (a mouse
    stroke of a figure is far within both: nothing changes for it).

    Args:
        polylines: list of ``(N_i, 2)`` point tensors in pixels, each with N_i >= 2.
        centre: ``(2,)`` ARP centre; radius: R, pixels: a number, or ``(G,)`` radii to
            describe the same drawing at G scales in one call.
        canvas_px: the canvas size, if known: points more than a canvas away from it are
            an error (a stroke far outside the canvas is a bug, not a drawing).

    Returns:
        ``(D,)`` for all polylines together (``(G, D)`` for G radii).
    """
    if not polylines:
        raise ValueError("no polylines to describe")
    _check_frame(centre, radius)
    if canvas_px is not None and not (math.isfinite(canvas_px) and canvas_px > 0):
        raise ValueError(f"canvas size must be positive, got {canvas_px}")
    radii = torch.as_tensor(radius, dtype=torch.float64).flatten()
    if step_px is not None and not step_px > 0:
        raise ValueError(f"step_px must be positive, got {step_px}")
    step = step_px if step_px is not None else cfg.sigma_px(float(radii.min())) / 3.0
    xs, ws = [], []
    for i, pl in enumerate(polylines):
        pl = torch.as_tensor(pl)
        if not pl.is_floating_point():
            pl = pl.double()
        check_polyline(pl, f"polyline {i}", canvas_px)
        if pl.shape[0] > MAX_DESCRIBE_POINTS:
            pl = resample(pl, MAX_DESCRIBE_POINTS)
        seg = torch.stack([pl[:-1], pl[1:]], dim=1)  # (S, 2, 2)
        length = (seg[:, 1] - seg[:, 0]).norm(dim=-1)
        own_step = max(step, float(length.sum()) / MAX_INK_SAMPLES)
        k = torch.ceil(length / own_step).clamp_min(1).long()
        dev = pl.device
        idx = torch.repeat_interleave(torch.arange(seg.shape[0], device=dev), k)
        start = torch.cumsum(k, 0) - k
        j = torch.arange(int(k.sum()), device=dev) - torch.repeat_interleave(start, k)
        t = (j.to(pl.dtype) + 0.5) / k[idx].to(pl.dtype)
        a, b = seg[idx, 0], seg[idx, 1]
        xs.append(a + t[:, None] * (b - a))
        ws.append(length[idx] / k[idx] * pixel_ink(seg)[idx])
    xy = torch.cat(xs)
    w = torch.cat(ws)
    c = torch.as_tensor(centre, dtype=xy.dtype, device=xy.device)
    r = radii.to(dtype=xy.dtype, device=xy.device)
    g = r.shape[0]
    out = soft_bin(xy.expand(g, *xy.shape), w.expand(g, *w.shape), c.expand(g, 2), r, cfg).reshape(g, cfg.size)
    return out if torch.as_tensor(radius).dim() > 0 else out[0]
