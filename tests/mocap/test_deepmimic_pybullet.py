"""Canonical FK of the DeepMimic humanoid agrees with pybullet itself on real frames."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.mocap.deepmimic import FRAME_LAYOUT, default_clip_paths, pybullet_data_dir, read_deepmimic
from sketchfit.mocap.retarget import retarget

pybullet = pytest.importorskip("pybullet")

# canonical joint <- (pybullet link, point in that link's frame)
_HEAD_TOP = (0.0, (0.70 + 0.41) * 0.25, 0.0)
LINKS = {
    "chest": "chest", "neck": "neck", "shoulder_l": "left_shoulder", "elbow_l": "left_elbow",
    "wrist_l": "left_wrist", "shoulder_r": "right_shoulder", "elbow_r": "right_elbow",
    "wrist_r": "right_wrist", "hip_l": "left_hip", "knee_l": "left_knee", "ankle_l": "left_ankle",
    "hip_r": "right_hip", "knee_r": "right_knee", "ankle_r": "right_ankle",
}
DM_TO_CANON = {
    "root": "pelvis", "chest": "chest", "neck": "neck", "right_hip": "hip_r", "right_knee": "knee_r",
    "right_ankle": "ankle_r", "right_shoulder": "shoulder_r", "right_elbow": "elbow_r",
    "left_hip": "hip_l", "left_knee": "knee_l", "left_ankle": "ankle_l",
    "left_shoulder": "shoulder_l", "left_elbow": "elbow_l",
}


def canonical_rotations(raw: np.ndarray) -> np.ndarray:
    """DeepMimic frames (T, 44) -> canonical axis-angle (T, 16, 3), turned into our frame."""
    c = np.array(sk.DEEPMIMIC_TO_CANONICAL)
    out = np.zeros((raw.shape[0], 16, 3))
    col = 4
    for node, kind, width in FRAME_LAYOUT:
        v = raw[:, col:col + width]
        col += width
        if kind == "quat":
            r = Rotation.from_quat(v, scalar_first=True).as_matrix()
        else:
            r = Rotation.from_rotvec(v * [0.0, 0.0, 1.0]).as_matrix()
        out[:, sk.JOINT_INDEX[DM_TO_CANON[node]]] = Rotation.from_matrix(c @ r @ c.T).as_rotvec()
    return out


@pytest.fixture(scope="module")
def sim():
    cid = pybullet.connect(pybullet.DIRECT)
    body = pybullet.loadURDF(str(pybullet_data_dir() / "humanoid" / "humanoid.urdf"),
                             globalScaling=0.25, useFixedBase=True, physicsClientId=cid)
    names = {pybullet.getJointInfo(body, j, physicsClientId=cid)[12].decode(): j
             for j in range(pybullet.getNumJoints(body, physicsClientId=cid))}
    yield cid, body, names
    pybullet.disconnect(cid)


def pybullet_joints(sim, frame: np.ndarray) -> np.ndarray:
    """Set one DeepMimic frame in pybullet, return canonical joints (16, 3) in pybullet's world.

    Quaternions are normalised first: a few clips (backflip, roll) store some of norm
    0.81-1.06, which pybullet would apply as a scaled, non-rigid transform.
    """
    cid, body, names = sim

    def wxyz(q: np.ndarray) -> list[float]:  # pybullet wants x, y, z, w
        q = q / np.linalg.norm(q)
        return [q[1], q[2], q[3], q[0]]

    pybullet.resetBasePositionAndOrientation(body, frame[1:4].tolist(), wxyz(frame[4:8]), physicsClientId=cid)
    col = 8
    for node, kind, width in FRAME_LAYOUT[1:]:
        v = frame[col:col + width]
        col += width
        target = wxyz(v) if kind == "quat" else [float(v[0])]
        pybullet.resetJointStateMultiDof(body, names[node], target, physicsClientId=cid)
    out = np.zeros((16, 3))
    out[0] = frame[1:4]  # the root link sits on the base
    for canon, link in list(LINKS.items()) + [("head", "neck")]:
        st = pybullet.getLinkState(body, names[link], computeForwardKinematics=True, physicsClientId=cid)
        pos, orn = np.array(st[4]), st[5]
        if canon == "head":
            rot = np.array(pybullet.getMatrixFromQuaternion(orn)).reshape(3, 3)
            pos = pos + rot @ np.array(_HEAD_TOP)
        out[sk.JOINT_INDEX[canon]] = pos
    return out


@pytest.mark.parametrize("path", default_clip_paths(), ids=lambda p: p.stem)
def test_fk_matches_pybullet(sim, path):
    """Every frame of every default clip."""
    frames = read_deepmimic(path).info["raw_frames"]
    rot = torch.from_numpy(canonical_rotations(frames))
    c = np.array(sk.DEEPMIMIC_TO_CANONICAL)
    root = torch.from_numpy(frames[:, 1:4] @ c.T)
    ours = forward_kinematics(rot, root_translation=root).numpy() @ c  # back to pybullet's frame
    ref = np.stack([pybullet_joints(sim, f) for f in frames])
    err = np.abs(ours - ref).max()
    assert err < 1e-4 * sk.body_height_m(), f"max joint error {err:.2e} m"


def test_retargeted_clip_reproduces_pybullet_positions(sim):
    """The general position-based retargeter reaches the same joints as the direct conversion."""
    path = next(p for p in default_clip_paths() if p.stem.endswith("spinkick"))
    motion = read_deepmimic(path)
    cm = retarget(motion)
    idx = np.linspace(0, motion.num_frames - 1, 6).astype(int)
    ours = cm.joint_positions(idx)
    ref = np.stack([pybullet_joints(sim, f) for f in motion.info["raw_frames"][idx]])
    assert np.abs(ours - ref).max() < 1e-4 * sk.body_height_m()
