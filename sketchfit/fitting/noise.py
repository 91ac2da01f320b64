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

All randomness comes from an explicit ``numpy.random.Generator``.
"""

from __future__ import annotations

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

    def __post_init__(self) -> None:
        for name in ("proportion", "jitter", "wobble", "spacing_jitter", "tremor_px"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"noise.{name} must be a non-negative number, got {v}")
        if not self.spacing_px > 0:
            raise ValueError(f"noise.spacing_px must be positive, got {self.spacing_px}")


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
    return [draw_polyline(j[[sk.JOINT_INDEX[n] for n in chain]], rng, noise) for _, chain in sk.PARTS], j
