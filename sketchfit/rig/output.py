"""A posed rig written in its own format: a BVH rig as BVH, a glTF rig as a GLB copy."""

from __future__ import annotations

from pathlib import Path

from ..formats.atomic import write_atomic
from .bvh_rig import rig_bvh_text
from .gltf_rig import posed_gltf_bytes
from .model import Rig
from .transfer import RigPose


def posed_suffix(rig: Rig) -> str:
    """The file ending of the rig's posed file: ``.bvh`` or ``.glb``."""
    return ".glb" if rig.source_format == "gltf" else ".bvh"


def posed_bytes(pose: RigPose) -> bytes:
    """The posed rig's file content in its own format."""
    if pose.rig.source_format == "gltf":
        return posed_gltf_bytes(pose.rig, pose.local_rotations)
    return rig_bvh_text(pose.rig, pose.local_rotations).encode()


def write_posed(path: str | Path, pose: RigPose) -> Path:
    """Write the posed rig, atomically (the rig's own file is never written)."""
    p = Path(path)
    if pose.rig.path is not None and p.resolve() == Path(pose.rig.path).resolve():
        raise ValueError(f"{p}: refusing to write over the rig's own file")
    return write_atomic(p, posed_bytes(pose))
