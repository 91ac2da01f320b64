"""The sketching interface's logic, free of Gradio: typed functions the UI calls and tests call.

The page owns the user's strokes (``canvas.js``); after every stroke it sends the whole
list. :func:`update_strokes` brings the user's :class:`UIState` to that list (one more
stroke: ``add_stroke``; one fewer: ``undo``; anything else, or another category or mode:
a fresh session) and :func:`hints` turns the top matches into the shadow lines drawn
under the strokes: the closer the pose, the wider and brighter.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..fitting.fitter import Fitter
from ..formats.atomic import write_atomic, write_json
from ..formats.jsonio import parse_json
from ..formats.records import Candidate, FitResult
from ..formats.sketch import MAX_FILE_BYTES, MAX_POINTS_PER_SKETCH, MAX_POINTS_PER_STROKE, Sketch, Stroke, stroke_budget
from ..formats.sketchfile import dumps_sketch, parse_sketch
from ..mocap.bvh import write_bvh
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from ..render.mannequin import write_glb
from ..render.palette import PART_HEX
from ..retrieval import RetrievalSession, placed_joints
from .presets import UIPresets, default_presets

MAX_UPLOAD_BYTES = 2 * 2**20


@dataclass
class UIState:
    """One user's state (a ``gr.State``: every page load has its own).

    Attributes:
        category, free: the page's category and free-hand mode.
        strokes: the page's strokes; session: the hint session fed them; tops: its top list
            after each stroke; last_ms: the server time of the last update.
        fit: the fitted result; result: the result shown (the fit, or a depth alternative of it).
        files: the downloads of ``result``.
        presets: the app's presets (canvas size, hints per stroke, fitting settings).
        download_dir: the temporary folder of ``files`` this state made (removed when the
            next downloads replace it and by :func:`release`), or None.
        lock: held by every call that reads or changes the state (page calls run in threads).
        version: counts the stroke lists; a fit of an older one is not kept.
        locked: the locked joints; objective: the fit's objective (its canvas frame, for drags),
            built on the first drag; undo_poses, redo_poses: the shown results drags and
            picks replaced; watch: the running fit's watcher (Cancel stops it), or None.
    """

    category: str = "any"
    free: bool = False
    strokes: list[np.ndarray] = field(default_factory=list)
    session: RetrievalSession | None = None
    tops: list[list[Candidate]] = field(default_factory=list)
    fit: FitResult | None = None
    result: FitResult | None = None
    files: dict[str, str] = field(default_factory=dict)
    last_ms: float = 0.0
    presets: UIPresets = field(default_factory=default_presets)
    download_dir: str | None = None
    lock: threading.RLock = field(default_factory=threading.RLock, repr=False)
    version: int = 0
    locked: set[int] = field(default_factory=set)
    objective: object | None = field(default=None, repr=False)
    undo_poses: list[FitResult] = field(default_factory=list, repr=False)
    redo_poses: list[FitResult] = field(default_factory=list, repr=False)
    watch: object | None = field(default=None, repr=False)

    def reset(self, category: str, free: bool, presets: UIPresets) -> None:
        """A clean canvas in another category, mode or presets (in place: the page's store holds this object)."""
        release(self)
        self.category, self.free, self.presets = category, free, presets
        self.strokes, self.tops, self.session = [], [], None
        self.clear_fit()

    def clear_fit(self) -> None:
        """Forget the fit and everything that hangs on it (the strokes changed)."""
        self.fit = self.result = None
        self.files = {}
        self.locked, self.objective = set(), None
        self.undo_poses, self.redo_poses = [], []


#: pose undo steps (drags, picks of an alternative) a page keeps; the oldest go beyond
MAX_UNDO_STEPS = 100


def push_undo(state: UIState, shown: FitResult) -> None:
    """Make ``shown`` (the pose before a drag or a pick) an undo step; the redo steps go, and
    the oldest step beyond :data:`MAX_UNDO_STEPS`."""
    state.undo_poses.append(shown)
    del state.undo_poses[:-MAX_UNDO_STEPS]
    state.redo_poses.clear()


def release(state: UIState | None) -> None:
    """Remove the temporary download folder ``state`` made (the session ended or the state
    was replaced); the ``gr.State``'s delete callback."""
    import shutil

    if state is not None and state.download_dir is not None:
        shutil.rmtree(state.download_dir, ignore_errors=True)
        state.download_dir = None


def downloads_folder(state: UIState, out_dir: str | None) -> Path:
    """Where the next downloads go: ``out_dir`` (the caller's, left alone), else a fresh
    temporary folder of the state's, the previous one removed (Gradio has served or copied
    its files by then)."""
    if out_dir:
        return Path(out_dir)
    release(state)
    state.download_dir = tempfile.mkdtemp(prefix="sketchfit-")
    return Path(state.download_dir)


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.allclose(a, b, atol=1e-6)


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


def _session(db: PoseDatabase, category: str, free: bool, presets: UIPresets) -> RetrievalSession:
    return RetrievalSession(db, category=None if category == "any" else category, top_k=presets.top_k,
                            canvas_px=float(presets.canvas_px), order="free" if free else "fixed",
                            index="auto")  # LSH if built


def update_strokes(db: PoseDatabase, state: UIState | None, strokes: list[np.ndarray], category: str = "any",
                   free: bool = False, presets: UIPresets | None = None) -> UIState:
    """Bring ``state`` to ``strokes`` (see the module docstring); returns the (new) state."""
    t0 = time.perf_counter()
    cat = category or "any"
    presets = presets or (state.presets if state is not None else default_presets())
    if state is None:
        state = UIState(category=cat, free=free, presets=presets)
    if state.category != cat or state.free != free or state.session is None or state.presets != presets:
        state.reset(cat, free, presets)
        state.session = _session(db, cat, free, presets)
    keep, before = 0, len(state.strokes)
    while keep < min(len(state.strokes), len(strokes)) and _same(state.strokes[keep], strokes[keep]):
        keep += 1
    old = list(state.strokes)
    try:
        _bring(db, state, strokes, keep, cat, free, presets)
    except (ValueError, SketchfitError) as e:  # refused by the session: back to the strokes it had
        state.session, state.strokes, state.tops = _session(db, cat, free, presets), [], []
        _bring(db, state, old, 0, cat, free, presets)
        raise SketchfitError(f"{e}; the strokes were not changed") from None
    if not keep == before == len(strokes):  # another sketch: the fit (and its drags, locks) is gone
        state.clear_fit()
        state.version += 1
    state.last_ms = 1e3 * (time.perf_counter() - t0)
    return state


def _bring(db: PoseDatabase, state: UIState, strokes: list[np.ndarray], keep: int, cat: str, free: bool,
           presets: UIPresets) -> None:
    """Feed the session ``strokes``, the first ``keep`` of which it already has."""
    if keep == 0 and state.strokes:  # cleared (or the first stroke redrawn): a fresh session, no re-scoring
        state.session = _session(db, cat, free, presets)
        state.strokes, state.tops = [], []
    while len(state.strokes) > keep:  # undone, or changed from stroke `keep` on: back to there
        state.session.undo()
        state.strokes.pop()
        state.tops.pop()
    for pts in strokes[len(state.strokes):]:
        state.tops.append(state.session.add_stroke(pts))
        state.strokes.append(pts)


def part_lines(joints: np.ndarray, decimals: int = 1) -> list[list[list[float]]]:
    """The seven parts' polylines through ``joints (16, 2)``, rounded (0 decimals: whole pixels as ints)."""
    out = []
    for _, chain in sk.PARTS:
        pts = np.round(joints[[sk.JOINT_INDEX[c] for c in chain]], decimals)
        out.append(pts.astype(int).tolist() if decimals == 0 else pts.tolist())
    return out


def torsos(db: PoseDatabase, category: str = "any", n: int = 12, seed: int = 0,
           canvas_px: int | None = None) -> list[list[list[float]]]:
    """Trunk polylines of random poses of a category, where a sketch of usual size would sit."""
    mask = db.category_mask(None if category in (None, "", "any") else category)
    pool = torch.arange(db.num_entries) if mask is None else mask.nonzero().squeeze(1)
    if pool.numel() == 0:
        return []
    g = torch.Generator().manual_seed(seed)
    pick = pool[torch.randperm(pool.numel(), generator=g)[:n]]
    trunk = [sk.JOINT_INDEX[c] for c in sk.PARTS[0][1]]
    size = canvas_px or default_presets().canvas_px
    # a usual sketch: the pelvis a little below the middle, the figure a little larger than the database's
    frame = CanvasFrame(size, size, (size / 2, size * 0.56), 1.15 * (size / DEFAULT_CANVAS_PX), image=db.frame)
    placed = frame.place(db.entry_pixels(pick)).numpy()
    return [np.round(p[trunk], 1).tolist() for p in placed]


def hints(db: PoseDatabase, state: UIState | None, category: str = "any", fit: np.ndarray | None = None,
          presets: UIPresets | None = None) -> str:
    """The hint layer as JSON: ``{"poses": [{"w", "lines"}], "torsos", "fit", "parts", "next", "message"}``
    (``parts``: the part index of each stroke; ``next``: the part to draw next, -1 for none
    or free hand; the shadows' lines in whole pixels)."""
    return json.dumps(hint_doc(db, state, category, fit, presets))


def hint_doc(db: PoseDatabase, state: UIState | None, category: str = "any", fit: np.ndarray | None = None,
             presets: UIPresets | None = None) -> dict:
    """:func:`hints` as a dict."""
    out: dict = {"poses": [], "torsos": [], "parts": [], "next": -1 if state is not None and state.free else 0,
                 "message": ""}
    if state is None or not state.strokes:
        out["torsos"] = torsos(db, category, canvas_px=(presets or default_presets()).canvas_px)
        out["message"] = ("Draw the trunk first: head to pelvis (then shoulders, arms, legs)"
                          if not (state and state.free) else "Free hand: draw the body parts in any order")
        return out
    top = state.tops[-1]
    if top:
        s = np.array([c.score for c in top])
        span = max(float(s[0] - s[-1]), 1e-9)
        for c, j, v in zip(top, placed_joints(db, top).numpy(), s):
            out["poses"].append({"w": round(float(0.25 + 0.75 * (v - s[-1]) / span), 3), "lines": part_lines(j, 0)})
    out["parts"] = [sk.PART_NAMES.index(p) for p in state.session.parts]
    nxt = state.session.next_part()
    out["next"] = sk.PART_NAMES.index(nxt) if nxt and not state.free else -1
    n = len(state.strokes)
    if n >= sk.NUM_PARTS:
        out["message"] = f"All 7 strokes drawn. Fit the pose. (hints in {state.last_ms:.0f} ms)"
    elif state.free:
        out["message"] = f"{n} strokes: {', '.join(state.session.parts)}. (hints in {state.last_ms:.0f} ms)"
    else:
        out["message"] = f"Next: {nxt.replace('_l', ' (left)').replace('_r', ' (right)')}  ({n}/7, hints in " \
                         f"{state.last_ms:.0f} ms)"
    if fit is not None:
        out["fit"] = part_lines(np.asarray(fit))
    return out


def current_sketch(state: UIState | None) -> Sketch:
    if state is None or not state.strokes:
        raise SketchfitError("draw at least one stroke first")
    parts = state.session.parts
    size = state.presets.canvas_px
    return Sketch(size, size, [Stroke(p, s) for p, s in zip(parts, state.strokes)],
                  None if state.category == "any" else state.category, free_order=state.free)


def fit_pose(db: PoseDatabase, state: UIState | None, method: str | None = None, budget_s: float | None = 1.0,
             alternatives: int | None = None, out_dir: str | None = None) -> UIState:
    """Fit the sketch on the page with the one :class:`~sketchfit.fitting.fitter.Fitter` (the
    path ``sketchfit fit`` runs: the same sketch, method and seed give the same result);
    writes the BVH, GLB and JSON downloads; returns the state with the result.

    Args:
        method: default: the presets' method.
        budget_s: seconds of refinement (None: the presets' iteration counts decide).
        alternatives: depth alternatives (default: the presets'; the fitted pose counts).
    """
    if state is None or not state.strokes:
        raise SketchfitError("draw at least one stroke first")
    pre = state.presets
    settings = pre.fit_settings(method or pre.method, budget_s, alternatives)
    sketch = current_sketch(state)
    state.fit = state.result = Fitter(db, settings).fit(sketch, "sketchfit-ui")
    state.objective = None
    state.undo_poses, state.redo_poses = [], []
    state.files = write_downloads(sketch, state.result, downloads_folder(state, out_dir))
    return state


def choose_alternative(state: UIState, index: int, out_dir: str | None = None) -> UIState:
    """Show depth alternative ``index`` (0: the fitted pose; i: the fit's i-th alternative);
    rewrites the downloads."""
    if state is None or state.fit is None:
        raise SketchfitError("fit a pose first")
    fit = state.fit
    if not 0 <= index <= len(fit.alternatives):
        raise SketchfitError(f"no alternative {index}")
    before = state.result
    if index == 0:
        state.result = fit
    else:
        a = fit.alternatives[index - 1]
        state.result = dataclasses.replace(fit, pose=a.pose, score=a.score, chosen_alternative=index)
    if before is not None and before is not state.result:  # one undo step, as a drag is
        push_undo(state, before)
    folder = downloads_folder(state, out_dir)
    state.files = write_downloads(current_sketch(state), state.result, folder)
    return state


def write_downloads(sketch: Sketch, result: FitResult, folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "bvh": str(write_bvh(folder / "pose.bvh", result.pose.joint_rotations)),
        "glb": str(write_glb(folder / "pose.glb", result.pose.joint_rotations)),
        "view": str(write_glb(folder / "view.glb", result.pose.joint_rotations, floor=True)),  # the 3D view
        "result": str(write_json(folder / "pose.result.json", result.to_json())),
        "sketch": str(write_atomic(folder / "sketch.json", dumps_sketch(sketch))),
    }
    return files


def thumbnails(state: UIState, size: int = 160) -> list:
    """PIL images of the fitted pose and its depth alternatives, front and side (their
    difference is depth)."""
    from PIL import Image, ImageDraw

    fit = state.fit if state is not None else None
    if fit is None:
        return []
    poses = [(fit.pose, fit.score, ())] + [(a.pose, a.score, a.flipped) for a in fit.alternatives]
    out = []
    for pose, score, flipped in poses:
        j = pose.joints_camera
        img = Image.new("RGB", (size, size), "white")
        d = ImageDraw.Draw(img)
        # front view (x, y) on the left half, side view (z, y) on the right half
        s = size * 0.45 / max(1e-6, float(np.ptp(j[:, 1])) or 1.0)
        for half, ax in enumerate((0, 2)):
            cx = size * (0.25 + 0.5 * half)
            for k, (_, chain) in enumerate(sk.PARTS):
                pts = [(cx + s * j[sk.JOINT_INDEX[c], ax], size * 0.5 - s * j[sk.JOINT_INDEX[c], 1]) for c in chain]
                d.line(pts, fill=PART_HEX[k], width=2)
        d.text((3, 3), f"{score:.3f} {'+'.join(flipped) or 'fit'}", fill=(0, 0, 0))
        out.append(img)
    return out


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


def mirror_payload(state: UIState | None, serial: int) -> str:
    """The sketch mirrored left <-> right (fixed order: only with both sides of every pair drawn)."""
    sketch = current_sketch(state)
    try:
        return sketch_payload(sketch.mirrored(allow_free_order=state.free), serial, state.presets.canvas_px)
    except ValueError as e:
        raise SketchfitError(f"{e} (or switch to free hand)") from None
