"""Views: orthographic cameras around a pose, and optimal views.

A view is ``(yaw, pitch)`` in degrees of an orthographic camera looking at the pose
from outside, relative to the pose's own heading (:func:`sketchfit.core.pose.heading`):
yaw 0 pitch 0 sees the character's front, yaw 90 its left side, pitch > 0 looks down
from above. The pelvis is moved to the origin first. Camera frame: x to the right of the
image, y up, z towards the viewer (DESIGN.md).

Glossary: B poses, V views, J joints.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..core.pose import remove_heading


def camera_rotation(yaw_deg: torch.Tensor, pitch_deg: torch.Tensor) -> torch.Tensor:
    """World-to-camera rotations of views, ``(V, 3, 3)``.

    The camera sits at direction ``(sin yaw cos pitch, sin pitch, cos yaw cos pitch)``
    from the pelvis (yaw 0 = in front of a character facing +z) and looks at it, y up.
    Rows of the matrix are the camera's x, y and z axes in the world.
    """
    yaw = torch.deg2rad(yaw_deg)
    pitch = torch.deg2rad(pitch_deg)
    z = torch.stack([torch.sin(yaw) * torch.cos(pitch), torch.sin(pitch), torch.cos(yaw) * torch.cos(pitch)], -1)
    x = torch.stack([torch.cos(yaw), torch.zeros_like(yaw), -torch.sin(yaw)], -1)
    y = torch.linalg.cross(z, x, dim=-1)
    return torch.stack([x, y, z], dim=-2)


def project(joints: torch.Tensor, rotations: torch.Tensor) -> torch.Tensor:
    """Joints in each view's camera frame, ``(B, V, J, 3)`` metres, pelvis at the origin.

    Args:
        joints: ``(B, J, 3)`` (heading already removed when views are heading-relative).
        rotations: ``(V, 3, 3)`` from :func:`camera_rotation`.
    """
    rel = joints - joints[:, :1]
    return torch.einsum("vij,bkj->bvki", rotations, rel)


@dataclass(frozen=True)
class ViewSet:
    """A list of views, degrees. ``yaw_deg`` and ``pitch_deg`` have one entry per view."""

    yaw_deg: tuple[float, ...]
    pitch_deg: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.yaw_deg) != len(self.pitch_deg) or not self.yaw_deg:
            raise ValueError("a view set needs as many yaws as pitches, at least one")

    def __len__(self) -> int:
        return len(self.yaw_deg)

    def rotations(self, dtype: torch.dtype = torch.float32, device: torch.device | str | None = None) -> torch.Tensor:
        return camera_rotation(torch.tensor(self.yaw_deg, dtype=dtype, device=device),
                               torch.tensor(self.pitch_deg, dtype=dtype, device=device))


def fixed_views(yaws: int = 12, pitches: tuple[float, ...] = (0.0, 20.0)) -> ViewSet:
    """``yaws`` evenly spaced yaws (starting at the front) times the given pitches."""
    if yaws < 1:
        raise ValueError(f"need at least one yaw, got {yaws}")
    ys, ps = [], []
    for p in pitches:
        for k in range(yaws):
            ys.append(360.0 * k / yaws)
            ps.append(float(p))
    return ViewSet(tuple(ys), tuple(ps))


_LIMB_PARTS = ("arm_l", "arm_r", "leg_l", "leg_r")


def view_scores(joints: torch.Tensor, views: ViewSet) -> torch.Tensor:
    """How much of each pose a 2D stick drawing shows from each view, ``(B, V)``; higher is better.

    In the spirit of Assa et al. 2008 (viewpoint selection for motion), for stick figures:

    * spread: the share of the joints' 3D variance that stays in the image plane: a
      view along the pose's thinnest axis sees most of it (a walk's stride from the side,
      a T-pose's arms from the front);
    * foreshortening: the mean ratio of projected to true length over the 15 segments,
      with an extra penalty for segments seen nearly end-on (ratio < 0.35);
    * separation: the four limbs and the trunk should not lie on top of each other: for
      each pair, the smallest 2D distance between their sampled points, as a share of
      0.15 m, capped at 1.

    Args:
        joints: ``(B, 16, 3)`` with the heading removed.
    """
    rot = views.rotations(joints.dtype, joints.device)
    cam = project(joints, rot)  # (B, V, J, 3)
    rel = joints - joints.mean(1, keepdim=True)
    total = (rel * rel).sum((-1, -2)).clamp_min(1e-12)  # (B,)
    depth = cam[..., 2] - cam[..., 2].mean(-1, keepdim=True)
    spread = 1.0 - (depth * depth).sum(-1) / total[:, None]  # (B, V)
    cam = cam[..., :2]
    segs = sk.part_segments()
    a = torch.tensor([s[1] for s in segs], device=joints.device)
    b = torch.tensor([s[2] for s in segs], device=joints.device)
    true_len = (joints[:, b] - joints[:, a]).norm(dim=-1).clamp_min(1e-6)  # (B, S)
    proj_len = (cam[:, :, b] - cam[:, :, a]).norm(dim=-1)  # (B, V, S)
    ratio = (proj_len / true_len[:, None]).clamp(0.0, 1.0)
    fore = ratio.mean(-1) - 2.0 * torch.relu(0.35 - ratio).mean(-1)

    # sampled points of each limb (and the trunk), 6 per segment
    t = torch.linspace(0.0, 1.0, 6, dtype=joints.dtype, device=joints.device)
    groups = []
    for name in _LIMB_PARTS + ("trunk",):
        chain = [sk.JOINT_INDEX[j] for j in dict(sk.PARTS)[name]]
        if name.startswith("leg"):
            chain = chain[1:]  # the hip-pelvis stub overlaps the trunk by design
        pts = [cam[:, :, i, None] + (cam[:, :, k, None] - cam[:, :, i, None]) * t[:, None]
               for i, k in zip(chain[:-1], chain[1:])]
        groups.append(torch.cat(pts, dim=2))  # (B, V, n, 2)
    sep = []
    for i in range(len(groups)):
        for k in range(i + 1, len(groups)):
            d = torch.cdist(groups[i], groups[k]).amin(dim=(-1, -2))  # (B, V)
            sep.append((d / 0.15).clamp(max=1.0))
    separation = torch.stack(sep, -1).mean(-1)
    return 2.0 * spread + fore + 0.5 * separation


#: the candidates :func:`optimal_views` chooses from by default
DEFAULT_CANDIDATES = fixed_views(24, (-10.0, 10.0, 30.0))


def _yaw_gap(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def optimal_views(joints: torch.Tensor, k: int = 4, candidates: ViewSet | None = None,
                  min_yaw_gap_deg: float = 40.0) -> list[ViewSet]:
    """The ``k`` best views of each pose, best first.

    Chosen views are at least ``min_yaw_gap_deg`` apart in yaw, and none is near the
    mirror image ``(yaw + 180, -pitch)`` of another (an orthographic drawing from behind
    is the front drawing flipped: the same shape, no new information).

    Args:
        joints: ``(B, 16, 3)``; the heading is removed here.
        candidates: views to choose from; default :data:`DEFAULT_CANDIDATES`.

    Returns:
        one :class:`ViewSet` per pose.
    """
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    cand = candidates or DEFAULT_CANDIDATES
    scores = view_scores(remove_heading(joints), cand)
    out = []
    for row in scores:
        order = torch.argsort(row, descending=True).tolist()
        chosen: list[int] = []
        for v in order:
            y = cand.yaw_deg[v]
            if all(_yaw_gap(y, cand.yaw_deg[c]) >= min_yaw_gap_deg
                   and _yaw_gap(y + 180.0, cand.yaw_deg[c]) >= min_yaw_gap_deg for c in chosen):
                chosen.append(v)
            if len(chosen) == k:
                break
        out.append(ViewSet(tuple(cand.yaw_deg[v] for v in chosen), tuple(cand.pitch_deg[v] for v in chosen)))
    return out
