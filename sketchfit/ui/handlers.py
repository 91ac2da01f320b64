"""The sketching interface's logic, free of Gradio: typed functions the UI calls and tests call.

The page owns the user's strokes (``canvas.js``); after every stroke it sends the whole
list. :func:`update_strokes` brings the user's :class:`UIState` to that list (one more
stroke: ``add_stroke``; one fewer: ``undo``; anything else, or another category or mode:
a fresh session) and :func:`hints` turns the top matches into the shadow lines drawn
under the strokes: the closer the pose, the wider and brighter.
"""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.pose import local_rotvecs
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.atomic import write_atomic, write_json
from ..formats.glb import write_glb
from ..formats.records import Candidate
from ..formats.sketch import Sketch, Stroke, dumps_sketch, parse_sketch
from ..mocap.bvh import write_bvh
from ..refine.pipeline import RefineConfig, objective_for, refine
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from ..retrieval.session import RetrievalSession, placed_joints, seed_candidates

CANVAS_PX = DEFAULT_CANVAS_PX
MAX_UPLOAD_BYTES = 2 * 2**20


@dataclass
class UIState:
    """One user's state (a ``gr.State``: every page load has its own)."""

    category: str = "any"
    free: bool = False
    strokes: list[np.ndarray] = field(default_factory=list)
    session: RetrievalSession | None = None
    tops: list[list[Candidate]] = field(default_factory=list)  # top list after each stroke
    result: dict | None = None
    files: dict[str, str] = field(default_factory=dict)
    last_ms: float = 0.0


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and np.allclose(a, b, atol=1e-6)


def parse_strokes(payload) -> list[np.ndarray]:
    """The page's stroke list -> ``(N, 2)`` arrays (strokes of fewer than 2 points dropped)."""
    out = []
    for s in payload or []:
        pts = np.asarray(s["points"] if isinstance(s, dict) else s, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] >= 2 and np.isfinite(pts).all():
            out.append(pts)
    if len(out) > sk.NUM_PARTS:
        raise SketchfitError(f"at most {sk.NUM_PARTS} strokes, got {len(out)}")
    return out


def update_strokes(db: PoseDatabase, state: UIState | None, strokes: list[np.ndarray], category: str = "any",
                   free: bool = False) -> UIState:
    """Bring ``state`` to ``strokes`` (see the module docstring); returns the (new) state."""
    t0 = time.perf_counter()
    cat = category or "any"
    if state is None or state.category != cat or state.free != free or state.session is None:
        state = UIState(category=cat, free=free)
        state.session = RetrievalSession(db, category=None if cat == "any" else cat, canvas_px=CANVAS_PX,
                                         order="free" if free else "fixed", index="auto")  # LSH if built
    keep = 0
    while keep < min(len(state.strokes), len(strokes)) and _same(state.strokes[keep], strokes[keep]):
        keep += 1
    while len(state.strokes) > keep:  # undone, or changed from stroke `keep` on: back to there
        state.session.undo()
        state.strokes.pop()
        state.tops.pop()
    for pts in strokes[len(state.strokes):]:
        state.tops.append(state.session.add_stroke(pts))
        state.strokes.append(pts)
    state.result = None
    state.last_ms = 1e3 * (time.perf_counter() - t0)
    return state


def _lines(joints: np.ndarray) -> list[list[list[float]]]:
    return [np.round(joints[[sk.JOINT_INDEX[c] for c in chain]], 1).tolist() for _, chain in sk.PARTS]


def torsos(db: PoseDatabase, category: str = "any", n: int = 12, seed: int = 0) -> list[list[list[float]]]:
    """Trunk polylines of random poses of a category, where a sketch of usual size would sit."""
    mask = db.category_mask(None if category in (None, "", "any") else category)
    pool = torch.arange(db.num_entries) if mask is None else mask.nonzero().squeeze(1)
    if pool.numel() == 0:
        return []
    g = torch.Generator().manual_seed(seed)
    pick = pool[torch.randperm(pool.numel(), generator=g)[:n]]
    trunk = [sk.JOINT_INDEX[c] for c in sk.PARTS[0][1]]
    frame = CanvasFrame(CANVAS_PX, CANVAS_PX, (CANVAS_PX / 2, CANVAS_PX * 0.56), 1.15, image=db.frame)
    placed = frame.place(db.entry_pixels(pick)).numpy()
    return [np.round(p[trunk], 1).tolist() for p in placed]


