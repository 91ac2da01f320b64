"""Time to accuracy: 3D and 2D error against wall-clock seconds, per refinement method, on held-out sketches.

The held-out sets of ``eval_fidelity.py`` (``common.fidelity_sets``, another seed by default);
every method is given each budget of ``--budgets`` (the whole fit: retrieval, refinement; no depth alternatives)
with iteration counts far above what the budget allows, so the budget decides. Methods:
``pso``, ``grad``, ``pso+grad`` (today's defaults: re-ranked seeds, the 2D evidence term,
the sketch's own scale, 4 hypotheses) and ``paper pso+grad`` (the descriptor's order, the
ARP score alone, one pose). Printed: mean error and mean seconds per method and budget;
``--png`` draws 3D error against seconds.

    python scripts/eval_time_to_accuracy.py [--per-source 4] [--per-clip 3] [--budgets 0.25,0.5,1,2]
        [--png report/time_to_accuracy.png]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import torch
from common import Stopwatch, fidelity_sets, line_plot

from sketchfit.fitting.evaluate import load_truth, score_pair
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.formats import load_sketch
from sketchfit.refine import PSO, Polish, RefineConfig

def methods() -> dict[str, tuple[str, dict]]:
    """label -> (method, FitSettings keywords)."""
    long = {"pso": PSO(iterations=10_000)}
    today = RefineConfig(**long, polish=Polish(steps=10_000))
    paper = RefineConfig(**long, polish=Polish(steps=10_000, placement=False, hypotheses=1), evidence_weight=0.0)
    return {"pso": ("pso", {"refine": today}), "grad": ("grad", {"refine": today}),
            "pso+grad": ("pso+grad", {"refine": today}),
            "paper pso+grad": ("pso+grad", {"refine": paper, "rerank": None})}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-source", type=int, default=4)
    ap.add_argument("--loo", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--per-clip", type=int, default=3)
    ap.add_argument("--budgets", default="0.25,0.5,1,2")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--png", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    budgets = [float(b) for b in args.budgets.split(",")]
    rows: dict[tuple[str, float], list[tuple[float, float, float]]] = {}
    n = 0
    with tempfile.TemporaryDirectory() as d:
        for _, db, pairs in fidelity_sets(args, Path(d)):
            for method, kw in methods().values():  # first-call allocations, not timed
                Fitter(db, FitSettings(method=method, time_budget_s=0.05, **kw)).fit(load_sketch(pairs[0][0]))
            for sketch_file, truth_file in pairs:
                sketch, truth = load_sketch(sketch_file), load_truth(truth_file)
                n += 1
                for label, (method, kw) in methods().items():
                    for b in budgets:
                        fitter = Fitter(db, FitSettings(method=method, seed=0, time_budget_s=b, **kw))
                        with Stopwatch() as sw:
                            r = fitter.fit(sketch)
                        s = score_pair(r, truth)
                        rows.setdefault((label, b), []).append((sw.seconds, s.err3d_deg, s.err2d_pct))
    print(f"{n} held-out sketches (seed {args.seed}), one torch thread; the budget bounds each whole fit\n")
    print("| method | budget s | seconds (mean) | 3D deg (mean) | 2D % height (mean) |\n|---|---:|---:|---:|---:|")
    series: dict[str, list[tuple[float, float]]] = {}
    for (label, b), vals in rows.items():
        sec, e3, e2 = (statistics.fmean(v[i] for v in vals) for i in range(3))
        print(f"| {label} | {b:g} | {sec:.2f} | {e3:.1f} | {e2:.2f} |")
        series.setdefault(label, []).append((sec, e3))
    if args.png:
        line_plot(args.png, series, markers=series, title=f"time to accuracy: {n} held-out sketches",
                  x_label="seconds per sketch (mean)", y_label="3D error, deg", legend="upper right")
        print(f"\nplot: {args.png}")


if __name__ == "__main__":
    main()
