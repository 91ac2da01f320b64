"""Differentiable, batched forward kinematics in torch.

The joint tree is compiled once into depth levels; each level's joints are posed in
one batched matmul from the level above, so a 16-joint skeleton takes five steps,
whatever the batch size. Everything is a pure function of its tensors: dtype and
device follow the inputs, and gradients reach rotations, offsets, bone scales and
the root translation.

Glossary: B batch, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from . import skeleton as sk
from .rotations import euler_to_matrix


@dataclass(frozen=True)
class KinematicTree:
    """A tree compiled into depth levels.

    Attributes:
        parents: J parent indices.
        levels: per depth >= 1, the joints at that depth.
        level_parents: per depth >= 1, each joint's parent as an index into the level above.
        order: all joints, level by level (level 0 first).
        inverse_order: ``inverse_order[j]`` is the position of joint j in ``order``.
    """

    parents: tuple[int, ...]
    levels: tuple[tuple[int, ...], ...]
    level_parents: tuple[tuple[int, ...], ...]
    order: tuple[int, ...]
    inverse_order: tuple[int, ...]


@lru_cache(maxsize=64)
def compile_tree(parents: tuple[int, ...]) -> KinematicTree:
    """Group the joints of a parent table by depth (cached per table)."""
    if not parents or parents[0] != -1:
        raise ValueError("parents[0] must be -1 (the root comes first)")
    depth = [0] * len(parents)
    for j, p in enumerate(parents[1:], start=1):
        if not 0 <= p < j:
            raise ValueError(f"parent of joint {j} is {p}: parents must come before their children")
        depth[j] = depth[p] + 1
    by_depth: list[list[int]] = [[] for _ in range(max(depth) + 1)]
    for j, d in enumerate(depth):
        by_depth[d].append(j)
    levels, level_parents = [], []
    for d in range(1, len(by_depth)):
        above = by_depth[d - 1]
        levels.append(tuple(by_depth[d]))
        level_parents.append(tuple(above.index(parents[j]) for j in by_depth[d]))
    order = tuple(j for lvl in by_depth for j in lvl)
    inverse = [0] * len(parents)
    for pos, j in enumerate(order):
        inverse[j] = pos
    return KinematicTree(tuple(parents), tuple(levels), tuple(level_parents), order, tuple(inverse))


def forward_kinematics_matrices(
    local_rotations: torch.Tensor,
    local_translations: torch.Tensor,
    parents: tuple[int, ...],
    root_rotation: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Global joint positions and rotations of any tree.

    ``R_world[j] = R_world[parent] @ R_local[j]`` and
    ``p[j] = p[parent] + R_world[parent] @ t[j]``; the root sits at ``t[root]``.

    Args:
        local_rotations: ``(B, J, 3, 3)``.
        local_translations: ``(J, 3)`` or ``(B, J, 3)`` offsets from the parent
            (the root's entry is its position).
        parents: J parent indices, parents first.
        root_rotation: optional ``(B, 3, 3)`` applied before the root's own rotation.

    Returns:
        positions ``(B, J, 3)`` and world rotations ``(B, J, 3, 3)``.
    """
    if local_rotations.dim() != 4 or local_rotations.shape[-2:] != (3, 3):
        raise ValueError(f"local_rotations must be (B, J, 3, 3), got {tuple(local_rotations.shape)}")
    b, j = local_rotations.shape[:2]
    if j != len(parents):
        raise ValueError(f"{j} rotations for a tree of {len(parents)} joints")
    if local_translations.shape[-2:] != (j, 3) or local_translations.dim() not in (2, 3):
        raise ValueError(f"local_translations must be (J, 3) or (B, J, 3) with J={j}, got {tuple(local_translations.shape)}")
    t = local_translations.expand(b, j, 3)
    tree = compile_tree(tuple(parents))
    dev = local_rotations.device

    rot0 = local_rotations[:, 0]
    if root_rotation is not None:
        rot0 = root_rotation @ rot0
    rots = [rot0.unsqueeze(1)]
    poss = [t[:, :1]]
    for lvl, lpar in zip(tree.levels, tree.level_parents):
        idx = torch.tensor(lvl, device=dev)
        pidx = torch.tensor(lpar, device=dev)
        prot = rots[-1].index_select(1, pidx)  # (B, n, 3, 3)
        ppos = poss[-1].index_select(1, pidx)  # (B, n, 3)
        rots.append(prot @ local_rotations.index_select(1, idx))
        poss.append(ppos + (prot @ t.index_select(1, idx).unsqueeze(-1)).squeeze(-1))
    inv = torch.tensor(tree.inverse_order, device=dev)
    positions = torch.cat(poss, dim=1).index_select(1, inv)
    world_rots = torch.cat(rots, dim=1).index_select(1, inv)
    return positions, world_rots


