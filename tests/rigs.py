"""Character rigs made in the tests: other names, rest poses, rolls, axes and units than ours.

:func:`humanoid` lays out a humanoid's rest pose in the canonical frame (x left, y up, z
forward, metres) under any joint names: a T-pose or an A-pose, a three-link spine,
clavicles, hip bones or not, twist bones, fingers and toes. :func:`write_bvh_rig` writes it
as a BVH in another frame and unit (a Z-up centimetre file, say); :func:`write_gltf_rig`
as a GLB character: a box mesh skinned to the joints, every joint's rest rotation rolled
about its bone, under an armature node that may turn and scale the skeleton.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

#: canonical frame -> a Z-up file frame (Blender's: x left of a character facing -y, z up)
Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

MIXAMO = {
    "hips": "mixamorig:Hips", "spine": ["mixamorig:Spine", "mixamorig:Spine1", "mixamorig:Spine2"],
    "neck": "mixamorig:Neck", "head": "mixamorig:Head", "head_end": "mixamorig:HeadTop_End",
    "clavicle": "mixamorig:{S}Shoulder", "upperarm": "mixamorig:{S}Arm", "forearm": "mixamorig:{S}ForeArm",
    "hand": "mixamorig:{S}Hand", "finger": "mixamorig:{S}HandIndex1", "thigh": "mixamorig:{S}UpLeg",
    "shin": "mixamorig:{S}Leg", "foot": "mixamorig:{S}Foot", "toe": "mixamorig:{S}ToeBase", "side": ("Left", "Right"),
}
UNREAL = {
    "hips": "pelvis", "spine": ["spine_01", "spine_02", "spine_03"], "neck": "neck_01", "head": "head",
    "clavicle": "clavicle_{s}", "upperarm": "upperarm_{s}", "upperarm_twist": "upperarm_twist_01_{s}",
    "forearm": "lowerarm_{s}", "forearm_twist": "lowerarm_twist_01_{s}", "hand": "hand_{s}",
    "finger": "index_01_{s}", "thigh": "thigh_{s}", "shin": "calf_{s}", "foot": "foot_{s}", "toe": "ball_{s}",
    "side": ("l", "r"), "root": "root",
}
BANDAI = {
    "hips": "Hips", "spine": ["Spine", "Chest"], "neck": "Neck", "head": "Head",
    "clavicle": "Shoulder_{S1}", "upperarm": "UpperArm_{S1}", "forearm": "LowerArm_{S1}", "hand": "Hand_{S1}",
    "thigh": "UpperLeg_{S1}", "shin": "LowerLeg_{S1}", "foot": "Foot_{S1}", "toe": "Toes_{S1}", "side": ("L", "R"),
}


def _name(scheme: dict, key: str, side: int | None = None) -> str | None:
    v = scheme.get(key)
    if v is None:
        return None
    if side is None:
        return v
    s = scheme["side"][side]
    return v.format(S=s, s=s, S1=s)


def humanoid(scheme: dict, *, arms_down_deg: float = 0.0, height_m: float = 1.8, shoulder_width: float = 1.0,
             ) -> tuple[list[str], list[int], np.ndarray]:
    """A humanoid's rest pose: ``(names, parents, positions (J, 3) metres, canonical frame)``.

    ``arms_down_deg`` 0 is a T-pose, 45 an A-pose. The proportions are not ours.
    """
    k = height_m / 1.8
    names: list[str] = []
    parents: list[int] = []
    pos: list[np.ndarray] = []

    def add(name: str | None, parent: int, p) -> int:
        if name is None:
            return parent
        names.append(name)
        parents.append(parent)
        pos.append(np.asarray(p, dtype=np.float64) * k)
        return len(names) - 1

    top = -1
    if scheme.get("root"):
        top = add(scheme["root"], -1, [0.0, 0.0, 0.0])
    hips = add(scheme["hips"], top, [0.0, 1.0, 0.0])
    j = hips
    spine = scheme["spine"]
    for i, n in enumerate(spine):
        j = add(n, j, [0.0, 1.08 + 0.38 * i / len(spine), 0.01])
    chest_top = j
    neck = add(scheme["neck"], chest_top, [0.0, 1.5, 0.0])
    head = add(scheme["head"], neck, [0.0, 1.6, 0.02])
    add(scheme.get("head_end"), head, [0.0, 1.8, 0.02])
    a = math.radians(arms_down_deg)
    for side, sx in ((0, 1.0), (1, -1.0)):
        cl = add(_name(scheme, "clavicle", side), chest_top, [sx * 0.03, 1.44, 0.0])
        sh = np.array([sx * 0.19 * shoulder_width, 1.44, -0.01])
        arm_dir = np.array([sx * math.cos(a), -math.sin(a), 0.0])
        up = add(_name(scheme, "upperarm", side), cl, sh)
        add(_name(scheme, "upperarm_twist", side), up, sh + 0.12 * arm_dir)
        el = sh + 0.3 * arm_dir
        fo = add(_name(scheme, "forearm", side), up, el)
        add(_name(scheme, "forearm_twist", side), fo, el + 0.12 * arm_dir)
        wr = el + 0.27 * arm_dir
        ha = add(_name(scheme, "hand", side), fo, wr)
        add(_name(scheme, "finger", side), ha, wr + 0.1 * arm_dir)
        hip = np.array([sx * 0.1, 0.95, 0.0])
        th = add(_name(scheme, "thigh", side), hips, hip)
        kn = hip + np.array([0.0, -0.45, 0.01])
        sn = add(_name(scheme, "shin", side), th, kn)
        an = kn + np.array([0.0, -0.42, -0.03])
        ft = add(_name(scheme, "foot", side), sn, an)
        add(_name(scheme, "toe", side), ft, an + np.array([0.0, -0.06, 0.14]))
    return names, parents, np.stack(pos)


def _bvh_block(names, parents, off, channels_of, j, depth, lines, kids) -> None:
    pad = "  " * depth
    lines += [f"{pad}{'ROOT' if parents[j] < 0 else 'JOINT'} {names[j]}", f"{pad}{{",
              f"{pad}  OFFSET {off[j][0]:.6f} {off[j][1]:.6f} {off[j][2]:.6f}", f"{pad}  CHANNELS {channels_of(j)}"]
    for c in kids[j]:
        _bvh_block(names, parents, off, channels_of, c, depth + 1, lines, kids)
    if not kids[j]:
        lines += [f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0.000000 {5.0 * 0.01 / 0.01:.6f} 0.000000",
                  f"{pad}  }}"]
    lines.append(f"{pad}}}")


def write_bvh_rig(path: Path, names, parents, pos, *, frame: np.ndarray = np.eye(3), unit_m: float = 0.01,
                  order: str = "ZXY") -> Path:
    """The rest pose as a one-frame BVH in another frame (rows: file axes in canonical terms) and unit."""
    p = np.asarray(pos) @ frame.T / unit_m
    off = [p[j] - (p[parents[j]] if parents[j] >= 0 else 0.0) for j in range(len(names))]
    kids = [[c for c in range(len(names)) if parents[c] == j] for j in range(len(names))]
    rot = " ".join(f"{a}rotation" for a in order)
    n_ch = [6 if parents[j] < 0 else 3 for j in range(len(names))]
    lines = ["HIERARCHY"]
    def channels(j: int) -> str:
        return f"{n_ch[j]} {'Xposition Yposition Zposition ' if n_ch[j] == 6 else ''}{rot}"

    _bvh_block(names, parents, off, channels, 0, 0, lines, kids)
    values = []

    def walk(j):
        values.extend(list(off[j]) + [0.0, 0.0, 0.0] if n_ch[j] == 6 else [0.0, 0.0, 0.0])
        for c in kids[j]:
            walk(c)

    walk(0)
    lines += ["MOTION", "Frames: 1", "Frame Time: 0.0333333", " ".join(f"{v:.6f}" for v in values)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _rolled_rest(names, parents, pos, roll_deg: float, seed: int) -> np.ndarray:
    """World rest rotations: each joint rolled about its bone (to its first child) by a different angle."""
    rng = np.random.default_rng(seed)
    out = np.empty((len(names), 3, 3))
    for j in range(len(names)):
        kids = [c for c in range(len(names)) if parents[c] == j]
        axis = pos[kids[0]] - pos[j] if kids else np.array([0.0, 1.0, 0.0])
        axis = axis / np.linalg.norm(axis)
        tilt = Rotation.from_rotvec(rng.normal(size=3) * 0.3)  # not aligned with anything
        out[j] = (Rotation.from_rotvec(axis * math.radians(roll_deg) * rng.uniform(-1, 1)) * tilt).as_matrix()
    return out


def write_gltf_rig(path: Path, names, parents, pos, *, roll_deg: float = 0.0, armature_rotation=np.eye(3),
                   armature_scale: float = 1.0, seed: int = 0, animation: bool = False) -> Path:
    """The rest pose as a skinned GLB character (see the module docstring).

    Joint translations are in the armature's units (``1 / armature_scale`` per metre) and its
    frame (``armature_rotation`` turns it into the glTF world). Each bone is a box rigidly
    skinned to its parent joint.
    """
    j_n = len(names)
    world_r = _rolled_rest(names, parents, pos, roll_deg, seed)
    # positions and rotations in the armature's own frame and units
    a_inv = np.asarray(armature_rotation).T
    p_arm = pos @ a_inv.T / armature_scale
    r_arm = np.einsum("ij,njk->nik", a_inv, world_r)
    nodes = [{"name": "Armature", "children": [], "scale": [armature_scale] * 3,
              "rotation": Rotation.from_matrix(armature_rotation).as_quat().tolist()}]
    for j in range(j_n):
        pr = r_arm[parents[j]] if parents[j] >= 0 else np.eye(3)
        pp = p_arm[parents[j]] if parents[j] >= 0 else np.zeros(3)
        local_r = pr.T @ r_arm[j]
        local_t = pr.T @ (p_arm[j] - pp)
        nodes.append({"name": names[j], "translation": local_t.tolist(),
                      "rotation": Rotation.from_matrix(local_r).as_quat().tolist(), "children": []})
    for j in range(j_n):
        (nodes[parents[j] + 1]["children"] if parents[j] >= 0 else nodes[0]["children"]).append(j + 1)
    # mesh: a box around every bone, skinned to the bone's parent joint
    verts, joints0, tris = [], [], []
    for c in range(j_n):
        p = parents[c]
        if p < 0:
            continue
        a, b = pos[p], pos[c]
        axis = b - a
        n1 = np.cross(axis, [0.3, 0.5, 0.8])
        n1 = 0.02 * n1 / np.linalg.norm(n1)
        n2 = np.cross(axis, n1)
        n2 = 0.02 * n2 / np.linalg.norm(n2)
        base = len(verts)
        for end in (a, b):
            for s1, s2 in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                verts.append(end + s1 * n1 + s2 * n2)
                joints0.append(p)
        for q in ((0, 1, 2, 3), (4, 7, 6, 5), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)):
            tris += [(base + q[0], base + q[1], base + q[2]), (base + q[0], base + q[2], base + q[3])]
    verts = np.asarray(verts, np.float32)
    # inverse bind matrices: inverse of each joint's world matrix (armature included)
    ibm = []
    for j in range(j_n):
        m = np.eye(4)
        m[:3, :3] = world_r[j] * armature_scale  # the armature scales every joint's world matrix
        m[:3, 3] = pos[j]
        ibm.append(np.linalg.inv(m).T.reshape(-1))
    blobs = [verts.tobytes(), np.asarray([[q, 0, 0, 0] for q in joints0], np.uint16).tobytes(),
             np.tile(np.array([1.0, 0, 0, 0], np.float32), (len(joints0), 1)).tobytes(),
             np.asarray(tris, np.uint16).tobytes(), np.asarray(ibm, np.float32).tobytes()]
    views, offset = [], 0
    for b in blobs:
        views.append({"buffer": 0, "byteOffset": offset, "byteLength": len(b)})
        offset += len(b)
    views[0]["target"] = views[1]["target"] = views[2]["target"] = 34962
    views[3]["target"] = 34963
    acc = [
        {"bufferView": 0, "componentType": 5126, "count": len(verts), "type": "VEC3",
         "min": verts.min(axis=0).tolist(), "max": verts.max(axis=0).tolist()},
        {"bufferView": 1, "componentType": 5123, "count": len(joints0), "type": "VEC4"},
        {"bufferView": 2, "componentType": 5126, "count": len(joints0), "type": "VEC4"},
        {"bufferView": 3, "componentType": 5123, "count": len(tris) * 3, "type": "SCALAR"},
        {"bufferView": 4, "componentType": 5126, "count": j_n, "type": "MAT4"},
    ]
    blob = b"".join(blobs)
    doc = {
        "asset": {"version": "2.0", "generator": "sketchfit tests"}, "scene": 0,
        "scenes": [{"nodes": [0, j_n + 1]}], "nodes": nodes + [{"name": "body", "mesh": 0, "skin": 0}],
        "meshes": [{"name": "body", "primitives": [{"attributes": {"POSITION": 0, "JOINTS_0": 1, "WEIGHTS_0": 2},
                                                     "indices": 3, "material": 0}]}],
        "materials": [{"name": "skin", "pbrMetallicRoughness": {"baseColorFactor": [0.8, 0.6, 0.5, 1.0]}}],
        "skins": [{"joints": list(range(1, j_n + 1)), "inverseBindMatrices": 4, "skeleton": 1}],
        "accessors": acc, "bufferViews": views, "buffers": [{"byteLength": len(blob)}],
    }
    if animation:  # a clip on the joints: the posed copy must drop it
        times = np.array([0.0, 1.0], np.float32).tobytes()
        q = np.tile(np.array(nodes[1]["rotation"], np.float32), (2, 1)).tobytes()
        doc["bufferViews"] += [{"buffer": 0, "byteOffset": len(blob), "byteLength": 8},
                               {"buffer": 0, "byteOffset": len(blob) + 8, "byteLength": 32}]
        doc["accessors"] += [{"bufferView": 5, "componentType": 5126, "count": 2, "type": "SCALAR", "min": [0.0],
                              "max": [1.0]}, {"bufferView": 6, "componentType": 5126, "count": 2, "type": "VEC4"}]
        doc["animations"] = [{"name": "idle", "samplers": [{"input": 5, "output": 6}],
                              "channels": [{"sampler": 0, "target": {"node": 1, "path": "rotation"}}]}]
        blob += times + q
        doc["buffers"][0]["byteLength"] = len(blob)
    import json

    js = json.dumps(doc).encode()
    js += b" " * (-len(js) % 4)
    blob += b"\0" * (-len(blob) % 4)
    out = struct.pack("<III", 0x46546C67, 2, 12 + 8 + len(js) + 8 + len(blob))
    out += struct.pack("<II", len(js), 0x4E4F534A) + js + struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(out)
    return path


def read_back_points(path: Path, mapping) -> np.ndarray:
    """``(16, 3)`` the canonical joints on the written file's posed rig, by readers that are not ours."""
    names = mapping.rig.joint_names
    if path.suffix == ".bvh":
        from bvh_check import bvhio_positions

        pos, _ = bvhio_positions(path, np.array([0]))
        joint_pos = np.stack([pos[n][0] for n in names])
    else:
        import pygltflib
        from gltf_check import node_world_matrices

        world = node_world_matrices(pygltflib.GLTF2().load(str(path)))
        joint_pos = np.stack([world[n.split("#")[0]][:3, 3] for n in names])
    return mapping.points(joint_pos)
