"""Retrieval of poses that are not in the database (harder than the paper's Table 1).

For each held-out default clip, a database is built from the other clips (leave one clip
out, ``common.leave_one_clip_out``); random frames of the held-out clip, seen from random
views of the fixed grid, are drawn as hand-like sketches and retrieved. Scored by 3D error:
the mean angle between corresponding bones of the true pose (in the query's camera frame)
and the retrieved pose (in its entry's camera frame), degrees, against the oracle: the
database entry with the smallest error.

The descriptor columns isolate the descriptor's ranking (a bare ``RetrievalSession``, the
paper's retrieval, no re-ranking): what the ARP descriptor alone finds. The product column
is the top-1 of the product's retrieval (``Fitter.retrieve``: the exact session with the
strokes in their chains' order, then the geometric re-ranking) of the same strokes.

    python scripts/eval_heldout.py [--clips walk,kick,dance_a,cartwheel] [--queries 40]
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from common import leave_one_clip_out, markdown_table, place, sketch_of

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import bone_directions as bone_dirs
from sketchfit.core.pose import remove_heading
from sketchfit.descriptor.describe import stick_pixels
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.render.views import ViewSet, camera_rotation, fixed_views, project
from sketchfit.retrieval import RetrievalSession


def angle_deg(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Mean angle over bones, degrees: ``(..., 15, 3)`` x2 -> ``(...)``."""
    return torch.rad2deg(torch.acos((a * b).sum(-1).clamp(-1, 1))).mean(-1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--queries", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    views = fixed_views(12, (0.0, 20.0))
    print("Stage isolated in the descriptor columns: the descriptor's ranking (a bare RetrievalSession, no "
          "re-ranking); the product column: the top-1 of Fitter.retrieve (re-ranked)\n")
    rows = []
    for clip, db, path in leave_one_clip_out(args.clips.split(",")):
        product = Fitter(db, FitSettings(method="none"))
        # every entry's bones in its own camera frame
        rot = camera_rotation(db.entry_yaw.double(), db.entry_pitch.double())  # (P, 3, 3)
        rel = db.joints.double()[db.entry_pose.long()]
        entry_dirs = bone_dirs(torch.einsum("pij,pkj->pki", rot, rel))  # (P, 15, 3)
        held = torch.from_numpy(retarget(load_motion(path)).joint_positions())
        top1, oracle, top5, ranked = [], [], [], []
        for f in rng.choice(held.shape[0], size=min(args.queries, held.shape[0]), replace=False):
            v = int(rng.integers(len(views)))
            view = ViewSet((views.yaw_deg[v],), (views.pitch_deg[v],))
            joints = remove_heading(held[f:f + 1])
            truth = bone_dirs(project(joints, view.rotations(torch.float64))[0, 0])
            px = place(db, stick_pixels(joints, view, db.frame, heading=False)[0, 0].numpy(), rng)
            strokes = draw_strokes(px, rng, NoiseConfig())
            s = RetrievalSession(db)
            for part, stroke in zip(sk.PART_NAMES, strokes):
                top = s.add_stroke(stroke, part)
            err = angle_deg(entry_dirs, truth[None])  # (P,)
            top1.append(float(err[top[0].entry]))
            top5.append(float(min(err[c.entry] for c in top[:5])))
            oracle.append(float(err.min()))
            ranked.append(float(err[product.retrieve(sketch_of(strokes)).top.entry]))
        t, o, t5, r = np.array(top1), np.array(oracle), np.array(top5), np.array(ranked)
        rows.append([clip, db.num_entries, len(t), f"{t.mean():.1f}", f"{o.mean():.1f}", f"{(t - o).mean():.1f}",
                     f"{t5.mean():.1f}", f"{r.mean():.1f}"])
        print(f"{clip}: {len(t)} queries", flush=True)
    print()
    print(markdown_table(["held-out clip", "entries", "queries", "descriptor top-1 error (deg)", "oracle error (deg)",
                          "descriptor top-1 - oracle", "descriptor top-5 best (deg)",
                          "product top-1 error (deg, re-ranked)"], rows))

if __name__ == "__main__":
    main()
