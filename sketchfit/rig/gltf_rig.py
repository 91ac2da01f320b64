"""A glTF/GLB character as a rig, and the pose written onto a copy of it.

Reading: the skin with the most joints is the rig; its joint nodes, parented as the node
tree parents them, are the joints, named by their node names. A joint's rest pose is its
node's transform in the file (``translation``/``rotation``/``scale`` or ``matrix``); the
nodes above the root joint (an armature node, often turned to make a Z-up export Y-up and
scaled to make centimetres metres) place the skeleton in the world. Scales must be
uniform: a joint scaled differently along its axes cannot be posed by rotations alone.

Writing (:func:`posed_gltf_bytes`): the user's file, reloaded, with each joint node's
rotation replaced by the pose's and nothing else changed: meshes, materials, textures,
skins and inverse bind matrices are untouched, so any viewer skins the character into the
pose. Animations that drive the joints are dropped from the copy (a viewer that plays the
first clip would show it instead of the pose); a ``.gltf`` with external buffers and
images becomes one self-contained GLB.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib
from scipy.spatial.transform import Rotation

from ..core.skeleton import Skeleton
from ..errors import RigError
from ..formats.atomic import write_atomic
from .model import Rig

_SCALE_RTOL = 1e-4


def _load(path: str | Path) -> pygltflib.GLTF2:
    try:
        doc = pygltflib.GLTF2().load(str(path))
    except Exception as e:  # pygltflib raises whatever its parsers raise on a broken file
        raise RigError(f"{path}: not a readable glTF/GLB file ({type(e).__name__}: {e})") from None
    if doc is None:
        raise RigError(f"{path}: not a readable glTF/GLB file")
    return doc


def _trs(node: pygltflib.Node, where: str) -> tuple[np.ndarray, np.ndarray, float]:
    """A node's local translation, rotation matrix and uniform scale."""
    if node.matrix is not None and list(node.matrix) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
        m = np.asarray(node.matrix, dtype=np.float64).reshape(4, 4).T  # glTF stores column-major
        t, rs = m[:3, 3], m[:3, :3]
        s = np.linalg.norm(rs, axis=0)
        if np.linalg.det(rs) <= 0:
            raise RigError(f"{where}: its matrix mirrors or collapses space; a rig needs rotations")
        r = rs / s
    else:
        t = np.asarray(node.translation if node.translation is not None else [0.0, 0.0, 0.0], dtype=np.float64)
        q = node.rotation if node.rotation is not None else [0.0, 0.0, 0.0, 1.0]
        r = Rotation.from_quat(np.asarray(q, dtype=np.float64)).as_matrix()
        s = np.asarray(node.scale if node.scale is not None else [1.0, 1.0, 1.0], dtype=np.float64)
    if not np.all(s > 0) or np.ptp(s) > _SCALE_RTOL * s.max():
        raise RigError(f"{where}: scale {s.tolist()} is not uniform; sketchfit poses rigs scaled the same on "
                       "every axis")
    return t, r, float(s.mean())


def _skin(doc: pygltflib.GLTF2, path: Path) -> pygltflib.Skin:
    skins = [s for s in doc.skins or [] if s.joints]
    if not skins:
        raise RigError(f"{path}: the file has no skin (no armature); export the character with its armature, "
                       "or give a BVH of its skeleton")
    return max(skins, key=lambda s: len(s.joints))


