"""The GLB in two viewers' own code. Blender's glTF importer, run headless, makes one armature of
the 16 joints and one mesh bound to it, the clips become actions, and the posed bones' heads
are the pose's joints (skipped with the reason without a ``blender`` binary; Debian: ``apt-get
install blender``; its importer needs numpy, found through ``PYTHONPATH``). three.js's
GLTFLoader under node lists the clips, and its AnimationMixer and skinning put the bones and
the skin where the pose and the spec have them (skipped without node or the npm package
``three`` in ``.tools``: ``npm install --prefix .tools three``)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from gltf_check import skinned_primitives

from sketchfit.core import skeleton as sk
from sketchfit.core.pose import clamp_pose, local_rotvecs
from sketchfit.render.mannequin import joint_positions, write_glb

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


def _pose(seed: int) -> np.ndarray:
    g = torch.Generator().manual_seed(seed)
    return local_rotvecs(clamp_pose(torch.randn(sk.NUM_JOINTS, 3, generator=g, dtype=torch.float64) * 0.6))


def _blender_import(glb: Path, tmp_path: Path) -> dict:
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("no blender binary: the Blender import check needs Blender (apt-get install blender)")
    import numpy

    numpy_path = str(Path(numpy.__file__).resolve().parents[1])  # the importer imports numpy
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([numpy_path, os.environ.get("PYTHONPATH", "")])}
    out = tmp_path / (glb.stem + ".json")
    run = subprocess.run([blender, "-b", "--factory-startup", "--python", str(HERE / "blender_import.py"), "--",
                          str(glb), str(out)], capture_output=True, text=True, env=env, timeout=300)
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads(out.read_text())


def test_blender_imports_one_armature_one_skinned_mesh_and_the_pose(tmp_path):
    pose = _pose(3)
    alt = pose.copy()
    alt[sk.JOINT_INDEX["elbow_r"]] *= 0.3
    got = _blender_import(write_glb(tmp_path / "p.glb", pose, floor=True, alternatives={"arm_r": alt}), tmp_path)
    assert len(got["armatures"]) == 1
    arm = got["armatures"][0]
    assert sorted(arm["bones"]) == sorted(sk.JOINT_NAMES)
    for j, p in enumerate(sk.PARENTS):
        assert arm["parents"][sk.JOINT_NAMES[j]] == (sk.JOINT_NAMES[p] if p >= 0 else None)
    skinned = [m for m in got["meshes"] if ["ARMATURE", arm["name"]] in m["modifiers"]]
    assert len(skinned) == 1 and skinned[0]["vertex_groups"] == sk.NUM_JOINTS
    assert len(got["meshes"]) == 2  # and the floor, not skinned
    assert len(got["actions"]) == 2 and arm["action"].startswith("pose")  # one action a clip, the pose's active
    assert all(mute for _, mute in arm["nla"])  # the other clips wait on muted tracks
    first, last = sorted(got["heads"], key=int)
    to_blender = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # glTF y up -> Blender z up
    for frame, rotations in ((first, np.zeros((sk.NUM_JOINTS, 3))), (last, pose)):
        heads = np.array([got["heads"][frame][n] for n in sk.JOINT_NAMES])
        assert np.abs(heads - joint_positions(rotations) @ to_blender.T).max() < 1e-3, frame


def _three(paths: list[Path]) -> dict:
    node = shutil.which("node")
    three = Path(os.environ.get("THREE_MODULE_DIR", ROOT / ".tools" / "node_modules" / "three"))
    if node is None or not (three / "examples" / "jsm" / "loaders" / "GLTFLoader.js").is_file():
        pytest.skip("three.js check needs node and the npm package three (npm install --prefix .tools three)")
    run = subprocess.run([node, str(HERE / "three_probe.mjs"), str(three), *map(str, paths)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr[-3000:]
    return json.loads(run.stdout)


def test_three_js_plays_each_clip_to_its_pose_and_skins_as_the_spec_does(tmp_path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    pose, alt = _pose(7), _pose(7)
    alt[sk.JOINT_INDEX["hip_l"]] *= -1.0
    path = write_glb(tmp_path / "p.glb", pose, alternatives={"leg_l": alt})
    got = _three([path])[str(path)]
    assert got["clips"] == [["pose", 16, 1.0], ["leg_l", 16, 1.0]]
    assert all(bones == sk.NUM_JOINTS for _, bones in got["skinned_meshes"])  # a mesh a primitive, one skeleton
    ours = skinned_primitives(pygltflib.GLTF2().load(str(path)))[0]["posed"]
    for clip, rotations in (("(no clip)", pose), ("pose", pose), ("leg_l", alt)):
        bones = np.array([got["poses"][clip]["bones"][n] for n in sk.JOINT_NAMES])
        assert np.abs(bones - joint_positions(rotations)).max() < 1e-4, clip
    vertices = np.array(got["poses"]["pose"]["vertices"])
    assert len(vertices) >= 40 and np.abs(vertices[:, 1:] - ours[vertices[:, 0].astype(int)]).max() < 1e-4
