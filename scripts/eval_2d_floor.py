"""What 2D joint error our skeleton can reach at all: oracle fits to known joints.

The fidelity target "the refined 2D joint error is at or below the drawn joints' own 2D
error" compares a pose of *our* skeleton (fixed bone proportions, the sketch's own scale)
with the truth's joints (another actor's proportions). This script measures how low that
error can go, per held-out sketch of ``eval_fidelity.py``, by fitting the angles, the scale
and the 2D shift of our skeleton by least squares (Adam, joint limits, from the pipeline's
refined pose) to joints given outright, no strokes involved:

* ``to truth``: to the truth's own canvas joints: the skeleton floor (the error left when
  every joint position is known exactly; only the proportions differ);
* ``to drawn``: to the joints the strokes were drawn through (known correspondences, the
  drawing's noise): what a fit that knew where every drawn joint is would reach;
* the pipeline's ``pso+grad`` refined pose and the drawn joints themselves, for reference.

    python scripts/eval_2d_floor.py [--per-source 12] [--per-clip 10] [--steps 300]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import fidelity_sets

from sketchfit.core.kinematics import forward_kinematics_euler
from sketchfit.core.pose import clamp_pose
from sketchfit.fitting.decompose import err2d_pct
from sketchfit.fitting.evaluate import load_truth
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.formats import load_sketch


def oracle_fit(euler: np.ndarray, target: np.ndarray, steps: int) -> np.ndarray:
    """Our skeleton's canvas joints ``(16, 2)`` fitted to ``target`` ``(16, 2)`` px: angles
    (joint limits), log scale and shift, least squares."""
    x = torch.tensor(euler, dtype=torch.float64)[None].requires_grad_(True)
    tgt = torch.tensor(target, dtype=torch.float64)
    with torch.no_grad():
        j = forward_kinematics_euler(x)[0]
        p = torch.stack([j[:, 0], -j[:, 1]], -1)
        a, b = p - p.mean(0), tgt - tgt.mean(0)
        s0 = float((a * b).sum() / (a * a).sum())
    log_s = torch.tensor(np.log(s0), dtype=torch.float64, requires_grad=True)
    shift = (tgt.mean(0) - s0 * p.mean(0)).clone().requires_grad_(True)
    opt = torch.optim.Adam([{"params": [x, log_s], "lr": 0.01}, {"params": [shift], "lr": 1.0}])
    for step in range(steps):
        j = forward_kinematics_euler(x)[0]
        px = torch.stack([j[:, 0], -j[:, 1]], -1) * torch.exp(log_s) + shift
        loss = ((px - tgt) ** 2).sum(-1).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        with torch.no_grad():
            x.copy_(clamp_pose(x))
            if step == steps // 2:  # a smaller step for the end
                for g in opt.param_groups:
                    g["lr"] *= 0.3
    with torch.no_grad():
        j = forward_kinematics_euler(x)[0]
        return (torch.stack([j[:, 0], -j[:, 1]], -1) * torch.exp(log_s) + shift).numpy()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-source", type=int, default=12)
    ap.add_argument("--loo", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--per-clip", type=int, default=10)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=300)
    args = ap.parse_args()
    torch.set_num_threads(1)
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for name, db, pairs in fidelity_sets(args, Path(d)):
            fitter = Fitter(db, FitSettings(method="pso+grad", seed=0))
            for sketch_file, truth_file in pairs:
                truth = load_truth(truth_file)
                result = fitter.fit(load_sketch(sketch_file), str(sketch_file))
                euler = result.pose.euler_xzy_rad
                rows.append({
                    "set": name,
                    "refined": err2d_pct(result.pose.joints_canvas, truth),
                    "drawn": err2d_pct(truth.joints_drawn, truth),
                    "to truth": err2d_pct(oracle_fit(euler, truth.joints_canvas, args.steps), truth),
                    "to drawn": err2d_pct(oracle_fit(euler, truth.joints_drawn, args.steps), truth),
                })
    keys = ("to truth", "to drawn", "drawn", "refined")
    print(f"{len(rows)} held-out sketches (eval_fidelity.py's sets, seed {args.seed}); 2D: mean joint distance to the "
          f"truth's joints, % of body height, mean (median)\n")
    print("| set | n | " + " | ".join(keys) + " |")
    print("|---|---:|" + "---:|" * len(keys))
    for name in [*dict.fromkeys(r["set"] for r in rows), "all"]:
        rs = [r for r in rows if name in ("all", r["set"])]
        print(f"| {name} | {len(rs)} | " + " | ".join(
            f"{statistics.fmean(r[k] for r in rs):.2f} ({statistics.median(r[k] for r in rs):.2f})" for k in keys)
            + " |")


if __name__ == "__main__":
    main()