def hints(db: PoseDatabase, state: UIState | None, category: str = "any", fit: np.ndarray | None = None) -> str:
    """The hint layer as JSON: ``{"poses": [{"w", "lines"}], "torsos", "fit", "parts", "message"}``."""
    out: dict = {"poses": [], "torsos": [], "parts": [], "message": ""}
    if state is None or not state.strokes:
        out["torsos"] = torsos(db, category)
        out["message"] = ("Draw the trunk first: head to pelvis (then shoulders, arms, legs)"
                          if not (state and state.free) else "Free hand: draw the body parts in any order")
        return json.dumps(out)
    top = state.tops[-1]
    if top:
        s = np.array([c.score for c in top])
        span = max(float(s[0] - s[-1]), 1e-9)
        for c, j, v in zip(top, placed_joints(db, top).numpy(), s):
            out["poses"].append({"w": round(float(0.25 + 0.75 * (v - s[-1]) / span), 3), "lines": _lines(j)})
    out["parts"] = [sk.PART_NAMES.index(p) for p in state.session.parts]
    nxt = state.session.next_part()
    n = len(state.strokes)
    if n >= sk.NUM_PARTS:
        out["message"] = f"All 7 strokes drawn. Fit the pose. (hints in {state.last_ms:.0f} ms)"
    elif state.free:
        out["message"] = f"{n} strokes: {', '.join(state.session.parts)}. (hints in {state.last_ms:.0f} ms)"
    else:
        out["message"] = f"Next: {nxt.replace('_l', ' (left)').replace('_r', ' (right)')}  ({n}/7, hints in " \
                         f"{state.last_ms:.0f} ms)"
    if fit is not None:
        out["fit"] = _lines(np.asarray(fit))
    return json.dumps(out)


def current_sketch(state: UIState | None) -> Sketch:
    if state is None or not state.strokes:
        raise SketchfitError("draw at least one stroke first")
    parts = state.session.parts
    return Sketch(CANVAS_PX, CANVAS_PX, [Stroke(p, s) for p, s in zip(parts, state.strokes)],
                  None if state.category == "any" else state.category, free_order=state.free)


def fit_pose(db: PoseDatabase, state: UIState | None, method: str = "pso+grad", budget_s: float = 1.0,
             alternatives: int = 4, out_dir: str | None = None) -> UIState:
    """Refine the top match; writes BVH, GLB and JSON downloads; returns the state with the result."""
    if state is None or not state.strokes:
        raise SketchfitError("draw at least one stroke first")
    seeds = seed_candidates(state.tops)
    strokes = dict(state.session.drawn_strokes())
    r = refine(db, strokes, seeds, method, RefineConfig(iterations=400, grad_steps=400),
               time_budget_s=budget_s, alternatives=alternatives, canvas_px=CANVAS_PX)
    sketch = current_sketch(state)
    result = {"sketch": "sketchfit-ui", "candidates": [c.to_json() for c in state.tops[-1]],
              "pose": r.pose_dict(), "score": r.score, "method": method,
              "timing_ms": {"retrieval": state.last_ms, "refinement": 1e3 * r.seconds},
              "start_score": r.start_score, "history": list(r.history)}
    alts = []
    obj = objective_for(db, strokes, seeds[0], canvas_px=CANVAS_PX)  # the frame refine used
    for pose, score, flipped in r.alternatives:
        with torch.no_grad():
            joints = obj.joints(pose[None])[0].numpy()
            canvas = obj.pixels(pose[None])[0].numpy()
        alts.append({"flipped": list(flipped), "score": score, "joint_rotations": local_rotvecs(pose).tolist(),
                     "joints_camera": joints.tolist(), "joints_canvas": canvas.tolist()})
    result["alternatives"] = alts
    state.result = result
    folder = Path(out_dir or tempfile.mkdtemp(prefix="sketchfit-"))
    state.files = write_downloads(sketch, result, folder)
    return state


