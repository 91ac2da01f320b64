"""Geometric re-ranking: the retrieved entries whose placed 2D bones agree best with the strokes.

The ARP descriptor is heavily blurred, so its top matches are noisy: the best of the top
20 is often much better than the first. :func:`geometric_costs` scores a larger pool of
descriptor candidates by the strokes directly. Each stroke is a known chain of joints
(DESIGN.md): the stroke is split at the arc-length fractions of the candidate's own 2D
bone lengths (so a stroke drawn through a bent elbow is cut near the corner when the
candidate bends there too), and each bone of the candidate, placed on the canvas where
retrieval put it, is compared with the matching piece of the stroke:

* direction: ``1 - cos`` of the angle between the two, weighted by the longer of the two
  (a bone seen nearly end-on says little about its direction, unless the stroke draws it
  long);
* length: the difference of the two lengths over the stroke's length (people draw bone
  lengths 10-15 % off, so this weighs less);
* position: the chamfer distance between the stroke and the placed part, over the radius.

:func:`rerank` orders candidates by the sum over the drawn parts.

Glossary: C candidates, K drawn parts, n samples per stroke, m bones of a part.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..formats.records import Candidate
from ..render.polylines import chamfer, resample
from .parts import placed_joints

#: samples each stroke is resampled to
STROKE_SAMPLES = 64


@dataclass(frozen=True)
class RerankConfig:
    """Weights of :func:`geometric_costs` and the pool it re-ranks (the defaults measured best
    on held-out sketches with ``scripts/eval_rerank.py``; direction carries most of it).

    Attributes:
        pool: descriptor candidates re-ranked (the best ``pool`` of the session).
        direction, length, position: weights of the three terms.
    """

    pool: int = 200
    direction: float = 1.0
    length: float = 0.15
    position: float = 0.25

    def __post_init__(self) -> None:
        if isinstance(self.pool, bool) or not isinstance(self.pool, int) or self.pool < 1:
            raise ValueError(f"rerank.pool must be a whole number >= 1, got {self.pool!r}")
        for name in ("direction", "length", "position"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v >= 0):
                raise ValueError(f"rerank.{name} must be a number >= 0, got {v!r}")


def split_at(points: torch.Tensor, fractions: torch.Tensor) -> torch.Tensor:
    """Points of a polyline ``(n, 2)`` at arc-length ``fractions`` ``(C, m + 1)`` (0 .. 1), ``(C, m + 1, 2)``."""
    seg = (points[1:] - points[:-1]).norm(dim=-1)
    cum = torch.cat([seg.new_zeros(1), seg.cumsum(0)])
    t = fractions * cum[-1]
    i = torch.searchsorted(cum, t.contiguous(), right=True).clamp(1, points.shape[0] - 1)
    c0, c1 = cum[i - 1], cum[i]
    w = ((t - c0) / (c1 - c0).clamp_min(1e-12)).clamp(0, 1)[..., None]
    return points[i - 1] + w * (points[i] - points[i - 1])


def part_costs(stroke: torch.Tensor, placed: torch.Tensor, part: int, radius_px: torch.Tensor,
               cfg: RerankConfig) -> torch.Tensor:
    """The three terms for one stroke of ``part`` against ``(C, 16, 2)`` placed candidates, ``(C,)``.

    Args:
        stroke: ``(N, 2)`` the stroke's points.
        radius_px: ``(C,)`` each candidate's ARP radius on the canvas (positions are measured in it).
    """
    chain = [sk.JOINT_INDEX[c] for c in sk.PARTS[part][1]]
    s = resample(stroke.to(placed), STROKE_SAMPLES)  # (n, 2)
    joints = placed[:, chain]  # (C, m + 1, 2)
    bones = joints[:, 1:] - joints[:, :-1]  # (C, m, 2)
    blen = bones.norm(dim=-1)  # (C, m)
    cum = torch.cat([blen.new_zeros(blen.shape[0], 1), blen.cumsum(-1)], dim=-1)
    frac = cum / cum[:, -1:].clamp_min(1e-9)  # where the candidate's joints sit along its part
    cuts = split_at(s, frac)  # (C, m + 1, 2): the stroke cut at the candidate's bone ratios
    pieces = cuts[:, 1:] - cuts[:, :-1]
    plen = pieces.norm(dim=-1)
    total = plen.sum(-1).clamp_min(1e-9)  # the stroke's length
    cos = (bones * pieces).sum(-1) / (blen * plen).clamp_min(1e-9)
    w = torch.maximum(blen, plen)
    direction = ((1.0 - cos) * w).sum(-1) / w.sum(-1).clamp_min(1e-9)
    length = (blen - plen).abs().sum(-1) / total
    position = chamfer(s[None], resample(joints, STROKE_SAMPLES)) / radius_px
    return cfg.direction * direction + cfg.length * length + cfg.position * position


def geometric_costs(db: PoseDatabase, strokes: dict[int, torch.Tensor], candidates: list[Candidate],
                    cfg: RerankConfig = RerankConfig()) -> torch.Tensor:
    """How badly each candidate's placed bones follow the strokes, ``(C,)`` (0: exactly; see the
    module docstring): the sum over the drawn parts."""
    if not candidates:
        return torch.zeros(0, dtype=torch.float64)
    placed = placed_joints(db, candidates)  # (C, 16, 2) float64
    radius = torch.tensor([c.scale * db.frame.radius_px for c in candidates], dtype=torch.float64)
    return sum(part_costs(torch.as_tensor(pts, dtype=torch.float64), placed, k, radius, cfg)
               for k, pts in strokes.items())


def rerank(db: PoseDatabase, strokes: dict[int, torch.Tensor], candidates: list[Candidate],
           cfg: RerankConfig = RerankConfig()) -> list[Candidate]:
    """``candidates`` ordered by :func:`geometric_costs`, best first (ties keep the descriptor order)."""
    costs = geometric_costs(db, strokes, candidates, cfg)
    order = sorted(range(len(candidates)), key=lambda i: (float(costs[i]), i))
    return [candidates[i] for i in order]
