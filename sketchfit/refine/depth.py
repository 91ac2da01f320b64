"""Depth alternatives: other 3D poses with the same drawing (limbs flipped front <-> back).

An orthographic drawing does not say whether a limb reaches towards the viewer or away;
:func:`depth_alternatives` offers the plausible other readings of a fitted pose: the other
hypotheses refinement polished side by side (each saying which limbs lie differently in
depth from the chosen pose), then the fitted pose's own limbs mirrored in depth; each the
most different from the fit and those before it (farthest-point sampling), since a near
copy of the fit is not worth a look. Measured on development sketches
(``scripts/eval_grid.py --split dev``, 32 a cell, 4 alternatives): the best of the 4 is
2.3 / 3.9 / 3.1 deg better in 3D than the fit at 0 / 1 / 2x the default hand, against
2.0 / 2.9 / 2.3 when they were ranked by score (pooling flips and hypotheses: 2.2 / 3.7 / 3.0).

Glossary: J = 16 joints, C flip combinations.
"""

from __future__ import annotations

import itertools
import math
import time
from typing import NamedTuple

import torch

from ..core import skeleton as sk
from ..core.kinematics import bone_directions
from ..core.pose import clamp_pose, matrix_to_euler, pose_limits
from ..core.rotations import euler_to_matrix
from .objective import SketchObjective
from .polish import masked_step


class Alternative(NamedTuple):
    """One depth alternative of a fitted pose.

    Attributes:
        pose: ``(16, 3)`` Euler angles (root in the camera frame).
        score: its objective value.
        flipped: the limbs that lie differently in depth from the fitted pose (``()`` for
            the fitted pose itself).
        placement: the sketch's own scale and shift it scores at, where it has its own
            (a polished hypothesis), else None (the fitted pose's).
        kind: ``"fit"`` (the fitted pose), ``"flip"`` (its limbs mirrored in depth: only
            they move, the drawing stays) or ``"hypothesis"`` (another pose refined side by
            side with it).
    """

    pose: torch.Tensor
    score: float
    flipped: tuple[str, ...]
    placement: torch.Tensor | None = None
    kind: str = "flip"


#: the four limbs: (part, root joint, middle joint, end joint)
LIMBS = (("arm_l", "shoulder_l", "elbow_l", "wrist_l"), ("arm_r", "shoulder_r", "elbow_r", "wrist_r"),
          ("leg_l", "hip_l", "knee_l", "ankle_l"), ("leg_r", "hip_r", "knee_r", "ankle_r"))


def differing_limbs(objective: SketchObjective, pose: torch.Tensor, other: torch.Tensor,
                    min_change_m: float = 0.08) -> tuple[str, ...]:
    """The limbs (part names of :data:`LIMBS`) whose elbow / knee or wrist / ankle lies at a
    depth relative to the limb's root that differs by at least ``min_change_m`` between two
    poses ``(16, 3)`` (camera frame: the depth is z)."""
    with torch.no_grad():
        a, b = objective.joints(torch.stack([pose, other]))
    out = []
    for part, root, mid, end in LIMBS:
        r, j = sk.JOINT_INDEX[root], [sk.JOINT_INDEX[mid], sk.JOINT_INDEX[end]]
        change = ((a[j, 2] - a[r, 2]) - (b[j, 2] - b[r, 2])).abs().max()
        if float(change) >= min_change_m:
            out.append(part)
    return tuple(out)


