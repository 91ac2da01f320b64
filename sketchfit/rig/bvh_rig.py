"""A posed rig written as BVH in the rig's own terms.

The hierarchy is the rig's: its joint names, its offsets in its file unit, each joint's
channels in its file's order, its End Sites with their offsets. The one frame of motion
is the pose: every rotation as Euler angles in that joint's channel order (``Zrotation
Xrotation Yrotation`` means ``R = Rz @ Rx @ Ry``, degrees), position channels holding the
joint's translation (the root's where the rig file's first frame put it). Reading the
file back (this package's reader, bvhio, Blender) gives the posed rig.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import RigError
from ..formats.atomic import write_atomic
from .model import Rig


def _num(v: float) -> str:
    return format(float(v), ".10g")


def rig_bvh_text(rig: Rig, local_rotations: np.ndarray, fps: float = 30.0) -> str:
    """The BVH text of one pose of a rig (``(J, 3, 3)`` local rotations)."""
    if len(rig.channels) != rig.num_joints:
        raise RigError(f"rig {rig.name!r} has no BVH channels to write")
    rot = np.asarray(local_rotations, dtype=np.float64)
    off = np.asarray(rig.skeleton.offsets_m) / rig.unit_m
    place = off.copy()  # what position channels hold: the offset, the root's where the rig stands
    if rig.root_position_m is not None:
        place[0] = np.asarray(rig.root_position_m) / rig.unit_m
    kids = rig.children()
    lines = ["HIERARCHY"]
    values: list[float] = []

    def emit(j: int, depth: int) -> None:
        pad = "\t" * depth
        name = rig.joint_names[j]
        if rig.is_end_site(j):
            lines.extend([f"{pad}End Site", f"{pad}{{", f"{pad}\tOFFSET {' '.join(map(_num, off[j]))}", f"{pad}}}"])
            return
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {name}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}\tOFFSET {' '.join(map(_num, off[j]))}")
        chans = rig.channels[j]
        lines.append(f"{pad}\tCHANNELS {len(chans)} {' '.join(chans)}".rstrip())
        axes = "".join(c[0] for c in chans if c.endswith("rotation"))
        euler = dict(zip(axes, Rotation.from_matrix(rot[j]).as_euler(axes, degrees=True))) if len(axes) == 3 else {}
        for c in chans:
            values.append(euler.get(c[0], 0.0) if c.endswith("rotation") else place[j]["XYZ".index(c[0])])
        for k in kids[j]:
            emit(k, depth + 1)
        lines.append(f"{pad}}}")

    emit(0, 0)
    lines += ["MOTION", "Frames: 1", f"Frame Time: {1.0 / fps:.8f}", " ".join(f"{v:.6f}" for v in values)]
    return "\n".join(lines) + "\n"


def write_rig_bvh(path: str | Path, rig: Rig, local_rotations: np.ndarray) -> Path:
    """Write a posed rig as BVH (:func:`rig_bvh_text`), atomically."""
    return write_atomic(path, rig_bvh_text(rig, local_rotations))
