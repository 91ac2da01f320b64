"""Binary glTF (GLB) stick figures of fitted poses.

One node per pose, a LINES mesh of the 15 bones (positions in metres, y up), which glTF
viewers, validators and ``pygltflib``/``trimesh`` load. Written atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..core import skeleton as sk
from .atomic import write_atomic


def glb_bytes(joints_m: np.ndarray) -> bytes:
    """A binary glTF 2.0 of stick figures: one node per frame, each a LINES mesh of the 15 bones.

    Args:
        joints_m: ``(16, 3)`` or ``(T, 16, 3)`` joint positions, metres (glTF is y up, metres).
    """
    import struct

    j = np.asarray(joints_m, dtype=np.float64)
    if j.ndim == 2:
        j = j[None]
    if j.ndim != 3 or j.shape[1:] != (sk.NUM_JOINTS, 3) or not np.isfinite(j).all():
        raise ValueError(f"joints must be finite (T, 16, 3), got shape {j.shape}")
    t = j.shape[0]
    pos = j.astype(np.float32)
    idx = np.array([[p, c] for p, c in sk.bones()], dtype=np.uint16).reshape(-1)
    blob = idx.tobytes()
    blob += b"\0" * (-len(blob) % 4)
    pos_offset = len(blob)
    blob += pos.tobytes()
    accessors = [{"bufferView": 0, "componentType": 5123, "count": int(idx.size), "type": "SCALAR"}]
    meshes, nodes = [], []
    for f in range(t):
        accessors.append({"bufferView": 1, "byteOffset": f * sk.NUM_JOINTS * 12, "componentType": 5126,
                          "count": sk.NUM_JOINTS, "type": "VEC3", "min": pos[f].min(0).tolist(),
                          "max": pos[f].max(0).tolist()})
        meshes.append({"name": f"pose{f}", "primitives": [{"attributes": {"POSITION": f + 1}, "indices": 0,
                                                             "mode": 1, "material": 0}]})
        nodes.append({"name": f"pose{f}", "mesh": f})
    doc = {
        "asset": {"version": "2.0", "generator": "sketchfit"},
        "scene": 0, "scenes": [{"nodes": list(range(t))}], "nodes": nodes, "meshes": meshes,
        "accessors": accessors,
        "materials": [{"name": "bones", "pbrMetallicRoughness": {"baseColorFactor": [0.05, 0.2, 0.75, 1.0],
                                                                  "metallicFactor": 0.0, "roughnessFactor": 1.0},
                       "emissiveFactor": [0.05, 0.2, 0.75]}],
        "bufferViews": [{"buffer": 0, "byteOffset": 0, "byteLength": int(idx.nbytes), "target": 34963},
                        {"buffer": 0, "byteOffset": pos_offset, "byteLength": int(pos.nbytes), "target": 34962}],
        "buffers": [{"byteLength": len(blob)}],
    }
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(blob), 0x004E4942) + blob)


def write_glb(path: str | Path, joints_m: np.ndarray) -> Path:
    """Write stick figures as a binary glTF (see :func:`glb_bytes`), atomically."""
    return write_atomic(path, glb_bytes(joints_m))
