"""The sketching interface's logic, free of Gradio: typed functions the UI calls and tests call.

The page owns the user's strokes (``canvas.js``); after every stroke it sends the whole
list. :func:`parse_strokes` checks it, :func:`update_strokes` brings the user's
:class:`~sketchfit.ui.pages.Page` to it (:meth:`~sketchfit.ui.pages.Page.draw`: one more
stroke is scored, one fewer undone, another category or mode starts a clean canvas) and
:func:`hints` turns the page state's top matches into the shadow lines drawn under the
strokes: the closer the pose, the wider and brighter. The rest reads a
:class:`~sketchfit.ui.state.PageState`: the depth alternatives' thumbnails, the sketch
mirrored, and a sketch file as the page's stroke list.
"""

from __future__ import annotations

import json

import numpy as np
import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.jsonio import parse_json
from ..formats.sketch import MAX_FILE_BYTES, MAX_POINTS_PER_SKETCH, MAX_POINTS_PER_STROKE, Sketch, stroke_budget
from ..formats.sketchfile import parse_sketch
from ..render.frames import DEFAULT_CANVAS_PX
from ..retrieval import placed_joints
from .pages import Page
from .presets import UIPresets, default_presets
from .state import PageState, PickAlternative, apply, readings

MAX_UPLOAD_BYTES = 2 * 2**20


#: the largest strokes JSON an API client may send (a sketch file's limit)
MAX_STROKES_TEXT = MAX_FILE_BYTES


def strokes_from_text(text: str) -> list:
    """An API client's strokes, JSON text ``{"strokes": [[[x, y], ...], ...]}``, as the page's
    stroke list (for :func:`parse_strokes`).

    Raises:
        SketchfitError: too long, not strict JSON, not that shape.
    """
    if len(text) > MAX_STROKES_TEXT:
        raise SketchfitError(f"strokes: {len(text)} characters of JSON; at most {MAX_STROKES_TEXT} are accepted")
    doc = parse_json(text, "strokes")
    if not isinstance(doc, dict) or not isinstance(doc.get("strokes"), list):
        raise SketchfitError('strokes: expected {"strokes": [[[x, y], ...], ...]}')
    return doc["strokes"]


def _pairs(raw, k: int) -> np.ndarray:
    """A stroke's points, a list of ``[x, y]`` pairs of JSON numbers, as ``(N, 2)`` float64:
    anything else (flat lists, bools, strings, nulls, deeper nesting) is refused, not coerced."""
    for pair in raw:
        if type(pair) not in (list, tuple) or len(pair) != 2 or type(pair[0]) not in (int, float) \
                or type(pair[1]) not in (int, float):
            raise SketchfitError(f"stroke {k + 1}: points must be a list of [x, y] pairs of numbers, got {_shown(pair)}")
    return np.array(raw, dtype=np.float64).reshape(-1, 2)


def _shown(v, limit: int = 40) -> str:
    text = json.dumps(v) if isinstance(v, (list, tuple, dict, str, int, float, bool, type(None))) else repr(v)
    return text if len(text) <= limit else text[:limit] + "..."


