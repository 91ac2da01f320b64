"""Views: camera conventions, heading removal, the image frame, optimal views."""

from __future__ import annotations

import math

import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics, forward_kinematics_euler
from sketchfit.core.pose import heading, remove_heading
from sketchfit.descriptor.describe import stick_images, stick_pixels
from sketchfit.render.frames import ImageFrame
from sketchfit.render.views import ViewSet, camera_rotation, fixed_views, optimal_views, view_scores

J = sk.JOINT_INDEX


def rest_joints(n: int = 1) -> torch.Tensor:
    return forward_kinematics(torch.zeros(n, 16, 3, dtype=torch.float64))


def t_pose() -> torch.Tensor:
    rot = torch.zeros(1, 16, 3, dtype=torch.float64)
    rot[0, J["shoulder_l"], 2] = math.pi / 2  # left arm out to the left (+x)
    rot[0, J["shoulder_r"], 2] = -math.pi / 2
    rot[0, J["hip_l"], 2] = 0.3
    rot[0, J["hip_r"], 2] = -0.3
    return forward_kinematics(rot)


def punch_pose() -> torch.Tensor:
    """Right arm straight forward (+z), the rest at rest."""
    rot = torch.zeros(1, 16, 3, dtype=torch.float64)
    rot[0, J["shoulder_r"], 0] = -math.pi / 2
    return forward_kinematics(rot)


def test_camera_rotations_are_proper_and_named_right():
    yaw = torch.tensor([0.0, 90.0, 180.0, 33.0], dtype=torch.float64)
    pitch = torch.tensor([0.0, 0.0, 0.0, 20.0], dtype=torch.float64)
    r = camera_rotation(yaw, pitch)
    eye = torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    assert torch.allclose(r @ r.transpose(-1, -2), eye, atol=1e-12)
    assert torch.allclose(torch.linalg.det(r), torch.ones(4, dtype=torch.float64))
    assert torch.allclose(r[0], torch.eye(3, dtype=torch.float64), atol=1e-12)  # front: camera = world
    # yaw 90 sits at the character's left (+x): the camera's z (towards the viewer) is +x
    assert torch.allclose(r[1, 2], torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64), atol=1e-12)
    # pitch > 0 looks from above: the camera's z points up a bit
    assert r[3, 2, 1] > 0.3


def test_front_view_shows_left_on_the_image_right_and_head_up():
    px = stick_pixels(rest_joints(), fixed_views(4, (0.0,)), ImageFrame())[0]  # (V, 16, 2)
    front, left_side, back = px[0], px[1], px[2]
    assert front[J["hand" if False else "wrist_l"], 0] > front[J["wrist_r"], 0]
    assert front[J["head"], 1] < front[J["ankle_l"], 1]  # y down: the head is higher up
    assert back[J["wrist_l"], 0] < back[J["wrist_r"], 0]  # from behind, mirrored
    # from the left side the two wrists overlap
    assert abs(left_side[J["wrist_l"], 0] - left_side[J["wrist_r"], 0]) < 1.0
    # the pelvis is at the image centre
    assert torch.allclose(front[J["pelvis"]], torch.tensor([239.5, 239.5], dtype=torch.float64))


def test_heading_removal_undoes_any_turn_about_y():
    g = torch.Generator().manual_seed(0)
    lim = torch.tensor(sk.LIMITS_DEG, dtype=torch.float64).deg2rad()
    e = lim[..., 0] + torch.rand(20, 16, 3, dtype=torch.float64, generator=g) * (lim[..., 1] - lim[..., 0])
    e[:, 0] = 0.0
    e[:, 0, 0] = 0.3 * torch.randn(20, dtype=torch.float64, generator=g)  # lean, but stay upright
    base = forward_kinematics_euler(e)
    turned = base.clone()
    psi = torch.rand(20, 1, dtype=torch.float64, generator=g) * 2 * math.pi
    c, s = torch.cos(psi), torch.sin(psi)
    turned[..., 0] = c * base[..., 0] + s * base[..., 2] + 3.0
    turned[..., 2] = -s * base[..., 0] + c * base[..., 2] - 1.0
    assert torch.allclose(remove_heading(turned), remove_heading(base), atol=1e-9)
    hips = remove_heading(base)
    assert torch.allclose(hips[:, J["hip_l"], 2], hips[:, J["hip_r"], 2], atol=1e-9)  # hip line along x
    assert (hips[:, J["hip_l"], 0] > hips[:, J["hip_r"], 0]).all()


