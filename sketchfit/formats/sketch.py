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

import json
import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..core.skeleton import NUM_PARTS, PART_MIRROR, PART_NAMES
from ..errors import FormatError
from .atomic import atomic_open

MAX_CANVAS_PX = 10_000
MAX_POINTS_PER_STROKE = 100_000
MAX_FILE_BYTES = 20 * 1024 * 1024

_TOP_KEYS = ("canvas", "strokes", "category", "order")
_CANVAS_KEYS = ("width", "height")
_STROKE_KEYS = ("part", "points")
_ORDERS = ("fixed", "free")
_FIXED_ORDER = ", ".join(PART_NAMES)


# ----------------------------------------------------------------------------- values


def _json_float(v: float) -> str:
    """A float as JSON spells it (``NaN``, ``Infinity``) or as Python's shortest repr."""
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    return repr(float(v))


def _describe(v: Any) -> str:
    """A JSON value, named for an error message."""
    if v is None:
        return "null"
    if v is True or v is False:
        return "true" if v else "false"
    if isinstance(v, str):
        return f"the string {v[:40]!r}" + ("..." if len(v) > 40 else "")
    if isinstance(v, float):
        return _json_float(v)
    if isinstance(v, int):
        s = str(v)
        return s if len(s) <= 20 else s[:8] + f"... ({len(s)} digits)"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, Mapping):
        return "an object"
    return type(v).__name__


def _canvas_size(v: Any, key: str) -> int:
    if isinstance(v, bool) or not isinstance(v, numbers.Integral):
        raise FormatError(f"expected a whole number of pixels, got {_describe(v)}", key=key)
    if not 1 <= v <= MAX_CANVAS_PX:
        raise FormatError(f"canvas size must lie in 1 .. {MAX_CANVAS_PX} px, got {int(v)}", key=key)
    return int(v)


def _check_part(part: Any, key: str = "part") -> None:
    if part is None or (isinstance(part, str) and part in PART_NAMES):
        return
    if not isinstance(part, str):
        raise FormatError(f"expected a part name or null, got {_describe(part)}", key=key)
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
            raise FormatError(f"{_json_float(v)} is not a finite coordinate", key=f"points[{i}]")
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
            raise FormatError(f"expected true or false, got {_describe(self.free_order)}", key="free_order")
        if self.category is not None and not (isinstance(self.category, str) and self.category.strip()):
            raise FormatError(f"expected a non-empty string, got {_describe(self.category)}", key="category")
        if isinstance(self.strokes, (str, bytes, Mapping)) or not isinstance(self.strokes, Iterable):
            raise FormatError(f"expected a sequence of strokes, got {_describe(self.strokes)}", key="strokes")
        strokes = tuple(self.strokes)
        object.__setattr__(self, "strokes", strokes)
        _check_count(len(strokes))
        seen: dict[str, int] = {}
        for k, s in enumerate(strokes):
            key = f"strokes[{k}]"
            if not isinstance(s, Stroke):
                raise FormatError(f"expected a Stroke, got {_describe(s)}", key=key)
            try:
                _check_bounds(s.points, self.canvas_width, self.canvas_height)
            except FormatError as e:
                raise e.within(key) from None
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


# ----------------------------------------------------------------------------- reading


def _object(v: Any, key: str | None, keys: tuple[str, ...], required: tuple[str, ...],
            strict: bool) -> Mapping:
    if not isinstance(v, Mapping):
        raise FormatError(f"expected an object, got {_describe(v)}", key=key)
    for k in required:
        if k not in v:
            raise FormatError(f"missing key {k!r}", key=key)
    if strict:
        for k in v:
            if k not in keys:
                raise FormatError(f"unknown key {k!r} (allowed: {', '.join(keys)})", key=key)
    return v


def _coordinates(raw: Any, key: str) -> list:
    """Type-check a JSON point list (fast path for lists of two floats); return it."""
    if not isinstance(raw, list):
        raise FormatError(f"expected a list of [x, y] pairs, got {_describe(raw)}", key=key)
    if len(raw) > MAX_POINTS_PER_STROKE:
        raise FormatError(
            f"{len(raw)} points in one stroke; at most {MAX_POINTS_PER_STROKE} are accepted (resample the stroke)",
            key=key)
    for i, p in enumerate(raw):
        if type(p) is list and len(p) == 2 and type(p[0]) is float and type(p[1]) is float:
            continue
        if not isinstance(p, list) or len(p) != 2:
            what = f"{len(p)} values" if isinstance(p, list) else _describe(p)
            raise FormatError(f"expected an [x, y] pair, got {what}", key=f"{key}[{i}]")
        for j, c in enumerate(p):
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise FormatError(f"expected a number, got {_describe(c)}", key=f"{key}[{i}][{j}]")
            if isinstance(c, int):
                try:
                    float(c)
                except OverflowError:
                    raise FormatError(f"{_describe(c)} is not a finite coordinate", key=f"{key}[{i}]") from None
    return raw