def parse_strokes(payload, canvas_px: float | None = None) -> list[np.ndarray]:
    """The page's stroke list -> ``(N, 2)`` arrays (strokes of fewer than 2 points dropped: a
    click, not a stroke), within the input budget of the library
    (:func:`~sketchfit.formats.sketch.stroke_budget`, ``MAX_POINTS_PER_SKETCH``), checked before
    anything is allocated for the points.

    Raises:
        SketchfitError: naming the stroke: not a list of strokes, more than 7 strokes, points
            that are not ``[x, y]`` pairs of numbers (bools and strings are not numbers),
            NaN or infinite coordinates (refused: dropping the stroke would shift every later
            stroke onto the wrong part), points a whole canvas or more outside the canvas, too
            many points, drawn too long.
    """
    if payload is None:
        payload = []
    if not isinstance(payload, (list, tuple)):
        raise SketchfitError(f"strokes must be a list of strokes, got {_shown(payload)}")
    strokes = list(payload)
    if len(strokes) > sk.NUM_PARTS:
        raise SketchfitError(f"at most {sk.NUM_PARTS} strokes, got {len(strokes)}")
    size = float(canvas_px or DEFAULT_CANVAS_PX)
    out, total = [], 0
    for k, s in enumerate(strokes):
        raw = s.get("points") if isinstance(s, dict) else s
        if not isinstance(raw, (list, tuple)):
            raise SketchfitError(f"stroke {k + 1}: points must be a list of [x, y] pairs")
        n = len(raw)
        total += n
        if n > MAX_POINTS_PER_STROKE or total > MAX_POINTS_PER_SKETCH:
            raise SketchfitError(f"stroke {k + 1}: {n} points (the strokes so far: {total}); at most "
                                 f"{MAX_POINTS_PER_STROKE} in a stroke and {MAX_POINTS_PER_SKETCH} in a sketch")
        pts = _pairs(raw, k)
        if not np.isfinite(pts).all():
            raise SketchfitError(f"stroke {k + 1}: NaN or infinite coordinates; the stroke was not added")
        if pts.shape[0] < 2:
            continue
        if ((pts < -size) | (pts > 2.0 * size)).any():  # the descriptor's own bound (check_polyline)
            raise SketchfitError(f"stroke {k + 1}: points lie a whole canvas or more outside the {size:g} px "
                                 "canvas; the stroke was not added")
        why = stroke_budget(pts, size)
        if why is not None:
            raise SketchfitError(f"stroke {k + 1}: {why}")
        out.append(pts)
    return out


def update_strokes(db: PoseDatabase, page: Page | None, strokes: list[np.ndarray], category: str = "any",
                   free: bool = False, presets: UIPresets | None = None) -> Page:
    """Bring ``page`` (None: a new one) to the page's stroke list ``strokes`` in ``category`` and
    mode ``free`` (see the module docstring); returns the page.

    Raises:
        SketchfitError: the session refused a stroke (the page keeps the strokes it had).
    """
    cat = category or "any"
    presets = presets or (page.presets if page is not None else default_presets())
    if page is None:
        page = Page(presets)
    st = page.state
    if page.session is None or (st.category, st.free, st.presets) != (cat, free, presets):
        page.new_canvas(cat, free, presets)
    page.draw(db, strokes)
    return page


def part_lines(joints: np.ndarray, decimals: int = 1) -> list[list[list[float]]]:
    """The seven parts' polylines through ``joints (16, 2)``, rounded (0 decimals: whole pixels as ints)."""
    out = []
    for _, chain in sk.PARTS:
        pts = np.round(joints[[sk.JOINT_INDEX[c] for c in chain]], decimals)
        out.append(pts.astype(int).tolist() if decimals == 0 else pts.tolist())
    return out


#: where the starting figures stand on an empty canvas: boxes ``(x0, y0, x1, y1)`` as fractions
#: of the canvas, a large one in the middle and smaller ones beside it, so that the page says
#: "a figure anywhere, at any reasonable size" (fitting does not depend on where it sits)
START_BOXES: tuple[tuple[float, float, float, float], ...] = (
    (0.32, 0.16, 0.68, 0.85), (0.03, 0.36, 0.27, 0.70), (0.74, 0.22, 0.97, 0.68))

#: an upright figure: its pelvis-to-head line within about 37 degrees of the vertical
_UPRIGHT = 0.8


