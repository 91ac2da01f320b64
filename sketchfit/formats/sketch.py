"""Sketches: the strokes a user drew, and the sketch file (DESIGN.md, "Sketch file").

A sketch file is JSON::

    {"canvas": {"width": 720, "height": 720},
     "strokes": [{"part": "trunk", "points": [[360.0, 180.5], [361.0, 184.0], ...]}, ...],
     "category": "walk"}

Points are canvas pixels, origin top-left, x right, y down, in drawing order (mouse
samples, not joints). The contract, checked by the constructors of :class:`Stroke` and
:class:`Sketch` (so a sketch built in code obeys the same rules as one read from disk):

* ``canvas``: ``width`` and ``height``, whole numbers in ``1 .. MAX_CANVAS_PX``.
* ``strokes``: 1 to 7 strokes; each has at least 2 and at most ``MAX_POINTS_PER_STROKE``
  finite points, none more than one canvas size outside the canvas (x in
  ``[-width, 2 width]``, y in ``[-height, 2 height]``, as
  :func:`sketchfit.descriptor.softbin.check_polyline` has it).
* Fixed order (the default and the paper's mode): stroke k's ``part`` is
  ``PART_NAMES[k]``, so a partial sketch is a prefix of
  ``trunk, shoulder_l, shoulder_r, arm_l, arm_r, leg_l, leg_r``.
* Free order (``"order": "free"`` in the file, ``free_order=True`` in code; the UI's
  free-hand mode): strokes come in any order; each named part appears at most once, and a
  part not known yet is ``null`` in the file and ``None`` in code (to be inferred later).
  ``None``/``null`` is the one spelling of an unknown part: ``"?"`` and other names are
  rejected. The ``order`` key is written only for free-order sketches, so fixed-order
  files are exactly DESIGN.md's format.
* ``category``: optional, a non-empty string (``null`` reads as absent).
* Unknown **top-level** keys are accepted and ignored (tools may add metadata such as
  an author or the pose a synthetic sketch came from; they are not kept, so saving a
  loaded sketch drops them). Inside ``canvas`` and the stroke records every key is
  part of the contract and an unknown one is an error.

Reading is strict JSON: duplicate keys, a top level that is not an object, and any
number that is not a plain JSON number (``true`` for a coordinate, ``"3"``) are errors;
``NaN``/``Infinity`` literals are read so that the error can name the point that holds
them. Files over ``MAX_FILE_BYTES`` are refused before they are parsed. Every error a
file can cause is a :class:`~sketchfit.errors.FormatError` that names the file
and the key path (``walk_03.json: strokes[2].points[5]: NaN is not a finite coordinate``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from ..core.skeleton import NUM_PARTS, PART_MIRROR, PART_NAMES
from ..errors import FormatError
from .jsonio import describe, json_float

MAX_CANVAS_PX = 10_000
MAX_FILE_BYTES = 20 * 1024 * 1024

# The input budget: the same in the library (Sketch, RetrievalSession.add_stroke), the CLI
# (sketch files) and the UI's stroke event. A mouse gives a few hundred points per stroke and
# a stroke of a figure is shorter than the canvas; these are far above that, and below what
# makes the work large. What is within them is described at a bounded cost (the descriptor
# resamples a stroke to at most ``softbin.MAX_DESCRIBE_POINTS`` points and
# ``softbin.MAX_INK_SAMPLES`` ink samples).
#: points in one stroke
MAX_POINTS_PER_STROKE = 100_000
#: points in all the strokes of a sketch
MAX_POINTS_PER_SKETCH = 200_000
#: a stroke's drawn length, in sizes of the canvas (its larger side)
MAX_STROKE_CANVASES = 10.0

_TOP_KEYS = ("canvas", "strokes", "category", "order")
_CANVAS_KEYS = ("width", "height")
_STROKE_KEYS = ("part", "points")
_ORDERS = ("fixed", "free")
_FIXED_ORDER = ", ".join(PART_NAMES)


# ----------------------------------------------------------------------------- values


def _canvas_size(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise FormatError(f"expected a whole number of pixels, got {describe(v)}", key=key)
    if not 1 <= v <= MAX_CANVAS_PX:
        raise FormatError(f"canvas size must lie in 1 .. {MAX_CANVAS_PX} px, got {int(v)}", key=key)
    return int(v)


def _check_part(part: Any, key: str = "part") -> None:
    if part is None or (isinstance(part, str) and part in PART_NAMES):
        return
    if not isinstance(part, str):
        raise FormatError(f"expected a part name or null, got {describe(part)}", key=key)
    hint = " (write null for a part to be inferred later)" if part.strip() in ("?", "", "unknown") else ""
    raise FormatError(f"unknown part {part!r}{hint}; parts are {_FIXED_ORDER}", key=key)


def _points_array(points: Any) -> np.ndarray:
    """``points`` as a fresh read-only ``(N, 2)`` float64 array; errors keyed ``points``."""
    if isinstance(points, torch.Tensor):
        points = points.detach().cpu().numpy()
    try:
        arr = np.asarray(points)
    except (ValueError, TypeError):  # ragged nesting
        raise FormatError("points must be a list of [x, y] pairs", key="points") from None
    if arr.dtype.kind not in "iuf":
        raise FormatError(f"points must be numbers, got dtype {arr.dtype}", key="points")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise FormatError(f"points must be (N, 2), got shape {tuple(arr.shape)}", key="points")
    if arr.shape[0] > MAX_POINTS_PER_STROKE:
        raise FormatError(
            f"{arr.shape[0]} points in one stroke; at most {MAX_POINTS_PER_STROKE} are accepted "
            "(resample the stroke)", key="points")
    out = np.array(arr, dtype=np.float64, order="C", copy=True)
    out.flags.writeable = False
    return out


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True, eq=False)
class Stroke:
    """One drawn stroke.

    Attributes:
        part: the body part (one of :data:`~sketchfit.core.skeleton.PART_NAMES`), or ``None``
            for a part not known yet (free-order sketches only).
        points: ``(N, 2)`` float64 canvas pixels (x right, y down), in drawing order,
            N >= 2; stored as a read-only copy.
    """

    part: str | None
    points: np.ndarray

    def __post_init__(self) -> None:
        _check_part(self.part)
        pts = _points_array(self.points)
        if pts.shape[0] < 2:
            raise FormatError(f"a stroke needs at least 2 points, got {pts.shape[0]}", key="points")
        bad = ~np.isfinite(pts).all(axis=1)
        if bad.any():
            i = int(np.argmax(bad))
            v = pts[i][~np.isfinite(pts[i])][0]
            raise FormatError(f"{json_float(v)} is not a finite coordinate", key=f"points[{i}]")
        object.__setattr__(self, "points", pts)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Stroke):
            return NotImplemented
        return self.part == other.part and np.array_equal(self.points, other.points)

    def __hash__(self) -> int:
        return hash((self.part, self.points.shape[0]))

    def __repr__(self) -> str:
        return f"Stroke(part={self.part!r}, points=<{self.points.shape[0]}x2>)"

    def to_dict(self) -> dict:
        """``{"part": ..., "points": [[x, y], ...]}`` (``None`` part as ``None``)."""
        return {"part": self.part, "points": self.points.tolist()}


def stroke_budget(points, canvas_px: float) -> str | None:
    """Why a stroke's ``(N, 2)`` points exceed the input budget (too many points, drawn too
    long for a canvas whose larger side is ``canvas_px``), or None when they are within it."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[0] > MAX_POINTS_PER_STROKE:
        return f"{pts.shape[0]} points in one stroke; at most {MAX_POINTS_PER_STROKE} are accepted (resample it)"
    length = float(np.sqrt((np.diff(pts, axis=0) ** 2).sum(-1)).sum()) if pts.shape[0] > 1 else 0.0
    if length > MAX_STROKE_CANVASES * canvas_px:
        return (f"the stroke is {length:.0f} px long, {length / canvas_px:.1f} times the canvas; at most "
                f"{MAX_STROKE_CANVASES:g} times ({MAX_STROKE_CANVASES * canvas_px:.0f} px) is accepted")
    return None


