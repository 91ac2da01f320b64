"""Reading a rig from a file: a glTF/GLB skin, a BVH, or any mocap file a registered reader takes."""

from __future__ import annotations

from pathlib import Path

from ..errors import RigError, SketchfitError
from .gltf_rig import read_gltf_rig
from .model import Rig, rig_from_motion


def load_rig(path: str | Path) -> Rig:
    """Read a rig: a BVH, a glTF/GLB with a skin, or any mocap file a registered reader takes.

    Raises:
        RigError: the file cannot be read as a rig (the message says why).
    """
    p = Path(path)
    if not p.is_file():
        raise RigError(f"{p}: no such rig file (give a .bvh, or a .glb/.gltf with a skin)")
    if p.suffix.lower() in (".glb", ".gltf"):
        return read_gltf_rig(p)
    from ..mocap.load import load_motion

    try:
        motion = load_motion(p)
    except SketchfitError as e:
        raise RigError(f"cannot read the rig: {e}") from None
    return rig_from_motion(motion, p.stem)