def depth_alternatives(objective: SketchObjective, pose: torch.Tensor, k: int = 4, steps: int = 300,
                       min_score_ratio: float = 0.97, max_shift_px: float = 3.0,
                       min_depth_change_m: float = 0.01, placement: torch.Tensor | None = None,
                       budget_s: float | None = None, others=(), hypotheses_first: bool = True) -> list[Alternative]:
    """Other 3D poses with the same 2D fit: other hypotheses, and limbs flipped front <-> back.

    ``others`` are ``(pose, placement)`` pairs refined against the same sketch (the
    hypotheses the polish refined beside the chosen one, next best first); each counts when
    some limb lies differently in depth (:func:`differing_limbs`) and it keeps
    ``min_score_ratio`` of the fitted pose's score. Of several with the same limbs
    differing, the best scored is kept.

    Every combination of the four limbs is flipped by mirroring the limb's joints through
    the image-parallel plane of its root joint (the drawing does not change), and the
    limb's angles are solved for the flipped joints (batched Adam IK within the limits).
    A solution counts when its joints stay within ``max_shift_px`` of the drawing's on the
    canvas, some joint moves in depth by at least ``min_depth_change_m`` (a limb lying in
    the image plane has no other side) and it keeps ``min_score_ratio`` of the score.

    Of those that count, at most k in all are returned, the input pose first (no flip), then
    each the most different from those before it (farthest-point sampling on the mean
    bone-direction angle, one per set of limbs differing), the other hypotheses before the
    flips when ``hypotheses_first``: readings worth looking at, not near copies of the fit.

    Args:
        placement: the sketch's own scale and shift the pose is scored at (None: none).
        budget_s: wall-clock seconds for the inverse kinematics (checked every step; the
            flips solved so far are judged when it runs out).

    Returns:
        :class:`Alternative` s, the fitted pose first.
    """
    base = objective.joints(pose[None])[0]
    combos = [c for r in range(1, 5) for c in itertools.combinations(range(4), r)]
    targets, masks = [], []
    lo, hi = pose_limits(pose.dtype, pose.device)
    for combo in combos:
        t = base.clone()
        m = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.bool, device=pose.device)
        for li in combo:
            _, root, mid, end = LIMBS[li]
            r, a, b = sk.JOINT_INDEX[root], sk.JOINT_INDEX[mid], sk.JOINT_INDEX[end]
            for j in (a, b):
                t[j, 2] = 2 * base[r, 2] - base[j, 2]
            m[r] = True
            m[a] = True
        targets.append(t)
        masks.append(m & (hi > lo))
    targets_t, masks_t = torch.stack(targets), torch.stack(masks)
    x = pose.detach()[None].repeat(len(combos), 1, 1).clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=0.05)
    t0 = time.perf_counter()
    for _ in range(steps):
        if budget_s is not None and time.perf_counter() - t0 >= budget_s:
            break
        loss = ((objective.joints(x) - targets_t) ** 2).sum()
        masked_step(opt, x, loss, masks_t)
        with torch.no_grad():
            x.copy_(clamp_pose(x))
    with torch.no_grad():
        scores = objective(x, placement)
        base_score = float(objective(pose[None], placement)[0])
        shift = (objective.pixels(x) - objective.pixels(pose[None])).norm(dim=-1).amax(-1)  # (C,)
        depth = (objective.joints(x) - base[None])[..., 2].abs().amax(-1)
    found = []
    for i in range(len(combos)):
        s = float(scores[i])
        if (math.isfinite(s) and s >= min_score_ratio * base_score and float(shift[i]) <= max_shift_px
                and float(depth[i]) >= min_depth_change_m):
            found.append(Alternative(x[i].detach().clone(), s, tuple(LIMBS[li][0] for li in combos[i])))
    for other, pl in others:
        with torch.no_grad():
            s = float(objective(other[None], pl)[0])
        limbs = differing_limbs(objective, pose, other)
        if limbs and math.isfinite(s) and s >= min_score_ratio * base_score:
            found.append(Alternative(other.detach().clone(), s, limbs, pl, "hypothesis"))
    return _most_different(objective, Alternative(pose.detach().clone(), base_score, (), None, "fit"), found, k,
                           hypotheses_first)


def _most_different(objective: SketchObjective, fitted: Alternative, found: list[Alternative], k: int,
                    hypotheses_first: bool) -> list[Alternative]:
    """The fitted pose, then up to ``k - 1`` of ``found``, each the one farthest from those
    already chosen (its smallest mean bone-direction angle to them the largest: farthest-point
    sampling), one per set of limbs differing; the other hypotheses before the flips when
    ``hypotheses_first``. Ties go to the better score."""
    found = sorted(found, key=lambda a: (hypotheses_first and a.kind != "hypothesis", -a.score))
    out = [fitted]
    if not found:
        return out
    with torch.no_grad():
        dirs = bone_directions(objective.joints(torch.stack([fitted.pose] + [a.pose for a in found])))
        # (F,) each one's mean angle to the nearest chosen so far (the fit first)
        gap = torch.rad2deg(torch.acos((dirs[1:] * dirs[0]).sum(-1).clamp(-1, 1))).mean(-1)
    left, seen = list(range(len(found))), set()
    while left and len(out) < k:
        left = [i for i in left if frozenset(found[i].flipped) not in seen]
        if not left:
            break
        pool = [i for i in left if not hypotheses_first or found[i].kind == found[left[0]].kind]
        i = max(pool, key=lambda j: (float(gap[j]), -pool.index(j)))  # the first of equals: the better scored
        left.remove(i)
        seen.add(frozenset(found[i].flipped))
        out.append(found[i])
        with torch.no_grad():
            to_i = torch.rad2deg(torch.acos((dirs[1:] * dirs[1 + i]).sum(-1).clamp(-1, 1))).mean(-1)
        gap = torch.minimum(gap, to_i)
    return out


def mirror_twin(pose: torch.Tensor) -> torch.Tensor:
    """The whole figure mirrored in depth, ``(16, 3)`` Euler angles for a pose ``(16, 3)``.

    Reflecting a pose through the canvas plane (z -> -z) draws the same lines, with its left
    and right sides swapped: the figure seen from behind instead of from the front, the one
    ambiguity of a free-hand sketch whose strokes carry no part names. As a pose of the same
    skeleton: the left/right mirror (x -> -x, the joints swapping sides, as the database's
    mirrored clips: ``Rx(a) Rz(c) Ry(b)`` becomes ``Rx(a) Rz(-c) Ry(-b)``, within the
    mirrored joint's limits, which are the mirror of the joint's), turned half a turn about
    the vertical axis; the pelvis stays where it is.
    """
    out = pose[list(sk.MIRROR)] * pose.new_tensor([1.0, -1.0, -1.0])
    half_turn = torch.diag(pose.new_tensor([-1.0, 1.0, -1.0]))  # about the vertical axis
    root = half_turn @ euler_to_matrix(out[0], sk.EULER_ORDER)
    out[0] = torch.from_numpy(matrix_to_euler(root.detach().numpy())).to(pose)
    return out
