"""Retargeting any :class:`~sketchfit.mocap.motion.Motion` to canonical joint angles.

The map places the 16 canonical joints on the source skeleton; the source's FK gives
their world positions per frame. Canonical world rotations are then solved joint by
joint, root first, so that canonical FK (with the canonical bone lengths) points every
bone the way the source does:

* pelvis and chest (three children each): the weighted Kabsch rotation that best
  aligns their rest offsets with the source's (exact when the proportions agree);
* neck: the smallest swing from the chest's frame onto the head direction;
* shoulders and hips: the upper bone exactly, twisted so that the elbow or knee
  hinge axis is normal to the limb's plane, bending the anatomical way (a reverse
  bend is kept only as a small hyperextension); the hinge angle then reaches the
  wrist or ankle exactly;
* leaves (head, wrists, ankles) carry no rotation.

The only error left is where the source bends between joints the canonical skeleton
treats as one rigid piece (the lumbar spine, the clavicles); the report of
:func:`bone_direction_errors_deg` measures it.

Glossary: T frames, J canonical joints (16).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from ..core import skeleton as sk
from ..core.kinematics import forward_kinematics
from ..core.rotations import kabsch, normalize, swing
from .jointmap import JointMap, builtin_map_for
from .motion import Motion

_Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
# weights of the children (spine, left, right) in the pelvis and chest fits; equal
# weights gave the smallest worst-case bone error on the CMU and endorphin clips
_SPINE_WEIGHTS = np.array([1.0, 1.0, 1.0])
HYPEREXTENSION_MAX_DEG = 10.0  # matches the hinge limits of the skeleton
_J = sk.JOINT_INDEX


@dataclass(frozen=True, eq=False)
class CanonicalMotion:
    """A clip on the canonical skeleton.

    Attributes:
        name: clip name.
        fps: frames per second.
        local_rotations_aa: ``(T, 16, 3)`` axis-angle local rotations (row 0 the root orientation).
        root_translation_m: ``(T, 3)`` pelvis position in the world.
        source_joints_m: ``(T, 16, 3)`` where the map put the canonical joints on the source.
        map_name: the joint map used.
        source_path: the file the motion came from.
        source_format: its format.
    """

    name: str
    fps: float
    local_rotations_aa: np.ndarray
    root_translation_m: np.ndarray
    source_joints_m: np.ndarray
    map_name: str
    source_path: str | None = None
    source_format: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.local_rotations_aa.shape[0])

    def joint_positions(self, frames: slice | np.ndarray | None = None, *, with_root: bool = True) -> np.ndarray:
        """Canonical FK, ``(T, 16, 3)`` metres (float64)."""
        sel = slice(None) if frames is None else frames
        rot = torch.from_numpy(np.ascontiguousarray(self.local_rotations_aa[sel]))
        root = torch.from_numpy(np.ascontiguousarray(self.root_translation_m[sel])) if with_root else None
        return forward_kinematics(rot, root_translation=root).numpy()


def _hinge_chain(
    g_parent: np.ndarray, upper: np.ndarray, middle: np.ndarray, end: np.ndarray,
    off_mid: np.ndarray, flexion_sign: float,
) -> tuple[np.ndarray, np.ndarray]:
    """World rotations of a ball joint and the x-axis hinge below it.

    Args:
        g_parent: ``(T, 3, 3)`` world rotation of the limb's parent (chest or pelvis).
        upper, middle, end: ``(T, 3)`` source positions (shoulder, elbow, wrist).
        off_mid: ``(3,)`` canonical offset of the middle joint (perpendicular to x).
        flexion_sign: +1 if the hinge flexes about +x (knee), -1 if about -x (elbow).

    Returns:
        ``(T, 3, 3)`` world rotations of the upper and middle joints.
    """
    d1 = normalize(middle - upper)
    d2 = normalize(end - middle)
    x = np.array([1.0, 0.0, 0.0])
    o = normalize(off_mid)
    # twist reference: the smallest swing of the parent frame onto the upper bone
    g_ref = swing(np.einsum("tij,j->ti", g_parent, o), d1) @ g_parent
    n_ref = np.einsum("tij,j->ti", g_ref, x)
    cross = np.cross(d1, d2)
    s = np.linalg.norm(cross, axis=-1)
    n_plane = cross / np.maximum(s, 1e-12)[:, None]
    bend = np.arctan2(s, np.sum(d1 * d2, axis=-1))
    n_anat = flexion_sign * n_plane
    reverse_closer = np.sum(-n_anat * n_ref, axis=-1) > np.sum(n_anat * n_ref, axis=-1)
    use_reverse = reverse_closer & (bend < math.radians(HYPEREXTENSION_MAX_DEG))
    n = np.where(use_reverse[:, None], -n_anat, n_anat)
    degenerate = s < 1e-9  # straight limb: no plane, keep the reference twist
    n_ref_perp = normalize(n_ref - np.sum(n_ref * d1, axis=-1, keepdims=True) * d1)
    n = np.where(degenerate[:, None], n_ref_perp, n)
    # frames: local (x, o, x*o) -> world (n, d1, n*d1)
    f_local = np.stack([x, o, np.cross(x, o)], axis=-1)
    f_world = np.stack([n, d1, np.cross(n, d1)], axis=-1)
    g_upper = f_world @ f_local.T
    theta = np.arctan2(np.sum(d2 * np.cross(n, d1), axis=-1), np.sum(d2 * d1, axis=-1))
    g_mid = g_upper @ Rotation.from_rotvec(theta[:, None] * x).as_matrix()
    return g_upper, g_mid


def solve_world_rotations(targets: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """Canonical world rotations whose FK points every bone along ``targets``.

    Args:
        targets: ``(T, 16, 3)`` joint positions to follow.
        offsets: ``(16, 3)`` canonical rest offsets (default the canonical skeleton's).

    Returns:
        ``(T, 16, 3, 3)`` world rotations.
    """
    off = np.asarray(sk.REST_OFFSETS_M if offsets is None else offsets, dtype=np.float64)
    t = targets.shape[0]
    g = np.empty((t, sk.NUM_JOINTS, 3, 3))
    p = targets

    def fit3(joint: str, kids: tuple[str, str, str]) -> np.ndarray:
        src = normalize(np.stack([off[_J[k]] for k in kids]))
        dst = normalize(np.stack([p[:, _J[k]] - p[:, _J[joint]] for k in kids], axis=1))
        return kabsch(np.broadcast_to(src, dst.shape), dst, _SPINE_WEIGHTS)

    g[:, _J["pelvis"]] = fit3("pelvis", ("chest", "hip_l", "hip_r"))
    g[:, _J["chest"]] = fit3("chest", ("neck", "shoulder_l", "shoulder_r"))
    gc = g[:, _J["chest"]]
    head_now = np.einsum("tij,j->ti", gc, off[_J["head"]])
    g[:, _J["neck"]] = swing(head_now, p[:, _J["head"]] - p[:, _J["neck"]]) @ gc
    g[:, _J["head"]] = g[:, _J["neck"]]
    for side in ("l", "r"):
        for upper, mid, end, parent, sign in (
            ("shoulder", "elbow", "wrist", "chest", -1.0),
            ("hip", "knee", "ankle", "pelvis", 1.0),
        ):
            u, m, e = (_J[f"{n}_{side}"] for n in (upper, mid, end))
            gu, gm = _hinge_chain(g[:, _J[parent]], p[:, u], p[:, m], p[:, e], off[m], sign)
            g[:, u], g[:, m], g[:, e] = gu, gm, gm
    return g


def world_to_local(g: np.ndarray) -> np.ndarray:
    """``(T, 16, 3, 3)`` world rotations to local axis-angle ``(T, 16, 3)``."""
    local = np.empty_like(g)
    local[:, 0] = g[:, 0]
    par = np.array(sk.PARENTS[1:])
    local[:, 1:] = np.swapaxes(g[:, par], -1, -2) @ g[:, 1:]
    return Rotation.from_matrix(local.reshape(-1, 3, 3)).as_rotvec().reshape(g.shape[0], sk.NUM_JOINTS, 3)


def mapped_positions(motion: Motion, joint_map: JointMap) -> np.ndarray:
    """Where the map puts the canonical joints on the source, ``(T, 16, 3)``, y up."""
    idx = joint_map.resolve(motion.skeleton)
    pos = motion.joint_positions()
    out = np.stack([pos[:, list(i)].mean(axis=1) for i in idx], axis=1)
    if joint_map.up == "z":
        out = out @ _Z_UP_TO_Y_UP.T
    return out


def retarget(motion: Motion, joint_map: JointMap | None = None) -> CanonicalMotion:
    """Retarget a motion to the canonical skeleton.

    Args:
        motion: any clip.
        joint_map: the map to use; default the built-in map that fits its skeleton.

    Raises:
        JointMapError: no map fits, or the given one lacks joints (the message lists them).
    """
    jm = joint_map or builtin_map_for(motion.skeleton)
    targets = mapped_positions(motion, jm)
    g = solve_world_rotations(targets)
    return CanonicalMotion(
        name=motion.name, fps=motion.fps, local_rotations_aa=world_to_local(g),
        root_translation_m=targets[:, 0].copy(), source_joints_m=targets, map_name=jm.name,
        source_path=motion.path, source_format=motion.source_format,
    )


def bone_direction_errors_deg(joints: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Angle between each canonical bone in two sets of joints, degrees.

    Args:
        joints, reference: ``(T, 16, 3)``.

    Returns:
        ``(T, 15)`` angles for the bones of :func:`sketchfit.core.skeleton.bones`.
    """
    par = np.array([p for p, _ in sk.bones()])
    chi = np.array([c for _, c in sk.bones()])
    a = normalize(joints[:, chi] - joints[:, par])
    b = normalize(reference[:, chi] - reference[:, par])
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1)))


def retarget_report(cm: CanonicalMotion) -> dict[str, float]:
    """Mean and max bone-direction error of a retargeted clip against its source, degrees."""
    err = bone_direction_errors_deg(cm.joint_positions(), cm.source_joints_m)
    return {"mean_deg": float(err.mean()), "max_deg": float(err.max()),
            "per_bone_mean_deg": err.mean(axis=0).tolist(), "per_bone_max_deg": err.max(axis=0).tolist()}
