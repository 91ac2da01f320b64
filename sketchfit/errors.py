"""The one exception family for user-facing failures.

Every error a user can cause (a bad file, a bad map, a bad config) is a
:class:`SketchfitError`. Its message names the file, line, key or value at fault,
so the command line can print ``str(err)`` as one line and exit 2.
"""

from __future__ import annotations

from pathlib import Path


class SketchfitError(Exception):
    """Base class of every user-facing sketchfit error."""


class MotionFormatError(SketchfitError):
    """A motion file (BVH, ASF/AMC, DeepMimic) cannot be read.

    Attributes:
        path: the file at fault (or ``None``).
        line: 1-based line number at fault (or ``None``).
        reason: the bare reason, without location.
    """

    def __init__(self, reason: str, path: str | Path | None = None, line: int | None = None):
        self.path = None if path is None else str(path)
        self.line = line
        self.reason = reason
        where = ""
        if self.path is not None:
            where = self.path + (f":{line}" if line is not None else "") + ": "
        elif line is not None:
            where = f"line {line}: "
        super().__init__(where + reason)


class JointMapError(SketchfitError):
    """A joint-name map does not fit a skeleton, or a map file is malformed."""


class ConfigError(SketchfitError):
    """A config file or value is invalid (unknown key, wrong type, missing file)."""
