"""The canonical skeleton: joints, stroke parts, rest offsets, mirror table, joint limits.

This module is the one place that defines them (DESIGN.md, "Canonical skeleton" and
"The seven strokes"); everything else imports them.

Conventions
-----------
* World frame: right-handed, y up, metres. In the rest pose the character stands
  upright, faces **+z**, and its own left is **+x**; arms and legs hang straight down.
* A joint's local rotation rotates the bones from that joint to its children
  (``position[child] = position[joint] + R_world[joint] @ offset[child]``), so the
  rotations of the leaves (head, wrists, ankles) move nothing. The pelvis' rotation is
  the root orientation.
* Joint limits are intrinsic Euler angles in the order ``XZY``
  (``R = Rx(a) @ Rz(b) @ Ry(c)``, degrees), given per axis as ``(lower, upper)``:
  x is flexion/extension, z is sideways (abduction, lateral bend), y is the twist
  about a limb hanging down or a spine pointing up. Knees and elbows are one-axis
  hinges about x: knee flexion is ``+x`` (the shin swings backwards), elbow flexion
  is ``-x`` (the forearm swings forwards).

Rest offsets come from the default data, the DeepMimic humanoid of ``pybullet_data``
(``humanoid/humanoid.urdf`` at the ``globalScaling=0.25`` DeepMimic uses), turned from
that file's frame (x forward, z right) into ours by ``DEEPMIMIC_TO_CANONICAL``. The
head joint is the top of the humanoid's head sphere. A test re-derives every number
from the URDF.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from .rotations import rotvec_to_euler

JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "chest", "neck", "head",
    "shoulder_l", "elbow_l", "wrist_l", "shoulder_r", "elbow_r", "wrist_r",
    "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r",
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINT_NAMES)}

#: parent of every joint (-1 for the root); parents come before their children
PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 1, 4, 5, 1, 7, 8, 0, 10, 11, 0, 13, 14)

#: the seven strokes, in the fixed drawing order: (part name, polyline through joints)
PARTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("trunk", ("head", "neck", "chest", "pelvis")),
    ("shoulder_l", ("neck", "shoulder_l")),
    ("shoulder_r", ("neck", "shoulder_r")),
    ("arm_l", ("shoulder_l", "elbow_l", "wrist_l")),
    ("arm_r", ("shoulder_r", "elbow_r", "wrist_r")),
    ("leg_l", ("pelvis", "hip_l", "knee_l", "ankle_l")),
    ("leg_r", ("pelvis", "hip_r", "knee_r", "ankle_r")),
)
PART_NAMES: tuple[str, ...] = tuple(name for name, _ in PARTS)
NUM_PARTS = len(PARTS)

#: MIRROR[j] is the joint that j becomes when the body is mirrored left <-> right
MIRROR: tuple[int, ...] = tuple(
    JOINT_INDEX[n[:-1] + ("r" if n.endswith("_l") else "l")] if n[-2:] in ("_l", "_r") else i
    for i, n in enumerate(JOINT_NAMES)
)
PART_MIRROR: tuple[int, ...] = tuple(
    PART_NAMES.index(n[:-1] + ("r" if n.endswith("_l") else "l")) if n[-2:] in ("_l", "_r") else i
    for i, n in enumerate(PART_NAMES)
)

#: the scale DeepMimic applies to humanoid.urdf, and the turn from its frame to ours
DEEPMIMIC_SCALE = 0.25
#: rows map DeepMimic (x forward, y up, z right) to canonical (x left, y up, z forward)
DEEPMIMIC_TO_CANONICAL: tuple[tuple[float, ...], ...] = ((0.0, 0.0, -1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))

# offsets of each joint from its parent in the rest pose, metres, canonical frame
_S = DEEPMIMIC_SCALE
REST_OFFSETS_M: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),                                  # pelvis (root)
    (0.0, 0.944604 * _S, 0.0),                        # chest      <- root
    (0.0, 0.895576 * _S, 0.0),                        # neck       <- chest
    (0.0, (0.70 + 0.41) * _S, 0.0),                   # head top   <- neck (sphere centre + radius)
    (0.73244 * _S, 0.974 * _S, -0.0962 * _S),         # shoulder_l <- chest
    (0.0, -1.099152 * _S, 0.0),                       # elbow_l
    (0.0, -1.035788 * _S, 0.0),                       # wrist_l
    (-0.73244 * _S, 0.974 * _S, -0.0962 * _S),        # shoulder_r <- chest
    (0.0, -1.099152 * _S, 0.0),                       # elbow_r
    (0.0, -1.035788 * _S, 0.0),                       # wrist_r
    (0.339548 * _S, 0.0, 0.0),                        # hip_l      <- pelvis
    (0.0, -1.686184 * _S, 0.0),                       # knee_l
    (0.0, -1.63948 * _S, 0.0),                        # ankle_l
    (-0.339548 * _S, 0.0, 0.0),                       # hip_r      <- pelvis
    (0.0, -1.686184 * _S, 0.0),                       # knee_r
    (0.0, -1.63948 * _S, 0.0),                        # ankle_r
)

EULER_ORDER = "XZY"  # intrinsic: R = Rx @ Rz @ Ry
HINGE_JOINTS: tuple[str, ...] = ("elbow_l", "elbow_r", "knee_l", "knee_r")
LEAF_JOINTS: tuple[str, ...] = ("head", "wrist_l", "wrist_r", "ankle_l", "ankle_r")
_FREE = (-180.0, 180.0)
_ZERO = (0.0, 0.0)

# limits of the left side and the middle, degrees, ((x), (y), (z)); right = mirror of left.
# Wide enough for the real mocap in the default data (cartwheel, backflip, dance),
# tight where anatomy is unambiguous (hinges, no backwards knee).
_LIMITS_LEFT: dict[str, tuple[tuple[float, float], ...]] = {
    "pelvis": (_FREE, _FREE, _FREE),
    "chest": ((-60.0, 95.0), (-70.0, 70.0), (-60.0, 60.0)),
    "neck": ((-70.0, 90.0), (-90.0, 90.0), (-60.0, 60.0)),
    "head": (_ZERO, _ZERO, _ZERO),
    "shoulder_l": (_FREE, _FREE, (-60.0, 180.0)),
    "elbow_l": ((-170.0, 10.0), _ZERO, _ZERO),
    "wrist_l": (_ZERO, _ZERO, _ZERO),
    "hip_l": ((-160.0, 60.0), (-90.0, 90.0), (-50.0, 120.0)),
    "knee_l": ((-10.0, 170.0), _ZERO, _ZERO),
    "ankle_l": (_ZERO, _ZERO, _ZERO),
}


def _mirror_limits(lim: tuple[tuple[float, float], ...]) -> tuple[tuple[float, float], ...]:
    # reflecting x -> -x keeps the x angle and negates the y and z angles
    (xl, xh), (yl, yh), (zl, zh) = lim
    return ((xl, xh), (-yh, -yl), (-zh, -zl))


def _build_limits() -> tuple[tuple[tuple[float, float], ...], ...]:
    out = []
    for name in JOINT_NAMES:
        if name.endswith("_r"):
            out.append(_mirror_limits(_LIMITS_LEFT[name[:-1] + "l"]))
        else:
            out.append(_LIMITS_LEFT[name])
    return tuple(out)


#: LIMITS_DEG[j][axis] = (lower, upper), axis 0..2 = x, y, z of the XZY Euler angles
LIMITS_DEG: tuple[tuple[tuple[float, float], ...], ...] = _build_limits()


@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree: names, parents (topologically ordered) and rest offsets.

    Used for the canonical skeleton and for the source skeletons of mocap files.

    Attributes:
        joint_names: J names.
        parents: J parent indices, -1 for the root; ``parents[j] < j``.
        offsets_m: J rest offsets from the parent, metres, ``(J, 3)`` as tuples.
    """

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets_m: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        n = len(self.joint_names)
        if len(self.parents) != n or len(self.offsets_m) != n:
            raise ValueError(
                f"skeleton needs as many parents and offsets as joints: "
                f"{n} names, {len(self.parents)} parents, {len(self.offsets_m)} offsets"
            )
        if n == 0 or self.parents[0] != -1:
            raise ValueError("skeleton's first joint must be the root (parent -1)")
        for j, p in enumerate(self.parents[1:], start=1):
            if not 0 <= p < j:
                raise ValueError(f"joint {self.joint_names[j]!r} has parent {p}: parents must come first")
        if len(set(self.joint_names)) != n:
            raise ValueError("skeleton joint names must be unique")

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        return self.joint_names.index(name)

    def offsets(self, dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
        """Rest offsets as a ``(J, 3)`` tensor."""
        return torch.tensor(self.offsets_m, dtype=dtype, device=device)


def canonical_skeleton() -> Skeleton:
    """The 16-joint canonical skeleton of DESIGN.md with the default data's proportions."""
    return Skeleton(JOINT_NAMES, PARENTS, REST_OFFSETS_M)


def body_height_m(skeleton: Skeleton | None = None) -> float:
    """Height of the rest pose from the lowest to the highest joint, metres."""
    sk = skeleton or canonical_skeleton()
    pos: list[tuple[float, float, float]] = []
    for j, p in enumerate(sk.parents):
        o = sk.offsets_m[j]
        base = (0.0, 0.0, 0.0) if p < 0 else pos[p]
        pos.append((base[0] + o[0], base[1] + o[1], base[2] + o[2]))
    ys = [q[1] for q in pos]
    return max(ys) - min(ys)


def limits_tensor(dtype: torch.dtype = torch.float64, device: torch.device | str | None = None) -> torch.Tensor:
    """Joint limits in radians, ``(J, 3, 2)``: ``[j, axis, 0]`` lower and ``[j, axis, 1]`` upper."""
    return torch.tensor(LIMITS_DEG, dtype=dtype, device=device) * (math.pi / 180.0)


def limit_violations(local_rotations_aa: np.ndarray, tol_deg: float = 1e-6) -> np.ndarray:
    """Which joint angles lie outside :data:`LIMITS_DEG`.

    Args:
        local_rotations_aa: ``(T, 16, 3)`` axis-angle local rotations.

    Returns:
        ``(T, 16, 3)`` booleans per Euler axis (x, y, z).
    """
    euler = np.degrees(rotvec_to_euler(local_rotations_aa, EULER_ORDER))
    lim = np.asarray(LIMITS_DEG)
    return (euler < lim[None, :, :, 0] - tol_deg) | (euler > lim[None, :, :, 1] + tol_deg)


def part_segments() -> tuple[tuple[int, int, int], ...]:
    """Every line segment of the stick figure: ``(part index, joint a, joint b)``.

    The seven parts' polylines, broken into their 15 segments, in part order.
    """
    segs = []
    for k, (_, chain) in enumerate(PARTS):
        for a, b in zip(chain[:-1], chain[1:]):
            segs.append((k, JOINT_INDEX[a], JOINT_INDEX[b]))
    return tuple(segs)


def bones() -> tuple[tuple[int, int], ...]:
    """The 15 (parent, child) bones of the canonical tree."""
    return tuple((p, j) for j, p in enumerate(PARENTS) if p >= 0)
