"""Strict JSON, read in one place: files and text in, typed values out, every error a
:class:`~sketchfit.errors.FormatError` that names the file and the key path.

Strict means: UTF-8 (a BOM is allowed), a size limit checked before parsing, no
duplicate keys, and no ``NaN``/``Infinity`` literals unless the caller asks to read them
(the sketch reader does, so that its error can name the point that holds one). The
typed accessors (:func:`field`, :func:`number`, :func:`whole`, :func:`text`,
:func:`joint_array` ...) check one value each and say what they got
(``pose.joints_canvas: expected 16 [x, y] lists (one per canonical joint), got 15``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..core import skeleton as sk
from ..errors import FormatError


class _DuplicateKey(Exception):
    pass


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


def _no_constants(name: str):
    raise FormatError(f"not valid JSON: {name} is not a JSON number")


def parse_json(text: str, path: str | Path | None = None, *, constants: bool = False) -> Any:
    """Strict JSON from text (see the module docstring); errors name ``path``."""
    try:
        if constants:
            return json.loads(text, object_pairs_hook=_no_duplicates)
        return json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constants)
    except FormatError as e:
        raise e.within(path=path) from None
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}", path) from None
    except _DuplicateKey as e:
        raise FormatError(f"not valid JSON: duplicate key {e.args[0]!r}", path) from None
    except RecursionError:
        raise FormatError("not valid JSON: nested too deeply", path) from None
    except ValueError as e:  # e.g. an integer with too many digits
        raise FormatError(f"not valid JSON: {e}", path) from None


def read_json(path: str | Path, max_bytes: int, *, what: str = "file", constants: bool = False) -> Any:
    """Strict JSON from a file of at most ``max_bytes`` (refused before it is read).

    Raises:
        FormatError: naming the file: missing, a folder, too large, not UTF-8, not strict JSON.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > max_bytes:
            raise FormatError(f"file of {size / 2**20:.1f} MiB is larger than the {max_bytes // 2**20} MiB a "
                              f"{what} may be", p)
        with p.open("rb") as f:
            raw = f.read(max_bytes + 1)
    except FileNotFoundError:
        raise FormatError(f"no such {what}", p) from None
    except IsADirectoryError:
        raise FormatError(f"is a folder, not a {what}", p) from None
    except OSError as e:
        raise FormatError(f"cannot read: {e.strerror or e}", p) from None
    if len(raw) > max_bytes:
        raise FormatError(f"file is larger than the {max_bytes // 2**20} MiB a {what} may be", p)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text (byte {e.start})", p) from None
    return parse_json(text, p, constants=constants)


# ----------------------------------------------------------------------------- typed values


def json_float(v: float) -> str:
    """A float as JSON spells it (``NaN``, ``Infinity``) or as Python's shortest repr."""
    if math.isnan(v):
        return "NaN"
    if math.isinf(v):
        return "Infinity" if v > 0 else "-Infinity"
    return repr(float(v))


def describe(v: Any) -> str:
    """A JSON value, named for an error message."""
    if v is None:
        return "null"
    if v is True or v is False:
        return "true" if v else "false"
    if isinstance(v, str):
        return f"the string {v[:40]!r}" + ("..." if len(v) > 40 else "")
    if isinstance(v, float):
        return json_float(v)
    if isinstance(v, int):
        s = str(v)
        return s if len(s) <= 20 else s[:8] + f"... ({len(s)} digits)"
    if isinstance(v, (list, tuple)):
        return f"a list of {len(v)}"
    if isinstance(v, Mapping):
        return "an object"
    return type(v).__name__


def obj(v: Any, key: str | None = None, path: str | Path | None = None) -> Mapping:
    """``v`` if it is a JSON object."""
    if not isinstance(v, Mapping):
        raise FormatError(f"expected an object, got {describe(v)}", path, key)
    return v


def document(v: Any, path: str | Path | None = None) -> dict:
    """``v`` if it is a JSON object at the top level of a file."""
    if not isinstance(v, dict):
        raise FormatError(f"expected a JSON object, got {describe(v)}", path)
    return v


