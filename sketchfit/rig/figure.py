"""A posed rig as a figure to look at: a GLB of round bones, for characters that have no mesh.

A BVH character is a skeleton only; the app's 3D view shows it as a tube per bone and a ball
per joint, coloured by the stroke part its nearest mapped joint belongs to (the trunk, each
arm, each leg: :data:`sketchfit.render.palette.PART_HEX`), the rest grey, turned into the
canonical frame (y up, facing the viewer, the pelvis at the origin) so it stands where the
mannequin stands, over a floor grid. The geometry is baked at the pose: nothing is skinned.
"""

from __future__ import annotations

import numpy as np

from ..core import skeleton as sk
from ..render.body_mesh import tube
from ..render.mannequin import ROTATES_PART, GlbBuffer, floor_node, linear_rgba, pack_glb
from ..render.palette import PART_HEX
from .transfer import RigPose, body_frame

_VERTICES, _INDICES = 34962, 34963
_OTHER = "#9a9a9a"


def bone_parts(pose: RigPose) -> list[str | None]:
    """Per rig joint, the stroke part of the bone ending at it (its nearest mapped ancestor's), or None."""
    m = pose.mapping
    owner: dict[int, int] = {}
    for c, a in enumerate(m.anchors):
        owner.setdefault(a, c)
    out: list[str | None] = []
    for j in range(m.rig.num_joints):
        p = m.rig.parents[j]
        while p >= 0 and p not in owner:
            p = m.rig.parents[p]
        if p < 0:
            out.append(None)
            continue
        part = ROTATES_PART[sk.JOINT_NAMES[owner[p]]]
        out.append("trunk" if part == "root" else part)
    return out


def rig_figure_glb(pose: RigPose, floor: bool = True) -> bytes:
    """The posed rig as GLB bytes (see the module docstring)."""
    pos, _ = pose.world()
    frame = body_frame(pose.mapping)
    pts = pose.mapping.points(pos)
    view = (pos - pts[sk.JOINT_INDEX["pelvis"]]) @ frame.T
    height = float(np.ptp(view[:, 1])) or 1.0
    radius = 0.018 * height
    parts = bone_parts(pose)
    colours = {**{name: PART_HEX[k] for k, name in enumerate(sk.PART_NAMES)}, None: _OTHER}
    pieces: dict[str | None, list[tuple[np.ndarray, ...]]] = {}
    for j, p in enumerate(pose.rig.parents):
        if p >= 0 and np.linalg.norm(view[j] - view[p]) > 1e-3 * height:
            pieces.setdefault(parts[j], []).append(tube(view[p], view[j], [(0.0, radius), (float(
                np.linalg.norm(view[j] - view[p])), 0.7 * radius)])[:3])
    buf = GlbBuffer([], [])
    doc: dict = {"materials": [], "meshes": [], "accessors": buf.accessors, "bufferViews": buf.views}
    primitives = []
    for part, tubes in pieces.items():
        p_all, n_all, t_all, base = [], [], [], 0
        for p, n, t in tubes:
            p_all.append(p)
            n_all.append(n)
            t_all.append(t + base)
            base += len(p)
        doc["materials"].append({"name": part or "other", "pbrMetallicRoughness": {
            "baseColorFactor": linear_rgba(colours[part]), "metallicFactor": 0.0, "roughnessFactor": 0.6}})
        tri = np.concatenate(t_all).reshape(-1)
        primitives.append({"attributes": {
            "POSITION": buf.add(np.concatenate(p_all).astype(np.float32), "VEC3", _VERTICES, bounds=True),
            "NORMAL": buf.add(np.concatenate(n_all).astype(np.float32), "VEC3", _VERTICES)},
            "indices": buf.add(tri.astype(np.uint32 if base > 65535 else np.uint16), "SCALAR", _INDICES),
            "material": len(doc["materials"]) - 1})
    doc["meshes"].append({"name": pose.rig.name, "primitives": primitives})
    nodes = [{"name": pose.rig.name, "mesh": 0}]
    if floor:
        nodes.append(floor_node(buf, doc, float(view[:, 1].min()) - 0.01 * height))
    doc.update({"asset": {"version": "2.0", "generator": "sketchfit"}, "scene": 0,
                "scenes": [{"name": "pose", "nodes": list(range(len(nodes)))}], "nodes": nodes,
                "buffers": [{"byteLength": len(buf.blob)}]})
    return pack_glb(doc, buf.blob)