def starting_figures(db: PoseDatabase, category: str = "any", seed: int = 0, canvas_px: int | None = None,
                     boxes: tuple[tuple[float, float, float, float], ...] = START_BOXES) -> list[tuple[int, np.ndarray]]:
    """Whole stick figures of random poses of a category, one in each of ``boxes``: ``(entry,
    (16, 2) canvas pixels)`` each, at the size at which a standing body fills its box's height,
    centred in it. Each box takes the first of the random entries that fits it at that size (as
    large as the box says), and in "any" category the first upright one (the head above the
    pelvis: the figures a person would draw, not a cartwheel's; a chosen category shows its
    own poses as they are); failing that any, shrunk to fit.
    """
    anything = category in (None, "", "any")
    mask = db.category_mask(None if anything else category)
    pool = torch.arange(db.num_entries) if mask is None else mask.nonzero().squeeze(1)
    if pool.numel() == 0:
        return []
    g = torch.Generator().manual_seed(seed)
    tried = pool[torch.randperm(pool.numel(), generator=g)[:16 * len(boxes)]]
    px = db.entry_pixels(tried).numpy()  # (E, 16, 2) the database's image pixels, y down
    trunk = px[:, sk.JOINT_INDEX["pelvis"]] - px[:, sk.JOINT_INDEX["head"]]
    upright = trunk[:, 1] > _UPRIGHT * np.linalg.norm(trunk, axis=1) if anything else np.ones(len(px), dtype=bool)
    extent = np.ptp(px, axis=1)  # (E, 2) width and height
    size = float(canvas_px or default_presets().canvas_px)
    standing_px = sk.body_height_m() * db.frame.px_per_m  # a standing body's height, image pixels
    out, used = [], set()
    for x0, y0, x1, y1 in boxes:
        w, h = size * (x1 - x0), size * (y1 - y0)
        s = h / standing_px
        fits = (extent[:, 0] * s <= w) & (extent[:, 1] * s <= h)
        for want in (upright & fits, upright, np.ones_like(upright)):
            free = [k for k in np.nonzero(want)[0] if k not in used]
            if free:
                break
        if not free:
            break
        k = free[0]
        used.add(k)
        j = px[k]
        s = min(s, w / max(float(extent[k, 0]), 1e-6), h / max(float(extent[k, 1]), 1e-6))
        centre = np.array([size * (x0 + x1) / 2, size * (y0 + y1) / 2])
        out.append((int(tried[k]), centre + s * (j - (j.min(0) + j.max(0)) / 2)))
    return out


def torsos(db: PoseDatabase, category: str = "any", seed: int = 0, canvas_px: int | None = None) -> list:
    """The trunk polylines of the :func:`starting_figures` (what is drawn first), rounded."""
    trunk = [sk.JOINT_INDEX[c] for c in sk.PARTS[0][1]]
    return [np.round(f[trunk], 1).tolist() for _, f in starting_figures(db, category, seed, canvas_px)]


def hints(db: PoseDatabase, state: PageState | None, category: str = "any", fit: np.ndarray | None = None,
          presets: UIPresets | None = None) -> str:
    """The hint layer as JSON: ``{"poses": [{"w", "lines"}], "torsos", "figures", "fit", "parts",
    "next", "message"}`` (``parts``: the part index of each stroke; ``next``: the part to draw
    next, -1 for none or free hand; the shadows' lines in whole pixels; on an empty canvas,
    ``figures``: a few whole faint stick figures, seven polylines each, spread over the canvas
    at several places and sizes (:func:`starting_figures`), and ``torsos``: their trunks, the
    stroke drawn first)."""
    return json.dumps(hint_doc(db, state, category, fit, presets))


def hint_doc(db: PoseDatabase, state: PageState | None, category: str = "any", fit: np.ndarray | None = None,
             presets: UIPresets | None = None) -> dict:
    """:func:`hints` as a dict (``category`` and ``presets``: those of the torsos shown on an
    empty canvas)."""
    out: dict = {"poses": [], "torsos": [], "figures": [], "parts": [],
                 "next": -1 if state is not None and state.free else 0, "message": ""}
    if state is None or not state.strokes:
        figures = starting_figures(db, category, canvas_px=(presets or default_presets()).canvas_px)
        out["figures"] = [part_lines(f) for _, f in figures]
        out["torsos"] = [lines[0] for lines in out["figures"]]
        out["message"] = ("Draw the trunk first: head to pelvis (then shoulders, arms, legs)"
                          if not (state and state.free) else "Free hand: draw the body parts in any order")
        return out
    top = list(state.tops[-1])
    if top:
        s = np.array([c.score for c in top])
        span = max(float(s[0] - s[-1]), 1e-9)
        for c, j, v in zip(top, placed_joints(db, top).numpy(), s):
            out["poses"].append({"w": round(float(0.25 + 0.75 * (v - s[-1]) / span), 3), "lines": part_lines(j, 0)})
    out["parts"] = [sk.PART_NAMES.index(p) for p in state.parts]
    nxt = state.next_part
    out["next"] = sk.PART_NAMES.index(nxt) if nxt else -1
    n, ms = len(state.strokes), state.hints_ms
    if n >= sk.NUM_PARTS:
        out["message"] = f"All 7 strokes drawn. Fit the pose. (hints in {ms:.0f} ms)"
    elif state.free:
        out["message"] = f"{n} strokes: {', '.join(state.parts)}. (hints in {ms:.0f} ms)"
    else:
        part = nxt.replace('_l', ' (left)').replace('_r', ' (right)')
        out["message"] = f"Next: {part}  ({n}/7, hints in {ms:.0f} ms)"
    if fit is not None:
        out["fit"] = part_lines(np.asarray(fit))
    return out


