"""``sketchfit fit --rig`` and a fitting config's ``rig:``: every fit also lands on the user's
character, in the character's own format, and what was mapped is printed."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rigs import MIXAMO, UNREAL, humanoid, read_back_points, write_bvh_rig, write_gltf_rig

from sketchfit.cli import main
from sketchfit.fitting.evaluate import load_result
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.rig import bone_errors_deg, load_rig, map_rig
from sketchfit.rig.transfer import canonical_world

TOL_DEG = 1.0


@pytest.mark.slow
def test_fit_writes_each_pose_onto_the_users_character(db_file, tmp_path: Path, capsys) -> None:
    sketches = tmp_path / "sketches"
    assert main(["synth-sketches", str(default_clip_paths()[3]), "--out", str(sketches), "--count", "2"]) == 0
    glb = write_gltf_rig(tmp_path / "hero.glb", *humanoid(MIXAMO), roll_deg=90.0)
    out = tmp_path / "out"
    args = ["fit", str(sketches / "*.json"), "--database", db_file, "--method", "pso", "--particles", "8",
            "--iterations", "4", "--quiet", "--out", str(out)]
    capsys.readouterr()
    assert main([*args, "--rig", str(glb)]) == 0
    printed = capsys.readouterr().out
    assert "built-in map 'mixamo'" in printed and "mixamorig:Spine2" in printed and "share its bend" in printed
    mapping = map_rig(load_rig(glb))
    stems = sorted(p.name[:-len(".result.json")] for p in out.glob("*.result.json"))
    assert len(stems) == 2
    for stem in stems:
        posed = out / f"{stem}.rig.glb"
        target, _ = canonical_world(load_result(out / f"{stem}.result.json").pose.joint_rotations)
        assert bone_errors_deg(read_back_points(posed, mapping), target).max() < TOL_DEG
    # a config naming another rig (a BVH, relative to the config): the fitted sketches are not
    # fitted again, but land on the new character
    (tmp_path / "cfg").mkdir()
    bvh = write_bvh_rig(tmp_path / "cfg" / "ue.bvh", *humanoid(UNREAL, arms_down_deg=40.0))
    cfg = tmp_path / "cfg" / "run.yaml"
    cfg.write_text(f"sketches: ['{sketches}/*.json']\ndatabase: {db_file}\nmethod: pso\n"
                   f"refine: {{pso: {{particles: 8, iterations: 4}}}}\nout: {out}\nrig: ue.bvh\n")
    before = {s: (out / f"{s}.result.json").stat().st_mtime_ns for s in stems}
    assert main(["fit", "--config", str(cfg), "--quiet"]) == 0
    assert "fitted:   0 (2 already done" in capsys.readouterr().out
    ue = map_rig(load_rig(bvh))
    for stem in stems:
        assert (out / f"{stem}.result.json").stat().st_mtime_ns == before[stem]
        target, _ = canonical_world(load_result(out / f"{stem}.result.json").pose.joint_rotations)
        assert bone_errors_deg(read_back_points(out / f"{stem}.rig.bvh", ue), target).max() < TOL_DEG


def test_a_rig_that_cannot_be_posed_stops_the_run_before_any_fit(tmp_path: Path, capsys) -> None:
    sketch = tmp_path / "s.json"
    sketch.write_text("{}")
    names, parents, pos = humanoid(UNREAL)
    anon = write_bvh_rig(tmp_path / "anon.bvh", [f"bone{i}" for i in range(len(names))], parents, pos)
    assert main(["fit", str(sketch), "--rig", str(anon), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "YAML joint map" in err and "--rig-map" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
    assert main(["fit", str(sketch), "--rig", str(tmp_path / "none.glb"), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "no such rig file" in capsys.readouterr().err
    np.testing.assert_equal(len(list(tmp_path.glob("o*"))), 0)


def test_sketchfit_rig_says_what_it_would_map_before_any_fit(tmp_path: Path, capsys) -> None:
    glb = write_gltf_rig(tmp_path / "hero.glb", *humanoid(MIXAMO), roll_deg=30.0)
    assert main(["rig", str(glb), "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr().out
    assert "built-in map 'mixamo'" in printed and "mixamorig:LeftForeArm" in printed and "worst bone 0.0000" in printed
    rest = tmp_path / "o" / "rest.rig.glb"
    mapping = map_rig(load_rig(glb))
    target, _ = canonical_world(np.zeros((16, 3)))
    assert bone_errors_deg(read_back_points(rest, mapping), target).max() < TOL_DEG
    assert main(["rig", str(tmp_path / "none.bvh")]) == 2
    assert "no such rig file" in capsys.readouterr().err
