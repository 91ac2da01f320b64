"""Refinement of sketches of poses that are not in the database: PSO vs gradient at equal time.

For each held-out default clip a database is built from the other clips (as in
``eval_heldout.py``); random frames of the held-out clip, seen from random views of the
fixed grid, are drawn as hand-like sketches (random place and size on the 720 px
canvas), retrieved stroke by stroke (fixed order, exact scan) and refined from the
candidates kept after each stroke (``eval_refine_grid.retrieve``) by every method at the
same wall-clock budget (``refine(..., time_budget_s=...)``; ``pso+grad`` spends half on
each), with iteration / step caps far above what the budget allows, so the budget is
what stops each method. One more row runs ``pso+grad`` with the 2D chamfer term.

Reported per method: the share of sketches whose score (the objective: weighted mean
dist2 of the drawn parts, 1 = perfect) went up over the top-1 retrieval, the mean score
before / after, the 3D error before / after (mean angle between corresponding bones of
the true pose in the query's camera frame and the pose's ``joints_camera``, degrees;
before: the top-1 retrieval's pose), the share of sketches whose 3D error went down,
seconds and objective evaluations per sketch.

    python scripts/eval_refine_heldout.py [--clips walk,kick,dance_a,cartwheel] [--sketches 25]
        [--budget 0.5] [--chamfer 0.5] [--particles 20] [--seed 0] [--threads 1]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np
import torch
from eval_heldout import angle_deg, bone_dirs
from eval_refine_grid import load_average, place, retrieve, set_threads

from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import remove_heading
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, SourceConfig
from sketchfit.database.poses import entry_poses
from sketchfit.descriptor.describe import stick_pixels
from sketchfit.fitting.fitter import refine_candidates
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.refine import PSO, Polish, RefineConfig
from sketchfit.render.views import ViewSet, fixed_views, project


def variants(chamfer: float) -> list[tuple[str, str, dict]]:
    """(label, method, polish overrides) of the rows."""
    out = [("pso", "pso", {}), ("grad", "grad", {}), ("pso+grad", "pso+grad", {})]
    if chamfer > 0:
        out.append((f"pso+grad, chamfer {chamfer:g}", "pso+grad", {"chamfer_weight": chamfer}))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--clips", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--sketches", type=int, default=25, help="sketches per held-out clip")
    ap.add_argument("--budget", type=float, default=0.5, help="wall-clock seconds per sketch and method")
    ap.add_argument("--chamfer", type=float, default=0.5, help="chamfer_weight of the extra pso+grad row (0: no row)")
    ap.add_argument("--particles", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    threads = set_threads(args.threads)
    paths = {p.stem.replace("humanoid3d_", ""): p for p in default_clip_paths()}
    rng = np.random.default_rng(args.seed)
    views = fixed_views(12, (0.0, 20.0))
    rows = variants(args.chamfer)

    def config(over: dict, seed: int = 0) -> RefineConfig:  # the budget stops the counts long before
        return RefineConfig(pso=PSO(particles=args.particles, iterations=1000), polish=Polish(steps=1000, **over),
                            seed=seed)

    keys = ("improved", "before", "after", "err_before", "err_after", "seconds", "evals")
    res = {label: {k: [] for k in keys} for label, _, _ in rows}
    clip_of: list[str] = []
    entries: dict[str, int] = {}
    t_start = time.perf_counter()
    n = 0
    for clip in args.clips.split(","):
        others = tuple(SourceConfig(path=str(p)) for name, p in paths.items() if name != clip)
        t0 = time.perf_counter()
        db = build_database(dataclasses.replace(DatabaseConfig(), sources=others))
        entries[clip] = db.num_entries
        print(f"held out {clip}: database of {db.num_entries} entries built in {time.perf_counter() - t0:.0f} s",
              flush=True)
        held = torch.from_numpy(retarget(load_motion(paths[clip])).joint_positions())
        frames = rng.choice(held.shape[0], size=min(args.sketches, held.shape[0]), replace=False)
        for f in frames:
            v = int(rng.integers(len(views)))
            view = ViewSet((views.yaw_deg[v],), (views.pitch_deg[v],))
            joints = remove_heading(held[f:f + 1])
            truth = bone_dirs(project(joints, view.rotations(torch.float64))[0, 0])  # (15, 3)
            px = place(db, stick_pixels(joints, view, db.frame, heading=False)[0, 0].numpy(), rng)
            strokes, cands = retrieve(db, draw_strokes(px, rng, NoiseConfig()))
            top1 = forward_kinematics_euler(entry_poses(db, [cands[0].entry]))[0]
            err0 = float(angle_deg(bone_dirs(top1), truth))
            if n == 0:  # warm-up of every method (first-call allocations, autograd), not recorded
                for _, method, over in rows:
                    refine_candidates(db, strokes, cands, method, config(over), time_budget_s=0.05)
            for label, method, over in rows:
                t0 = time.perf_counter()
                r, _ = refine_candidates(db, strokes, cands, method, config(over, args.seed + n),
                                         time_budget_s=args.budget)
                dt = time.perf_counter() - t0
                out = res[label]
                out["improved"].append(r.score > r.start_score + 1e-9)
                out["before"].append(r.start_score)
                out["after"].append(r.score)
                out["err_before"].append(err0)
                out["err_after"].append(float(angle_deg(bone_dirs(r.joints_camera), truth)))
                out["seconds"].append(dt)
                out["evals"].append(r.evaluations)
            clip_of.append(clip)
            n += 1
    clip_arr = np.array(clip_of)
    print(f"\n{n} sketches of held-out poses ({args.sketches} per clip: {args.clips}), random views of a "
          f"12 x 2 grid, default noise; budget {args.budget:g} s per method; caps: {args.particles} particles x "
          f"1000 iterations, 1000 gradient steps; {threads}, at the end: {load_average()}; "
          f"total {time.perf_counter() - t_start:.0f} s\n")
    print("| method | sketches | score improved | score before | score after | 3D error before (deg) | "
          "3D error after (deg) | 3D error down | s / sketch | evaluations |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for label, _, _ in rows:
        o = {k: np.array(v, dtype=float) for k, v in res[label].items()}
        print(f"| {label} | {len(o['after'])} | {100 * o['improved'].mean():.0f}% | {o['before'].mean():.4f} | "
              f"{o['after'].mean():.4f} | {o['err_before'].mean():.1f} | {o['err_after'].mean():.1f} | "
              f"{100 * (o['err_after'] < o['err_before'] - 1e-9).mean():.0f}% | {o['seconds'].mean():.3f} | "
              f"{o['evals'].mean():.0f} |")
    print("\nPer held-out clip: mean score after / mean 3D error after (deg); top-1: before refinement\n")
    print("| clip | entries | sketches | top-1 | " + " | ".join(label for label, _, _ in rows) + " |")
    print("|---|---:|---:|---:|" + "---:|" * len(rows))
    for clip, size in entries.items():
        m = clip_arr == clip
        first = {k: np.array(v, dtype=float)[m] for k, v in res[rows[0][0]].items()}
        cells = []
        for label, _, _ in rows:
            o = {k: np.array(v, dtype=float)[m] for k, v in res[label].items()}
            cells.append(f"{o['after'].mean():.3f} / {o['err_after'].mean():.1f}")
        print(f"| {clip} | {size} | {int(m.sum())} | {first['before'].mean():.3f} / "
              f"{first['err_before'].mean():.1f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
