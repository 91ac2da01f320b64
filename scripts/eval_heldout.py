"""Retrieval of poses that are not in the database (harder than the paper's Table 1).

For each held-out default clip, a database is built from the other clips; random frames
of the held-out clip, seen from random views of the fixed grid, are drawn as hand-like
sketches and retrieved. Scored by 3D error: the mean angle between corresponding bones
of the true pose (in the query's camera frame) and the retrieved pose (in its entry's
camera frame), degrees, against the oracle: the database entry with the smallest error.

    python scripts/eval_heldout.py [--clips walk,kick,dance_a,cartwheel] [--queries 40]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.pose import remove_heading
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, SourceConfig
from sketchfit.descriptor.describe import stick_pixels
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.render.frames import CanvasFrame
from sketchfit.render.views import ViewSet, camera_rotation, fixed_views, project
from sketchfit.retrieval import RetrievalSession

_PAR = torch.tensor([p for p, _ in sk.bones()])
_CHI = torch.tensor([c for _, c in sk.bones()])


def bone_dirs(cam: torch.Tensor) -> torch.Tensor:
    """``(..., 16, 3)`` camera-frame joints -> ``(..., 15, 3)`` unit bone directions."""
    d = cam[..., _CHI, :] - cam[..., _PAR, :]
    return d / d.norm(dim=-1, keepdim=True).clamp_min(1e-9)


def angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean angle over bones, degrees: ``(..., 15, 3)`` x2 -> ``(...)``."""
    return torch.rad2deg(torch.acos((a * b).sum(-1).clamp(-1, 1))).mean(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--queries", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    paths = {p.stem.replace("humanoid3d_", ""): p for p in default_clip_paths()}
    rng = np.random.default_rng(args.seed)
    views = fixed_views(12, (0.0, 20.0))
    print("| held-out clip | entries | queries | top-1 error (deg) | oracle error (deg) | top-1 - oracle | top-5 best (deg) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for clip in args.clips.split(","):
        others = tuple(SourceConfig(path=str(p)) for n, p in paths.items() if n != clip)
        db = build_database(dataclasses.replace(DatabaseConfig(), sources=others))
        # every entry's bones in its own camera frame
        rot = camera_rotation(db.entry_yaw.double(), db.entry_pitch.double())  # (P, 3, 3)
        rel = db.joints.double()[db.entry_pose.long()]
        entry_dirs = bone_dirs(torch.einsum("pij,pkj->pki", rot, rel))  # (P, 15, 3)
        held = torch.from_numpy(retarget(load_motion(paths[clip])).joint_positions())
        top1, oracle, top5 = [], [], []
        for f in rng.choice(held.shape[0], size=min(args.queries, held.shape[0]), replace=False):
            v = int(rng.integers(len(views)))
            view = ViewSet((views.yaw_deg[v],), (views.pitch_deg[v],))
            joints = remove_heading(held[f:f + 1])
            truth = bone_dirs(project(joints, view.rotations(torch.float64))[0, 0])
            px = stick_pixels(joints, view, db.frame, heading=False)[0, 0].numpy()
            px = CanvasFrame(scale=rng.uniform(0.8, 1.5), image=db.frame).place(px) + rng.uniform(-60, 60, size=2)
            s = RetrievalSession(db)
            for part, stroke in zip(sk.PART_NAMES, draw_strokes(px, rng, NoiseConfig())):
                top = s.add_stroke(stroke, part)
            err = angle_deg(entry_dirs, truth[None])  # (P,)
            top1.append(float(err[top[0].entry]))
            top5.append(float(min(err[c.entry] for c in top[:5])))
            oracle.append(float(err.min()))
        t, o, t5 = np.array(top1), np.array(oracle), np.array(top5)
        print(f"| {clip} | {db.num_entries} | {len(t)} | {t.mean():.1f} | {o.mean():.1f} | {(t - o).mean():.1f} | "
              f"{t5.mean():.1f} |", flush=True)


if __name__ == "__main__":
    main()
