"""The BVH the app and ``sketchfit fit`` write, in Blender's own importer (run headless;
skipped with the reason without a ``blender`` binary: Debian ``apt-get install blender``).

Before: the leaf joints' End Sites had zero offsets; Blender warned "zero length bone" for the
head, the wrists and the ankles and gave each a 1 mm stub. Now each is a bone of its own
length along the limb (:data:`~sketchfit.mocap.bvh.END_SITES_M`), posed where our reader puts
the End Site."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from sketchfit.core import skeleton as sk
from sketchfit.database.build import default_clip_paths
from sketchfit.mocap.bvh import END_SITES_M, write_bvh
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget

HERE = Path(__file__).resolve().parent
#: BVH (y up) to Blender (z up, the figure facing -y), as its importer turns the file
TO_BLENDER = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _blender_import(bvh: Path, tmp_path: Path) -> tuple[dict, str]:
    blender = shutil.which("blender")
    if blender is None:
        pytest.skip("no blender binary: the Blender import check needs Blender (apt-get install blender)")
    out = tmp_path / (bvh.stem + ".json")
    run = subprocess.run([blender, "-b", "--factory-startup", "--python", str(HERE / "blender_bvh_import.py"), "--",
                          str(bvh), str(out)], capture_output=True, text=True, timeout=300, env=dict(os.environ))
    assert run.returncode == 0 and out.is_file(), run.stdout[-3000:] + run.stderr[-3000:]
    return json.loads(out.read_text()), run.stdout + run.stderr


def test_blender_imports_every_bone_with_a_length_leaves_included(tmp_path):
    m = retarget(load_motion(default_clip_paths()[0]))
    frames = slice(0, 40, 8)
    path = write_bvh(tmp_path / "walk.bvh", m.local_rotations_aa[frames], m.root_translation_m[frames], m.fps)
    got, log = _blender_import(path, tmp_path)
    assert "zero length" not in log, log[-2000:]
    bones = got["bones"]
    assert sorted(bones) == sorted(sk.JOINT_NAMES)  # one bone a joint; each leaf's runs to its End Site
    for j, p in enumerate(sk.PARENTS):
        assert bones[sk.JOINT_NAMES[j]]["parent"] == (sk.JOINT_NAMES[p] if p >= 0 else None)
    assert all(b["length"] > 5.0 for b in bones.values()), bones  # centimetres: no stub
    for leaf, end in END_SITES_M.items():
        assert abs(bones[leaf]["length"] - 100.0 * np.linalg.norm(end)) < 1e-3, leaf  # 10 / 8 / 12 cm
    # posed: each leaf bone ends where our reader puts its End Site (<leaf>_end), every frame
    back = load_motion(path)
    names = back.skeleton.joint_names
    ours = back.joint_positions() * 100.0 @ TO_BLENDER.T  # metres -> the file's centimetres, Blender's axes
    assert len(got["frames"]) == back.num_frames == 5
    for f, (_, posed) in enumerate(sorted(got["frames"].items(), key=lambda kv: int(kv[0]))):
        for leaf in END_SITES_M:
            head, tail = (np.asarray(v) for v in posed[leaf])
            assert np.abs(head - ours[f, names.index(leaf)]).max() < 1e-3, (f, leaf)
            assert np.abs(tail - ours[f, names.index(leaf + "_end")]).max() < 1e-3, (f, leaf)
