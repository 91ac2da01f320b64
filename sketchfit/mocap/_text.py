"""Reading a text motion file: one place for encodings, line endings and file errors."""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import MotionFormatError

_NEWLINE = re.compile(r"\r\n|\r|\n")


def read_lines(path: Path, what: str = "file") -> list[str]:
    """The file's lines, split on LF, CRLF or CR only (so line numbers match editors).

    A UTF-8 byte-order mark is dropped; undecodable bytes become U+FFFD.

    Raises:
        MotionFormatError: the file is missing, a folder, or unreadable.
    """
    try:
        text = path.read_text(encoding="utf-8-sig", errors="replace")
    except FileNotFoundError:
        raise MotionFormatError(f"no such {what}", path) from None
    except IsADirectoryError:
        raise MotionFormatError(f"is a folder, not a {what}", path) from None
    except OSError as e:
        raise MotionFormatError(f"cannot read: {e.strerror}", path) from None
    lines = _NEWLINE.split(text)
    if lines and lines[-1] == "":
        lines.pop()
    return lines
