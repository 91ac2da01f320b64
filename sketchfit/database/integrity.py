"""A database file's checksums (format 5): a CRC-32 per array and of the large arrays' edges.

:func:`integrity` makes the record :func:`sign_arrays` stores as the member ``integrity``;
:func:`damaged` names the arrays that no longer match it, at their edges only for the arrays of
:data:`LAZY_BYTES` or more (what every open checks) or every byte (what a verify checks). A
version 4 file has one checksum over every array (:func:`array_checksum`), checked in full.
See :mod:`sketchfit.database.store` for what is checked when.
"""

from __future__ import annotations

import json
import zlib
from pathlib import Path

import numpy as np

from .table import DatabaseError

#: arrays of this many bytes or more are checked at their edges on open, in full on demand
LAZY_BYTES = 64 << 20
EDGE_BYTES = 1 << 20


def _crc_bytes(a: np.ndarray, crc: int, start: int = 0, stop: int | None = None) -> int:
    """CRC-32 of bytes ``[start, stop)`` of an array, continuing ``crc``. A memory-mapped array
    is read from its file in chunks: the pages stay in the page cache, not in this process (a
    mapping is resident only where a session reads it)."""
    stop = a.nbytes if stop is None else min(stop, a.nbytes)
    if isinstance(a, np.memmap) and a.flags.c_contiguous and a.filename:
        with open(a.filename, "rb") as fh:
            fh.seek(a.offset + start)
            left = stop - start
            while left > 0:
                chunk = fh.read(min(left, 1 << 24))
                if not chunk:
                    raise ValueError("an array is cut short")
                crc = zlib.crc32(chunk, crc)
                left -= len(chunk)
        return crc
    return zlib.crc32(np.ascontiguousarray(a).reshape(-1).view(np.uint8)[start:stop], crc)  # (zero-size too)


def array_checksum(arrays: dict[str, np.ndarray]) -> str:
    """CRC-32 over every array's name, dtype, shape and bytes (fast: about 1 GB/s, no copies):
    the one checksum of a version 4 file."""
    crc = 0
    for k in sorted(arrays):
        a = arrays[k]
        crc = _crc_bytes(a, zlib.crc32(f"{k}|{a.dtype}|{a.shape}".encode(), crc))
    return f"crc32:{crc:08x}"


def _head(name: str, a: np.ndarray) -> int:
    return zlib.crc32(f"{name}|{a.dtype}|{a.shape}".encode())


def array_crc(name: str, a: np.ndarray) -> str:
    """One array's CRC-32 over its name, dtype, shape and every byte."""
    return f"{_crc_bytes(a, _head(name, a)):08x}"


def edge_crc(name: str, a: np.ndarray) -> str:
    """One array's CRC-32 over its name, dtype, shape and its first and last :data:`EDGE_BYTES`."""
    crc = _crc_bytes(a, _head(name, a), 0, EDGE_BYTES)
    return f"{_crc_bytes(a, crc, max(EDGE_BYTES, a.nbytes - EDGE_BYTES)):08x}"


def integrity(arrays: dict[str, np.ndarray]) -> dict:
    """The ``integrity`` member of a version 5 file: ``{"crc": {name: crc}, "edges": {name: crc}}``
    (edges: the arrays of :data:`LAZY_BYTES` or more)."""
    return {"crc": {k: array_crc(k, a) for k, a in sorted(arrays.items())},
            "edges": {k: edge_crc(k, a) for k, a in sorted(arrays.items()) if a.nbytes >= LAZY_BYTES}}


def sign_arrays(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``arrays`` (a file's, without its ``integrity`` or ``checksum``) with their ``integrity``
    member, as :func:`save_database` writes it (tests change an array and sign again)."""
    out = {k: v for k, v in arrays.items() if k not in ("integrity", "checksum")}
    out["integrity"] = np.frombuffer(json.dumps(integrity(out), sort_keys=True).encode("ascii"), dtype=np.uint8)
    return out


def read_integrity(path: Path, arrays: dict) -> dict:
    """The ``integrity`` member (``arrays`` loses it), checked for shape: it names every array."""
    try:
        doc = json.loads(arrays.pop("integrity").tobytes().decode("ascii"))
        crc, edges = doc["crc"], doc["edges"]
        if not (isinstance(crc, dict) and isinstance(edges, dict)):
            raise TypeError
    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError):
        raise DatabaseError(f"{path}: corrupt integrity record; rebuild it") from None
    if set(crc) != set(arrays):
        raise DatabaseError(f"{path}: its arrays are not those it was written with "
                            f"(missing {sorted(set(crc) - set(arrays))}, extra {sorted(set(arrays) - set(crc))})")
    return doc


def damaged(path: Path, arrays: dict, every_byte: bool) -> tuple[list[str], bool]:
    """The names of the arrays that do not match their checksums (``arrays`` loses its
    ``integrity`` or ``checksum`` member), and whether the file has one per array. Without
    ``every_byte`` the arrays of :data:`LAZY_BYTES` or more are checked at their edges only.
    A version 4 file's one checksum is checked in full: ``["checksum"]`` when it fails."""
    if "integrity" not in arrays:
        stored = arrays.pop("checksum").tobytes().decode("ascii", errors="replace")
        return ([] if array_checksum(arrays) == stored else ["checksum"]), False
    doc = read_integrity(path, arrays)

    def bad(k: str, a: np.ndarray) -> bool:
        if a.nbytes >= LAZY_BYTES and not every_byte:
            return edge_crc(k, a) != doc["edges"].get(k)
        return array_crc(k, a) != doc["crc"][k]

    return [k for k, a in sorted(arrays.items()) if bad(k, a)], True
