"""Retargeting: exact on the canonical proportions, small error on real foreign skeletons."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import SHARED_CLIPS, shared_path

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics, forward_kinematics_euler
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.jointmap import builtin_map_for, builtin_maps, parse_joint_map
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.motion import Motion
from sketchfit.mocap.retarget import (
    bone_direction_errors_deg,
    retarget,
    retarget_report,
    solve_world_rotations,
    world_to_local,
)


def random_poses(n: int, seed: int) -> torch.Tensor:
    """Euler poses drawn uniformly inside the joint limits (root free)."""
    g = torch.Generator().manual_seed(seed)
    lim = torch.tensor(sk.LIMITS_DEG, dtype=torch.float64).deg2rad()
    u = torch.rand(n, 16, 3, dtype=torch.float64, generator=g)
    return lim[..., 0] + u * (lim[..., 1] - lim[..., 0])


def test_round_trip_on_canonical_proportions_is_exact():
    joints = forward_kinematics_euler(random_poses(200, 0)).numpy()
    g = solve_world_rotations(joints)
    local = world_to_local(g)
    again = forward_kinematics(torch.from_numpy(local)).numpy()
    assert np.abs(again - joints).max() < 1e-8
    # hinges stay hinges: elbows and knees rotate about x only
    for name in sk.HINGE_JOINTS:
        assert np.abs(local[:, sk.JOINT_INDEX[name], 1:]).max() < 1e-9


def test_solution_respects_the_hinge_limits():
    joints = forward_kinematics_euler(random_poses(300, 1)).numpy()
    local = world_to_local(solve_world_rotations(joints))
    v = sk.limit_violations(local)
    for name in sk.HINGE_JOINTS:
        assert not v[:, sk.JOINT_INDEX[name]].any(), name


@pytest.mark.parametrize("path", default_clip_paths(), ids=lambda p: p.stem)
def test_default_clips_retarget_exactly(path):
    cm = retarget(load_motion(path))
    assert cm.map_name == "deepmimic"
    rep = retarget_report(cm)
    assert rep["max_deg"] < 1e-4
    assert np.abs(cm.joint_positions() - cm.source_joints_m).max() < 1e-9


@pytest.mark.parametrize("clip", sorted(SHARED_CLIPS))
def test_shared_clips_bone_direction_error(clip):
    motion = load_motion(shared_path(SHARED_CLIPS[clip]))
    cm = retarget(motion)
    rep = retarget_report(cm)
    assert rep["mean_deg"] < 2.0, rep
    assert rep["max_deg"] < 10.0, rep
    # limbs below the shoulders and hips are reproduced exactly
    err = bone_direction_errors_deg(cm.joint_positions(), cm.source_joints_m)
    limb = [k for k, (p, c) in enumerate(sk.bones()) if sk.JOINT_NAMES[p].split("_")[0] in ("shoulder", "elbow", "hip", "knee")]
    assert err[:, limb].max() < 1e-6


def test_builtin_maps_are_picked_by_skeleton():
    expected = {"131_01": "cmu_bvh", "lambada": "cmu_asf", "endorphin_walk": "endorphin"}
    for clip, name in expected.items():
        motion = load_motion(shared_path(SHARED_CLIPS[clip]))
        assert builtin_map_for(motion.skeleton).name == name
    assert {m.name for m in builtin_maps()} >= {"deepmimic", "cmu_bvh", "cmu_asf", "endorphin", "mixamo"}


def test_z_up_source_with_a_z_up_map_matches_the_y_up_clip():
    motion = load_motion(default_clip_paths()[0])
    y_to_z = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # y up -> z up
    rots = motion.local_rotations.copy()
    rots[:, 0] = y_to_z @ rots[:, 0]
    trans = motion.local_translations_m.copy()
    trans[:, 0] = trans[:, 0] @ y_to_z.T
    z_up = Motion(name="z", fps=motion.fps, skeleton=motion.skeleton, local_rotations=rots,
                  local_translations_m=trans, source_format="test")
    assert np.allclose(z_up.joint_positions()[..., 2], motion.joint_positions()[..., 1])
    dm = next(m for m in builtin_maps() if m.name == "deepmimic")
    doc = {"name": "dmz", "up": "z", "joints": {c: a[0][0] for c, a in zip(sk.JOINT_NAMES, dm.joints)}}
    a = retarget(motion).joint_positions()
    b = retarget(z_up, parse_joint_map(doc)).joint_positions()
    assert np.abs(a - b).max() < 1e-9
