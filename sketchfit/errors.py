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


class RigError(SketchfitError):
    """A character rig (a BVH or glTF skeleton given to pose) cannot be read or posed."""


class ConfigError(SketchfitError):
    """A config file or value is invalid (unknown key, wrong type, missing file)."""


class FormatError(SketchfitError):
    """A file or record (sketch, result, truth) breaks its contract (DESIGN.md).

    The message reads ``path: key: reason`` (parts left out when unknown), e.g.
    ``walk_03.json: strokes[2].points[5]: NaN is not a finite coordinate``.

    Attributes:
        path: the file (or other source) at fault, or ``None``.
        key: the key path at fault (``strokes[2].points[5]``), or ``None`` for the whole document.
        reason: the bare reason, without location.
    """

    def __init__(self, reason: str, path: str | Path | None = None, key: str | None = None):
        self.path = None if path is None else str(path)
        self.key = key
        self.reason = reason
        super().__init__("".join(f"{p}: " for p in (self.path, key) if p) + reason)

    def within(self, prefix: str | None = None, path: str | Path | None = None) -> "FormatError":
        """The same error located inside ``prefix`` (a key path) of ``path``."""
        key = ".".join(k for k in (prefix, self.key) if k) or None
        return FormatError(self.reason, path if path is not None else self.path, key)
