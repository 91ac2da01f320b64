"""Transfer fidelity of posing user rigs: every mapped bone of the written file against the fit's.

    python scripts/rig_transfer.py [--poses 150] [--out report/rig_transfer.md]

Rigs: the three of ``../shared/data`` (the CMU BVH skeleton; the CMU and endorphin ASF
skeletons written as BVH) and those the tests make (``tests/rigs.py``: an A-pose with
rolled bones and Unreal names, Mixamo names in centimetres, a Z-up centimetre BVH with
Bandai-style names, a Z-up centimetre glTF under a turned and scaled armature). Poses: frames
spread over all 15 default clips (flips, cartwheels, kicks, dances). For each rig and pose
the pose is put on the rig, written in its format and read back (bvhio for BVH, the test's
own glTF node composer for GLB); the table gives the map, the mean and max bone error
(pelvis frame, degrees), the share of poses whose bends were spread in full, and the
solver's median and max time per pose.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "scripts"))

from common import Stopwatch, load_average, markdown_table  # noqa: E402
from rigs import BANDAI, MIXAMO, UNREAL, Z_UP, humanoid, read_back_points, write_bvh_rig, write_gltf_rig  # noqa: E402

from sketchfit.mocap.deepmimic import default_clip_paths  # noqa: E402
from sketchfit.mocap.load import load_motion  # noqa: E402
from sketchfit.mocap.retarget import retarget  # noqa: E402
from sketchfit.rig import bone_errors_deg, load_rig, map_rig, pose_rig, write_posed  # noqa: E402
from sketchfit.rig.bvh_rig import write_rig_bvh  # noqa: E402
from sketchfit.rig.transfer import canonical_world  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"


def rigs(tmp: Path) -> dict[str, Path]:
    out = {}
    if (SHARED / "cmu_bvh" / "131_01.bvh").is_file():
        out["CMU BVH (shared)"] = SHARED / "cmu_bvh" / "131_01.bvh"
    for name, amc in (("CMU ASF as BVH (shared)", "cmu_asf_amc/lambada.amc"),
                      ("endorphin ASF as BVH (shared)", "asf_amc_endorphin/walking.amc")):
        if (SHARED / amc).is_file():
            r = load_rig(SHARED / amc)
            out[name] = write_rig_bvh(tmp / f"{r.name}.bvh", r, r.rest_rotations)
    out["A-pose, rolled, Unreal names (GLB)"] = write_gltf_rig(tmp / "a_pose.glb", *humanoid(UNREAL, arms_down_deg=45.0),
                                                               roll_deg=170.0)
    out["Mixamo names, cm (BVH)"] = write_bvh_rig(tmp / "mixamo.bvh", *humanoid(MIXAMO, height_m=1.65,
                                                                              shoulder_width=1.3), unit_m=0.01)
    out["Z-up cm, Bandai names (BVH)"] = write_bvh_rig(tmp / "z_up.bvh", *humanoid(BANDAI, arms_down_deg=20.0),
                                                       frame=Z_UP, unit_m=0.01, order="XYZ")
    out["Z-up cm armature, Mixamo (GLB)"] = write_gltf_rig(tmp / "z_up.glb", *humanoid(MIXAMO, height_m=1.9),
                                                           roll_deg=60.0, armature_rotation=Z_UP.T,
                                                           armature_scale=0.01)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--poses", type=int, default=150)
    ap.add_argument("--out", type=Path, default=ROOT / "report" / "rig_transfer.md")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    clips = [retarget(load_motion(p)) for p in default_clip_paths()]
    poses = []
    for k in range(args.poses):
        cm = clips[k % len(clips)]
        poses.append(cm.local_rotations_aa[int(rng.integers(cm.num_frames))])
    rows = []
    load = load_average()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, path in rigs(tmp).items():
            mapping = map_rig(load_rig(path))
            errs, full, times = [], 0, []
            for k, aa in enumerate(poses):
                with Stopwatch() as sw:
                    pose = pose_rig(mapping, aa)
                times.append(1e3 * sw.seconds)
                full += pose.spread == 1.0
                out = write_posed(tmp / f"p{k}{'.glb' if mapping.rig.source_format == 'gltf' else '.bvh'}", pose)
                target, _ = canonical_world(aa)
                errs.append(bone_errors_deg(read_back_points(out, mapping), target))
            e = np.stack(errs)
            how = "read from its joint names" if mapping.how == "names" else f"{mapping.how} {mapping.map_name}"
            rows.append([label, mapping.rig.num_joints, how, f"{e.mean():.5f}",
                         f"{e.max():.5f}", f"{100 * full / len(poses):.0f} %", f"{np.median(times):.0f}",
                         f"{max(times):.0f}"])
            print(rows[-1], flush=True)
    table = markdown_table(["rig", "joints", "map", "mean error (deg)", "max error (deg)", "bends spread in full",
                            "median ms", "max ms"], rows)
    text = (f"# Posing user rigs: transfer fidelity\n\n`python scripts/rig_transfer.py --poses {args.poses}`: "
            f"{args.poses} poses spread over the 15 default clips, each put on every rig, written in the rig's "
            "format and read back by a reader that is not ours (bvhio; the glTF node transforms composed in "
            "`tests/gltf_check.py`); the angle of each of the 15 canonical bones against the fit's, in each one's "
            f"pelvis frame. One thread, load average {load}.\n\n{table}\n")
    args.out.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
