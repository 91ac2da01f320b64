"""Poses of the canonical skeleton: facing, joint limits and the conversions between the
parametrisations (axis-angle local rotations, intrinsic XZY Euler angles).

A pose in refinement is ``(16, 3)`` intrinsic XZY Euler angles in radians, indexed by
axis (the joint-limit parametrisation of :mod:`sketchfit.core.skeleton`); row 0 is the
root orientation.

Glossary: B poses, J joints.
"""

from __future__ import annotations

import numpy as np
import torch

from . import skeleton as sk
from .rotations import euler_to_matrix


def heading(joints: torch.Tensor) -> torch.Tensor:
    """Facing angle about +y of each pose, ``(B,)`` radians; 0 when it faces +z.

    The facing is the pelvis' forward axis ``left x up`` (left: the hip line; up: pelvis
    to chest), flattened onto the floor. When that axis is nearly vertical (lying face
    down or up) the hip line turned a quarter turn takes over, so the heading is defined
    for every pose, cartwheels and rolls included.
    """
    left = joints[:, sk.JOINT_INDEX["hip_l"]] - joints[:, sk.JOINT_INDEX["hip_r"]]
    up = joints[:, sk.JOINT_INDEX["chest"]] - joints[:, sk.JOINT_INDEX["pelvis"]]
    left = left / left.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    up = up / up.norm(dim=-1, keepdim=True).clamp_min(1e-9)
    fwd = torch.linalg.cross(left, up, dim=-1)
    flat = torch.stack([fwd[:, 0], fwd[:, 2]], -1)  # (x, z) on the floor
    from_hips = torch.stack([-left[:, 2], left[:, 0]], -1)  # the hip line turned a quarter turn
    w = (flat.norm(dim=-1, keepdim=True) / 0.3).clamp(max=1.0)  # trust the forward axis unless vertical
    h = w * flat + (1 - w) * from_hips
    return torch.atan2(h[:, 0], h[:, 1])


def remove_heading(joints: torch.Tensor) -> torch.Tensor:
    """Move the pelvis to the origin and turn each pose about y to face +z (see :func:`heading`).

    Args:
        joints: ``(B, 16, 3)`` world positions.

    Returns:
        ``(B, 16, 3)``.
    """
    rel = joints - joints[:, :1]
    psi = heading(joints)
    c, s = torch.cos(-psi)[:, None], torch.sin(-psi)[:, None]
    x = c * rel[..., 0] + s * rel[..., 2]
    z = -s * rel[..., 0] + c * rel[..., 2]
    return torch.stack([x, rel[..., 1], z], dim=-1)


def pose_limits(dtype: torch.dtype = torch.float64,
                device: torch.device | str | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Lower and upper bounds of a pose ``(16, 3)`` each, radians (the root is free)."""
    lim = sk.limits_tensor(dtype, device)
    return lim[..., 0], lim[..., 1]


def clamp_pose(x: torch.Tensor) -> torch.Tensor:
    lo, hi = pose_limits(x.dtype, x.device)
    return torch.maximum(torch.minimum(x, hi), lo)


def matrix_to_euler(m: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(*, 3, 3)`` -> intrinsic XZY Euler angles ``(*, 3)`` radians, indexed by axis."""
    import warnings

    from scipy.spatial.transform import Rotation

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        seq = Rotation.from_matrix(m).as_euler(sk.EULER_ORDER)
    return seq[..., [sk.EULER_ORDER.index(a) for a in "XYZ"]]


def local_rotvecs(x: torch.Tensor) -> np.ndarray:
    """Pose ``(16, 3)`` Euler -> ``(16, 3)`` axis-angle local rotations (row 0: root, camera frame)."""
    from scipy.spatial.transform import Rotation

    m = euler_to_matrix(x.detach().double(), sk.EULER_ORDER).numpy()
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec().reshape(sk.NUM_JOINTS, 3)
