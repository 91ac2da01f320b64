"""Thumbnails of a pose's depth readings, for a person to pick one: the gallery under the 3D view.

The readings of one drawing differ in depth only (a limb reaching towards the viewer or
away), so a front view would draw them all alike. Each thumbnail shows its pose from the
same oblique view instead: turned :data:`YAW_DEG` about the vertical and seen
:data:`PITCH_DEG` from above, every reading at the same scale and place, over a faint floor
ellipse with a mark on the side the drawing was seen from ("you"). In a reading other than
the pose shown, the limbs that lie otherwise than in the pose shown are drawn thick in their
part colour (the one palette, :mod:`sketchfit.render.palette`: the colour of their stroke
on the canvas), with a thin ghost of the pose shown's limb, and the rest of the figure faint;
the pose shown is drawn whole in its colours. A caption strip under the figure says which
limbs differ ("left arm, both legs flipped", or "shown now") and the score.

Glossary: R readings, J = 16 joints.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from ..core import skeleton as sk
from .palette import PART_RGB

#: the oblique view: degrees turned about the vertical (the viewer moves to the figure's left,
#: the image's right) and degrees seen from above
YAW_DEG = 55.0
PITCH_DEG = 18.0
#: the caption's font size (px) and the strip it fills under the figure
CAPTION_PX = 14
_STRIP_PX = 2 * CAPTION_PX + 14
_FAINT = (205, 208, 214)
_LIMB_WORDS = {"arm_l": ("left", "arm"), "arm_r": ("right", "arm"), "leg_l": ("left", "leg"), "leg_r": ("right", "leg")}


def flip_caption(flipped: Sequence[str]) -> str:
    """The limbs a reading differs by, in words: ``("arm_l", "leg_l", "leg_r")`` ->
    ``"left arm, both legs flipped"``; no limb: ``"another pose"``."""
    words = []
    for kind in ("arm", "leg"):
        sides = [_LIMB_WORDS[n][0] for n in flipped if _LIMB_WORDS.get(n, ("", ""))[1] == kind]
        if len(sides) == 2:
            words.append(f"both {kind}s")
        elif sides:
            words.append(f"{sides[0]} {kind}")
    if words == ["both arms", "both legs"]:
        return "all limbs flipped"
    return ", ".join(words) + " flipped" if words else "another pose"


def oblique(joints: np.ndarray, yaw_deg: float = YAW_DEG, pitch_deg: float = PITCH_DEG) -> np.ndarray:
    """Camera-frame points ``(..., 3)`` (x right, y up, z towards the viewer) seen from the
    oblique view: ``(..., 3)`` of image right, image up and towards the eye."""
    t, p = math.radians(yaw_deg), math.radians(pitch_deg)
    right = np.array([math.cos(t), 0.0, -math.sin(t)])
    up = np.array([-math.sin(t) * math.sin(p), math.cos(p), -math.cos(t) * math.sin(p)])
    eye = np.array([math.sin(t) * math.cos(p), math.sin(p), math.cos(t) * math.cos(p)])
    return np.asarray(joints, dtype=np.float64) @ np.stack([right, up, eye], axis=1)


def _font(size: int):
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow before 10.1: the small bitmap font
        return ImageFont.load_default()


def _floor(joints: np.ndarray) -> tuple[np.ndarray, float]:
    """The floor under the readings ``(R, J, 3)``: its centre (camera frame) and radius (m)."""
    centre = np.array([0.0, float(joints[..., 1].min()), 0.0])
    radius = max(0.35, float(np.abs(joints[..., [0, 2]]).max()) * 1.1)
    return centre, radius


def reading_thumbnails(joints: np.ndarray, scores: Sequence[float], flipped: Sequence[Sequence[str]], shown: int,
                       size: int = 240) -> list[Image.Image]:
    """``size`` x ``size`` RGB thumbnails of R readings of one drawing (see the module docstring).

    Args:
        joints: ``(R, 16, 3)`` camera-frame joints, metres (pelvis at the origin).
        scores: ``(R,)`` their scores; flipped: per reading, the limbs (part names) that lie
            otherwise than in reading ``shown``, the pose shown (whose own entry is ignored).
    """
    joints = np.asarray(joints, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"joints must be (R, {sk.NUM_JOINTS}, 3), got {joints.shape}")
    if not len(scores) == len(flipped) == joints.shape[0] or not 0 <= shown < joints.shape[0]:
        raise ValueError(f"{joints.shape[0]} readings: need as many scores and flips, and shown in range; "
                         f"got {len(scores)}, {len(flipped)} and {shown}")
    centre, radius = _floor(joints)
    ring = np.array([[math.cos(a) * radius, 0.0, math.sin(a) * radius] for a in np.linspace(0, 2 * math.pi, 73)])
    you = np.array([[0.0, 0.0, radius * 1.05], [0.0, 0.0, radius * 1.45]])
    seen = oblique(joints)
    floor = oblique(centre + np.concatenate([ring, you]))
    every = np.concatenate([seen[..., :2].reshape(-1, 2), floor[:, :2]])
    lo, hi = every.min(0), every.max(0)
    box_w, box_h = size - 16, size - _STRIP_PX - 12
    s = min(box_w / max(float(hi[0] - lo[0]), 1e-6), box_h / max(float(hi[1] - lo[1]), 1e-6))
    mid = (lo + hi) / 2

    def px(p: np.ndarray) -> list[tuple[float, float]]:
        return [(size / 2 + s * (q[0] - mid[0]), 6 + box_h / 2 - s * (q[1] - mid[1])) for q in p]

    font, small = _font(CAPTION_PX), _font(CAPTION_PX - 2)
    chains = [[sk.JOINT_INDEX[c] for c in chain] for _, chain in sk.PARTS]
    out = []
    for r in range(joints.shape[0]):
        img = Image.new("RGB", (size, size), "white")
        d = ImageDraw.Draw(img, "RGBA")
        d.line(px(floor[:73]), fill=(222, 224, 228), width=1)
        a, b = px(floor[73:])
        d.line([b, a], fill=(170, 175, 185), width=2)
        d.ellipse([a[0] - 3, a[1] - 3, a[0] + 3, a[1] + 3], fill=(170, 175, 185))
        d.text((b[0], b[1] + 2), "you", fill=(150, 155, 165), font=small, anchor="mt")
        differ = set() if r == shown else set(flipped[r])
        # far parts first: the nearer drawn over them
        order = sorted(range(sk.NUM_PARTS), key=lambda k: float(seen[r, chains[k], 2].mean()))
        for k in order:
            name = sk.PART_NAMES[k]
            if r == shown:
                d.line(px(seen[r, chains[k], :2]), fill=PART_RGB[k], width=4, joint="curve")
            elif name in differ:
                d.line(px(seen[shown, chains[k], :2]), fill=(*PART_RGB[k], 90), width=2, joint="curve")
            else:
                d.line(px(seen[r, chains[k], :2]), fill=_FAINT, width=3, joint="curve")
        for k in order:  # the differing limbs over everything
            if sk.PART_NAMES[k] in differ:
                pts = px(seen[r, chains[k], :2])
                d.line(pts, fill=PART_RGB[k], width=7, joint="curve")
                x, y = pts[-1]
                d.ellipse([x - 5, y - 5, x + 5, y + 5], fill=PART_RGB[k])
        top = size - _STRIP_PX + 4
        d.line([(6, top - 3), (size - 6, top - 3)], fill=(230, 231, 234), width=1)
        title = "shown now" if r == shown else flip_caption(flipped[r])
        f = font if d.textlength(title, font=font) <= size - 12 else small
        d.text((size / 2, top), title, fill=(20, 20, 20), font=f, anchor="ma")
        d.text((size / 2, top + CAPTION_PX + 4), f"score {float(scores[r]):.3f}", fill=(90, 90, 90), font=small,
               anchor="ma")
        out.append(img)
    return out
