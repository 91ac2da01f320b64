"""Binary glTF (GLB) of a fitted pose: a solid mannequin on its skeleton.

The file holds the skeleton of DESIGN.md as glTF nodes, one per joint, named by the
joint names, parented as the skeleton is: each node's translation is the joint's rest
offset from its parent and its rotation the pose's local rotation (the root's: its
orientation in the camera frame), so a 3D tool shows the joint hierarchy and the pose, and
turning a node turns the body below it. The body is rigid meshes on those nodes:
capsules along the bones (limbs, trunk), spheres at the joints and a sphere for the head,
triangles with normals, coloured per part as the strokes are
(:mod:`sketchfit.render.palette`). Metres, y up, the camera frame of the sketch (x right,
z to the viewer). With ``floor`` a grid of lines lies under the feet (the app's 3D view;
the download has none). Written atomically.
"""

from __future__ import annotations

import functools
import json
import math
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core import skeleton as sk
from ..formats.atomic import write_atomic
from .palette import PART_HEX

#: the radius of each bone's capsule, by the joint it ends at (metres)
BONE_RADIUS_M: dict[str, float] = {
    "chest": 0.085, "neck": 0.075, "head": 0.035, "shoulder_l": 0.04, "shoulder_r": 0.04,
    "elbow_l": 0.045, "wrist_l": 0.037, "elbow_r": 0.045, "wrist_r": 0.037,
    "hip_l": 0.06, "knee_l": 0.065, "ankle_l": 0.05, "hip_r": 0.06, "knee_r": 0.065, "ankle_r": 0.05,
}
#: the head: a sphere of the humanoid's head radius on the neck -> head bone (the head joint is its top)
HEAD_RADIUS_M = 0.41 * sk.DEEPMIMIC_SCALE

#: the part (stroke colour) of the bone that ends at each joint; the pelvis is the trunk's
JOINT_PART: dict[str, str] = {
    "pelvis": "trunk", "chest": "trunk", "neck": "trunk", "head": "trunk",
    "shoulder_l": "shoulder_l", "elbow_l": "arm_l", "wrist_l": "arm_l",
    "shoulder_r": "shoulder_r", "elbow_r": "arm_r", "wrist_r": "arm_r",
    "hip_l": "leg_l", "knee_l": "leg_l", "ankle_l": "leg_l", "hip_r": "leg_r", "knee_r": "leg_r", "ankle_r": "leg_r",
}

_RINGS, _SEGMENTS = 8, 16  # per hemisphere, around


def _linear(hex_colour: str) -> list[float]:
    c = [int(hex_colour[i:i + 2], 16) / 255.0 for i in (1, 3, 5)]
    return [round(((v + 0.055) / 1.055) ** 2.4 if v > 0.04045 else v / 12.92, 5) for v in c] + [1.0]


