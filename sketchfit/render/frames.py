"""Frames: where stick figures sit in pixels.

:class:`ImageFrame`: the database's stick images. The pelvis at the image centre and one
fixed scale for the canonical body, chosen so that no joint of any pose can leave the
outermost ARP circle of radius R: ``px_per_m = margin * R / reach``, ``reach`` being the
longest chain from the pelvis. A database stores the frame it was built in.

Glossary: J joints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..core import skeleton as sk


@dataclass(frozen=True)
class ImageFrame:
    """Where stick images live.

    Attributes:
        size_px: width = height of the image.
        radius_px: R, the radius of the outermost ARP circle, centred in the image.
        px_per_m: pixels per metre of the canonical body.
    """

    size_px: int = 480
    radius_px: float = 240.0
    px_per_m: float = 0.0

    def __post_init__(self) -> None:
        if self.size_px <= 0 or not math.isfinite(self.size_px):
            raise ValueError(f"image size must be positive, got {self.size_px}")
        if not 0 < self.radius_px <= self.size_px:
            raise ValueError(f"ARP radius must be in (0, size], got {self.radius_px}")
        if self.px_per_m == 0.0:
            object.__setattr__(self, "px_per_m", 0.97 * self.radius_px / reach_m())

    @property
    def centre_px(self) -> tuple[float, float]:
        c = (self.size_px - 1) / 2.0
        return (c, c)

    def scaled(self, size_px: int) -> ImageFrame:
        """The same frame on an image of another size (R and scale follow)."""
        f = size_px / self.size_px
        return ImageFrame(size_px, self.radius_px * f, self.px_per_m * f)


def reach_m(offsets: tuple[tuple[float, float, float], ...] = sk.REST_OFFSETS_M) -> float:
    """Longest chain of bones from the pelvis to any joint (the body's reach), metres."""
    dist = [0.0] * sk.NUM_JOINTS
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            dist[j] = dist[p] + math.sqrt(sum(v * v for v in offsets[j]))
    return max(dist)


def to_pixels(camera_xy: torch.Tensor, frame: ImageFrame) -> torch.Tensor:
    """Camera-frame x, y (metres, pelvis at 0) to image pixels (x right, y down), ``(..., 2)``."""
    cx, cy = frame.centre_px
    u = cx + camera_xy[..., 0] * frame.px_per_m
    v = cy - camera_xy[..., 1] * frame.px_per_m
    return torch.stack([u, v], dim=-1)
