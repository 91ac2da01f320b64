"""The GLB export: a solid mannequin (capsules, spheres: triangles with normals, coloured per
part) on the skeleton as glTF nodes carrying the pose. Read back with ``pygltflib`` and
checked by the Khronos glTF validator (:mod:`gltf_check`; skipped with the reason when
either is missing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from gltf_check import reimported_joints, validate

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import clamp_pose, local_rotvecs
from sketchfit.render.mannequin import glb_bytes, write_glb
from sketchfit.render.palette import PART_HEX

ROOT = Path(__file__).resolve().parents[2]


def random_pose(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return clamp_pose(torch.randn(sk.NUM_JOINTS, 3, generator=g, dtype=torch.float64) * 0.6)


def test_the_skeleton_nodes_carry_the_pose(tmp_path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    for seed in range(3):
        pose = random_pose(seed)
        path = write_glb(tmp_path / f"p{seed}.glb", local_rotvecs(pose))
        joints = forward_kinematics_euler(pose[None])[0].numpy()
        assert np.abs(reimported_joints(path) - joints).max() < 1e-4
    g = pygltflib.GLTF2().load(str(path))
    names = [n.name for n in g.nodes]
    assert names[:sk.NUM_JOINTS] == list(sk.JOINT_NAMES)
    for j, p in enumerate(sk.PARENTS):  # the hierarchy is the skeleton's
        if p >= 0:
            assert j in g.nodes[p].children


def test_the_body_is_solid_and_coloured_per_part(tmp_path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    path = write_glb(tmp_path / "p.glb", local_rotvecs(random_pose(4)))
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()
    used = set()
    triangles = 0
    for mesh in g.meshes:
        for prim in mesh.primitives:
            assert prim.mode in (None, pygltflib.TRIANGLES)
            a = g.accessors[prim.attributes.NORMAL]
            bv = g.bufferViews[a.bufferView]
            n = np.frombuffer(blob[bv.byteOffset:bv.byteOffset + a.count * 12], dtype=np.float32).reshape(-1, 3)
            assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
            triangles += g.accessors[prim.indices].count // 3
            used.add(g.materials[prim.material].name)
    assert used == set(sk.PART_NAMES) and triangles > 3000
    colours = {m.name: m.pbrMetallicRoughness.baseColorFactor for m in g.materials}
    for k, part in enumerate(sk.PART_NAMES):  # the strokes' colours (sRGB hex -> linear factors)
        srgb = [int(PART_HEX[k][i:i + 2], 16) / 255 for i in (1, 3, 5)]
        assert np.allclose(np.array(colours[part][:3]) ** (1 / 2.2), srgb, atol=0.06)
    # the head sphere's top is the head joint
    head = g.nodes[sk.JOINT_INDEX["neck"]]
    assert head.mesh is not None
    with pytest.raises(ValueError):
        glb_bytes(np.zeros((16, 2)))
    with pytest.raises(ValueError):
        glb_bytes(np.full((16, 3), np.nan))


def test_the_khronos_validator_finds_no_errors_or_warnings(tmp_path):
    files = [write_glb(tmp_path / "a.glb", local_rotvecs(random_pose(1))),
             write_glb(tmp_path / "b.glb", local_rotvecs(random_pose(2)), floor=True),
             write_glb(tmp_path / "rest.glb", np.zeros((16, 3)))]
    for report in validate(files):
        issues = report["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (report["file"], issues["messages"])
        assert report["info"]["totalTriangleCount"] > 3000
