"""Binary glTF (GLB) of a fitted pose: a skinned mannequin on its skeleton.

The file holds the skeleton of DESIGN.md as glTF nodes, one per joint, named by the joint
names, parented as the skeleton is: each node's translation is the joint's rest offset from
its parent and its rotation the pose's local rotation (the root's: its orientation in the
camera frame), so a 3D tool shows the joint hierarchy and the pose. The 16 nodes are the
joints of one glTF ``skin`` (``skeleton``: the pelvis), whose inverse bind matrices are the
rest pose's, and the body is one mesh on a node of its own at the scene's root, skinned to
them (:mod:`sketchfit.render.body_mesh`: tubes that bend at the joints, balls at the joints,
``JOINTS_0``/``WEIGHTS_0`` with at most two influences a vertex), one primitive per part,
coloured as the strokes are (:mod:`sketchfit.render.palette`).

With ``animation`` the file has a clip ``pose``: every joint's rotation from the rest pose at
0 s to the pose at 1 s, for viewers that play animations; each of ``alternatives``
(``{name: rotations}``, e.g. the depth alternatives of a fit, named by the limbs they change:
:func:`alternative_clips`) is one more clip of the same kind, from the rest pose to the
alternative. Metres, y up, the camera frame of the sketch (x right, z to the viewer). With
``floor`` a grid of lines, not skinned, lies under the feet (the app's 3D view; the download
has none). Written atomically.
"""

from __future__ import annotations

import functools
import json
import struct
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..core import skeleton as sk
from ..formats.atomic import write_atomic
from ..formats.records import DepthAlternative
from .body_mesh import body_parts, rest_joints_m
from .palette import PART_HEX

_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125
_VERTICES, _INDICES = 34962, 34963

#: the stroke part whose bones each joint's rotation turns (none: a leaf); the pelvis turns all
ROTATES_PART: dict[str, str | None] = {
    "pelvis": "root", "chest": "trunk", "neck": "trunk", "head": None,
    "shoulder_l": "arm_l", "elbow_l": "arm_l", "wrist_l": None, "shoulder_r": "arm_r", "elbow_r": "arm_r",
    "wrist_r": None, "hip_l": "leg_l", "knee_l": "leg_l", "ankle_l": None, "hip_r": "leg_r", "knee_r": "leg_r",
    "ankle_r": None,
}


def linear_rgba(hex_colour: str) -> list[float]:
    c = [int(hex_colour[i:i + 2], 16) / 255.0 for i in (1, 3, 5)]
    return [round(((v + 0.055) / 1.055) ** 2.4 if v > 0.04045 else v / 12.92, 5) for v in c] + [1.0]


class GlbBuffer:
    """The accessors, buffer views and binary buffer of a glTF document being written."""

    def __init__(self, accessors: list, views: list, blob: bytes = b"") -> None:
        self.accessors, self.views, self.blob = accessors, views, bytearray(blob)

    def add(self, data: np.ndarray, kind: str, target: int | None = None, bounds: bool = False) -> int:
        """Append ``data`` (rows: elements) as one accessor of its own view; its index."""
        component = {np.dtype(np.float32): _FLOAT, np.dtype(np.uint8): _UBYTE, np.dtype(np.uint16): _USHORT,
                     np.dtype(np.uint32): _UINT}[data.dtype]
        raw = np.ascontiguousarray(data).tobytes()
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.views.append(view)
        self.blob.extend(raw + b"\0" * (-len(raw) % 4))
        acc = {"bufferView": len(self.views) - 1, "componentType": component, "count": int(data.shape[0]), "type": kind}
        if bounds:
            flat = data.reshape(data.shape[0], -1)
            acc["min"], acc["max"] = flat.min(0).tolist(), flat.max(0).tolist()
        self.accessors.append(acc)
        return len(self.accessors) - 1


class _Body(NamedTuple):
    """The pose-independent part of every GLB."""

    doc: str  # JSON of the body mesh, its materials, accessors and buffer views
    blob: bytes  # their binary buffer
    inverse_bind: int  # the accessor of the skin's inverse bind matrices


