"""The user's character for a fitting run or a page: a rig file, its joint map, its outputs.

:func:`load_character` reads the rig and places the canonical joints on it once (a worker
process keeps it: :func:`character_for`); :func:`write_character_pose` writes a fitted pose
onto it as ``<stem>.rig.bvh`` or ``<stem>.rig.glb``.
"""

from __future__ import annotations

import functools
import os
from pathlib import Path

import numpy as np

from ..mocap.jointmap import load_joint_map
from .mapping import RigMapping, map_rig
from .load import load_rig
from .output import posed_suffix, write_posed
from .transfer import pose_rig

#: the infix of a posed rig's file: ``<stem>.rig.bvh`` beside ``<stem>.bvh`` (the canonical skeleton)
RIG_INFIX = ".rig"


def load_character(rig: str | Path, rig_map: str | Path | None = None) -> RigMapping:
    """Read a rig and place the canonical joints on it (with ``rig_map``, a YAML joint map,
    else the built-in maps or the names).

    Raises:
        RigError, JointMapError: the rig cannot be read, or no map fits it.
    """
    return map_rig(load_rig(rig), load_joint_map(rig_map) if rig_map else None)


@functools.lru_cache(maxsize=4)
def _cached(rig: str, rig_map: str | None, stamp: tuple) -> RigMapping:
    return load_character(rig, rig_map)


def _stamp(path: str | None) -> tuple:
    try:
        st = os.stat(path)
    except (TypeError, OSError):  # none given, or missing: the reader says so
        return (path,)
    return (st.st_mtime_ns, st.st_size)


def character_for(rig: str, rig_map: str | None = None) -> RigMapping:
    """:func:`load_character`, read again only when either file changed (a worker's cache)."""
    return _cached(rig, rig_map, _stamp(rig) + _stamp(rig_map))


def character_file(out: Path, stem: str, mapping: RigMapping) -> Path:
    """Where a sketch's posed character goes: ``<stem>.rig.bvh`` or ``<stem>.rig.glb``."""
    return out / f"{stem}{RIG_INFIX}{posed_suffix(mapping.rig)}"


def write_character_pose(out: Path, stem: str, mapping: RigMapping, joint_rotations: np.ndarray) -> Path:
    """Pose the character as a fitted pose (``(16, 3)`` axis-angle) and write it (see the
    module docstring); the file written."""
    return write_posed(character_file(out, stem, mapping), pose_rig(mapping, joint_rotations))
