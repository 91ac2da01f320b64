"""Mocap readers. :func:`load_motion` picks the reader from the file.

* ``.bvh``: :func:`sketchfit.mocap.bvh.read_bvh`
* ``.amc``: :func:`sketchfit.mocap.asfamc.read_amc`; its skeleton is ``asf`` when given,
  else the ``.asf`` of the same stem beside it, else the only ``.asf`` in its folder
* ``.txt`` / ``.json`` holding a DeepMimic ``Frames`` list: :func:`sketchfit.mocap.deepmimic.read_deepmimic`
"""

from __future__ import annotations

from pathlib import Path

from ..errors import MotionFormatError
from .asfamc import read_amc, read_asf
from .bvh import read_bvh
from .deepmimic import default_clip_paths, is_deepmimic_file, read_deepmimic
from .motion import Motion

__all__ = ["default_clip_paths", "find_asf", "is_deepmimic_file", "load_motion", "read_amc", "read_asf",
           "read_bvh", "read_deepmimic"]


def find_asf(amc: str | Path, asf: str | Path | None = None) -> Path:
    """The skeleton file of an AMC motion (see the module docstring)."""
    amc = Path(amc)
    if asf is not None:
        asf = Path(asf)
        if not asf.is_file():
            raise MotionFormatError("no such ASF file (given with --asf or a source's `asf:`)", asf)
        return asf
    same = amc.with_suffix(".asf")
    if same.is_file():
        return same
    for alt in (amc.with_suffix(".ASF"),):
        if alt.is_file():
            return alt
    candidates = sorted(q for q in amc.parent.glob("*") if q.suffix.lower() == ".asf")
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise MotionFormatError(
            f"no skeleton for this AMC: no {same.name} and no .asf in its folder; give one with --asf "
            "(inspect, synth-sketches) or as the source's `asf:` (a build-db config)", amc)
    names = ", ".join(c.name for c in candidates)
    raise MotionFormatError(f"no {same.name} and several .asf files in its folder ({names}); pick one with --asf "
                            "(inspect, synth-sketches) or as the source's `asf:` (a build-db config)", amc)


def load_motion(path: str | Path, *, asf: str | Path | None = None, unit_m: float | None = None,
                fps: float | None = None) -> Motion:
    """Read any supported mocap file into a :class:`~sketchfit.mocap.motion.Motion`.

    Args:
        path: a .bvh, .amc or DeepMimic .txt/.json file.
        asf: the skeleton of an .amc (default: found beside it).
        unit_m: metres per file unit (BVH and ASF); default inferred.
        fps: frame rate of an .amc (default 120, CMU's rate); ignored for other formats.

    Raises:
        MotionFormatError: the file is missing, of an unknown kind, or malformed.
    """
    p = Path(path)
    if not p.exists():
        raise MotionFormatError("no such file", p)
    if p.is_dir():
        raise MotionFormatError("is a folder, not a motion file", p)
    suffix = p.suffix.lower()
    if suffix == ".bvh":
        return read_bvh(p, unit_m=unit_m)
    if suffix == ".amc":
        return read_amc(p, find_asf(p, asf), fps=120.0 if fps is None else fps, unit_m=unit_m)
    if suffix == ".asf":
        raise MotionFormatError("an .asf holds a skeleton only: give its .amc motion file", p)
    if suffix in (".txt", ".json") and is_deepmimic_file(p):
        return read_deepmimic(p)
    raise MotionFormatError("unknown motion format (expected .bvh, .amc, or a DeepMimic .txt)", p)