def choose_alternative(state: UIState, index: int, out_dir: str | None = None) -> UIState:
    """Make depth alternative ``index`` (0 = the fitted pose) the result; rewrites the downloads."""
    if state is None or state.result is None:
        raise SketchfitError("fit a pose first")
    alts = state.result.get("alternatives") or []
    if not 0 <= index < len(alts):
        raise SketchfitError(f"no alternative {index}")
    a = alts[index]
    pose = dict(state.result["pose"], joints_camera=a["joints_camera"], joints_canvas=a["joints_canvas"],
                joint_rotations=a["joint_rotations"], root_orientation=a["joint_rotations"][0])
    state.result = dict(state.result, pose=pose, score=a["score"], chosen_alternative=index)
    folder = Path(out_dir or tempfile.mkdtemp(prefix="sketchfit-"))
    state.files = write_downloads(current_sketch(state), state.result, folder)
    return state


def write_downloads(sketch: Sketch, result: dict, folder: Path) -> dict[str, str]:
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "bvh": str(write_bvh(folder / "pose.bvh", np.asarray(result["pose"]["joint_rotations"]))),
        "glb": str(write_glb(folder / "pose.glb", np.asarray(result["pose"]["joints_camera"]))),
        "result": str(write_json(folder / "pose.result.json", result)),
        "sketch": str(write_atomic(folder / "sketch.json", dumps_sketch(sketch))),
    }
    return files


def thumbnails(state: UIState, size: int = 160) -> list:
    """PIL images of the depth alternatives seen from the side (their difference is depth)."""
    from PIL import Image, ImageDraw

    out = []
    for a in (state.result or {}).get("alternatives", []):
        j = np.asarray(a["joints_camera"])
        img = Image.new("RGB", (size, size), "white")
        d = ImageDraw.Draw(img)
        # front view (x, y) on the left half, side view (z, y) on the right half
        s = size * 0.45 / max(1e-6, float(np.ptp(j[:, 1])) or 1.0)
        for half, (ax, sign) in enumerate(((0, 1.0), (2, 1.0))):
            cx = size * (0.25 + 0.5 * half)
            for k, (_, chain) in enumerate(sk.PARTS):
                pts = [(cx + sign * s * j[sk.JOINT_INDEX[c], ax], size * 0.5 - s * j[sk.JOINT_INDEX[c], 1])
                       for c in chain]
                d.line(pts, fill=("#222", "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b")[k],
                       width=2)
        d.text((3, 3), f"{a['score']:.3f} {'+'.join(a['flipped']) or 'fit'}", fill=(0, 0, 0))
        out.append(img)
    return out


def load_payload(text: bytes | str, serial: int) -> str:
    """A sketch file's strokes as the page's ``load`` prop (JSON); raises SketchFormatError."""
    if isinstance(text, bytes):
        if len(text) > MAX_UPLOAD_BYTES:
            raise SketchfitError(f"the file is {len(text) / 2**20:.1f} MiB; a sketch may be at most "
                                 f"{MAX_UPLOAD_BYTES // 2**20} MiB")
        text = text.decode("utf-8", errors="replace")
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise SketchfitError(f"not a sketch file: not valid JSON ({e.msg}, line {e.lineno})") from None
    sketch = parse_sketch(doc, "upload")
    return sketch_payload(sketch, serial)


def sketch_payload(sketch: Sketch, serial: int) -> str:
    f = CANVAS_PX / max(sketch.canvas_width, sketch.canvas_height)
    return json.dumps({"serial": serial, "strokes": [{"part": s.part, "points": (np.asarray(s.points) * f).round(2)
                                                      .tolist()} for s in sketch.strokes]})


def mirror_payload(state: UIState | None, serial: int) -> str:
    """The sketch mirrored left <-> right (fixed order: only with both sides of every pair drawn)."""
    sketch = current_sketch(state)
    try:
        return sketch_payload(sketch.mirrored(allow_free_order=state.free), serial)
    except ValueError as e:
        raise SketchfitError(f"{e} (or switch to free hand)") from None