def choose_alternative(page: Page, index: int, out_dir: str | None = None) -> Page:
    """Show reading ``index`` of the pose shown (the gallery's slot: 0 the fitted or dragged
    pose, i its i-th depth alternative; :class:`~sketchfit.ui.state.PickAlternative`) and
    write its downloads.

    Raises:
        SketchfitError: no fit, or no such alternative.
    """
    if page is None:
        raise SketchfitError("fit a pose first")
    with page.lock:
        page.state = apply(page.state, PickAlternative(index))
        page.write_downloads(out_dir)
    return page


#: the gallery's thumbnails, pixels a side: the size the page shows them at (four in a row under
#: the 720 px canvas, whose column is at least 890 px wide), so that none is drawn enlarged
THUMBNAIL_PX = 200


def thumbnails(state: PageState | None, size: int = THUMBNAIL_PX) -> list:
    """PIL images of the readings of the pose shown (:func:`~sketchfit.ui.state.readings`: the
    gallery's slots, the pose shown at its own), each from one oblique view with the limbs
    that differ from the pose shown highlighted and a caption naming them
    (:func:`~sketchfit.render.thumbnails.reading_thumbnails`); none before a fit."""
    from ..render.thumbnails import reading_thumbnails

    shown = state.result if state is not None else None
    if shown is None:
        return []
    rs = readings(shown)
    return reading_thumbnails(np.stack([np.asarray(a.pose.joints_camera) for a in rs]), [a.score for a in rs],
                              [a.flipped for a in rs], shown.chosen_alternative or 0, size)


def load_payload(text: bytes | str, serial: int, canvas_px: int | None = None) -> str:
    """A sketch file's strokes as the page's ``load`` prop (JSON); raises FormatError."""
    if isinstance(text, bytes):
        if len(text) > MAX_UPLOAD_BYTES:
            raise SketchfitError(f"the file is {len(text) / 2**20:.1f} MiB; a sketch may be at most "
                                 f"{MAX_UPLOAD_BYTES // 2**20} MiB")
        text = text.decode("utf-8", errors="replace")
    sketch = parse_sketch(parse_json(text, "upload", constants=True), "upload")
    return sketch_payload(sketch, serial, canvas_px)


def sketch_payload(sketch: Sketch, serial: int, canvas_px: int | None = None) -> str:
    """A sketch's strokes as the page's ``load`` prop, scaled onto the page's canvas."""
    f = (canvas_px or default_presets().canvas_px) / max(sketch.canvas_width, sketch.canvas_height)
    return json.dumps({"serial": serial, "strokes": [{"part": s.part, "points": (np.asarray(s.points) * f).round(2)
                                                      .tolist()} for s in sketch.strokes]})


def mirror_payload(state: PageState | None, serial: int) -> str:
    """The sketch mirrored left <-> right (fixed order: only with both sides of every pair drawn)."""
    if state is None:
        raise SketchfitError("draw at least one stroke first")
    sketch = state.sketch()
    try:
        return sketch_payload(sketch.mirrored(allow_free_order=state.free), serial, state.presets.canvas_px)
    except ValueError as e:
        raise SketchfitError(f"{e} (or switch to free hand)") from None
