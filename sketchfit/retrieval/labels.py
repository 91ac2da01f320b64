"""Free hand: which part each stroke of a whole sketch is, from how the strokes join.

A free-hand sketch gives seven strokes in any order and no parts. The stick figure's
strokes meet in a fixed pattern (DESIGN.md's chains, as :mod:`~sketchfit.retrieval.orient`
reads them): both legs start at the pelvis, where the trunk ends; both shoulders start at
the neck, on the trunk at :data:`~sketchfit.retrieval.orient.NECK_FRACTION` of its length
from the head; each arm starts where a shoulder ends. :func:`label_strokes` scores every
structure (which stroke is the trunk and which way it runs, which two are legs, which two
are shoulders, which arm hangs from which shoulder: 7 x 2 x 15 x 6 x 2 = 2,520) by the gaps
between the points that must meet, each stroke taken from whichever end fits best, plus by
how much a shoulder stroke is longer than :data:`SHOULDER_PER_ARM` of its arm's (the joins
alone swapped a short arm and its shoulder in 6 of 60 development sketches at twice the
default hand with the habits; 3 with a shoulder no longer than its arm, none with 0.6 of it),
all over the sketch's diagonal, and keeps the least.

Left and right are not in the joins: a figure seen from the front and the same figure seen
from behind draw the same strokes with left and right swapped (the mirror twin, a depth
ambiguity). A labelling names the sides by a convention, the figure seen from the front: the
shoulder and the hip on the image's right of the trunk are the figure's left (shoulders by
their strokes, hips at :data:`HIP_FRACTION` along the legs: a spine keeps them roughly
parallel, so the two pairs agree, where whole limbs cross each other in walking and
kicking). :func:`mirror_choices` gives the labelling and its twin, for a caller that can score them
(the Fitter does, by its fitness). Trying the half twins as well (only the arms' or only the
legs' sides swapped), taken when one fits better by 0.15, measured worse on the development
split (``scripts/eval_free_hand.py --split dev --fit``, 30 sketches: the fixed-order fit is
the free-hand fit or its twin in 90 % and 67 % of the sketches at the default hand and at
twice it with the habits, against 93 % and 80 % without them).

Glossary: K strokes (7), S structures.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..errors import SketchfitError
from .orient import NECK_FRACTION
from .rerank import split_at

_T, _SL, _SR, _AL, _AR, _LL, _LR = range(sk.NUM_PARTS)

#: a shoulder stroke longer than this share of its arm's costs the excess as a gap: at rest a
#: shoulder is a third of its arm, and drawn bones stray by about 15 %
SHOULDER_PER_ARM = 0.6

_LEG_BONES = [math.dist((0.0, 0.0, 0.0), sk.REST_OFFSETS_M[sk.JOINT_INDEX[n]]) for n in ("hip_l", "knee_l", "ankle_l")]
#: where the hip lies along a leg stroke, as a share of its length from the pelvis (rest pose)
HIP_FRACTION = _LEG_BONES[0] / sum(_LEG_BONES)


@dataclass(frozen=True)
class Labelling:
    """The parts of a free-hand sketch's strokes.

    Attributes:
        parts: the part index of each stroke, in the strokes' order.
        cost: the summed gaps of the joins (over the sketch's diagonal; 0: every join closes).
    """

    parts: tuple[int, ...]
    cost: float


def _ends(strokes: list[torch.Tensor]) -> torch.Tensor:
    """``(K, 2, 2)``: each stroke's first and last point."""
    return torch.stack([torch.stack([p[0], p[-1]]) for p in strokes])


def _side(points: torch.Tensor, base: torch.Tensor, axis: torch.Tensor) -> float:
    """Where a stroke lies across the trunk's axis: > 0 on the image's right of the axis
    (x right, y down, the axis running from the head to the pelvis)."""
    d = points.mean(0) - base
    return float(axis[1] * d[0] - axis[0] * d[1])


def label_strokes(strokes: list[torch.Tensor]) -> Labelling:
    """The parts of seven strokes drawn in any order (see the module docstring).

    Args:
        strokes: seven ``(N, 2)`` canvas polylines (x right, y down), as drawn.

    Raises:
        SketchfitError: not seven strokes.
    """
    if len(strokes) != sk.NUM_PARTS:
        raise SketchfitError(f"a free-hand sketch is labelled whole: {sk.NUM_PARTS} strokes, got {len(strokes)}")
    pts = [torch.as_tensor(p, dtype=torch.float64) for p in strokes]
    every = torch.cat(pts)
    size = max(float((every.amax(0) - every.amin(0)).norm()), 1e-9)
    ends = _ends(pts)  # (K, 2, 2)
    lengths = [float((p[1:] - p[:-1]).norm(dim=-1).sum()) / size for p in pts]  # over the diagonal
    k = len(pts)
    # gap[i, a, j, b]: end a of stroke i to end b of stroke j, over the diagonal
    gap = (ends[:, :, None, None] - ends[None, None]).norm(dim=-1) / size
    gap = gap.tolist()
    # per stroke, the neck if it were a trunk with its head at end 0 or at end 1
    necks = [split_at(p, p.new_tensor([[NECK_FRACTION, 1 - NECK_FRACTION]]))[0] for p in pts]
    to_neck = [[[[float((ends[j, b] - necks[t][a]).norm()) / size for b in range(2)] for j in range(k)]
                for a in range(2)] for t in range(k)]  # [t][a][j][b]
    best: tuple[float, tuple[int, ...], int, dict[int, int]] | None = None
    for t in range(k):
        rest = [i for i in range(k) if i != t]
        for a in range(2):  # the trunk's head is its end a; the pelvis its end 1 - a
            pel = 1 - a
            for legs in itertools.combinations(rest, 2):
                i, j = legs
                # each leg starts at the pelvis, and the two starts meet
                leg_cost, bi, bj = min((gap[t][pel][i][bi] + gap[t][pel][j][bj] + gap[i][bi][j][bj], bi, bj)
                                       for bi in range(2) for bj in range(2))
                upper = [r for r in rest if r not in legs]
                for shoulders in itertools.combinations(upper, 2):
                    arms = [r for r in upper if r not in shoulders]
                    for pairing in (arms, arms[::-1]):
                        c = leg_cost + _upper_cost(gap, to_neck[t][a], shoulders, pairing)
                        # a shoulder drawn longer than SHOULDER_PER_ARM of its arm: rather the arm
                        c += sum(max(0.0, lengths[sh] - SHOULDER_PER_ARM * lengths[arm])
                                 for sh, arm in zip(shoulders, pairing))
                        labels = [0] * k
                        labels[t] = _T
                        labels[shoulders[0]], labels[shoulders[1]] = _SL, _SR
                        labels[pairing[0]], labels[pairing[1]] = _AL, _AR
                        labels[i], labels[j] = _LL, _LR
                        if best is None or c < best[0]:  # of equals, the first
                            best = (c, tuple(labels), a, {i: bi, j: bj})
    cost, labels, head, pelvis_end = best
    return Labelling(_sided(pts, labels, head, pelvis_end), cost)


def _upper_cost(gap, neck, shoulders, arms) -> float:
    """The shoulders' starts at the neck and at each other, each arm's start at its shoulder's end."""
    (s, u), (x, y) = shoulders, arms
    out = math.inf
    for bs in range(2):
        for bu in range(2):
            c = neck[s][bs] + neck[u][bu] + gap[s][bs][u][bu]
            c += min(gap[x][bx][s][1 - bs] for bx in range(2)) + min(gap[y][by][u][1 - bu] for by in range(2))
            out = min(out, c)
    return out


def _sided(pts: list[torch.Tensor], labels: tuple[int, ...], head: int, pelvis_end: dict[int, int]) -> tuple[int, ...]:
    """``labels`` with each pair's left on the image's right of the trunk (the figure seen
    from the front): the shoulders by their strokes, the legs by their hips (the point at
    :data:`HIP_FRACTION` of a leg's length from the pelvis), so that shoulders and hips, which
    a spine keeps roughly parallel, agree; the trunk's head is its end ``head`` (0: its first
    point); ``pelvis_end`` gives each leg's end at the pelvis."""
    out = list(labels)
    t = labels.index(_T)
    trunk = pts[t] if head == 0 else torch.flip(pts[t], [0])
    axis = trunk[-1] - trunk[0]
    axis = axis / axis.norm().clamp_min(1e-9)
    base = trunk.mean(0)

    def point(i: int) -> torch.Tensor:
        p = pts[i] if pelvis_end.get(i, 0) == 0 else torch.flip(pts[i], [0])
        if labels[i] in (_LL, _LR):
            return split_at(p, p.new_tensor([[HIP_FRACTION, 1 - HIP_FRACTION]])).reshape(-1, 2)[:1]
        return p  # a shoulder: all of it lies to one side of the neck

    for left, right in ((_SL, _SR), (_LL, _LR)):
        i, j = labels.index(left), labels.index(right)
        if _side(point(i), base, axis) < _side(point(j), base, axis):
            out[i], out[j] = right, left
            if left == _SL:  # the arms follow their shoulders
                a, b = labels.index(_AL), labels.index(_AR)
                out[a], out[b] = _AR, _AL
    return tuple(out)


def mirror_choices(parts: tuple[int, ...]) -> list[tuple[int, ...]]:
    """``parts`` and its mirror twin (every left part named right and back), ``parts`` first."""
    return [parts, tuple(sk.PART_MIRROR[p] for p in parts)]