def _canonical_translations(
    like: torch.Tensor,
    offsets: torch.Tensor | None,
    bone_scale: torch.Tensor | None,
    root_translation: torch.Tensor | None,
) -> torch.Tensor:
    b = like.shape[0]
    if offsets is None:
        offsets = torch.tensor(sk.REST_OFFSETS_M, dtype=like.dtype, device=like.device)
    t = offsets.expand(b, sk.NUM_JOINTS, 3) if offsets.dim() == 2 else offsets
    if t.shape != (b, sk.NUM_JOINTS, 3):
        raise ValueError(f"offsets must be ({sk.NUM_JOINTS}, 3) or (B, {sk.NUM_JOINTS}, 3), got {tuple(offsets.shape)}")
    if bone_scale is not None:
        if bone_scale.dim() == 1:
            bone_scale = bone_scale[:, None]
        if bone_scale.shape not in ((b, 1), (b, sk.NUM_JOINTS)):
            raise ValueError(f"bone_scale must be (B,), (B, 1) or (B, J), got {tuple(bone_scale.shape)}")
        t = t * bone_scale[..., None]
    if root_translation is not None:
        if root_translation.shape != (b, 3):
            raise ValueError(f"root_translation must be (B, 3), got {tuple(root_translation.shape)}")
        t = torch.cat([root_translation[:, None] + t[:, :1], t[:, 1:]], dim=1)
    return t


def _check_batch(x: torch.Tensor, name: str) -> None:
    if x.dim() != 3 or x.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"{name} must be (B, {sk.NUM_JOINTS}, 3), got {tuple(x.shape)}")


def forward_kinematics(
    local_rotations_aa: torch.Tensor,
    root_orientation_aa: torch.Tensor | None = None,
    *,
    offsets: torch.Tensor | None = None,
    bone_scale: torch.Tensor | None = None,
    root_translation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Canonical skeleton FK from axis-angle rotations.

    Args:
        local_rotations_aa: ``(B, 16, 3)`` axis-angle (radians) local rotations; row 0
            (pelvis) is the root orientation in the world.
        root_orientation_aa: optional ``(B, 3)`` applied before row 0, for callers that
            keep the root orientation apart (then row 0 is usually zero).
        offsets: ``(16, 3)`` or ``(B, 16, 3)`` rest offsets; default the canonical ones.
        bone_scale: optional ``(B,)``, ``(B, 1)`` or ``(B, 16)`` scale of each joint's offset.
        root_translation: optional ``(B, 3)`` pelvis position; default the origin.

    Returns:
        ``(B, 16, 3)`` world joint positions, metres.
    """
    _check_batch(local_rotations_aa, "local_rotations_aa")
    rot = axis_angle_to_rotation_matrix(local_rotations_aa)
    root = None
    if root_orientation_aa is not None:
        if root_orientation_aa.shape != (local_rotations_aa.shape[0], 3):
            raise ValueError(f"root_orientation_aa must be (B, 3), got {tuple(root_orientation_aa.shape)}")
        root = axis_angle_to_rotation_matrix(root_orientation_aa)
    t = _canonical_translations(local_rotations_aa, offsets, bone_scale, root_translation)
    return forward_kinematics_matrices(rot, t, sk.PARENTS, root)[0]


def forward_kinematics_euler(
    euler_xzy: torch.Tensor,
    *,
    order: str = sk.EULER_ORDER,
    offsets: torch.Tensor | None = None,
    bone_scale: torch.Tensor | None = None,
    root_translation: torch.Tensor | None = None,
) -> torch.Tensor:
    """Canonical skeleton FK from intrinsic Euler angles (the joint-limit parametrisation).

    Args:
        euler_xzy: ``(B, 16, 3)`` radians, indexed by axis (x, y, z) and composed in ``order``
            (default the skeleton's intrinsic XZY); row 0 is the root orientation.

    Returns:
        ``(B, 16, 3)`` world joint positions, metres.
    """
    _check_batch(euler_xzy, "euler_xzy")
    rot = euler_to_matrix(euler_xzy, order)
    t = _canonical_translations(euler_xzy, offsets, bone_scale, root_translation)
    return forward_kinematics_matrices(rot, t, sk.PARENTS)[0]


def bone_directions(joints: torch.Tensor) -> torch.Tensor:
    """Unit bone directions ``(..., 15, 3)`` of joints ``(..., 16, 3)``."""
    par = [p for p, _ in sk.bones()]
    chi = [c for _, c in sk.bones()]
    d = joints[..., chi, :] - joints[..., par, :]
    return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-9)
