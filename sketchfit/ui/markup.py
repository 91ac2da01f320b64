"""The page's static markup: the canvas' HTML and CSS templates (the drawing guide's figure,
the how-to line, the palette filled in) and the canvas script (``canvas.js``)."""

from __future__ import annotations

from pathlib import Path

from ..core import skeleton as sk
from ..render.palette import PART_HEX

_HTML = """
<div class="sf-root" data-strokes="0" data-hints="0" data-size="{size}" data-palette="{palette}">
  <div class="sf-row">
    <div>
      <div class="sf-stack">
        <canvas class="sf-hints" width="{size}" height="{size}"></canvas>
        <canvas class="sf-ink" width="{size}" height="{size}"></canvas>
      </div>
      <div class="sf-bar">
        <button class="sf-undo" type="button" title="Ctrl+Z">Undo</button>
        <button class="sf-redo" type="button" title="Ctrl+Shift+Z">Redo</button>
        <button class="sf-clear" type="button" title="Delete">Clear</button>
        <select class="sf-redraw" title="the next stroke replaces this one">
          <option value="">Redraw stroke...</option>
          <option value="0">1</option><option value="1">2</option><option value="2">3</option>
          <option value="3">4</option><option value="4">5</option><option value="5">6</option>
          <option value="6">7</option>
        </select>
        <span class="sf-next"></span>
      </div>
      <div class="sf-howto">{howto}</div>
    </div>
    <div class="sf-guide" title="the part to draw next">
      <svg width="110" height="165" viewBox="0 0 110 165">{guide}</svg>
      <div class="sf-guide-caption"></div>
    </div>
  </div>
</div>
"""

_HOWTO = ("How to draw: one stroke per part, in order: the trunk from the head down to the pelvis, the left "
          "shoulder and the right shoulder (from the neck out), the left and right arm (shoulder to hand), the "
          "left and right leg (pelvis to foot); left is the figure's own left. Shadows show poses that match. "
          "After a fit, drag a dot to move a joint, click a dot to lock it. "
          "Ctrl+Z undo, Ctrl+Shift+Z redo, Delete clears.")

#: the guide figure, facing you (its left on your right): joint -> (x, y) in a 110 x 165 box
_GUIDE_AT = {"head": (55, 10), "neck": (55, 34), "chest": (55, 58), "pelvis": (55, 86), "shoulder_l": (78, 38),
             "elbow_l": (88, 64), "wrist_l": (94, 90), "shoulder_r": (32, 38), "elbow_r": (22, 64),
             "wrist_r": (16, 90), "hip_l": (66, 90), "knee_l": (70, 122), "ankle_l": (72, 155), "hip_r": (44, 90),
             "knee_r": (40, 122), "ankle_r": (38, 155)}


def _guide_svg() -> str:
    out = []
    for k, (_, chain) in enumerate(sk.PARTS):
        pts = " ".join(f"{_GUIDE_AT[c][0]},{_GUIDE_AT[c][1]}" for c in chain)
        out.append(f'<polyline data-part="{k}" points="{pts}" fill="none" stroke="#cccccc" stroke-width="4" '
                   f'stroke-linecap="round" stroke-linejoin="round"/>')
    return "".join(out)


_CSS = """
.sf-row { display: flex; gap: 14px; align-items: flex-start; }
.sf-stack { position: relative; box-sizing: content-box; width: {size}px; height: {size}px; border: 1px solid #bbb; touch-action: none; }
.sf-stack canvas { position: absolute; left: 0; top: 0; width: {size}px; height: {size}px; touch-action: none; }
.sf-ink { cursor: crosshair; }
.sf-bar { margin-top: 6px; display: flex; gap: 8px; align-items: center; }
.sf-bar button { padding: 4px 12px; border: 1px solid #999; border-radius: 4px; background: #f4f4f4; }
.sf-next { font-weight: 600; margin-left: 10px; }
.sf-howto { margin-top: 4px; font-size: 12px; color: #555; max-width: {size}px; }
.sf-guide { width: 120px; text-align: center; font-size: 12px; color: #333; }


"""


def canvas_js() -> str:
    return (Path(__file__).with_name("canvas.js")).read_text(encoding="utf-8")


def page_html(size: int) -> tuple[str, str]:
    """The canvas' HTML and CSS templates for a ``size`` x ``size`` canvas, in the one palette."""
    fill = {"{size}": str(size), "{palette}": ",".join(PART_HEX), "{howto}": _HOWTO, "{guide}": _guide_svg()}
    html, css = _HTML, _CSS
    for k, v in fill.items():
        html, css = html.replace(k, v), css.replace(k, v)
    return html, css
