"""Forward kinematics: golden values, batch shapes, bad input, gradcheck, fast vs naive."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import (
    compile_tree,
    forward_kinematics,
    forward_kinematics_euler,
    forward_kinematics_matrices,
)
from sketchfit.core.rotations import euler_to_matrix


def naive_fk(rot: torch.Tensor, offsets: torch.Tensor, parents: tuple[int, ...]) -> torch.Tensor:
    """One joint at a time, the textbook recursion: the slow reference."""
    b, j = rot.shape[:2]
    g = [None] * j
    p = [None] * j
    for k in range(j):
        par = parents[k]
        if par < 0:
            g[k], p[k] = rot[:, k], offsets[:, k]
        else:
            g[k] = g[par] @ rot[:, k]
            p[k] = p[par] + (g[par] @ offsets[:, k, :, None])[..., 0]
    return torch.stack(p, dim=1)


def test_rest_pose_is_the_offsets_summed():
    pos = forward_kinematics(torch.zeros(1, 16, 3, dtype=torch.float64))[0].numpy()
    off = np.array(sk.REST_OFFSETS_M)
    assert np.allclose(pos[0], 0.0)
    for j, par in enumerate(sk.PARENTS[1:], start=1):
        assert np.allclose(pos[j], pos[par] + off[j])
    # upright, facing +z, left at +x, about 1.57 m from ankles to head top
    assert pos[sk.JOINT_INDEX["head"], 1] > 0.7 and pos[sk.JOINT_INDEX["ankle_l"], 1] < -0.8
    assert pos[sk.JOINT_INDEX["shoulder_l"], 0] > 0 > pos[sk.JOINT_INDEX["shoulder_r"], 0]
    assert pos[sk.JOINT_INDEX["hip_l"], 0] > 0 > pos[sk.JOINT_INDEX["hip_r"], 0]
    assert math.isclose(pos[:, 1].max() - pos[:, 1].min(), sk.body_height_m(), rel_tol=1e-12)


def test_golden_elbow_and_knee_flexion():
    """Elbow flexion is -x (forearm forward, +z), knee flexion +x (shin backward, -z)."""
    rot = torch.zeros(1, 16, 3, dtype=torch.float64)
    rot[0, sk.JOINT_INDEX["elbow_l"], 0] = -math.pi / 2
    rot[0, sk.JOINT_INDEX["knee_r"], 0] = math.pi / 2
    pos = forward_kinematics(rot)[0]
    fore = pos[sk.JOINT_INDEX["wrist_l"]] - pos[sk.JOINT_INDEX["elbow_l"]]
    shin = pos[sk.JOINT_INDEX["ankle_r"]] - pos[sk.JOINT_INDEX["knee_r"]]
    assert torch.allclose(fore, torch.tensor([0.0, 0.0, 1.035788 * 0.25], dtype=torch.float64), atol=1e-12)
    assert torch.allclose(shin, torch.tensor([0.0, 0.0, -1.63948 * 0.25], dtype=torch.float64), atol=1e-12)


def test_root_orientation_turns_the_whole_body():
    rot = torch.randn(3, 16, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1)) * 0.4
    yaw = torch.tensor([[0.0, 0.7, 0.0]] * 3, dtype=torch.float64)
    a = forward_kinematics(rot, yaw)
    r = axis_angle_to_rotation_matrix(yaw)
    b = forward_kinematics(rot) @ r.transpose(-1, -2)
    assert torch.allclose(a, b, atol=1e-12)


@pytest.mark.parametrize("b", [1, 7, 64])
def test_levels_match_naive_recursion(b):
    g = torch.Generator().manual_seed(b)
    rot = torch.randn(b, 16, 3, dtype=torch.float64, generator=g)
    off = torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64).expand(b, 16, 3)
    fast = forward_kinematics(rot)
    slow = naive_fk(axis_angle_to_rotation_matrix(rot), off, sk.PARENTS)
    assert fast.shape == (b, 16, 3)
    assert torch.allclose(fast, slow, atol=1e-12)


def test_any_tree_matches_naive():
    parents = (-1, 0, 1, 1, 0, 4, 5, 2, 3, 3)
    g = torch.Generator().manual_seed(3)
    rot = axis_angle_to_rotation_matrix(torch.randn(5, 10, 3, dtype=torch.float64, generator=g))
    off = torch.randn(5, 10, 3, dtype=torch.float64, generator=g)
    pos, _ = forward_kinematics_matrices(rot, off, parents)
    assert torch.allclose(pos, naive_fk(rot, off, parents), atol=1e-12)
    tree = compile_tree(parents)
    assert sorted(tree.order) == list(range(10)) and len(tree.levels) == 3


def test_translation_scale_and_dtype_follow_inputs():
    rot = torch.randn(4, 16, 3, generator=torch.Generator().manual_seed(0))
    root = torch.tensor([[1.0, 2.0, 3.0]]).expand(4, 3)
    pos = forward_kinematics(rot, root_translation=root, bone_scale=torch.full((4,), 2.0))
    assert pos.dtype == torch.float32
    ref = forward_kinematics(rot) * 2.0 + root[:, None]
    assert torch.allclose(pos, ref, atol=1e-5)


def test_euler_fk_equals_matrix_fk():
    g = torch.Generator().manual_seed(4)
    e = torch.randn(6, 16, 3, dtype=torch.float64, generator=g)
    a = forward_kinematics_euler(e)
    off = torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64)
    b, _ = forward_kinematics_matrices(euler_to_matrix(e, "XZY"), off, sk.PARENTS)
    assert torch.allclose(a, b, atol=1e-12)
    # XZY intrinsic: Rx @ Rz @ Ry
    x, y, z = (e[0, 1, i] for i in range(3))
    ref = axis_angle_to_rotation_matrix(torch.stack([x, 0 * x, 0 * x]))
    ref = ref @ axis_angle_to_rotation_matrix(torch.stack([0 * z, 0 * z, z]))
    ref = ref @ axis_angle_to_rotation_matrix(torch.stack([0 * y, y, 0 * y]))
    assert torch.allclose(euler_to_matrix(e[0, 1], "XZY"), ref, atol=1e-12)


def test_gradcheck_float64():
    g = torch.Generator().manual_seed(5)
    rot = (torch.randn(2, 16, 3, dtype=torch.float64, generator=g) * 0.5).requires_grad_()
    root = torch.randn(2, 3, dtype=torch.float64, generator=g).requires_grad_()
    scale = (1 + 0.1 * torch.randn(2, 16, dtype=torch.float64, generator=g)).requires_grad_()
    offsets = torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64).requires_grad_()
    trans = torch.randn(2, 3, dtype=torch.float64, generator=g).requires_grad_()
    assert torch.autograd.gradcheck(
        lambda r, o, s, off, t: forward_kinematics(r, o, bone_scale=s, offsets=off, root_translation=t),
        (rot, root, scale, offsets, trans), eps=1e-6, atol=1e-6)
    e = (torch.randn(2, 16, 3, dtype=torch.float64, generator=g) * 0.5).requires_grad_()
    assert torch.autograd.gradcheck(forward_kinematics_euler, (e,), eps=1e-6, atol=1e-6)


def test_gradient_is_finite_at_the_rest_pose():
    rot = torch.zeros(1, 16, 3, dtype=torch.float64, requires_grad=True)
    forward_kinematics(rot).sum().backward()
    assert torch.isfinite(rot.grad).all()
    # a joint with children gets a gradient, a leaf joint none
    assert rot.grad[0, sk.JOINT_INDEX["shoulder_l"]].abs().sum() > 0
    assert rot.grad[0, sk.JOINT_INDEX["wrist_l"]].abs().sum() == 0


@pytest.mark.parametrize(
    "shape", [(16, 3), (2, 15, 3), (2, 16, 4), (2, 16)],
)
def test_bad_shapes_are_clear_errors(shape):
    with pytest.raises(ValueError, match=r"\(B, 16, 3\)"):
        forward_kinematics(torch.zeros(shape))


def test_bad_root_and_scale_shapes():
    rot = torch.zeros(2, 16, 3)
    with pytest.raises(ValueError, match="root_orientation_aa"):
        forward_kinematics(rot, torch.zeros(3, 3))
    with pytest.raises(ValueError, match="bone_scale"):
        forward_kinematics(rot, bone_scale=torch.ones(2, 5))
    with pytest.raises(ValueError, match="root_translation"):
        forward_kinematics(rot, root_translation=torch.zeros(2, 2))
    with pytest.raises(ValueError, match="parents"):
        compile_tree((0, 0))
