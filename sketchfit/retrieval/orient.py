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
between the points that must meet (over the diagonal of the sketch's bounding box) plus
:data:`TURN_COST` for each stroke turned, and the least wins (Lv et
al.'s strokes are connected polylines; this is the connectivity a person keeps however
they hold the pen). A stroke that nothing ties to keeps the direction it was drawn in
(a trunk alone is read head first, as DESIGN.md draws it: a prior of "the head is up"
measured worse, since it turns the trunks of cartwheels and handstands round and free-hand
part inference then goes wrong from the second stroke on). A partial sketch may be read one
way and then the other as strokes arrive (a trunk drawn from the pelvis, then its
shoulders): the session re-derives every stroke's direction after each change.

Glossary: K drawn parts.
"""

from __future__ import annotations

import itertools
import math

import torch

from ..core import skeleton as sk

_TRUNK_BONES = [math.dist((0.0, 0.0, 0.0), sk.REST_OFFSETS_M[sk.JOINT_INDEX[n]]) for n in ("head", "neck", "chest")]
#: where the neck lies along a trunk stroke, as a share of its length from the head (rest pose)
NECK_FRACTION = _TRUNK_BONES[0] / sum(_TRUNK_BONES)

#: the cost of turning a stroke round, in sketch diagonals: a stroke is turned only when that
#: closes the gaps by more (a limb's or a trunk's wrong reading opens gaps of 0.1-0.5 diagonals;
#: a part seen end-on, a few pixels long, reads the same either way and keeps its direction)
TURN_COST = 0.02

_T, _SL, _SR, _AL, _AR, _LL, _LR = range(sk.NUM_PARTS)


def point_at(points: torch.Tensor, fraction: float) -> torch.Tensor:
    """The point ``(2,)`` at ``fraction`` (0 .. 1) of a polyline's ``(N, 2)`` length."""
    seg = (points[1:] - points[:-1]).norm(dim=-1)
    cum = torch.cat([seg.new_zeros(1), seg.cumsum(0)])
    t = fraction * float(cum[-1])
    i = int(torch.searchsorted(cum, torch.tensor([t], dtype=cum.dtype), right=True).clamp(1, points.shape[0] - 1))
    w = (t - float(cum[i - 1])) / max(float(cum[i] - cum[i - 1]), 1e-12)
    return points[i - 1] + min(max(w, 0.0), 1.0) * (points[i] - points[i - 1])


def _gaps(ends: dict[int, tuple[torch.Tensor, torch.Tensor]], neck: torch.Tensor | None) -> float:
    """The summed distances between the points that must meet, for strokes oriented as ``ends``
    (part -> (start, end) in chain order) and the trunk's neck point."""
    d = []

    def gap(a: torch.Tensor, b: torch.Tensor) -> None:
        d.append(float((a - b).norm()))

    for sh in (_SL, _SR):
        if sh in ends and neck is not None:
            gap(ends[sh][0], neck)
    if _SL in ends and _SR in ends:
        gap(ends[_SL][0], ends[_SR][0])
    for arm, sh in ((_AL, _SL), (_AR, _SR)):
        if arm in ends:
            if sh in ends:
                gap(ends[arm][0], ends[sh][1])
            elif neck is not None:
                gap(ends[arm][0], neck)
    for leg in (_LL, _LR):
        if leg in ends and _T in ends:
            gap(ends[leg][0], ends[_T][1])
    if _LL in ends and _LR in ends:
        gap(ends[_LL][0], ends[_LR][0])
    return sum(d)


def orientations(strokes: dict[int, torch.Tensor]) -> dict[int, bool]:
    """For each drawn part, whether its stroke runs backwards (drawn from its chain's end).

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
    ends = {k: (p[0], p[-1]) for k, p in pts.items()}
    necks = {r: point_at(pts[_T], 1.0 - NECK_FRACTION if r else NECK_FRACTION) for r in (False, True)} \
        if _T in pts else {}
    best, choice = math.inf, {k: False for k in parts}
    for flags in itertools.product((False, True), repeat=len(parts)):
        flip = dict(zip(parts, flags))
        oriented = {k: (e[1], e[0]) if flip[k] else e for k, e in ends.items()}
        cost = _gaps(oriented, necks.get(flip.get(_T, False))) / size + TURN_COST * sum(flags)
        if cost < best - 1e-12:
            best, choice = cost, flip
    return choice


def orient(strokes: dict[int, torch.Tensor]) -> dict[int, torch.Tensor]:
    """The strokes with each one's points in its chain's order (:func:`orientations`);
    strokes that need no turn are returned as they are (the same objects)."""
    flips = orientations(strokes)
    return {k: (torch.flip(torch.as_tensor(v), [0]) if flips[k] else v) for k, v in strokes.items()}