def _check_bounds(pts: np.ndarray, width: int, height: int) -> None:
    lo = np.array([-width, -height], dtype=np.float64)
    hi = -2.0 * lo
    bad = ((pts < lo) | (pts > hi)).any(axis=1)
    if bad.any():
        i = int(np.argmax(bad))
        x, y = pts[i]
        raise FormatError(
            f"({x:g}, {y:g}) lies more than a canvas size outside the {width}x{height} canvas "
            f"(x must lie in [{-width}, {2 * width}], y in [{-height}, {2 * height}])", key=f"points[{i}]")


@dataclass(frozen=True)
class Sketch:
    """A sketch: the canvas, 1 to 7 strokes and an optional category.

    Attributes:
        canvas_width, canvas_height: canvas size, whole pixels in ``1 .. MAX_CANVAS_PX``.
        strokes: the strokes in drawing order (see the module docstring for the rules of
            the fixed and the free order); a list is stored as a tuple.
        category: the chosen semantic category (``"walk"``), or ``None``.
        free_order: strokes in any order, parts unique, ``None`` parts allowed.

    Raises:
        FormatError: the arguments break the contract; its key names the field
            (``canvas_width``, ``strokes[2].points[5]``).
    """

    canvas_width: int
    canvas_height: int
    strokes: tuple[Stroke, ...]
    category: str | None = None
    free_order: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "canvas_width", _canvas_size(self.canvas_width, "canvas_width"))
        object.__setattr__(self, "canvas_height", _canvas_size(self.canvas_height, "canvas_height"))
        if not isinstance(self.free_order, bool):
            raise FormatError(f"expected true or false, got {describe(self.free_order)}", key="free_order")
        if self.category is not None and not (isinstance(self.category, str) and self.category.strip()):
            raise FormatError(f"expected a non-empty string, got {describe(self.category)}", key="category")
        if isinstance(self.strokes, (str, bytes, Mapping)) or not isinstance(self.strokes, Iterable):
            raise FormatError(f"expected a sequence of strokes, got {describe(self.strokes)}", key="strokes")
        strokes = tuple(self.strokes)
        object.__setattr__(self, "strokes", strokes)
        _check_count(len(strokes))
        seen: dict[str, int] = {}
        total = 0
        for k, s in enumerate(strokes):
            key = f"strokes[{k}]"
            if not isinstance(s, Stroke):
                raise FormatError(f"expected a Stroke, got {describe(s)}", key=key)
            try:
                _check_bounds(s.points, self.canvas_width, self.canvas_height)
            except FormatError as e:
                raise e.within(key) from None
            why = stroke_budget(s.points, max(self.canvas_width, self.canvas_height))
            if why is not None:
                raise FormatError(why, key=f"{key}.points")
            total += s.points.shape[0]
            if total > MAX_POINTS_PER_SKETCH:
                raise FormatError(f"the strokes up to this one hold {total} points; at most {MAX_POINTS_PER_SKETCH} "
                                  "in a sketch are accepted", key=f"{key}.points")
            if not self.free_order:
                if s.part != PART_NAMES[k]:
                    got = "null (an unknown part, allowed only in free-order sketches)" if s.part is None \
                        else repr(s.part)
                    raise FormatError(
                        f"expected {PART_NAMES[k]!r} (strokes come in the fixed order {_FIXED_ORDER}), got {got}",
                        key=f"{key}.part")
            elif s.part is not None:
                if s.part in seen:
                    raise FormatError(f"part {s.part!r} is drawn twice (first as strokes[{seen[s.part]}])",
                                            key=f"{key}.part")
                seen[s.part] = k

    # ------------------------------------------------------------------ views

    @property
    def parts(self) -> tuple[str | None, ...]:
        """The part of each stroke, in drawing order."""
        return tuple(s.part for s in self.strokes)

    @property
    def next_part(self) -> str | None:
        """Fixed order: the part the next stroke must be (``None`` when all 7 are drawn).
        Free order: always ``None``."""
        if self.free_order or len(self.strokes) >= NUM_PARTS:
            return None
        return PART_NAMES[len(self.strokes)]

    def polylines(self, dtype: torch.dtype = torch.float64,
                  device: torch.device | str | None = None) -> list[torch.Tensor]:
        """The strokes' points as ``(N_i, 2)`` tensors (copies), for
        :func:`sketchfit.descriptor.softbin.arp_from_polylines`."""
        return [torch.tensor(s.points, dtype=dtype, device=device) for s in self.strokes]

    def to_dict(self) -> dict:
        """The sketch file's JSON document (``order`` only when free, ``category`` only when set)."""
        doc: dict[str, Any] = {
            "canvas": {"width": self.canvas_width, "height": self.canvas_height},
            "strokes": [s.to_dict() for s in self.strokes],
        }
        if self.category is not None:
            doc["category"] = self.category
        if self.free_order:
            doc["order"] = "free"
        return doc

    # ------------------------------------------------------------------ edits (new sketches)

    def _replace(self, strokes: Iterable[Stroke], free_order: bool | None = None) -> Sketch:
        return Sketch(self.canvas_width, self.canvas_height, tuple(strokes), self.category,
                      self.free_order if free_order is None else free_order)

    def with_stroke(self, stroke: Stroke) -> Sketch:
        """This sketch with ``stroke`` drawn last (in fixed order it must be :attr:`next_part`)."""
        return self._replace(self.strokes + (stroke,))

    def without_last(self) -> Sketch:
        """Undo: this sketch without its last stroke.

        Raises:
            ValueError: the sketch has one stroke; a sketch holds at least one, so a caller
                that undoes the first stroke keeps "no sketch" itself (e.g. as ``None``).
        """
        if len(self.strokes) <= 1:
            raise ValueError("cannot undo the only stroke: a sketch holds 1 to 7 strokes")
        return self._replace(self.strokes[:-1])

    def mirrored(self, *, allow_free_order: bool = False) -> Sketch:
        """The sketch mirrored left <-> right: ``x -> width - x``, ``_l`` and ``_r`` parts swapped.

        Each stroke keeps its drawing direction. A free-order sketch keeps its stroke
        order. A fixed-order sketch is reordered into the fixed order; that works when its
        sides come in pairs (1, 3, 5 or 7 strokes). An unpaired side (e.g. trunk and
        shoulder_l, which mirror to trunk and shoulder_r) has no fixed-order mirror: then
        ``allow_free_order=True`` returns a free-order sketch (strokes in the original
        drawing order), and otherwise this raises.

        ``x -> width - x`` is exact for the coordinates of a 1/2^k pixel grid; mirroring
        twice may move other coordinates by a rounding error.

        Raises:
            ValueError: a fixed-order sketch with an unpaired side and ``allow_free_order=False``.
        """
        w = float(self.canvas_width)
        flipped = []
        for s in self.strokes:
            pts = s.points.copy()
            pts[:, 0] = w - pts[:, 0]
            part = None if s.part is None else PART_NAMES[PART_MIRROR[PART_NAMES.index(s.part)]]
            flipped.append(Stroke(part, pts))
        if self.free_order:
            return self._replace(flipped)
        order = sorted(flipped, key=lambda s: PART_NAMES.index(s.part))
        if [s.part for s in order] == list(PART_NAMES[: len(order)]):
            return self._replace(order)
        if allow_free_order:
            return self._replace(flipped, free_order=True)
        missing = [p for p in PART_NAMES[: len(order)] if p not in {s.part for s in order}]
        raise ValueError(
            f"the mirror of this {len(self.strokes)}-stroke sketch lacks {', '.join(missing)}, so it has no "
            "fixed-order form; pass allow_free_order=True for a free-order mirror")

    def translated(self, dx: float, dy: float) -> Sketch:
        """Every point moved by ``(dx, dy)`` pixels (the result must stay near the canvas)."""
        d = np.array([dx, dy], dtype=np.float64)
        if not np.isfinite(d).all():
            raise ValueError(f"translation must be finite, got ({dx}, {dy})")
        return self._replace(Stroke(s.part, s.points + d) for s in self.strokes)

    def scaled(self, factor: float, origin: tuple[float, float] | None = None) -> Sketch:
        """Every point scaled by ``factor`` > 0 about ``origin`` (pixels; default the canvas centre)."""
        if not (math.isfinite(factor) and factor > 0):
            raise ValueError(f"scale factor must be positive and finite, got {factor}")
        o = np.array(origin if origin is not None else (self.canvas_width / 2.0, self.canvas_height / 2.0),
                     dtype=np.float64)
        if o.shape != (2,) or not np.isfinite(o).all():
            raise ValueError(f"origin must be a finite (x, y) pair, got {origin}")
        return self._replace(Stroke(s.part, o + factor * (s.points - o)) for s in self.strokes)


def _check_count(n: int) -> None:
    if not 1 <= n <= NUM_PARTS:
        got = "none" if n == 0 else str(n)
        raise FormatError(f"a sketch holds 1 to {NUM_PARTS} strokes (one per part), got {got}", key="strokes")