def test_every_pose_fits_inside_the_arp_circle():
    g = torch.Generator().manual_seed(1)
    rot = torch.randn(500, 16, 3, dtype=torch.float64, generator=g) * 2.0
    frame = ImageFrame()
    views = fixed_views(12, (-30.0, 0.0, 45.0, 90.0))
    px = stick_pixels(forward_kinematics(rot), views, frame)
    r = (px - torch.tensor(frame.centre_px, dtype=torch.float64)).norm(dim=-1)
    assert r.max() <= frame.radius_px
    # and a standing body is large: from head to ankles over half the image
    rest = stick_pixels(rest_joints(), ViewSet((0.0,), (0.0,)), frame)[0, 0]
    assert rest[J["ankle_l"], 1] - rest[J["head"], 1] > 0.6 * frame.size_px
    assert frame.scaled(720).radius_px == 360.0 and math.isclose(frame.scaled(720).px_per_m, 1.5 * frame.px_per_m)


def test_t_pose_is_best_seen_from_the_front_and_worst_from_the_side():
    views = fixed_views(8, (0.0,))
    s = view_scores(remove_heading(t_pose()), views)[0]
    side = (s[2] + s[6]) / 2  # yaw 90, 270
    front = (s[0] + s[4]) / 2  # yaw 0, 180
    assert front > side + 0.1
    best = optimal_views(t_pose(), k=2, candidates=views)[0]
    assert best.yaw_deg[0] in (0.0, 180.0)
    # the second pick is not the first one's mirror image (the back view)
    assert best.yaw_deg[1] not in (0.0, 180.0)


def test_a_stride_is_better_seen_three_quarters_on_than_from_the_front():
    rot = torch.zeros(1, 16, 3, dtype=torch.float64)
    rot[0, J["hip_l"], 0] = -0.6  # left leg forward
    rot[0, J["hip_r"], 0] = 0.5   # right leg back
    rot[0, J["knee_r"], 0] = 0.4
    rot[0, J["shoulder_l"], 0] = 0.5
    rot[0, J["shoulder_r"], 0] = -0.5
    s = view_scores(remove_heading(forward_kinematics(rot)), fixed_views(8, (0.0,)))[0]
    # (a pure side view loses the shoulder strokes, seen end-on, and stacks the limbs)
    assert max(s[1], s[3]) > max(s[0], s[4]) + 0.05


def test_heading_of_a_pose_on_its_side_follows_the_pelvis():
    """Hips stacked vertically (a cartwheel): the heading comes from the pelvis' forward axis."""
    rot = torch.zeros(2, 16, 3, dtype=torch.float64)
    rot[:, 0] = torch.tensor([0.0, 0.0, math.pi / 2], dtype=torch.float64)  # roll onto the right side
    rot[1, 0] = torch.tensor([0.0, 0.0, math.pi / 2 + 0.05], dtype=torch.float64)  # and a little more
    h = heading(forward_kinematics(rot))
    assert torch.allclose(h, torch.zeros(2, dtype=torch.float64), atol=1e-6)  # still faces +z


def test_a_punch_is_best_seen_three_quarters_on():
    """Front on, the punching arm is end-on; side on, the legs and arms overlap: 3/4 views win."""
    views = fixed_views(8, (0.0,))
    s = view_scores(remove_heading(punch_pose()), views)[0]
    three_quarter = max(s[1], s[3], s[5], s[7])
    assert three_quarter > s[0] + 0.05 and three_quarter > s[2] + 0.05
    v = optimal_views(punch_pose(), k=3)[0]
    assert len(v) == 3
    # chosen views are at least the minimum yaw gap apart
    yaws = v.yaw_deg
    for i in range(3):
        for k in range(i + 1, 3):
            assert abs((yaws[i] - yaws[k] + 180) % 360 - 180) >= 40.0


def test_stick_images_are_parts_and_their_union():
    img = stick_images(rest_joints(2), fixed_views(2, (0.0,)), ImageFrame())
    assert img.shape == (2, 2, 8, 480, 480)
    union = img[:, :, :7].amax(2)
    assert torch.equal(union, img[:, :, 7])
    assert (img[:, :, :7].sum((-1, -2)) > 0).all()  # every part drawn
