"""The fitted pose laid over its sketch, as a PNG to look at."""

from __future__ import annotations

import io

import numpy as np

from ..core import skeleton as sk
from ..formats.records import FitResult
from ..formats.sketch import Sketch
from ..render.palette import PART_RGB


def overlay_png(sketch: Sketch, result: FitResult) -> bytes:
    """The sketch (grey strokes) with the fitted pose over it (one colour per part), PNG bytes."""
    from PIL import Image, ImageDraw

    w, h = sketch.canvas_width, sketch.canvas_height
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    lw = max(1, round(max(w, h) / 240))
    for s in sketch.strokes:
        d.line([tuple(p) for p in np.asarray(s.points).tolist()], fill=(190, 190, 190), width=lw + 5, joint="curve")
    px = result.pose.joints_canvas
    for k, (_, chain) in enumerate(sk.PARTS):
        pts = [tuple(px[sk.JOINT_INDEX[c]]) for c in chain]
        d.line(pts, fill=PART_RGB[k], width=lw + 1, joint="curve")
    for x, y in px:
        d.ellipse([x - lw - 1, y - lw - 1, x + lw + 1, y + lw + 1], fill=(0, 0, 0))
    d.text((6, 6), f"{result.method}  score {result.score:.3f} (top-1 {result.start_score:.3f})", fill=(0, 0, 0))
    buf = io.BytesIO()
    img.save(buf, "PNG")
    return buf.getvalue()
