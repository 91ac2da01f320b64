"""Hand-drawn-looking strokes from 2D stick figures: the noise model of synthetic sketches.

A person copying a stick figure gets proportions a little wrong, misplaces joints, and
draws wobbly lines sampled unevenly by the mouse. :func:`draw_strokes` reproduces that,
in this order, on 2D joints (canvas pixels):

1. proportion error: each bone's 2D vector is scaled by ``1 + N(0, proportion)`` and the
   chain below it follows;
2. joint jitter: every joint moves by ``N(0, jitter * body height)`` in x and y;
3. wobble: along every segment the line bends sideways by two random low-frequency
   sine waves of amplitude ``wobble * segment length`` (zero at the joints);
4. mouse sampling: points every ``spacing_px`` on average, the gaps varying by
   ``+-spacing_jitter``, with ``tremor_px`` of high-frequency noise.

and two drawing habits, off by default:

5. overshoot: each stroke's two ends run on past the end joint or stop short of it, by
   ``N(0, overshoot)`` times the end bone's drawn length (people overshoot a wrist or
   stop before a foot);
6. reverse: each stroke is drawn from its other end with probability ``reverse`` (a leg
   from the foot up, an arm from the wrist, a trunk from the pelvis).

:meth:`NoiseConfig.scaled` turns the hand's noise (1-3 and the tremor) up or down by one
factor: the noise dial of the evaluation (2x: 2.4 % joint jitter, +-16 % bone lengths).

All randomness comes from an explicit ``numpy.random.Generator``; the habits draw theirs
after everything else, and only when they are on, so sketches drawn without them are the
same as before they existed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..core import skeleton as sk


@dataclass(frozen=True)
class NoiseConfig:
    """Settings of the hand-drawing noise (all dimensionless shares unless ``_px``)."""

    proportion: float = 0.08
    jitter: float = 0.012
    wobble: float = 0.02
    spacing_px: float = 6.0
    spacing_jitter: float = 0.5
    tremor_px: float = 0.4
    overshoot: float = 0.0
    reverse: float = 0.0

    def __post_init__(self) -> None:
        for name in ("proportion", "jitter", "wobble", "spacing_jitter", "tremor_px", "overshoot", "reverse"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v >= 0):
                raise ValueError(f"noise.{name} must be a non-negative number, got {v!r}")
        if not (isinstance(self.spacing_px, (int, float)) and self.spacing_px > 0):
            raise ValueError(f"noise.spacing_px must be positive, got {self.spacing_px!r}")
        if self.reverse > 1:
            raise ValueError(f"noise.reverse is a probability (0 to 1), got {self.reverse!r}")

    def scaled(self, factor: float) -> NoiseConfig:
        """The same hand with its noise (proportion, jitter, wobble, tremor) times ``factor``
        (the habits and the mouse's spacing unchanged)."""
        if not (math.isfinite(factor) and factor >= 0):
            raise ValueError(f"a noise factor must be a number >= 0, got {factor!r}")
        return dataclasses.replace(self, proportion=self.proportion * factor, jitter=self.jitter * factor,
                                   wobble=self.wobble * factor, tremor_px=self.tremor_px * factor)


NO_NOISE = NoiseConfig(proportion=0.0, jitter=0.0, wobble=0.0, spacing_jitter=0.0, tremor_px=0.0)


def perturb_joints(joints_px: np.ndarray, rng: np.random.Generator, noise: NoiseConfig) -> np.ndarray:
    """Proportion error and joint jitter on ``(16, 2)`` joints (steps 1 and 2)."""
    out = np.array(joints_px, dtype=np.float64)
    height = max(float(np.ptp(out[:, 1])), float(np.ptp(out[:, 0])), 1.0)
    if noise.proportion > 0:
        new = out.copy()
        for j, p in enumerate(sk.PARENTS):
            if p >= 0:
                bone = out[j] - out[p]
                new[j] = new[p] + bone * (1.0 + noise.proportion * rng.standard_normal())
        out = new
    if noise.jitter > 0:
        out = out + rng.normal(0.0, noise.jitter * height, size=out.shape)
    return out


def draw_polyline(points: np.ndarray, rng: np.random.Generator, noise: NoiseConfig) -> np.ndarray:
    """A wobbly, mouse-sampled drawing of the polyline through ``points (n, 2)``: ``(N, 2)``."""
    out = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        d = b - a
        length = float(np.linalg.norm(d))
        if length < 1e-9:
            continue
        normal = np.array([-d[1], d[0]]) / length
        # uneven mouse steps along the segment
        n = max(2, int(math.ceil(length / noise.spacing_px)))
        steps = 1.0 + noise.spacing_jitter * rng.uniform(-1.0, 1.0, size=n)
        t = np.cumsum(steps)
        t = t / t[-1]
        amp = noise.wobble * length
        phase = rng.uniform(0, 2 * math.pi, size=2)
        bend = amp * (np.sin(math.pi * t) * math.cos(phase[0]) + 0.5 * np.sin(2 * math.pi * t + phase[1]) * np.sin(math.pi * t))
        pts = a + t[:, None] * d + bend[:, None] * normal
        if noise.tremor_px > 0:
            pts = pts + rng.normal(0.0, noise.tremor_px, size=pts.shape)
        out.extend(pts)
    return np.asarray(out)


def draw_strokes(joints_px: np.ndarray, rng: np.random.Generator, noise: NoiseConfig = NoiseConfig()) -> list[np.ndarray]:
    """The seven strokes of a stick figure drawn by hand, in the fixed order.

    Args:
        joints_px: ``(16, 2)`` joints in canvas pixels.

    Returns:
        7 polylines ``(N_k, 2)``.
    """
    return draw_sketch(joints_px, rng, noise)[0]


def draw_sketch(joints_px: np.ndarray, rng: np.random.Generator,
                noise: NoiseConfig = NoiseConfig()) -> tuple[list[np.ndarray], np.ndarray]:
    """:func:`draw_strokes` (the same random draws), and the ``(16, 2)`` joints the strokes
    were drawn through (after the proportion error and the jitter: the sketch's own error
    against the true joints)."""
    j = perturb_joints(joints_px, rng, noise)
    chains = [j[[sk.JOINT_INDEX[n] for n in chain]] for _, chain in sk.PARTS]
    strokes = [draw_polyline(c, rng, noise) for c in chains]
    if noise.overshoot > 0:
        strokes = [overshoot(s, rng.normal(0.0, noise.overshoot, size=2), c) for s, c in zip(strokes, chains)]
    if noise.reverse > 0:
        turned = rng.uniform(size=len(strokes)) < noise.reverse
        strokes = [s[::-1].copy() if flip else s for s, flip in zip(strokes, turned)]
    return strokes, j


def overshoot(stroke: np.ndarray, amounts: np.ndarray, chain: np.ndarray) -> np.ndarray:
    """A stroke ``(N, 2)`` whose start and end run on (amount > 0) or stop short (< 0) by
    ``amounts[0]`` and ``amounts[1]`` times the drawn length of the chain's first and last
    bone (``chain``: ``(m + 1, 2)`` the joints it was drawn through)."""
    pts = np.asarray(stroke, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    total = float(seg.sum())
    if len(pts) < 2 or total <= 1e-9:
        return pts
    first, last = (float(np.linalg.norm(chain[1] - chain[0])), float(np.linalg.norm(chain[-1] - chain[-2])))
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    lo, hi = -amounts[0] * first, total + amounts[1] * last
    lo, hi = min(max(lo, -total), 0.45 * total), max(min(hi, 2.0 * total), 0.55 * total)  # never gone, never huge
    inner = pts[(cum > lo) & (cum < hi)]

    def at(t: float) -> np.ndarray:  # the point at arc length t along the stroke
        return np.array([np.interp(t, cum, pts[:, 0]), np.interp(t, cum, pts[:, 1])])

    def beyond(t: float, end: int) -> np.ndarray:  # along the direction of the stroke's last few pixels
        k = len(pts) - 1 if end else 0
        ref = at(max(total - 0.05 * total, 0.0)) if end else at(min(0.05 * total, total))
        d = pts[k] - ref
        d = d / max(float(np.linalg.norm(d)), 1e-12)
        return pts[k] + d * (t - total if end else -t)

    start = at(lo) if lo >= 0 else beyond(lo, 0)
    stop = at(hi) if hi <= total else beyond(hi, 1)
    return np.vstack([start[None], inner, stop[None]])
