"""Bone-direction error of retargeting every default clip and every clip in ../shared/data.

    python scripts/retarget_table.py [--shared ../shared/data]

Prints a markdown table: per clip, the map used, frames, mean and max error (degrees)
over the 15 canonical bones and all frames, the worst bone, and the share of frames
with a joint outside the skeleton's limits.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from sketchfit.core import skeleton as sk
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion, motion_files
from sketchfit.mocap.retarget import bone_direction_errors_deg, retarget


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--shared", type=Path, default=Path(__file__).resolve().parents[1].parent / "shared" / "data")
    args = ap.parse_args()
    files = list(default_clip_paths())
    if args.shared.is_dir():
        files += motion_files(args.shared)  # every file a registered reader takes, by path
    names = [f"{sk.JOINT_NAMES[p]}-{sk.JOINT_NAMES[c]}" for p, c in sk.bones()]
    print("| clip | format | map | frames | mean (deg) | max (deg) | worst bone | frames outside limits |")
    print("|---|---|---|---:|---:|---:|---|---:|")
    for f in files:
        m = load_motion(f)
        cm = retarget(m)
        err = bone_direction_errors_deg(cm.joint_positions(), cm.source_joints_m)
        worst = names[int(err.max(axis=0).argmax())]
        out = sk.limit_violations(cm.local_rotations_aa).any(axis=(1, 2)).mean()
        print(f"| {m.name} | {m.source_format} | {cm.map_name} | {m.num_frames} | {err.mean():.3f} | "
              f"{err.max():.2f} | {worst} | {100 * out:.1f}% |")


if __name__ == "__main__":
    main()
