"""Motion capture in: one module per file format (BVH read and write, ASF/AMC, DeepMimic),
the table of readers by extension, joint-name maps, retargeting to the canonical skeleton.

:func:`load_motion` picks the reader from the file and :func:`motion_files` finds a folder's
motion files, both through :data:`~sketchfit.mocap.load.READERS`; :func:`register_reader`
adds a format (from a plugin module too).
"""

from __future__ import annotations

from .deepmimic import default_clip_paths
from .load import READERS, MotionReader, find_asf, load_motion, motion_files, register_reader
from .motion import Motion
from .retarget import CanonicalMotion, retarget

__all__ = ["READERS", "CanonicalMotion", "Motion", "MotionReader", "default_clip_paths", "find_asf", "load_motion",
           "motion_files", "register_reader", "retarget"]
