"""Motion capture in: one module per file format (BVH read and write, ASF/AMC, DeepMimic),
joint-name maps, retargeting to the canonical skeleton, contact sheets.

:func:`load_motion` picks the reader from the file.
"""

from __future__ import annotations

from .deepmimic import default_clip_paths
from .load import find_asf, load_motion
from .motion import Motion
from .retarget import CanonicalMotion, retarget

__all__ = ["CanonicalMotion", "Motion", "default_clip_paths", "find_asf", "load_motion", "retarget"]
