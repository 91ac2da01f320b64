"""The posed copy of a glTF character in Blender (Debian's ``blender``; skipped with the reason
without it): one armature with the character's bones and the mesh on an Armature modifier,
every posed bone head where the pose puts the joint (within 1 mm)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from rigs import MIXAMO, Z_UP, humanoid, write_gltf_rig

from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.rig import load_rig, map_rig, pose_rig, write_posed

IMPORT = Path(__file__).resolve().parents[1] / "render" / "blender_import.py"


@pytest.mark.slow
def test_blender_opens_the_posed_character_in_the_pose(tmp_path: Path) -> None:
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("no blender binary: the Blender import check needs Blender (apt-get install blender)")
    src = write_gltf_rig(tmp_path / "hero.glb", *humanoid(MIXAMO, height_m=1.9), roll_deg=60.0,
                         armature_rotation=Z_UP.T, armature_scale=0.01)
    rig = load_rig(src)
    cm = retarget(load_motion(default_clip_paths()[5]))
    pose = pose_rig(map_rig(rig), cm.local_rotations_aa[cm.num_frames // 3])
    posed = write_posed(tmp_path / "hero.posed.glb", pose)
    out = tmp_path / "blender.json"
    env = dict(os.environ, PYTHONPATH=str(Path(np.__file__).resolve().parents[1]))  # the importer needs numpy
    run = subprocess.run([blender, "-b", "--factory-startup", "--python", str(IMPORT), "--", str(posed), str(out)],
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0 and out.is_file(), run.stderr[-2000:]
    got = json.loads(out.read_text())
    assert len(got["armatures"]) == 1
    assert set(got["armatures"][0]["bones"]) == set(rig.joint_names)
    assert [m["modifiers"] for m in got["meshes"]] == [[["ARMATURE", got["armatures"][0]["name"]]]]
    heads = next(iter(got["heads"].values()))
    to_blender = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # glTF y up -> Blender z up
    world, _ = pose.world()
    for j, name in enumerate(rig.joint_names):
        assert np.abs(np.asarray(heads[name]) - to_blender @ world[j]).max() < 1e-3, name