@functools.cache
def _body() -> _Body:
    """The skinned body mesh and the rest pose's inverse bind matrices (built once)."""
    buf = GlbBuffer([], [])
    materials, primitives = [], []
    for k, part in enumerate(body_parts()):
        materials.append({"name": part.part, "pbrMetallicRoughness": {
            "baseColorFactor": linear_rgba(PART_HEX[k]), "metallicFactor": 0.0, "roughnessFactor": 0.6}})
        attributes = {"POSITION": buf.add(part.positions, "VEC3", _VERTICES, bounds=True),
                      "NORMAL": buf.add(part.normals, "VEC3", _VERTICES),
                      "JOINTS_0": buf.add(part.joints, "VEC4", _VERTICES),
                      "WEIGHTS_0": buf.add(part.weights, "VEC4", _VERTICES)}
        primitives.append({"attributes": attributes, "material": k,
                           "indices": buf.add(part.triangles.reshape(-1).astype(np.uint16), "SCALAR", _INDICES)})
    ibm = np.tile(np.eye(4), (sk.NUM_JOINTS, 1, 1))
    ibm[:, :3, 3] = -rest_joints_m()  # the rest pose turns nothing: each joint's bind matrix is a translation
    inverse_bind = buf.add(ibm.transpose(0, 2, 1).reshape(-1, 16).astype(np.float32), "MAT4")  # column-major
    doc = {"meshes": [{"name": "mannequin", "primitives": primitives}], "materials": materials,
           "accessors": buf.accessors, "bufferViews": buf.views}
    return _Body(json.dumps(doc), bytes(buf.blob), inverse_bind)


def _quats_xyzw(joint_rotations: np.ndarray) -> np.ndarray:
    """``(16, 4)`` unit quaternions (glTF's x, y, z, w order, w >= 0) of checked axis-angle rotations."""
    from scipy.spatial.transform import Rotation

    rv = np.asarray(joint_rotations, dtype=np.float64)
    if rv.shape != (sk.NUM_JOINTS, 3) or not np.isfinite(rv).all():
        raise ValueError(f"joint rotations must be finite (16, 3) axis-angle, got shape {rv.shape}")
    q = Rotation.from_rotvec(rv).as_quat()
    return q * np.where(q[:, 3:] < 0, -1.0, 1.0)


def _nodes(quats: np.ndarray) -> list[dict]:
    """The 16 joint nodes (rest offsets, the pose's rotations) and the skinned mesh's node."""
    nodes = []
    for j, name in enumerate(sk.JOINT_NAMES):
        node = {"name": name, "translation": [float(v) for v in sk.REST_OFFSETS_M[j]],
                "rotation": [float(v) for v in quats[j]]}
        children = [c for c, p in enumerate(sk.PARENTS) if p == j]
        if children:
            node["children"] = children
        nodes.append(node)
    nodes.append({"name": "mannequin", "mesh": 0, "skin": 0})
    return nodes


def _animation(buf: GlbBuffer, name: str, quats: np.ndarray, times: int) -> dict:
    """A clip ``name``: every joint's rotation from the rest pose (0 s) to ``quats`` (1 s);
    ``times`` is the accessor of the two key times."""
    keys = np.zeros((sk.NUM_JOINTS, 2, 4), dtype=np.float32)
    keys[:, 0, 3] = 1.0
    keys[:, 1] = quats
    samplers = [{"input": times, "output": buf.add(keys[j], "VEC4"), "interpolation": "LINEAR"}
                for j in range(sk.NUM_JOINTS)]
    channels = [{"sampler": j, "target": {"node": j, "path": "rotation"}} for j in range(sk.NUM_JOINTS)]
    return {"name": name, "samplers": samplers, "channels": channels}


