"""Which end of each stroke the pen started from: strokes put back in their chain's order.

DESIGN.md names each stroke's chain (a trunk runs head -> neck -> chest -> pelvis, a leg
pelvis -> hip -> knee -> ankle), not the pen's direction, and people draw a leg from the
foot up or a trunk from the pelvis as often as the other way. The descriptor does not
care, but the frame (the pelvis is the trunk's end), the joint evidence and the
re-ranking (a stroke cut at the chain's bone ratios) do. :func:`orientations` decides,
for all drawn strokes jointly, which of them run backwards, by how the chains join:

* both shoulders start at the neck, which lies on the trunk at :data:`NECK_FRACTION` of
  its length from the head;
* an arm starts where its shoulder stroke ends (or, without it, near the neck);
* both legs start at the pelvis, where the trunk ends.

Every one of the 2^K ways to orient the K drawn strokes is scored by the sum of the gaps
between the points that must meet (over the diagonal of the sketch's bounding box), and
the least wins (Lv et al.'s strokes are connected polylines; this is the connectivity a
person keeps however they hold the pen). The score of a reading depends only on which end
of each stroke is taken for its chain's start, never on the pen's direction, so a sketch
drawn with any strokes reversed is read the same (a cost per stroke turned, tried first,
broke that: a shoulder seen end-on was then read the way it was drawn, and the pose fitted
to the same strokes differed by up to 19 degrees). Only exact ties keep the direction drawn:
a stroke that nothing ties to keeps the direction it was drawn in
(a trunk alone is read head first, as DESIGN.md draws it: a prior of "the head is up"
measured worse, since it turns the trunks of cartwheels and handstands round and free-hand
part inference then goes wrong from the second stroke on). A partial sketch may be read one
way and then the other as strokes arrive (a trunk drawn from the pelvis, then its
shoulders): the session re-derives every stroke's direction after each change.

Glossary: K drawn parts.
"""

from __future__ import annotations

import math

import torch

from ..core import skeleton as sk
from .rerank import split_at

_TRUNK_BONES = [math.dist((0.0, 0.0, 0.0), sk.REST_OFFSETS_M[sk.JOINT_INDEX[n]]) for n in ("head", "neck", "chest")]
#: where the neck lies along a trunk stroke, as a share of its length from the head (rest pose)
NECK_FRACTION = _TRUNK_BONES[0] / sum(_TRUNK_BONES)

_T, _SL, _SR, _AL, _AR, _LL, _LR = range(sk.NUM_PARTS)

#: the points that must meet, as ((part, point), (part, point)); a point is a stroke's chain
#: "start" or "end", or the trunk's "neck"
_JOINS = (((_SL, "start"), (_T, "neck")), ((_SR, "start"), (_T, "neck")), ((_SL, "start"), (_SR, "start")),
          ((_AL, "start"), (_SL, "end")), ((_AR, "start"), (_SR, "end")),
          ((_LL, "start"), (_T, "end")), ((_LR, "start"), (_T, "end")), ((_LL, "start"), (_LR, "start")))
#: an arm whose shoulder is not drawn starts near the neck
_NECK_JOINS = (((_AL, "start"), (_T, "neck"), _SL), ((_AR, "start"), (_T, "neck"), _SR))


def orientations(strokes: dict[int, torch.Tensor]) -> dict[int, bool]:
    """For each drawn part, whether its stroke runs backwards (drawn from its chain's end).

    Every join costs a 2 x 2 table of distances (the two strokes' flags); all 2^K readings are
    scored at once from the tables.

    Args:
        strokes: ``{part index: (N, 2) canvas points}`` as drawn (y down).

    Returns:
        ``{part index: reversed}`` for the same parts (see the module docstring).
    """
    parts = sorted(strokes)
    if not parts:
        return {}
    pts = {k: torch.as_tensor(strokes[k], dtype=torch.float64) for k in parts}
    every = torch.cat(list(pts.values()))
    size = max(float((every.amax(0) - every.amin(0)).norm()), 1e-9)  # the sketch's diagonal
    # each part's points by its flag: [not turned, turned]
    at = {(k, "start"): torch.stack([p[0], p[-1]]) for k, p in pts.items()}
    at |= {(k, "end"): torch.stack([p[-1], p[0]]) for k, p in pts.items()}
    if _T in pts:
        at[(_T, "neck")] = split_at(pts[_T], pts[_T].new_tensor([[NECK_FRACTION, 1.0 - NECK_FRACTION]]))[0]
    joins = [(a, b) for a, b in _JOINS if a in at and b in at]
    joins += [(a, b) for a, b, sh in _NECK_JOINS if sh not in pts and a in at and b in at]
    column = {k: i for i, k in enumerate(parts)}
    flags = torch.cartesian_prod(*[torch.tensor([0, 1])] * len(parts)).reshape(-1, len(parts))  # (2^K, K)
    cost = torch.zeros(len(flags), dtype=torch.float64)
    for a, b in joins:
        table = (at[a][:, None] - at[b][None]).norm(dim=-1) / size  # (2, 2): a's flag x b's flag
        cost = cost + table[flags[:, column[a[0]]], flags[:, column[b[0]]]]
    best = flags[int(cost.argmin())]  # of exact equals, the first (the earlier parts kept)
    return {k: bool(best[column[k]]) for k in parts}


def in_chain_order(parts, points, before=()) -> tuple[torch.Tensor, ...]:
    """Strokes ``points`` (``(N, 2)`` each) of ``parts`` (indices, unique) in their chains' order
    (:func:`orientations`): a stroke that needs no turn is returned as it is (the same object).

    Args:
        before: ``(points, in chain order)`` pairs of an earlier call, aligned with these
            strokes: a stroke given again and turned the same way keeps that tensor.
    """
    flips = orientations(dict(zip(parts, points)))
    out = []
    for i, (k, p) in enumerate(zip(parts, points)):
        if i < len(before) and before[i][0] is p and (before[i][1] is not p) == flips[k]:
            out.append(before[i][1])
        else:
            out.append(torch.flip(torch.as_tensor(p), [0]) if flips[k] else p)
    return tuple(out)


def orient(strokes: dict[int, torch.Tensor]) -> dict[int, torch.Tensor]:
    """:func:`in_chain_order` of ``{part index: (N, 2) points}``."""
    return dict(zip(strokes, in_chain_order(list(strokes), list(strokes.values()))))
