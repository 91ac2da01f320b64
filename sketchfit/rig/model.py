"""A user's character rig: any joint tree with its own rest pose, axes and units.

A :class:`Rig` is read from a BVH file (its hierarchy, names, offsets, channel orders and
End Sites), from a glTF/GLB skin (:mod:`sketchfit.rig.gltf_rig`), or from any mocap file a
registered reader takes (an ASF skeleton, say, which is then written out as BVH). It keeps
what writing the pose back in the rig's own terms needs, and nothing is assumed about its
conventions: the rest pose may be a T-pose or an A-pose, the bones may be rolled (glTF
rest rotations), the file may be Z-up or Y-up, in centimetres or metres.

Conventions: ``rest_rotations[j]`` and ``offsets_m[j]`` are joint ``j``'s rest rotation and
translation relative to its parent, the translation in metres (a glTF ancestor's uniform
scale already applied); ``base_rotation`` / ``base_translation_m`` place the root's parent
(a glTF armature node; identity for BVH) in the file's world. A pose is ``(J, 3, 3)``
local rotations replacing the rest rotations; translations never change.

Glossary: J joints of the rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.skeleton import Skeleton

#: channels written for joints of a rig whose source file has none (an ASF skeleton)
DEFAULT_ROOT_CHANNELS = ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
DEFAULT_CHANNELS = ("Zrotation", "Xrotation", "Yrotation")


@dataclass(frozen=True, eq=False)
class Rig:
    """A character's skeleton in its own conventions.

    Attributes:
        name: the rig's name (file stem).
        skeleton: names, parents and rest translations (metres) of the joints.
        rest_rotations: ``(J, 3, 3)`` rest local rotations (identity for BVH).
        source_format: ``"bvh"`` or ``"gltf"`` (what :func:`sketchfit.rig.write_posed` writes);
            a rig read from another mocap format is written as BVH.
        path: the file read.
        unit_m: metres per length unit of the file (BVH offsets are written back in it).
        channels: per joint, its BVH channel names in file order (``()`` for End Sites).
        end_sites: per joint, whether it is a BVH End Site (no channels, no rotation).
        base_rotation: ``(3, 3)`` world rotation of the root's parent node.
        base_translation_m: ``(3,)`` its world position.
        gltf_nodes: per joint, its node index in the glTF file.
        root_position_m: ``(3,)`` where the root stands (a BVH's first frame puts it there,
            replacing its offset); default its offset.
    """

    name: str
    skeleton: Skeleton
    rest_rotations: np.ndarray
    source_format: str
    path: str | None = None
    unit_m: float = 1.0
    channels: tuple[tuple[str, ...], ...] = ()
    end_sites: tuple[bool, ...] = ()
    base_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    base_translation_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gltf_nodes: tuple[int, ...] = ()
    root_position_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        j = self.skeleton.num_joints
        if self.rest_rotations.shape != (j, 3, 3):
            raise ValueError(f"rest_rotations must be ({j}, 3, 3), got {self.rest_rotations.shape}")
        if self.end_sites and len(self.end_sites) != j:
            raise ValueError("end_sites needs one flag per joint")

    @property
    def num_joints(self) -> int:
        return self.skeleton.num_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.skeleton.joint_names

    @property
    def parents(self) -> tuple[int, ...]:
        return self.skeleton.parents

    def is_end_site(self, j: int) -> bool:
        return bool(self.end_sites and self.end_sites[j])

    def rotatable(self, j: int) -> bool:
        """Whether the file can store a rotation for joint ``j`` (BVH: three rotation channels)."""
        if self.is_end_site(j):
            return False
        if self.source_format == "bvh" and self.channels:
            return sum(c.endswith("rotation") for c in self.channels[j]) == 3
        return True

    def world(self, local_rotations: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Forward kinematics in the file's world frame.

        Args:
            local_rotations: ``(J, 3, 3)``; default the rest rotations.

        Returns:
            positions ``(J, 3)`` metres and world rotations ``(J, 3, 3)``.
        """
        rot = self.rest_rotations if local_rotations is None else np.asarray(local_rotations, np.float64)
        off = np.asarray(self.skeleton.offsets_m, dtype=np.float64)
        if self.root_position_m is not None:
            off = off.copy()
            off[0] = self.root_position_m
        # a loop in numpy, not core.kinematics' batched torch FK: the pose solver calls this after
        # every turn of one joint (some hundred times a pose), where torch's per-call cost tripled the time
        pos = np.empty((self.num_joints, 3))
        g = np.empty((self.num_joints, 3, 3))
        for j, p in enumerate(self.parents):
            if p < 0:
                g[j] = self.base_rotation @ rot[j]
                pos[j] = self.base_translation_m + self.base_rotation @ off[j]
            else:
                g[j] = g[p] @ rot[j]
                pos[j] = pos[p] + g[p] @ off[j]
        return pos, g

    def children(self) -> list[list[int]]:
        kids: list[list[int]] = [[] for _ in range(self.num_joints)]
        for j, p in enumerate(self.parents):
            if p >= 0:
                kids[p].append(j)
        return kids


def rig_from_motion(motion, name: str | None = None) -> Rig:
    """The rig of a mocap clip's skeleton: its rest pose is the skeleton's offsets.

    A BVH keeps its channels and End Sites; the root keeps its first frame's position (where
    the file puts the character), every other joint its offset. Other formats get
    :data:`DEFAULT_CHANNELS`, and leaves named ``<parent>_end`` become End Sites.
    """
    skel = motion.skeleton
    info = motion.info or {}
    names = skel.joint_names
    kids = [0] * len(names)
    for p in skel.parents[1:]:
        kids[p] += 1
    if motion.source_format == "bvh" and "channels" in info:
        ends = set(info.get("end_sites", ()))
        end_sites = tuple(n in ends for n in names)
        channels = tuple(tuple(info["channels"][n]) for n in names)
    else:
        end_sites = tuple(kids[j] == 0 and j > 0 and n == names[skel.parents[j]] + "_end"
                          for j, n in enumerate(names))
        channels = tuple(() if e else (DEFAULT_ROOT_CHANNELS if j == 0 else DEFAULT_CHANNELS)
                         for j, e in enumerate(end_sites))
    return Rig(
        name=name or motion.name, skeleton=skel, root_position_m=np.array(motion.local_translations_m[0, 0]),
        rest_rotations=np.broadcast_to(np.eye(3), (len(names), 3, 3)).copy(), source_format="bvh",
        path=motion.path, unit_m=motion.unit_m, channels=channels, end_sites=end_sites,
    )
