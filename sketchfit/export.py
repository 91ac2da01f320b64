"""Exports of fitted poses: BVH (one frame or a sequence), binary glTF (GLB) stick figures, JSON.

BVH: the canonical skeleton (:func:`sketchfit.skeleton.canonical_skeleton`) in
centimetres, joints by their canonical names, every joint with ``Xrotation Zrotation
Yrotation`` channels (the skeleton's intrinsic XZY Euler order, degrees) and the root
with three position channels first; the leaf joints (head, wrists, ankles) end in a
zero-length End Site. sketchfit's own reader, and independent ones, read the file back
to the same joint positions; ``sketchfit inspect`` maps it with the built-in
``sketchfit`` joint map.

GLB: one node per pose, a LINES mesh of the 15 bones (positions in metres, y up), which
glTF viewers, validators and ``pygltflib``/``trimesh`` load.

Files are written atomically (a temporary file in the same folder, then a rename).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import skeleton as sk
from ._files import atomic_open
from .rotations import rotvec_to_euler_xyz

_ORDER = sk.EULER_ORDER  # "XZY": R = Rx @ Rz @ Ry


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file and a rename (no half-written file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path) as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def bvh_text(local_rotations_aa: np.ndarray, root_translation_m: np.ndarray | None = None, fps: float = 30.0,
             unit_m: float = 0.01) -> str:
    """The BVH text of canonical poses.

    Args:
        local_rotations_aa: ``(T, 16, 3)`` or ``(16, 3)`` axis-angle local rotations (row 0 the root).
        root_translation_m: ``(T, 3)`` pelvis positions (default: at the origin).
        fps: frame rate.
        unit_m: metres per file unit (default centimetres).
    """
    rot = np.asarray(local_rotations_aa, dtype=np.float64)
    if rot.ndim == 2:
        rot = rot[None]
    if rot.ndim != 3 or rot.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"rotations must be (T, 16, 3), got {rot.shape}")
    t = rot.shape[0]
    trans = np.zeros((t, 3)) if root_translation_m is None else np.asarray(root_translation_m, np.float64).reshape(t, 3)
    if not (np.isfinite(rot).all() and np.isfinite(trans).all()):
        raise ValueError("poses hold NaN or infinite values")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    children: list[list[int]] = [[] for _ in sk.JOINT_NAMES]
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            children[p].append(j)
    channels = " ".join(f"{a}rotation" for a in _ORDER)
    lines: list[str] = ["HIERARCHY"]

    order: list[int] = []  # joints in the order their channels appear (depth first, as emitted)

    def emit(j: int, depth: int) -> None:
        order.append(j)
        pad = "  " * depth
        off = np.asarray(sk.REST_OFFSETS_M[j]) / unit_m if j > 0 else np.zeros(3)
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.JOINT_NAMES[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if j == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {channels}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0.000000 0.000000 0.000000", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    euler = np.degrees(rotvec_to_euler_xyz(rot.reshape(-1, 3), _ORDER)).reshape(t, sk.NUM_JOINTS, 3)
    axis = ["XYZ".index(a) for a in _ORDER]
    lines += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / fps:.8f}"]
    for f in range(t):
        vals = list(trans[f] / unit_m)
        for j in order:
            vals += [euler[f, j, a] for a in axis]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, local_rotations_aa: np.ndarray, root_translation_m: np.ndarray | None = None,
              fps: float = 30.0, unit_m: float = 0.01) -> Path:
    """Write canonical poses as a BVH file (see :func:`bvh_text`), atomically."""
    return write_atomic(path, bvh_text(local_rotations_aa, root_translation_m, fps, unit_m))


def write_json(path: str | Path, obj) -> Path:
    """Write JSON (strict: NaN and infinity are errors), atomically."""
    return write_atomic(path, json.dumps(obj, indent=1, allow_nan=False) + "\n")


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