def read_gltf_rig(path: str | Path) -> Rig:
    """Read the rig of a glTF/GLB file's skin (see the module docstring).

    Raises:
        RigError: no skin, joints that are not one tree, non-uniform scales.
    """
    p = Path(path)
    doc = _load(p)
    nodes = doc.nodes or []
    skin = _skin(doc, p)
    parent = {}
    for i, n in enumerate(nodes):
        for c in n.children or []:
            parent[c] = i
    joints = set(skin.joints)
    depth = {}
    for j in joints:
        d, k = 0, j
        while k in parent:
            k, d = parent[k], d + 1
        depth[j] = d
    order = sorted(joints, key=lambda j: (depth[j], skin.joints.index(j)))
    roots = [j for j in order if parent.get(j) not in joints]
    if len(roots) != 1:
        names = ", ".join(repr(nodes[j].name) for j in roots[:5])
        raise RigError(f"{p}: the skin's joints form {len(roots)} separate trees ({names}); sketchfit poses one "
                       "skeleton")
    # parents first: a depth-first walk from the root joint
    kids = {j: [c for c in (nodes[j].children or []) if c in joints] for j in joints}
    walk, stack = [], [roots[0]]
    while stack:
        j = stack.pop()
        walk.append(j)
        stack.extend(reversed(kids[j]))
    if len(walk) != len(joints):
        lost = sorted(joints - set(walk))
        raise RigError(f"{p}: joint node(s) {[nodes[j].name for j in lost[:5]]} hang under nodes that are not joints "
                       "of the skin; sketchfit needs the skin's joints to be one unbroken tree")
    index = {j: i for i, j in enumerate(walk)}
    base_r, base_t, base_s = np.eye(3), np.zeros(3), 1.0
    chain, k = [], parent.get(roots[0])
    while k is not None:
        chain.append(k)
        k = parent.get(k)
    for k in reversed(chain):  # from the scene root down to the root joint's parent
        t, r, s = _trs(nodes[k], f"{p}: node {nodes[k].name!r}")
        base_t, base_r, base_s = base_t + base_s * (base_r @ t), base_r @ r, base_s * s
    names, parents, offsets, rots, scale = [], [], [], [], {}
    for j in walk:
        t, r, s = _trs(nodes[j], f"{p}: joint {nodes[j].name!r}")
        pj = parent.get(j) if j != roots[0] else None
        above = base_s if pj is None else scale[pj]
        scale[j] = above * s
        name = nodes[j].name or f"node{j}"
        names.append(name if name not in names else f"{name}#{j}")
        parents.append(-1 if pj is None else index[pj])
        offsets.append(tuple(float(v) for v in above * t))
        rots.append(r)
    return Rig(
        name=p.stem, skeleton=Skeleton(tuple(names), tuple(parents), tuple(offsets)),
        rest_rotations=np.stack(rots), source_format="gltf", path=str(p), unit_m=1.0,
        base_rotation=base_r, base_translation_m=base_t, gltf_nodes=tuple(walk),
    )


def posed_gltf_bytes(rig: Rig, local_rotations: np.ndarray) -> bytes:
    """The rig's file as GLB bytes with the pose on its joints (see the module docstring)."""
    if rig.source_format != "gltf" or rig.path is None:
        raise RigError(f"rig {rig.name!r} was not read from a glTF file")
    doc = _load(rig.path)
    rot = np.asarray(local_rotations, dtype=np.float64)
    for j, n in enumerate(rig.gltf_nodes):
        node = doc.nodes[n]
        q = Rotation.from_matrix(rot[j]).as_quat()
        if node.matrix is not None and list(node.matrix) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
            t, _, s = _trs(node, node.name or f"node{n}")
            m = np.eye(4)
            m[:3, :3] = rot[j] * s
            m[:3, 3] = t
            node.matrix = [float(v) for v in m.T.reshape(-1)]
        else:
            node.rotation = [float(v) for v in q]
    joint_nodes = set(rig.gltf_nodes)
    doc.animations = [a for a in doc.animations or []
                      if not any(ch.target.node in joint_nodes for ch in a.channels or [])]
    if Path(rig.path).suffix.lower() == ".gltf":
        doc.convert_images(pygltflib.ImageFormat.DATAURI)
        doc.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
    return b"".join(doc.save_to_bytes())


def write_posed_gltf(path: str | Path, rig: Rig, local_rotations: np.ndarray) -> Path:
    """Write the posed copy of a glTF rig as a GLB file, atomically (the user's file is not touched)."""
    return write_atomic(path, posed_gltf_bytes(rig, local_rotations))
