"""Contact sheets: a few frames of a clip as stick figures, front and side, for a person to look at.

Each figure is turned so that the character faces the viewer in the front row (its
heading removed) and shows its left side in the side row. The character's left limbs
are blue and cyan, its right limbs red and orange, the trunk near-black (the one palette of
:mod:`sketchfit.render.palette`); the source skeleton's
mapped joints are grey dots under the lines. In the front view the character's left
therefore appears on the image's right.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
from PIL import Image, ImageDraw

from ..core import skeleton as sk
from ..core.pose import heading
from ..mocap.retarget import CanonicalMotion
from .palette import rgb


def heading_rad(joints: np.ndarray) -> np.ndarray:
    """Facing angle about +y of each pose, ``(T,)``: 0 when the character faces +z (see
    :func:`sketchfit.core.pose.heading`)."""
    return heading(torch.from_numpy(np.ascontiguousarray(joints))).numpy()


def turn_about_y(points: np.ndarray, angle: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Rotate ``(T, N, 3)`` points by ``angle (T,)`` radians about the vertical through ``centre (T, 3)``."""
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    rel = points - centre[:, None]
    return np.stack([c * rel[..., 0] + s * rel[..., 2], rel[..., 1], -s * rel[..., 0] + c * rel[..., 2]], axis=-1)


def _draw_figure(draw: ImageDraw.ImageDraw, pts2d: np.ndarray, dots: np.ndarray | None,
                 origin: tuple[float, float], scale: float) -> None:
    ox, oy = origin

    def px(p: np.ndarray) -> tuple[float, float]:
        return (ox + p[0] * scale, oy - p[1] * scale)

    if dots is not None:
        for p in dots:
            x, y = px(p)
            draw.ellipse((x - 2.5, y - 2.5, x + 2.5, y + 2.5), fill=(170, 170, 170))
    for name, chain in sk.PARTS:
        pts = [px(pts2d[sk.JOINT_INDEX[j]]) for j in chain]
        draw.line(pts, fill=rgb(name), width=3, joint="curve")
    # the head: a circle hanging from the head top towards the neck
    top, neck = pts2d[sk.JOINT_INDEX["head"]], pts2d[sk.JOINT_INDEX["neck"]]
    r = 0.09
    centre = top + (neck - top) / max(float(np.linalg.norm(neck - top)), 1e-9) * r
    cx, cy = px(centre)
    draw.ellipse((cx - r * scale, cy - r * scale, cx + r * scale, cy + r * scale), outline=(20, 20, 20), width=2)


def contact_sheet(cm: CanonicalMotion, out: str | Path, frames: list[int] | None = None, *,
                  count: int = 6, cell_px: int = 220, title: str | None = None) -> Path:
    """Write a PNG of ``count`` frames (or the given ones): front row above, side row below.

    Returns:
        the PNG path.
    """
    n = cm.num_frames
    if frames is None:
        frames = sorted({int(round(v)) for v in np.linspace(0, n - 1, min(count, n))})
    bad = [f for f in frames if not 0 <= f < n]
    if bad:
        raise ValueError(f"frames {bad} are outside the clip's 0..{n - 1}")
    sel = np.array(frames)
    world = cm.joint_positions(sel)
    psi = heading_rad(world)
    joints = turn_about_y(world, -psi, world[:, 0])
    src = turn_about_y(cm.source_joints_m[sel], -psi, world[:, 0])

    header = 28
    w, h = cell_px * len(frames), 2 * cell_px + header + 22
    img = Image.new("RGB", (w, h), "white")
    draw = ImageDraw.Draw(img)
    draw.text((6, 6), title or f"{cm.name}  ({cm.map_name}, {n} frames @ {cm.fps:.2f} fps)", fill=(0, 0, 0))
    scale = cell_px / 2.3  # metres to pixels: a 1.6 m figure fills ~70% of a cell
    for k, f in enumerate(frames):
        x0 = k * cell_px
        for row, (axes, label) in enumerate((((0, 1), "front"), ((2, 1), "side (left)"))):
            y0 = header + row * cell_px
            draw.rectangle((x0, y0, x0 + cell_px - 1, y0 + cell_px - 1), outline=(215, 215, 215))
            # front: image right = character's left (+x); side seen from +x: image right = -z
            sign = np.array([1.0, 1.0]) if row == 0 else np.array([-1.0, 1.0])
            pts = joints[k][:, axes] * sign
            dots = src[k][:, axes] * sign
            origin = (x0 + cell_px / 2, y0 + cell_px * 0.52)
            _draw_figure(draw, pts, dots, origin, scale)
            draw.text((x0 + 4, y0 + 3), f"frame {f}  {label}", fill=(90, 90, 90))
    draw.text((6, h - 18), "blue = character's left, red = right; grey dots = source joints",
              fill=(60, 60, 60))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    img.save(tmp, format="PNG")
    tmp.replace(out)
    return out
