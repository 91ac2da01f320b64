"""Dragging one joint of a fitted pose on the canvas: inverse kinematics through the same
differentiable kinematics the fit uses.

:func:`drag_joint` moves one joint's projection to a canvas point and leaves every joint
that does not hang below the turned joints exactly where it was. A limb joint (elbow,
wrist, knee, ankle, head) turns only the joints of its own chain above it (the wrist: the
shoulder and the elbow; the head: the neck), so the pelvis, the head and the other limbs
stay put bit for bit. The neck and the shoulders turn the chest (the upper body follows,
as on a real spine); the pelvis, the chest and the hips move the whole figure (its
placement on the canvas). Locked joints stay where they are: a rotation that would move
one is not used. Joint limits hold after every step (the same projection as the fit's).

The solver is damped Gauss-Newton (Levenberg-Marquardt) on the few free angles: the 2D
distance to the pointer plus a small pull towards the pose before the drag (the least
change that reaches the pointer, so the limb does not swing in depth for nothing).

Glossary: J = 16 joints, F free angles.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable

import torch

from ..core import skeleton as sk
from ..core.pose import clamp_pose, pose_limits
from ..errors import SketchfitError


@functools.cache
def ancestors(joint: int) -> tuple[int, ...]:
    """The strict ancestors of a joint, the root first (their rotations move it)."""
    out, p = [], sk.PARENTS[joint]
    while p >= 0:
        out.append(p)
        p = sk.PARENTS[p]
    return tuple(reversed(out))


#: the rotations (pose rows) a drag of each joint may turn; empty: the drag moves the figure
_DRAG_ROWS: dict[str, tuple[str, ...]] = {
    "pelvis": (), "chest": (), "hip_l": (), "hip_r": (),
    "neck": ("chest",), "shoulder_l": ("chest",), "shoulder_r": ("chest",), "head": ("neck",),
    "elbow_l": ("shoulder_l",), "wrist_l": ("shoulder_l", "elbow_l"),
    "elbow_r": ("shoulder_r",), "wrist_r": ("shoulder_r", "elbow_r"),
    "knee_l": ("hip_l",), "ankle_l": ("hip_l", "knee_l"),
    "knee_r": ("hip_r",), "ankle_r": ("hip_r", "knee_r"),
}


def drag_rows(joint: int, locked: Iterable[int] = ()) -> tuple[int, ...]:
    """The pose rows a drag of ``joint`` turns: its own (see the module docstring), less any
    that would move a locked joint (the rotations of a locked joint's ancestors)."""
    held = {a for j in locked for a in ancestors(int(j))}
    return tuple(sk.JOINT_INDEX[n] for n in _DRAG_ROWS[sk.JOINT_NAMES[joint]] if sk.JOINT_INDEX[n] not in held)


def moves_figure(joint: int) -> bool:
    """Whether dragging ``joint`` moves the whole figure (the pelvis, the chest, the hips)."""
    return not _DRAG_ROWS[sk.JOINT_NAMES[joint]]


def held_rows(locked: Iterable[int]) -> torch.Tensor:
    """``(16, 3)`` bool: the angles a fit holds so that the locked joints keep their place
    relative to the pelvis (their ancestors' rotations, the root's orientation included)."""
    mask = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.bool)
    for j in locked:
        for a in ancestors(int(j)):
            mask[a] = True
    return mask


def drag_joint(project: Callable[[torch.Tensor], torch.Tensor], pose: torch.Tensor, joint: int,
               target_px, locked: Iterable[int] = (), iterations: int = 12, stay: float = 0.05,
               tol_px: float = 0.05) -> torch.Tensor:
    """The pose ``(16, 3)`` with ``joint``'s projection moved to ``target_px`` (as near as its
    chain and limits allow).

    Args:
        project: poses ``(B, 16, 3)`` -> canvas joints ``(B, 16, 2)`` (differentiable).
        pose: the pose before this drag step (Euler angles, the fit's parametrisation).
        joint: the joint index; it must not be one that moves the figure (:func:`moves_figure`).
        target_px: ``(2,)`` canvas pixels.
        locked: joints that must not move.
        iterations: Gauss-Newton steps at most; stay: the pull towards ``pose``, per
            radian, in pixels; tol_px: stop once this close.

    Raises:
        SketchfitError: the joint moves the whole figure, or every rotation that could move it
            would move a locked joint.
    """
    if moves_figure(joint):
        raise SketchfitError(f"dragging the {sk.JOINT_NAMES[joint]} moves the whole figure, not a pose")
    rows = drag_rows(joint, locked)
    if not rows:
        raise SketchfitError(f"the {sk.JOINT_NAMES[joint]} cannot move: the joints it hangs from are locked")
    x0 = pose.detach().double()
    lo, hi = pose_limits(x0.dtype, x0.device)
    mask = torch.zeros_like(x0, dtype=torch.bool)
    mask[list(rows)] = True
    mask &= hi > lo
    idx = mask.nonzero(as_tuple=True)
    target = torch.as_tensor(target_px, dtype=x0.dtype).reshape(2)
    q0 = x0[idx].clone()

    def place(q: torch.Tensor) -> torch.Tensor:
        return project(_put(x0, idx, q)[None])[0, joint]

    q, damping = q0.clone(), 1e-3
    for _ in range(iterations):
        p = place(q)
        r = p - target
        if float(r.norm()) <= tol_px:
            break
        jac = torch.autograd.functional.jacobian(place, q)  # (2, F)
        # minimise |r + J dq|^2 + stay^2 |q + dq - q0|^2 (+ damping): the normal equations
        a = jac.T @ jac + (stay ** 2 + damping) * torch.eye(q.numel(), dtype=q.dtype)
        b = -(jac.T @ r) - stay ** 2 * (q - q0)
        step = torch.linalg.solve(a, b)
        trial = clamp_pose(_put(x0, idx, q + step))[idx]
        if float((place(trial) - target).norm()) < float(r.norm()):
            q, damping = trial, max(damping / 3, 1e-6)
        else:
            damping *= 10
            if damping > 1e6:
                break
    return _put(x0, idx, q)


def _put(x: torch.Tensor, idx, q: torch.Tensor) -> torch.Tensor:
    out = x.clone()
    out[idx] = q
    return out
