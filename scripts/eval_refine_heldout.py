"""Refinement of sketches of poses that are not in the database: PSO vs gradient at equal time.

This isolates the refinement stage (the methods at one equal budget, after one and the same
retrieval); retrieval, seeds and objective are the product's. For each held-out default clip a
database is built from the other clips (leave one clip out, ``common.leave_one_clip_out``,
as in ``eval_heldout.py``); random frames of the held-out clip, seen from random views of the
fixed grid, are drawn as hand-like sketches (random place and size on the 720 px canvas),
retrieved by the product's retrieval (``Fitter.retrieve``: the exact session in the fixed
order, then the geometric re-ranking) and refined by the product's refinement
(``Fitter.refine`` from ``Retrieval.seeds`` against ``Fitter.objective``, the library's
refinement settings) with every method at the same wall-clock budget (``budget_s``;
``pso+grad`` spends half on each stage), with iteration / step caps far above what the
budget allows, so the budget is what stops each method. One more row runs ``pso+grad`` with
the 2D chamfer term. The product's whole fit (``Fitter.fit`` with ``time_budget_s``) would
also count the retrieval in its budget: here the budget is the refinement's alone.

Reported per method: the share of sketches whose score (the objective: weighted mean
dist2 of the drawn parts, 1 = perfect) went up over the re-ranked top-1 retrieval, the mean
score before / after, the 3D error before / after (mean angle between corresponding bones of
the true pose in the query's camera frame and the pose's ``joints_camera``, degrees;
before: the re-ranked top-1's pose), the share of sketches whose 3D error went down,
seconds and objective evaluations per sketch.

    python scripts/eval_refine_heldout.py [--clips walk,kick,dance_a,cartwheel] [--sketches 25]
        [--budget 0.5] [--chamfer 0.5] [--particles 20] [--seed 0] [--threads 1]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import torch
from common import Stopwatch, leave_one_clip_out, load_average, markdown_table, place, set_threads, sketch_of

from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import remove_heading
from sketchfit.database.poses import entry_poses
from sketchfit.descriptor.describe import stick_pixels
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import bone_direction_errors_deg, retarget
from sketchfit.render.views import ViewSet, fixed_views, project

STAGE_NOTE = ("stage isolated: the product's refinement (Fitter.refine) at an equal budget per method, after the "
              "product's retrieval (exact session, re-ranked) and with its seeds and objective")


def variants(chamfer: float) -> list[tuple[str, str, dict]]:
    """(label, method, polish overrides) of the rows."""
    out = [("pso", "pso", {}), ("grad", "grad", {}), ("pso+grad", "pso+grad", {})]
    if chamfer > 0:
        out.append((f"pso+grad, chamfer {chamfer:g}", "pso+grad", {"chamfer_weight": chamfer}))
    return out


def err3d(joints: torch.Tensor, truth: torch.Tensor) -> float:
    """Mean bone-direction error (degrees) of camera-frame joints ``(16, 3)`` against ``truth``."""
    return float(bone_direction_errors_deg(np.asarray(joints, np.float64)[None],
                                           np.asarray(truth, np.float64)[None]).mean())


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
    rng = np.random.default_rng(args.seed)
    views = fixed_views(12, (0.0, 20.0))
    rows = variants(args.chamfer)

    base = FitSettings().refine

    def fitter(db, method: str, over: dict, seed: int = 0) -> Fitter:  # the budget stops the counts long before
        refine = dataclasses.replace(base, pso=dataclasses.replace(base.pso, particles=args.particles, iterations=1000),
                                     polish=dataclasses.replace(base.polish, steps=1000, **over))
        return Fitter(db, FitSettings(method=method, seed=seed, refine=refine))

    keys = ("improved", "before", "after", "err_before", "err_after", "seconds", "evals")
    res = {label: {k: [] for k in keys} for label, _, _ in rows}
    clip_of: list[str] = []
    entries: dict[str, int] = {}
    total = Stopwatch()
    n = 0
    clips = args.clips.split(",")
    built = leave_one_clip_out(clips)
    for clip in clips:
        with Stopwatch() as sw:
            _, db, path = next(built)
        entries[clip] = db.num_entries
        print(f"held out {clip}: database of {db.num_entries} entries built in {sw.seconds:.0f} s", flush=True)
        product = Fitter(db, FitSettings())
        held = torch.from_numpy(retarget(load_motion(path)).joint_positions())
        frames = rng.choice(held.shape[0], size=min(args.sketches, held.shape[0]), replace=False)
        for f in frames:
            v = int(rng.integers(len(views)))
            view = ViewSet((views.yaw_deg[v],), (views.pitch_deg[v],))
            joints = remove_heading(held[f:f + 1])
            truth = project(joints, view.rotations(torch.float64))[0, 0]  # (16, 3) camera frame
            px = place(db, stick_pixels(joints, view, db.frame, heading=False)[0, 0].numpy(), rng)
            retrieval = product.retrieve(sketch_of(draw_strokes(px, rng, NoiseConfig())))
            top1 = forward_kinematics_euler(entry_poses(db, [retrieval.top.entry]))[0]
            err0 = err3d(top1, truth)
            if n == 0:  # warm-up of every method (first-call allocations, autograd), not recorded
                for _, method, over in rows:
                    warm = fitter(db, method, over)
                    warm.refine(warm.objective(retrieval), retrieval, 0.05)
            for label, method, over in rows:
                cell = fitter(db, method, over, args.seed + n)
                with Stopwatch() as sw:
                    r = cell.refine(cell.objective(retrieval), retrieval, args.budget)
                out = res[label]
                out["improved"].append(r.score > r.start_score + 1e-9)
                out["before"].append(r.start_score)
                out["after"].append(r.score)
                out["err_before"].append(err0)
                out["err_after"].append(err3d(r.joints_camera, truth))
                out["seconds"].append(sw.seconds)
                out["evals"].append(r.evaluations)
            clip_of.append(clip)
            n += 1
    clip_arr = np.array(clip_of)
    cfg = FitSettings().refine
    print(f"\n{n} sketches of held-out poses ({args.sketches} per clip: {args.clips}), random views of a "
          f"12 x 2 grid, default noise; the product's retrieval (re-ranked) and refinement settings (evidence weight "
          f"{cfg.evidence_weight:g}, freeze threshold {cfg.freeze_threshold}, {cfg.polish.hypotheses} polish "
          f"hypotheses); budget {args.budget:g} s per method; caps: {args.particles} particles x "
          f"1000 iterations, 1000 gradient steps; {threads}, at the end: {load_average()}; "
          f"total {total.elapsed:.0f} s\n")
    print(f"{STAGE_NOTE}\n")
    table = []
    for label, _, _ in rows:
        o = {k: np.array(v, dtype=float) for k, v in res[label].items()}
        table.append([label, len(o["after"]), f"{100 * o['improved'].mean():.0f}%", f"{o['before'].mean():.4f}",
                      f"{o['after'].mean():.4f}", f"{o['err_before'].mean():.1f}", f"{o['err_after'].mean():.1f}",
                      f"{100 * (o['err_after'] < o['err_before'] - 1e-9).mean():.0f}%", f"{o['seconds'].mean():.3f}",
                      f"{o['evals'].mean():.0f}"])
    print(markdown_table(["method", "sketches", "score improved", "score before", "score after",
                          "3D error before (deg)", "3D error after (deg)", "3D error down", "s / sketch",
                          "evaluations"], table))
    print("\nPer held-out clip: mean score after / mean 3D error after (deg); top-1: the re-ranked top-1, "
          "before refinement\n")
    table = []
    for clip, size in entries.items():
        m = clip_arr == clip
        first = {k: np.array(v, dtype=float)[m] for k, v in res[rows[0][0]].items()}
        cells = []
        for label, _, _ in rows:
            o = {k: np.array(v, dtype=float)[m] for k, v in res[label].items()}
            cells.append(f"{o['after'].mean():.3f} / {o['err_after'].mean():.1f}")
        table.append([clip, size, int(m.sum()), f"{first['before'].mean():.3f} / {first['err_before'].mean():.1f}",
                      *cells])
    print(markdown_table(["clip", "entries", "sketches", "top-1", *(label for label, _, _ in rows)], table))

if __name__ == "__main__":
    main()
