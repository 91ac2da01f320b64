"""Frames: where stick figures sit in pixels.

* :class:`ImageFrame`: the database's stick images. The pelvis at the image centre and
  one fixed scale for the canonical body, chosen so that no joint of any pose can leave
  the outermost ARP circle of radius R: ``px_per_m = margin * R / reach``, ``reach``
  being the longest chain from the pelvis. A database stores the frame it was built in.
* :class:`CanvasFrame`: where a figure sits on a user's canvas: its pelvis at a canvas
  pixel, the image frame scaled by a factor. It is the one place that turns joints into
  canvas pixels: database entries (:meth:`CanvasFrame.place`, from image pixels) and
  poses (:meth:`CanvasFrame.project`, from camera-frame metres), for retrieval,
  refinement, the UI's hints and torsos, synthetic sketches, tests and scripts.

Pixels: x right, y down, pixel centres at integers. Camera frame: x right, y up, metres.

Glossary: J joints.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import torch

from ..core import skeleton as sk


def reach_m(offsets: tuple[tuple[float, float, float], ...] = sk.REST_OFFSETS_M) -> float:
    """Longest chain of bones from the pelvis to any joint (the body's reach), metres."""
    dist = [0.0] * sk.NUM_JOINTS
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            dist[j] = dist[p] + math.sqrt(sum(v * v for v in offsets[j]))
    return max(dist)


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


#: the canvas size when none is given (the UI's, and DESIGN.md's example sketch)
DEFAULT_CANVAS_PX = 720


@dataclass(frozen=True)
class CanvasFrame:
    """Where a figure sits on a canvas of ``width_px`` x ``height_px`` pixels.

    The figure's pelvis is at ``centre_px``; the database's image frame ``image`` is
    scaled by ``scale`` (canvas pixels per image pixel), so its ARP radius on the canvas
    is :attr:`radius_px` and one metre of the body is ``px_per_m`` canvas pixels.

    Attributes:
        width_px, height_px: the canvas.
        centre_px: ``(x, y)`` canvas pixel of the pelvis.
        scale: canvas pixels per pixel of ``image`` (how database entries are placed).
        px_per_m: canvas pixels per metre (how poses are projected); 0 (the default)
            derives it from ``scale``: ``image.px_per_m * radius_px / image.radius_px``,
            in that order, so that the numbers refinement sees are reproducible bit for
            bit. :meth:`at_px_per_m` derives ``scale`` from it instead.
        image: the image frame of the database the figure comes from.
    """

    width_px: int = DEFAULT_CANVAS_PX
    height_px: int = DEFAULT_CANVAS_PX
    centre_px: tuple[float, float] = (DEFAULT_CANVAS_PX / 2.0, DEFAULT_CANVAS_PX / 2.0)
    scale: float = 1.0
    px_per_m: float = 0.0
    image: ImageFrame = ImageFrame()

    def __post_init__(self) -> None:
        for name in ("width_px", "height_px"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ValueError(f"canvas {name} must be a positive number of pixels, got {v!r}")
        c = tuple(float(v) for v in self.centre_px)
        if len(c) != 2 or not all(math.isfinite(v) for v in c):
            raise ValueError(f"canvas centre must be a finite (x, y) pair, got {self.centre_px!r}")
        object.__setattr__(self, "centre_px", c)
        if not (math.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"canvas scale must be positive and finite, got {self.scale!r}")
        if self.px_per_m == 0.0:
            object.__setattr__(self, "px_per_m", self.image.px_per_m * self.radius_px / self.image.radius_px)
        elif not (math.isfinite(self.px_per_m) and self.px_per_m > 0):
            raise ValueError(f"px_per_m must be positive and finite, got {self.px_per_m!r}")
        elif not math.isclose(self.px_per_m, self.scale * self.image.px_per_m, rel_tol=1e-9):
            raise ValueError(f"px_per_m {self.px_per_m!r} disagrees with scale {self.scale!r} times the image's "
                             f"{self.image.px_per_m!r}")

    @classmethod
    def at_px_per_m(cls, width_px: int, height_px: int, centre_px: tuple[float, float], px_per_m: float,
                    image: ImageFrame = ImageFrame()) -> CanvasFrame:
        """The frame that draws one metre as ``px_per_m`` canvas pixels (its scale derived from it)."""
        return cls(width_px, height_px, centre_px, px_per_m / image.px_per_m, px_per_m, image)

    @property
    def size_px(self) -> int:
        """The larger side of the canvas (strokes a whole canvas outside it are errors)."""
        return max(self.width_px, self.height_px)

    @property
    def radius_px(self) -> float:
        """R on the canvas: the image's ARP radius times :attr:`scale`."""
        return self.scale * self.image.radius_px

    def moved(self, centre_px: tuple[float, float]) -> CanvasFrame:
        """The same frame with the pelvis at another canvas pixel."""
        return dataclasses.replace(self, centre_px=centre_px)

    def rescaled(self, scale: float) -> CanvasFrame:
        """The same frame at another scale (``px_per_m`` follows)."""
        return dataclasses.replace(self, scale=scale, px_per_m=0.0)

    def place(self, image_px, scale=None):
        """Points in pixels of :attr:`image` -> canvas pixels: ``centre + (p - image centre) * scale``.

        Args:
            image_px: ``(..., 2)`` tensor or array (e.g. database entries' joints,
                :meth:`sketchfit.database.table.PoseDatabase.entry_pixels`).
            scale: optional per-figure scales broadcasting against ``image_px[..., :1]``
                (e.g. ``(C, 1, 1)`` for C figures of 16 joints); default :attr:`scale`.

        Returns:
            the same type and shape as ``image_px``.
        """
        s = self.scale if scale is None else scale
        c = self.image.centre_px[0]
        if torch.is_tensor(image_px):
            centre = torch.tensor(self.centre_px, dtype=image_px.dtype, device=image_px.device)
        else:
            import numpy as np

            centre = np.asarray(self.centre_px, dtype=np.float64)
        return centre + (image_px - c) * s

    def project(self, joints_camera: torch.Tensor) -> torch.Tensor:
        """Camera-frame joints ``(..., J, 3)`` or ``(..., J, 2)`` metres, pelvis at 0 ->
        canvas pixels ``(..., J, 2)`` (orthographic: x right, y flipped down)."""
        cx, cy = self.centre_px
        return torch.stack([cx + joints_camera[..., 0] * self.px_per_m, cy - joints_camera[..., 1] * self.px_per_m],
                           dim=-1)


def to_pixels(camera_xy: torch.Tensor, frame: ImageFrame) -> torch.Tensor:
    """Camera-frame x, y (metres, pelvis at 0) to image pixels (x right, y down), ``(..., 2)``."""
    cx, cy = frame.centre_px
    u = cx + camera_xy[..., 0] * frame.px_per_m
    v = cy - camera_xy[..., 1] * frame.px_per_m
    return torch.stack([u, v], dim=-1)