def string(v: Any, key: str, path: str | Path | None = None, *, what: str = "a string") -> str:
    """A JSON string (possibly empty)."""
    if not isinstance(v, str):
        raise FormatError(f"expected {what}, got {describe(v)}", path, key)
    return v


def field(o: Any, name: str, where: str | None = None, path: str | Path | None = None) -> Any:
    """``o[name]``; ``o`` must be an object holding it (``where`` is its key path)."""
    o = obj(o, where, path)
    if name not in o:
        raise FormatError(f"missing key {name!r}", path, where)
    return o[name]


def key_of(where: str | None, name: str) -> str:
    """The key path of ``name`` inside ``where``."""
    return f"{where}.{name}" if where else name


def number(v: Any, key: str, path: str | Path | None = None, *, nonneg: bool = False,
           allow_nan: bool = False) -> float:
    """A finite JSON number (``allow_nan``: or NaN, as written by a float NaN)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise FormatError(f"expected a number, got {describe(v)}", path, key)
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not (math.isfinite(f) or (allow_nan and math.isnan(f))):
        raise FormatError("expected a finite number", path, key)
    if nonneg and f < 0:
        raise FormatError(f"expected a number >= 0, got {f:g}", path, key)
    return f


def whole(v: Any, key: str, path: str | Path | None = None, *, low: int | None = None) -> int:
    """A JSON integer (not a bool), at least ``low``."""
    if isinstance(v, bool) or not isinstance(v, int):
        raise FormatError(f"expected a whole number, got {describe(v)}", path, key)
    if low is not None and v < low:
        raise FormatError(f"expected a whole number >= {low}, got {v}", path, key)
    return int(v)


def text(v: Any, key: str, path: str | Path | None = None, *, what: str = "a string") -> str:
    """A non-empty JSON string."""
    if not isinstance(v, str) or not v.strip():
        raise FormatError(f"expected {what}, got {describe(v)}", path, key)
    return v


def boolean(v: Any, key: str, path: str | Path | None = None) -> bool:
    if not isinstance(v, bool):
        raise FormatError(f"expected true or false, got {describe(v)}", path, key)
    return v


def array_of(v: Any, key: str, path: str | Path | None = None) -> list:
    """``v`` if it is a JSON list."""
    if not isinstance(v, list):
        raise FormatError(f"expected a list, got {describe(v)}", path, key)
    return v


def vector(v: Any, width: int, key: str, path: str | Path | None = None) -> np.ndarray:
    """A list of ``width`` finite numbers, as float64 ``(width,)``."""
    what = {2: "[x, y]", 3: "[x, y, z]"}.get(width, f"{width} numbers")
    if not isinstance(v, list) or len(v) != width:
        raise FormatError(f"expected {what}, got {describe(v)}", path, key)
    return np.array([number(c, f"{key}[{i}]", path) for i, c in enumerate(v)], dtype=np.float64)


def joint_array(v: Any, width: int, key: str, path: str | Path | None = None) -> np.ndarray:
    """One ``width``-vector per canonical joint, as a read-only float64 ``(16, width)``."""
    what = {2: "[x, y]", 3: "[x, y, z]"}.get(width, f"{width}-number")
    n = sk.NUM_JOINTS
    if not isinstance(v, list):
        raise FormatError(f"expected {n} {what} lists, got {describe(v)}", path, key)
    if len(v) != n:
        raise FormatError(f"expected {n} {what} lists (one per canonical joint), got {len(v)}", path, key)
    out = np.stack([vector(row, width, f"{key}[{i}]", path) for i, row in enumerate(v)])
    out.flags.writeable = False
    return out


def joint_names(v: Any, key: str, path: str | Path | None = None) -> None:
    """The 16 canonical joint names, in order."""
    if v != list(sk.JOINT_NAMES):
        raise FormatError(f"expected the 16 canonical joints in order ({', '.join(sk.JOINT_NAMES)}), "
                          f"got {describe(v) if not isinstance(v, list) else v}", path, key)
