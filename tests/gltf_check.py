"""Reading GLB files back for tests: the joint nodes' world positions through ``pygltflib``
(the node transforms composed here, not by our kinematics), and the Khronos glTF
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


def node_world_positions(g) -> dict[str, np.ndarray]:
    """Every node's world position, composing the nodes' translations and rotations from the scene root."""
    out = {}

    def visit(i: int, m: np.ndarray) -> None:
        n = g.nodes[i]
        local = np.eye(4)
        local[:3, :3] = _quat_matrix(n.rotation or [0, 0, 0, 1])
        local[:3, 3] = n.translation or [0, 0, 0]
        w = m @ local
        out[n.name] = w[:3, 3]
        for c in n.children or []:
            visit(c, w)

    for i in g.scenes[g.scene].nodes:
        visit(i, np.eye(4))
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
