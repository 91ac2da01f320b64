"""Reading GLB files back for tests: the joint nodes' world positions through ``pygltflib``
(the node transforms composed here, not by our kinematics), a skinned mesh's posed vertices
(linear blend skinning as the glTF 2.0 spec defines it, written here), and the Khronos glTF
validator (npm ``gltf-validator`` under node; ``.ci/run`` installs it into ``.tools/``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sketchfit.core import skeleton as sk

ROOT = Path(__file__).resolve().parents[1]


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def node_world_matrices(g) -> dict[str, np.ndarray]:
    """Every node's ``(4, 4)`` world matrix, composing the nodes' matrices (or translation, rotation
    and scale) from the scene root."""
    out = {}

    def visit(i: int, m: np.ndarray) -> None:
        n = g.nodes[i]
        if n.matrix is not None:
            local = np.asarray(n.matrix, dtype=np.float64).reshape(4, 4).T  # column-major
        else:
            local = np.eye(4)
            local[:3, :3] = _quat_matrix(n.rotation or [0, 0, 0, 1]) * np.asarray(n.scale or [1, 1, 1])
            local[:3, 3] = n.translation or [0, 0, 0]
        w = m @ local
        out[n.name] = w
        for c in n.children or []:
            visit(c, w)

    for i in g.scenes[g.scene].nodes:
        visit(i, np.eye(4))
    return out


def node_world_positions(g) -> dict[str, np.ndarray]:
    """Every node's world position."""
    return {k: m[:3, 3] for k, m in node_world_matrices(g).items()}


def accessor_array(g, index: int) -> np.ndarray:
    """An accessor's elements, ``(count, components)`` (matrices ``(count, 4, 4)``, row-major)."""
    import pygltflib

    a = g.accessors[index]
    bv = g.bufferViews[a.bufferView]
    dtype = {pygltflib.FLOAT: np.float32, pygltflib.UNSIGNED_BYTE: np.uint8, pygltflib.UNSIGNED_SHORT: np.uint16,
             pygltflib.UNSIGNED_INT: np.uint32}[a.componentType]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}[a.type]
    assert bv.byteStride in (None, width * np.dtype(dtype).itemsize)  # tightly packed
    start = (bv.byteOffset or 0) + (a.byteOffset or 0)
    data = np.frombuffer(g.binary_blob(), dtype=dtype, count=a.count * width, offset=start).reshape(a.count, width)
    return data.reshape(-1, 4, 4).transpose(0, 2, 1) if a.type == "MAT4" else data  # glTF matrices are column-major


def skin_matrices(g, skin: int = 0) -> np.ndarray:
    """``(J, 4, 4)`` a skin's joint matrices: each joint node's world matrix times its inverse bind matrix."""
    s = g.skins[skin]
    world = node_world_matrices(g)
    ibm = accessor_array(g, s.inverseBindMatrices).astype(np.float64)
    return np.stack([world[g.nodes[j].name] @ ibm[k] for k, j in enumerate(s.joints)])


def skinned_primitives(g, node_name: str = "mannequin") -> list[dict[str, np.ndarray]]:
    """The primitives of a skinned mesh node, posed: ``rest`` and ``posed`` ``(vertices, 3)`` positions,
    ``joints`` ``(vertices, 4)`` (node indices), ``weights`` ``(vertices, 4)`` and ``triangles`` ``(triangles, 3)``.

    The spec's linear blend skinning: ``posed = sum_k w_k * (world[joint_k] @ inverse_bind[joint_k]) @ rest``.
    """
    node = next(n for n in g.nodes if n.name == node_name)
    mats = skin_matrices(g, node.skin)
    out = []
    for prim in g.meshes[node.mesh].primitives:
        rest = accessor_array(g, prim.attributes.POSITION).astype(np.float64)
        slots = accessor_array(g, prim.attributes.JOINTS_0).astype(np.int64)
        w = accessor_array(g, prim.attributes.WEIGHTS_0).astype(np.float64)
        blend = np.einsum("vk,vkij->vij", w, mats[slots])
        posed = np.einsum("vij,vj->vi", blend, np.concatenate([rest, np.ones((len(rest), 1))], 1))[:, :3]
        joints = np.asarray(g.skins[node.skin].joints)[slots]
        out.append({"rest": rest, "posed": posed, "joints": joints, "weights": w,
                    "triangles": accessor_array(g, prim.indices).reshape(-1, 3).astype(np.int64)})
    return out


def reimported_joints(path) -> np.ndarray:
    """``(16, 3)`` the joint nodes' world positions of a GLB, read with pygltflib."""
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    g = pygltflib.GLTF2().load(str(path))
    pos = node_world_positions(g)
    return np.stack([pos[n] for n in sk.JOINT_NAMES])


def validator() -> tuple[str, str] | str:
    """``(node, its module folder)`` of the glTF validator, or why there is none."""
    node = shutil.which("node")
    if node is None:
        return "no node binary: the Khronos glTF validator runs under node"
    roots = [os.environ.get("GLTF_VALIDATOR_NODE_PATH", ""), str(ROOT / ".tools" / "node_modules")]
    npm = shutil.which("npm")
    if npm:
        roots.append(subprocess.run([npm, "root", "-g"], capture_output=True, text=True).stdout.strip())
    for r in roots:
        if r and (Path(r) / "gltf-validator").is_dir():
            return node, r
    return "the npm package gltf-validator is not installed (npm install --prefix .tools gltf-validator)"


def validate(paths) -> list[dict]:
    """The Khronos glTF validator's reports of ``paths`` (the test skips without the validator)."""
    found = validator()
    if isinstance(found, str):
        pytest.skip(found)
    node, modules = found
    out = subprocess.run([node, str(Path(__file__).with_name("gltf_validate.js")), *map(str, paths)],
                         capture_output=True, text=True, env={**os.environ, "NODE_PATH": modules}, timeout=120)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def validate_or_skip(path) -> dict | None:
    """One file's report, or None without the validator (the rest of a test goes on)."""
    if isinstance(validator(), str):
        return None
    return validate([path])[0]
