"""Database entries as poses to refine: joint angles in the camera frame of each entry's view.

Glossary: E entries, J = 16 joints.
"""

from __future__ import annotations

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.kinematics import forward_kinematics
from ..core.pose import clamp_pose, heading, matrix_to_euler
from ..core.rotations import rotvec_to_euler
from ..render.views import camera_rotation
from .table import PoseDatabase


def entry_poses(db: PoseDatabase, entries) -> torch.Tensor:
    """Entries as poses in their views' camera frames, ``(E, 16, 3)`` float64 intrinsic XZY
    Euler angles (:mod:`sketchfit.core.pose`), within the joint limits.

    A pose's projection is its entry's stick image (heading removed, then the view's
    rotation): :meth:`~sketchfit.render.frames.CanvasFrame.project` of its joints at the
    entry's scale is the entry placed on the canvas.

    Args:
        entries: an entry index or ``(E,)`` indices.
    """
    from scipy.spatial.transform import Rotation

    e = torch.as_tensor(entries, dtype=torch.long).reshape(-1)
    rot = db.rotations_aa[db.entry_pose[e].long()].double()  # (E, 16, 3) local, root with its heading
    psi = heading(forward_kinematics(rot)).numpy()
    r_h = Rotation.from_rotvec(np.stack([np.zeros_like(psi), -psi, np.zeros_like(psi)], -1)).as_matrix()
    r_cam = camera_rotation(db.entry_yaw[e].double(), db.entry_pitch[e].double()).numpy()
    root = r_cam @ r_h @ Rotation.from_rotvec(rot[:, 0].numpy()).as_matrix()
    out = np.empty((e.shape[0], sk.NUM_JOINTS, 3))
    out[:, 0] = matrix_to_euler(root)
    out[:, 1:] = rotvec_to_euler(rot[:, 1:].numpy())
    return clamp_pose(torch.from_numpy(out))


def canonical_poses(db: PoseDatabase) -> torch.Tensor:
    """Every pose of the database as ``(Q, 16, 3)`` float64 intrinsic XZY Euler angles within the
    joint limits (row 0, the root's orientation in the world, as stored)."""
    rot = db.rotations_aa.double().numpy()
    return clamp_pose(torch.from_numpy(rotvec_to_euler(rot)))
