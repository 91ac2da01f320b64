"""The one part-colour palette: how each of the seven strokes is drawn everywhere (the canvas
strokes and hints, the fitted pose's overlay, thumbnails, contact sheets).

The character's left parts are cool colours (blues, cyan), its right parts warm ones
(reds, orange), the trunk near-black: a figure seen from the front shows its left on the
image's right, and the colours say which side is which.
"""

from __future__ import annotations

from ..core import skeleton as sk

#: ``#rrggbb`` per part, in :data:`sketchfit.core.skeleton.PART_NAMES` order
PART_HEX: tuple[str, ...] = ("#222222", "#6baed6", "#fc8d59", "#1f77b4", "#d62728", "#17becf", "#ff7f0e")


def rgb(part: int | str) -> tuple[int, int, int]:
    """A part's colour (index or name) as 0..255 RGB."""
    k = sk.PART_NAMES.index(part) if isinstance(part, str) else int(part)
    h = PART_HEX[k].lstrip("#")
    return int(h[0:2], 16), int(h[2:4], 16), int(h[4:6], 16)


#: 0..255 RGB per part
PART_RGB: tuple[tuple[int, int, int], ...] = tuple(rgb(k) for k in range(sk.NUM_PARTS))
