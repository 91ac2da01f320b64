"""The sketch file (DESIGN.md, "Sketch file"): reading and writing the JSON document of a
:class:`~sketchfit.formats.sketch.Sketch` (the rules are in :mod:`sketchfit.formats.sketch`).

Reading is strict (:mod:`sketchfit.formats.jsonio`): duplicate keys, a top level that is
not an object, and any number that is not a plain JSON number (``true`` for a
coordinate, ``"3"``) are errors; ``NaN``/``Infinity`` literals are read so that the
error can name the point that holds them. Files over ``MAX_FILE_BYTES`` are refused
before they are parsed. Writing is atomic, one stroke per line.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import FormatError
from .atomic import atomic_open
from .jsonio import describe, read_json
from .sketch import (
    _CANVAS_KEYS,
    _ORDERS,
    _STROKE_KEYS,
    _TOP_KEYS,
    MAX_FILE_BYTES,
    MAX_POINTS_PER_STROKE,
    Sketch,
    Stroke,
    _canvas_size,
    _check_count,
    _check_part,
)


def _object(v: Any, key: str | None, keys: tuple[str, ...], required: tuple[str, ...],
            strict: bool) -> Mapping:
    if not isinstance(v, Mapping):
        raise FormatError(f"expected an object, got {describe(v)}", key=key)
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
        raise FormatError(f"expected a list of [x, y] pairs, got {describe(raw)}", key=key)
    if len(raw) > MAX_POINTS_PER_STROKE:
        raise FormatError(
            f"{len(raw)} points in one stroke; at most {MAX_POINTS_PER_STROKE} are accepted (resample the stroke)",
            key=key)
    for i, p in enumerate(raw):
        if type(p) is list and len(p) == 2 and type(p[0]) is float and type(p[1]) is float:
            continue
        if not isinstance(p, list) or len(p) != 2:
            what = f"{len(p)} values" if isinstance(p, list) else describe(p)
            raise FormatError(f"expected an [x, y] pair, got {what}", key=f"{key}[{i}]")
        for j, c in enumerate(p):
            if isinstance(c, bool) or not isinstance(c, (int, float)):
                raise FormatError(f"expected a number, got {describe(c)}", key=f"{key}[{i}][{j}]")
            if isinstance(c, int):
                try:
                    float(c)
                except OverflowError:
                    raise FormatError(f"{describe(c)} is not a finite coordinate", key=f"{key}[{i}]") from None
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
            raise FormatError(f"expected 'fixed' or 'free', got {describe(order)}", key="order")
        free = order == "free"
        canvas = _object(top["canvas"], "canvas", _CANVAS_KEYS, _CANVAS_KEYS, strict=True)
        width = _canvas_size(canvas["width"], "canvas.width")
        height = _canvas_size(canvas["height"], "canvas.height")
        raw_strokes = top["strokes"]
        if not isinstance(raw_strokes, list):
            raise FormatError(f"expected a list of strokes, got {describe(raw_strokes)}", key="strokes")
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


def load_sketch(path: str | Path) -> Sketch:
    """Read a sketch file (see the module docstring for the rules).

    Raises:
        FormatError: naming the file and, where it applies, the line and column or
            the key path at fault.
    """
    p = Path(path)
    return parse_sketch(read_json(p, MAX_FILE_BYTES, what="sketch file", constants=True), p)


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
