"""The one type every mocap reader returns: :class:`Motion`.

A motion is a source skeleton (any tree, offsets in metres) and, per frame, the local
rotation and local translation of every joint. Readers convert lengths to metres and
angles to matrices; nothing else about the source's conventions survives, so
retargeting and FK never need to know which format a clip came from.

Glossary: T frames, J joints of the source skeleton.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from ..core.kinematics import forward_kinematics_matrices
from ..core.skeleton import Skeleton
from ..errors import MotionFormatError

#: candidate lengths of one source unit, metres, tried when a file does not say
UNIT_CANDIDATES_M: dict[str, float] = {
    "m": 1.0,
    "cm": 0.01,
    "mm": 0.001,
    "inch": 0.0254,
    "cmu": 0.0254 / 0.45,  # CMU's ASF/BVH unit: inches times 0.45
    "dm": 0.1,
}
TYPICAL_HEIGHT_M = 1.7


def infer_unit_m(height_units: float, extra_candidates: dict[str, float] | None = None) -> tuple[float, str]:
    """Pick the unit that makes a skeleton's rest height closest to a person's.

    Args:
        height_units: rest-pose height (or largest extent) in file units.
        extra_candidates: more named candidates (e.g. one a file declares).

    Returns:
        (metres per unit, its name).
    """
    if not math.isfinite(height_units) or height_units <= 0:
        raise ValueError(f"cannot infer units from a skeleton of height {height_units}")
    cands = dict(UNIT_CANDIDATES_M)
    cands.update(extra_candidates or {})
    name = min(cands, key=lambda k: abs(math.log(height_units * cands[k] / TYPICAL_HEIGHT_M)))
    return cands[name], name


def rest_positions(skeleton: Skeleton) -> np.ndarray:
    """Rest-pose joint positions ``(J, 3)`` (root at the origin)."""
    pos = np.zeros((skeleton.num_joints, 3))
    off = np.asarray(skeleton.offsets_m, dtype=np.float64)
    for j, p in enumerate(skeleton.parents):
        if p >= 0:
            pos[j] = pos[p] + off[j]
    return pos


@dataclass(frozen=True, eq=False)
class Motion:
    """A mocap clip on its own skeleton.

    Attributes:
        name: clip name (file stem by default).
        fps: frames per second.
        skeleton: the source skeleton; offsets in metres. End sites are joints too.
        local_rotations: ``(T, J, 3, 3)`` local rotation of every joint.
        local_translations_m: ``(T, J, 3)`` local translation of every joint from its
            parent (the rest offset unless the file animates it); the root's row is the
            root position in the world.
        source_format: the name of the reader that read it (``"bvh"``, ``"asf/amc"``,
            ``"deepmimic"`` or a plugin's: :data:`sketchfit.mocap.load.READERS`).
        path: the file read.
        unit_m: metres per length unit of the file.
        unit_name: how that unit was chosen (declared, inferred name, or given).
        info: extra facts a reader found (e.g. the ASF file, channel orders).
    """

    name: str
    fps: float
    skeleton: Skeleton
    local_rotations: np.ndarray
    local_translations_m: np.ndarray
    source_format: str
    path: str | None = None
    unit_m: float = 1.0
    unit_name: str = "m"
    info: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = self.local_rotations.shape[0] if self.local_rotations.ndim == 4 else -1
        j = self.skeleton.num_joints
        if t < 1:
            raise MotionFormatError("motion has no frames", self.path)
        if self.local_rotations.shape != (t, j, 3, 3):
            raise ValueError(f"local_rotations must be (T, {j}, 3, 3), got {self.local_rotations.shape}")
        if self.local_translations_m.shape != (t, j, 3):
            raise ValueError(f"local_translations_m must be (T, {j}, 3), got {self.local_translations_m.shape}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise MotionFormatError(f"frame rate must be a positive number, got {self.fps}", self.path)
        if not (np.isfinite(self.local_rotations).all() and np.isfinite(self.local_translations_m).all()):
            raise MotionFormatError("motion holds NaN or infinite values", self.path)

    @property
    def num_frames(self) -> int:
        return int(self.local_rotations.shape[0])

    @property
    def duration_s(self) -> float:
        return self.num_frames / self.fps

    @property
    def root_translation_m(self) -> np.ndarray:
        """``(T, 3)`` root position per frame."""
        return self.local_translations_m[:, 0]

    def joint_positions(self, frames: np.ndarray | slice | None = None) -> np.ndarray:
        """World positions of every source joint, ``(T, J, 3)`` metres (float64)."""
        sel = slice(None) if frames is None else frames
        rot = torch.from_numpy(np.ascontiguousarray(self.local_rotations[sel]))
        trans = torch.from_numpy(np.ascontiguousarray(self.local_translations_m[sel]))
        pos, _ = forward_kinematics_matrices(rot, trans, self.skeleton.parents)
        return pos.numpy()