def floor_node(buf: GlbBuffer, doc: dict, lowest_m: float) -> dict:
    """A 2 m square grid of lines (20 cm squares) at height ``lowest_m``: its mesh added, its node returned."""
    lines = []
    for v in np.linspace(-1.0, 1.0, 11):
        lines += [(v, lowest_m, -1.0), (v, lowest_m, 1.0), (-1.0, lowest_m, v), (1.0, lowest_m, v)]
    pos = buf.add(np.asarray(lines, dtype=np.float32), "VEC3", _VERTICES, bounds=True)
    doc["materials"].append({"name": "floor", "pbrMetallicRoughness": {
        "baseColorFactor": [0.35, 0.35, 0.38, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
    doc["meshes"].append({"name": "floor", "primitives": [{"attributes": {"POSITION": pos}, "mode": 1,
                                                            "material": len(doc["materials"]) - 1}]})
    return {"name": "floor", "mesh": len(doc["meshes"]) - 1}


def glb_bytes(joint_rotations: np.ndarray, floor: bool = False, alternatives: dict[str, np.ndarray] | None = None,
              animation: bool = True) -> bytes:
    """The pose as a binary glTF 2.0 (see the module docstring).

    Args:
        joint_rotations: ``(16, 3)`` axis-angle local rotations (row 0: the root's orientation
            in the camera frame), as :class:`~sketchfit.formats.records.PoseRecord` holds them.
        floor: add a grid of lines under the lowest point of the body.
        alternatives: ``{clip name: (16, 3) rotations}``, one more clip each (needs ``animation``).
        animation: add the clip ``pose`` (and the alternatives'); without, the nodes alone hold the pose.
    """
    quats = _quats_xyzw(joint_rotations)
    alts = {str(k): _quats_xyzw(v) for k, v in (alternatives or {}).items()}
    if alts and not animation:
        raise ValueError("alternatives are animation clips: they need animation=True")
    if "pose" in alts:
        raise ValueError("'pose' is the fitted pose's clip: name the alternatives otherwise")
    body = _body()
    doc = json.loads(body.doc)  # a fresh copy of the pose-independent part
    buf = GlbBuffer(doc["accessors"], doc["bufferViews"], body.blob)
    nodes = _nodes(quats)
    doc["skins"] = [{"name": "skeleton", "joints": list(range(sk.NUM_JOINTS)), "skeleton": 0,
                     "inverseBindMatrices": body.inverse_bind}]
    if animation:
        times = buf.add(np.array([0.0, 1.0], dtype=np.float32), "SCALAR", bounds=True)
        doc["animations"] = [_animation(buf, name, q, times) for name, q in {"pose": quats, **alts}.items()]
    scene_nodes = [0, sk.NUM_JOINTS]
    if floor:
        nodes.append(floor_node(buf, doc, float(joint_positions(joint_rotations)[:, 1].min()) - 0.06))
        scene_nodes.append(len(nodes) - 1)
    doc.update({"asset": {"version": "2.0", "generator": "sketchfit"}, "scene": 0,
                "scenes": [{"name": "pose", "nodes": scene_nodes}], "nodes": nodes,
                "buffers": [{"byteLength": len(buf.blob)}]})
    return pack_glb(doc, buf.blob)


def pack_glb(doc: dict, blob: bytes) -> bytes:
    """A glTF document and its binary buffer as GLB bytes (the JSON chunk padded with spaces)."""
    js = json.dumps(doc, separators=(",", ":")).encode("utf-8")
    js += b" " * (-len(js) % 4)
    total = 12 + 8 + len(js) + 8 + len(blob)
    return (struct.pack("<III", 0x46546C67, 2, total) + struct.pack("<II", len(js), 0x4E4F534A) + js
            + struct.pack("<II", len(blob), 0x004E4942) + bytes(blob))


def changed_parts(joint_rotations: np.ndarray, other: np.ndarray, tol_rad: float = 1e-4) -> list[str]:
    """The parts (:data:`ROTATES_PART`, ``root`` for the root's orientation) whose joints turn
    differently in two ``(16, 3)`` axis-angle poses, in skeleton order."""
    from scipy.spatial.transform import Rotation

    a, b = Rotation.from_rotvec(np.asarray(joint_rotations, float)), Rotation.from_rotvec(np.asarray(other, float))
    differ = (a.inv() * b).magnitude() > tol_rad
    out: list[str] = []
    for j, name in enumerate(sk.JOINT_NAMES):
        part = ROTATES_PART[name]
        if differ[j] and part is not None and part not in out:
            out.append(part)
    return out


def clip_names(limbs: list[tuple[str, ...] | list[str]]) -> list[str]:
    """Clip names of alternatives from the limbs each changes: ``arm_l+leg_r`` (``same`` for
    none), with ``#2``, ``#3``, ... where two change the same limbs."""
    names: list[str] = []
    for changed in limbs:
        base = "+".join(changed) or "same"
        name, k = base, 1
        while name in names:
            k += 1
            name = f"{base}#{k}"
        names.append(name)
    return names


def alternative_names(joint_rotations: np.ndarray, alternatives: list[np.ndarray]) -> list[str]:
    """Clip names of alternatives to a pose: the parts each turns differently (:func:`changed_parts`)."""
    return clip_names([changed_parts(joint_rotations, alt) for alt in alternatives])


def alternative_clips(alternatives: tuple[DepthAlternative, ...]) -> dict[str, np.ndarray]:
    """A fit's depth alternatives as ``glb_bytes``' ``alternatives``: each named by the limbs it flipped."""
    return dict(zip(clip_names([a.flipped for a in alternatives]), (a.pose.joint_rotations for a in alternatives)))


def joint_positions(joint_rotations: np.ndarray) -> np.ndarray:
    """``(16, 3)`` joint positions, metres, of ``(16, 3)`` axis-angle local rotations (the
    canonical skeleton's kinematics, pelvis at the origin)."""
    import torch
    from scipy.spatial.transform import Rotation

    from ..core.kinematics import forward_kinematics_matrices

    m = torch.from_numpy(Rotation.from_rotvec(np.asarray(joint_rotations, dtype=np.float64)).as_matrix())
    pos, _ = forward_kinematics_matrices(m[None], torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64), sk.PARENTS)
    return pos[0].numpy()


def write_glb(path: str | Path, joint_rotations: np.ndarray, floor: bool = False,
              alternatives: dict[str, np.ndarray] | None = None, animation: bool = True) -> Path:
    """Write a pose as a binary glTF (see :func:`glb_bytes`), atomically."""
    return write_atomic(path, glb_bytes(joint_rotations, floor, alternatives, animation))
