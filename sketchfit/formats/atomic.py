"""Atomic file writes: a temporary file beside the target, then ``os.replace`` (no half-written file).

A write that is killed (SIGKILL, power loss) leaves its hidden temporary file
(``.<name>.<12 hex digits>.tmp``) behind; the first write of a process to a folder removes
such files there that are older than :data:`STALE_TMP_S` (a live write's file is younger).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import time
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

#: a temporary file this old is left over from a killed write
STALE_TMP_S = 600.0
_TMP = re.compile(r"^\..+\.[0-9a-f]{12}\.tmp$")
_CLEANED: set[str] = set()


def clean_stale_tmp(folder: str | Path, older_than_s: float = STALE_TMP_S) -> list[Path]:
    """Remove the temporary files of killed atomic writes in ``folder`` (older than
    ``older_than_s``); returns what was removed."""
    folder = Path(folder)
    now, gone = time.time(), []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return gone
    for e in entries:
        if _TMP.match(e.name) and e.is_file(follow_symlinks=False):
            with contextlib.suppress(OSError):
                if now - e.stat(follow_symlinks=False).st_mtime > older_than_s:
                    os.unlink(e.path)
                    gone.append(Path(e.path))
    return gone


@contextlib.contextmanager
def atomic_open(path: str | Path) -> Iterator[BinaryIO]:
    """Open ``path`` for writing so that it appears complete or not at all.

    Writes go to a hidden temporary file in the same folder (created with the default
    permissions, i.e. ``0o666`` less the umask), which is flushed, fsynced and renamed
    over ``path`` when the block ends; on any error it is removed and ``path`` is untouched.
    """
    path = Path(path)
    folder = os.path.abspath(path.parent)
    if folder not in _CLEANED:  # once per folder and process: leftovers of killed writes
        _CLEANED.add(folder)
        clean_stale_tmp(folder)
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(6)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (no half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path) as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def write_json(path: str | Path, obj) -> Path:
    """Write JSON (strict: NaN and infinity are errors), atomically."""
    return write_atomic(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")