def capsule(start: np.ndarray, end: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A capsule from ``start`` to ``end`` (a sphere if they coincide): positions ``(V, 3)``,
    unit normals ``(V, 3)`` and triangle indices ``(T, 3)``, counter-clockwise from outside."""
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    axis = end - start
    length = float(np.linalg.norm(axis))
    lats = np.linspace(-math.pi / 2, math.pi / 2, 2 * _RINGS + 1)
    if length > 1e-9:  # the equator twice: the bottom cap's top ring and the top cap's bottom ring
        lats = np.concatenate([lats[:_RINGS + 1], lats[_RINGS:]])
    lift = np.zeros(len(lats))
    if length > 1e-9:
        lift[_RINGS + 1:] = length
    lon = np.linspace(0, 2 * math.pi, _SEGMENTS + 1)  # the seam twice (a closed ring of quads)
    phi, theta = np.meshgrid(lats, lon, indexing="ij")
    n = np.stack([np.cos(phi) * np.cos(theta), np.sin(phi), -np.cos(phi) * np.sin(theta)], -1).reshape(-1, 3)
    p = n * radius + np.repeat(lift, len(lon))[:, None] * np.array([0.0, 1.0, 0.0])
    rot = _from_y(axis / length if length > 1e-9 else np.array([0.0, 1.0, 0.0]))
    p, n = p @ rot.T + start, n @ rot.T
    rows, cols = len(lats), len(lon)
    tris = []
    for i in range(rows - 1):
        for j in range(cols - 1):
            a, b, c, d = i * cols + j, i * cols + j + 1, (i + 1) * cols + j, (i + 1) * cols + j + 1
            tris += [(a, b, d), (a, d, c)]
    t = np.asarray(tris, dtype=np.int64)
    area = np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1)
    return p, n, t[area > 1e-12]  # no degenerate triangles at the poles


def _from_y(v: np.ndarray) -> np.ndarray:
    """The rotation taking +y to the unit vector ``v``."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(y @ v)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(y, v)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + kx + kx @ kx / (1 + c)


def _joint_geometry(j: int) -> dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """The meshes on joint ``j``'s node, in its frame, by part: its sphere and the capsules to its children."""
    out: dict[str, list] = {}
    name = sk.JOINT_NAMES[j]
    children = [c for c, p in enumerate(sk.PARENTS) if p == j]
    radius = max([BONE_RADIUS_M.get(name, 0.085)] + [BONE_RADIUS_M[sk.JOINT_NAMES[c]] for c in children])
    if name != "head":
        out.setdefault(JOINT_PART[name], []).append(capsule(np.zeros(3), np.zeros(3), 1.15 * radius))
    for c in children:
        cname = sk.JOINT_NAMES[c]
        off = np.asarray(sk.REST_OFFSETS_M[c])
        if cname == "head":  # a short neck, then the head sphere whose top is the head joint
            centre = off * (1 - HEAD_RADIUS_M / np.linalg.norm(off))
            out.setdefault("trunk", []).append(capsule(np.zeros(3), centre, BONE_RADIUS_M["head"]))
            out["trunk"].append(capsule(centre, centre, HEAD_RADIUS_M))
        else:
            out.setdefault(JOINT_PART[cname], []).append(capsule(np.zeros(3), off, BONE_RADIUS_M[cname]))
    return out


class _Body(NamedTuple):
    """The pose-independent part of every GLB: the meshes in their joints' frames."""

    doc: str  # JSON of the meshes, materials, accessors and buffer views
    blob: bytes  # their binary buffer
    mesh_of: tuple[int | None, ...]  # each joint node's mesh


@functools.cache
def _body() -> _Body:
    """The mannequin's meshes (built once: they are the same for every pose)."""
    parts = list(sk.PART_NAMES)
    materials = [{"name": p, "pbrMetallicRoughness": {"baseColorFactor": _linear(PART_HEX[k]), "metallicFactor": 0.0,
                                                       "roughnessFactor": 0.6}} for k, p in enumerate(parts)]
    blob = bytearray()
    views, accessors, meshes = [], [], []

    def add(data: np.ndarray, target: int, component: int, kind: str, bounds: bool = False) -> int:
        raw = data.tobytes()
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw), "target": target})
        blob.extend(raw + b"\0" * (-len(raw) % 4))
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": int(data.shape[0]), "type": kind}
        if bounds:
            acc["min"], acc["max"] = data.min(0).tolist(), data.max(0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    def primitive(pieces, material: int) -> dict:
        pos, nrm, idx, base = [], [], [], 0
        for p, n, t in pieces:
            pos.append(p), nrm.append(n), idx.append(t + base)
            base += len(p)
        pos_a = add(np.concatenate(pos).astype(np.float32), 34962, 5126, "VEC3", bounds=True)
        nrm_a = add(np.concatenate(nrm).astype(np.float32), 34962, 5126, "VEC3")
        idx_a = add(np.concatenate(idx).reshape(-1).astype(np.uint16), 34963, 5123, "SCALAR")
        return {"attributes": {"POSITION": pos_a, "NORMAL": nrm_a}, "indices": idx_a, "material": material}

    mesh_of: list[int | None] = []
    for j, name in enumerate(sk.JOINT_NAMES):
        geometry = _joint_geometry(j)
        if geometry:
            meshes.append({"name": f"{name}_body", "primitives": [primitive(g, parts.index(part))
                                                                   for part, g in sorted(geometry.items())]})
        mesh_of.append(len(meshes) - 1 if geometry else None)
    doc = {"meshes": meshes, "materials": materials, "accessors": accessors, "bufferViews": views}
    return _Body(json.dumps(doc), bytes(blob), tuple(mesh_of))


def glb_bytes(joint_rotations: np.ndarray, floor: bool = False) -> bytes:
    """The pose as a binary glTF 2.0 (see the module docstring).

    Args:
        joint_rotations: ``(16, 3)`` axis-angle local rotations (row 0: the root's orientation
            in the camera frame), as :class:`~sketchfit.formats.records.PoseRecord` holds them.
        floor: add a grid of lines under the lowest point of the body.
    """
    from scipy.spatial.transform import Rotation

    rv = np.asarray(joint_rotations, dtype=np.float64)
    if rv.shape != (sk.NUM_JOINTS, 3) or not np.isfinite(rv).all():
        raise ValueError(f"joint rotations must be finite (16, 3) axis-angle, got shape {rv.shape}")
    quats = Rotation.from_rotvec(rv).as_quat()  # (x, y, z, w), glTF's order
    body = _body()
    doc = json.loads(body.doc)  # a fresh copy of the pose-independent part
    blob = bytearray(body.blob)
    nodes = []
    for j, name in enumerate(sk.JOINT_NAMES):
        node = {"name": name, "translation": [float(v) for v in sk.REST_OFFSETS_M[j]],
                "rotation": [float(v) for v in quats[j]]}
        children = [c for c, p in enumerate(sk.PARENTS) if p == j]
        if children:
            node["children"] = children
        if body.mesh_of[j] is not None:
            node["mesh"] = body.mesh_of[j]
        nodes.append(node)
    scene_nodes = [0]
    if floor:
        lowest = float(joint_positions(rv)[:, 1].min()) - 0.06
        lines = []
        for v in np.linspace(-1.0, 1.0, 11):  # 2 m square, 20 cm squares
            lines += [(v, lowest, -1.0), (v, lowest, 1.0), (-1.0, lowest, v), (1.0, lowest, v)]
        pos = np.asarray(lines, dtype=np.float32)
        raw = pos.tobytes()
        doc["bufferViews"].append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(raw), "target": 34962})
        blob.extend(raw)
        doc["accessors"].append({"bufferView": len(doc["bufferViews"]) - 1, "componentType": 5126,
                                 "count": int(pos.shape[0]), "type": "VEC3", "min": pos.min(0).tolist(),
                                 "max": pos.max(0).tolist()})
        doc["materials"].append({"name": "floor", "pbrMetallicRoughness": {
            "baseColorFactor": [0.35, 0.35, 0.38, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
        doc["meshes"].append({"name": "floor", "primitives": [{"attributes": {"POSITION": len(doc["accessors"]) - 1},
                                                                "mode": 1, "material": len(doc["materials"]) - 1}]})
        nodes.append({"name": "floor", "mesh": len(doc["meshes"]) - 1})
        scene_nodes.append(len(nodes) - 1)
    doc.update({"asset": {"version": "2.0", "generator": "sketchfit"}, "scene": 0,
                "scenes": [{"name": "pose", "nodes": scene_nodes}], "nodes": nodes,
                "buffers": [{"byteLength": len(blob)}]})
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(blob), 0x004E4942) + bytes(blob))


def joint_positions(joint_rotations: np.ndarray) -> np.ndarray:
    """``(16, 3)`` joint positions, metres, of ``(16, 3)`` axis-angle local rotations (the
    canonical skeleton's kinematics, pelvis at the origin)."""
    import torch
    from scipy.spatial.transform import Rotation

    from ..core.kinematics import forward_kinematics_matrices

    m = torch.from_numpy(Rotation.from_rotvec(np.asarray(joint_rotations, dtype=np.float64)).as_matrix())
    pos, _ = forward_kinematics_matrices(m[None], torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64), sk.PARENTS)
    return pos[0].numpy()


def write_glb(path: str | Path, joint_rotations: np.ndarray, floor: bool = False) -> Path:
    """Write a pose as a binary glTF (see :func:`glb_bytes`), atomically."""
    return write_atomic(path, glb_bytes(joint_rotations, floor))
