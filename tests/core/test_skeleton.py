"""The canonical skeleton: one definition, consistent tables, numbers from the default data."""

from __future__ import annotations

import numpy as np

from sketchfit.core import skeleton as sk
from sketchfit.mocap.deepmimic import urdf_skeleton


def test_joint_and_part_tables():
    assert sk.JOINT_NAMES == (
        "pelvis", "chest", "neck", "head", "shoulder_l", "elbow_l", "wrist_l", "shoulder_r",
        "elbow_r", "wrist_r", "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")
    assert sk.PART_NAMES == ("trunk", "shoulder_l", "shoulder_r", "arm_l", "arm_r", "leg_l", "leg_r")
    assert dict(sk.PARTS)["leg_r"] == ("pelvis", "hip_r", "knee_r", "ankle_r")
    assert len(sk.part_segments()) == 15 and len(sk.bones()) == 15
    # every part segment joins joints that are adjacent in the tree, or neck-shoulder
    for _, a, b in sk.part_segments():
        assert sk.PARENTS[a] == b or sk.PARENTS[b] == a or {a, b} <= {2, 4, 7}


def test_mirror_tables_are_involutions_that_swap_sides():
    m = sk.MIRROR
    assert all(m[m[j]] == j for j in range(16))
    for j, name in enumerate(sk.JOINT_NAMES):
        other = sk.JOINT_NAMES[m[j]]
        assert other == name.replace("_l", "_r") if name.endswith("_l") else (
            other == name.replace("_r", "_l") if name.endswith("_r") else other == name)
    pm = sk.PART_MIRROR
    assert sk.PART_NAMES[pm[sk.PART_NAMES.index("arm_l")]] == "arm_r"
    assert all(pm[pm[k]] == k for k in range(7))
    # rest offsets are mirror images across x = 0
    off = np.array(sk.REST_OFFSETS_M)
    assert np.allclose(off[list(m)] * [-1, 1, 1], off)


def test_rest_offsets_come_from_the_humanoid_urdf():
    """Re-derive every canonical offset from pybullet_data's humanoid.urdf."""
    dm = urdf_skeleton()
    c = np.array(sk.DEEPMIMIC_TO_CANONICAL)
    name_map = {
        "pelvis": "root", "chest": "chest", "neck": "neck", "head": "head_top",
        "shoulder_l": "left_shoulder", "elbow_l": "left_elbow", "wrist_l": "left_wrist",
        "shoulder_r": "right_shoulder", "elbow_r": "right_elbow", "wrist_r": "right_wrist",
        "hip_l": "left_hip", "knee_l": "left_knee", "ankle_l": "left_ankle",
        "hip_r": "right_hip", "knee_r": "right_knee", "ankle_r": "right_ankle",
    }
    for j, name in enumerate(sk.JOINT_NAMES):
        k = dm.index(name_map[name])
        assert np.allclose(c @ np.array(dm.offsets_m[k]), sk.REST_OFFSETS_M[j], atol=1e-12), name
        par = sk.PARENTS[j]
        assert (par < 0 and dm.parents[k] < 0) or dm.joint_names[dm.parents[k]] == name_map[sk.JOINT_NAMES[par]]
    # DeepMimic's right is +z, canonical left is +x: the turn keeps right-handedness
    assert np.isclose(np.linalg.det(c), 1.0)
    assert 1.5 < sk.body_height_m() < 1.65


def test_limits_are_mirrored_and_hinges_have_one_axis():
    lim = np.array(sk.LIMITS_DEG)  # (16, 3, 2)
    assert (lim[..., 0] <= lim[..., 1]).all()
    for j, name in enumerate(sk.JOINT_NAMES):
        if name.endswith("_r"):
            left = lim[sk.MIRROR[j]]
            assert np.allclose(lim[j, 0], left[0])
            assert np.allclose(lim[j, 1:], -left[1:, ::-1])
    for name in sk.HINGE_JOINTS:
        j = sk.JOINT_INDEX[name]
        assert lim[j, 0, 1] - lim[j, 0, 0] > 150  # x swings
        assert np.allclose(lim[j, 1:], 0.0)  # y and z locked
    assert lim[sk.JOINT_INDEX["knee_l"], 0, 1] > 90 and lim[sk.JOINT_INDEX["elbow_l"], 0, 0] < -90
    for name in sk.LEAF_JOINTS:
        assert np.allclose(lim[sk.JOINT_INDEX[name]], 0.0)


def test_limit_violations_flags_a_backwards_knee():
    rot = np.zeros((2, 16, 3))
    rot[0, sk.JOINT_INDEX["knee_l"], 0] = np.radians(90)   # fine
    rot[1, sk.JOINT_INDEX["knee_l"], 0] = np.radians(-45)  # bends forwards
    v = sk.limit_violations(rot)
    assert not v[0].any()
    assert v[1, sk.JOINT_INDEX["knee_l"], 0] and v[1].sum() == 1
