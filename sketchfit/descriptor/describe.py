"""From poses to stick drawings and their ARP descriptors: the pipeline of the paper's section 4.

``joints (B, 16, 3)`` → heading removed, pelvis at the origin → each view's camera →
pixels of an :class:`~sketchfit.render.frames.ImageFrame` → the 15 part segments → one ARP per
part and one for the whole body: ``(B, V, 8, D)``, index ``k < 7`` the k-th stroke's
part, index 7 (:data:`WHOLE`) the whole body.

Three interchangeable ways to get the descriptors:

* ``"segments"`` (default): raster-free, smooth in the joints; for database builds,
  particle swarms and gradients;
* ``"soft"``: the differentiable soft rasterizer at ``soft_size`` pixels, then the raster ARP;
* ``"hard"``: the paper's one-pixel 480x480 images, then the raster ARP (no gradient).

Glossary: B poses, V views, D descriptor length.
"""

from __future__ import annotations

import torch

from ..core import skeleton as sk
from ..core.pose import remove_heading
from ..render.frames import ImageFrame, to_pixels
from ..render.soft import render_segments_soft
from ..render.sticks import render_segments_hard, segment_parts, stick_segments
from ..render.views import ViewSet, project
from .arp import ARPConfig, arp_from_image
from .softbin import arp_from_segments

WHOLE = sk.NUM_PARTS  # index of the whole-body descriptor / image
NUM_IMAGES = sk.NUM_PARTS + 1
_CHUNK = 256


def stick_pixels(joints: torch.Tensor, views: ViewSet, frame: ImageFrame = ImageFrame(), *,
                 heading: bool = True) -> torch.Tensor:
    """2D joints of every pose in every view, ``(B, V, 16, 2)`` pixels.

    Args:
        joints: ``(B, 16, 3)`` world positions.
        heading: remove each pose's heading first, so that yaw 0 is its front.
    """
    if joints.dim() != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints must be (B, 16, 3), got {tuple(joints.shape)}")
    j = remove_heading(joints) if heading else joints - joints[:, :1]
    cam = project(j, views.rotations(joints.dtype, joints.device))
    return to_pixels(cam[..., :2], frame)


def _whole_last(per_part: torch.Tensor) -> torch.Tensor:
    return torch.cat([per_part, per_part.sum(-2, keepdim=True)], dim=-2)


def stick_descriptors(seg: torch.Tensor, frame: ImageFrame, describe_segments) -> torch.Tensor:
    """The 8 raw descriptors of stick figures' segments by a raster-free segment descriptor.

    Args:
        seg: ``(B, 15, 2, 2)`` the stick segments (:func:`~sketchfit.render.sticks.stick_segments`),
            pixels of ``frame``.
        describe_segments: ``(seg (b, S, 2, 2), centre, radius, parts, num_parts) -> (b, 7, D)``,
            such as :func:`~sketchfit.descriptor.softbin.arp_from_segments` with its config bound.

    Returns:
        ``(B, 8, D)``: the 7 parts, then the whole body (their sum), not normalised.
    """
    parts = segment_parts()
    # chunks keep the per-sample weight tensors in cache on big database batches
    per_part = torch.cat([describe_segments(c, frame.centre_px, frame.radius_px, parts, sk.NUM_PARTS)
                          for c in torch.split(seg, _CHUNK)])
    return _whole_last(per_part)


def descriptors_from_pixels(joints_px: torch.Tensor, cfg: ARPConfig = ARPConfig(),
                            frame: ImageFrame = ImageFrame(), method: str = "segments",
                            soft_size: int = 96) -> torch.Tensor:
    """The 8 descriptors of 2D stick figures.

    Args:
        joints_px: ``(B, 16, 2)`` joints in pixels of ``frame``.
        method: ``"segments"``, ``"soft"`` or ``"hard"`` (see the module docstring).

    Returns:
        ``(B, 8, D)``.
    """
    seg = stick_segments(joints_px)
    parts = segment_parts()
    if method == "segments":
        return stick_descriptors(seg, frame, lambda s, c, r, p, k: arp_from_segments(s, cfg, c, r, p, k))
    if method == "soft":
        small = frame.scaled(soft_size)
        f = soft_size / frame.size_px
        c_big, c_small = frame.centre_px[0], small.centre_px[0]
        seg_small = (seg - c_big) * f + c_small
        img = render_segments_soft(seg_small, soft_size, parts, sk.NUM_PARTS, cfg.soft_sigma_px(small.radius_px))
        return _whole_last(arp_from_image(img, cfg, small.centre_px, small.radius_px, blur=False))
    if method == "hard":
        img = render_segments_hard(seg, frame.size_px, parts, sk.NUM_PARTS)
        whole = img.amax(1, keepdim=True)  # the union of the parts, as drawn
        img = torch.cat([img, whole], 1).to(joints_px.dtype)
        return arp_from_image(img, cfg, frame.centre_px, frame.radius_px)
    raise ValueError(f"method must be 'segments', 'soft' or 'hard', got {method!r}")


def pose_descriptors(joints: torch.Tensor, views: ViewSet, cfg: ARPConfig = ARPConfig(),
                     frame: ImageFrame = ImageFrame(), method: str = "segments") -> torch.Tensor:
    """ARP descriptors of poses seen from views, ``(B, V, 8, D)``."""
    px = stick_pixels(joints, views, frame)
    b, v = px.shape[:2]
    return descriptors_from_pixels(px.reshape(b * v, sk.NUM_JOINTS, 2), cfg, frame, method).reshape(
        b, v, NUM_IMAGES, cfg.size)


def stick_images(joints: torch.Tensor, views: ViewSet, frame: ImageFrame = ImageFrame()) -> torch.Tensor:
    """The paper's hard stick images, ``(B, V, 8, H, W)``: 7 parts then the whole body (1 = ink)."""
    px = stick_pixels(joints, views, frame)
    b, v = px.shape[:2]
    seg = stick_segments(px.reshape(b * v, sk.NUM_JOINTS, 2))
    img = render_segments_hard(seg, frame.size_px, segment_parts(), sk.NUM_PARTS)
    img = torch.cat([img, img.amax(1, keepdim=True)], 1)
    return img.reshape(b, v, NUM_IMAGES, frame.size_px, frame.size_px)