def parse_sketch(doc: Any, source: str | Path | None = None) -> Sketch:
    """A sketch from its JSON document (the dict :meth:`Sketch.to_dict` gives).

    Args:
        doc: the parsed JSON.
        source: the file (or other origin) named in error messages.

    Raises:
        FormatError: naming ``source`` and the key path at fault.
    """
    try:
        top = _object(doc, None, _TOP_KEYS, ("canvas", "strokes"), strict=False)
        order = top.get("order", "fixed")
        if order not in _ORDERS:
            raise FormatError(f"expected 'fixed' or 'free', got {_describe(order)}", key="order")
        free = order == "free"
        canvas = _object(top["canvas"], "canvas", _CANVAS_KEYS, _CANVAS_KEYS, strict=True)
        width = _canvas_size(canvas["width"], "canvas.width")
        height = _canvas_size(canvas["height"], "canvas.height")
        raw_strokes = top["strokes"]
        if not isinstance(raw_strokes, list):
            raise FormatError(f"expected a list of strokes, got {_describe(raw_strokes)}", key="strokes")
        _check_count(len(raw_strokes))
        strokes = []
        for k, raw in enumerate(raw_strokes):
            key = f"strokes[{k}]"
            rec = _object(raw, key, _STROKE_KEYS, _STROKE_KEYS, strict=True)
            part = rec["part"]
            _check_part(part, f"{key}.part")
            pts = _coordinates(rec["points"], f"{key}.points")
            try:
                strokes.append(Stroke(part, np.array(pts, dtype=np.float64) if pts else np.zeros((0, 2))))
            except FormatError as e:
                raise e.within(key) from None
        category = top.get("category")
        # the canvas and the order were checked above, so the constructor's keys are the file's
        return Sketch(width, height, tuple(strokes), category, free)
    except FormatError as e:
        raise e.within(path=source) from None


class _DuplicateKey(Exception):
    pass


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def load_sketch(path: str | Path) -> Sketch:
    """Read a sketch file (see the module docstring for the rules).

    Raises:
        FormatError: naming the file and, where it applies, the line and column or
            the key path at fault.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise FormatError(f"file of {size / 2**20:.1f} MiB is larger than the "
                                    f"{MAX_FILE_BYTES // 2**20} MiB a sketch may be", p)
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise FormatError("no such sketch file", p) from None
    except IsADirectoryError:
        raise FormatError("is a folder, not a sketch file", p) from None
    except OSError as e:
        raise FormatError(f"cannot read: {e.strerror or e}", p) from None
    if len(raw) > MAX_FILE_BYTES:
        raise FormatError(f"file is larger than the {MAX_FILE_BYTES // 2**20} MiB a sketch may be", p)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text (byte {e.start})", p) from None
    try:
        doc = json.loads(text, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}", p) from None
    except _DuplicateKey as e:
        raise FormatError(f"not valid JSON: duplicate key {e.args[0]!r}", p) from None
    except RecursionError:
        raise FormatError("not valid JSON: nested too deeply", p) from None
    except ValueError as e:  # e.g. an integer with too many digits
        raise FormatError(f"not valid JSON: {e}", p) from None
    return parse_sketch(doc, p)


# ----------------------------------------------------------------------------- writing


def dumps_sketch(sketch: Sketch) -> str:
    """The sketch file's text: one stroke per line, floats in shortest round-trip form."""
    doc = sketch.to_dict()
    lines = ["{", f'  "canvas": {json.dumps(doc["canvas"])},', '  "strokes": [']
    strokes = [json.dumps(s, allow_nan=False) for s in doc["strokes"]]
    lines += [f"    {s}," for s in strokes[:-1]] + [f"    {strokes[-1]}"]
    rest = [f"  {json.dumps(k)}: {json.dumps(doc[k])}" for k in ("category", "order") if k in doc]
    lines.append("  ]" + ("," if rest else ""))
    lines += [r + "," for r in rest[:-1]] + rest[-1:]
    lines.append("}")
    return "\n".join(lines) + "\n"


def save_sketch(sketch: Sketch | Mapping, path: str | Path) -> None:
    """Write a sketch file atomically: to a temporary file beside ``path``, then ``os.replace``.

    Args:
        sketch: a :class:`Sketch`, or a dict in the file's format (validated first, so an
            invalid dict raises :class:`FormatError` and touches no file).
        path: the file to write; an existing file is replaced only once the new one is
            completely written. The new file gets the default permissions (umask).
    """
    p = Path(path)
    if not isinstance(sketch, Sketch):
        sketch = parse_sketch(sketch, p)
    data = dumps_sketch(sketch).encode("utf-8")
    try:
        with atomic_open(p) as f:
            f.write(data)
    except OSError as e:
        raise FormatError(f"cannot write: {e.strerror or e}", p) from None
