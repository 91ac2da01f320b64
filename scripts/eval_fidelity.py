"""Fit fidelity on poses the database has never seen: the error decomposition, per method.

Two held-out sets (``common.fidelity_sets``), drawn by ``sketchfit.fitting.synth.synthesize`` with the synthesiser's
default hand-drawing noise (random view, size and place):

* other studios: the clips of ``../shared/data`` (CMU BVH, CMU ASF/AMC, endorphin) against
  the default database;
* leave one clip out: each of ``--loo`` against a database of the other default clips.

Every sketch is fitted by the one ``Fitter`` with each method (seed 0, default counts,
``--budget`` seconds when given) and scored with its decomposition
(``sketchfit.fitting.decompose``): the database floor, the best of the candidates, the
descriptor's top-1, the seed, the refined pose, and the drawn joints' own 2D error. Means
over all sketches, one torch thread.

    python scripts/eval_fidelity.py [--per-source 12] [--loo walk,kick,dance_a,cartwheel] [--per-clip 10]
        [--methods none,pso+grad] [--budget 1.0] [--csv out.csv]
"""

from __future__ import annotations

import argparse
import csv
import math
import statistics
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import Stopwatch, fidelity_sets

from sketchfit.fitting.evaluate import DECOMPOSITION, load_truth, score_pair
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.formats import load_sketch
from sketchfit.refine import Polish, RefineConfig
from sketchfit.retrieval import RerankConfig

ROWS = ("floor", "best", "top1", "seed", "refined", "drawn")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-source", type=int, default=12, help="sketches per shared clip")
    ap.add_argument("--loo", default="walk,kick,dance_a,cartwheel", help="default clips held out, one at a time")
    ap.add_argument("--per-clip", type=int, default=10, help="sketches per held-out default clip")
    ap.add_argument("--methods", default="none,pso+grad")
    ap.add_argument("--budget", type=float, default=None, help="time_budget_s of every fit (default: the counts)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--polish", default="", help="polish settings, e.g. 'steps=100,lr=0.05'")
    ap.add_argument("--evidence", type=float, default=None, help="RefineConfig.evidence_weight (default: its default)")
    ap.add_argument("--no-rerank", action="store_true", help="the descriptor's order (the paper's)")
    ap.add_argument("--csv", default=None, help="per-sketch rows")
    args = ap.parse_args()
    torch.set_num_threads(1)
    methods = args.methods.split(",")
    over = {k: (v == "true") if v in ("true", "false") else float(v) if "." in v or k.endswith("weight") or k == "lr"
            else int(v) for k, v in (kv.split("=") for kv in args.polish.split(",") if kv)}
    refine_cfg = RefineConfig(polish=Polish(**over), **({} if args.evidence is None else
                                                          {"evidence_weight": args.evidence}))
    rows, per_set = [], {}
    with tempfile.TemporaryDirectory() as d:
        for name, db, pairs in fidelity_sets(args, Path(d)):
            for sketch_file, truth_file in pairs:
                sketch, truth = load_sketch(sketch_file), load_truth(truth_file)
                for method in methods:
                    fitter = Fitter(db, FitSettings(method=method, seed=0, time_budget_s=args.budget, refine=refine_cfg,
                                                    rerank=None if args.no_rerank else RerankConfig()))
                    with Stopwatch() as sw:
                        result = fitter.fit(sketch, str(sketch_file))
                    s = score_pair(result, truth, sketch_file.stem, db=db)
                    rows.append({"set": name, "method": method, "stem": s.stem, "seconds": sw.seconds,
                                 "refined_3d_deg": s.err3d_deg, "refined_2d_pct": s.err2d_pct,
                                 **{k: getattr(s, k) for k in DECOMPOSITION}})
            per_set[name] = len(pairs)
    n = len(rows) // len(methods)
    print(f"{n} held-out sketches ({', '.join(f'{k}: {v}' for k, v in per_set.items())}), synthesiser's default "
          f"noise, one torch thread; budget {args.budget if args.budget else 'none (the counts)'}; "
          f"{'descriptor order' if args.no_rerank else 're-ranked'}; evidence weight {refine_cfg.evidence_weight:g}; "
          f"polish {refine_cfg.polish}\n")
    print("Mean (median) error per stage; 3D: mean bone-direction error in the camera frame, degrees; "
          "2D: mean joint distance, % of body height\n")
    print("| method | " + " | ".join(f"{r} 3D | {r} 2D" if r != "drawn" else "drawn 2D" for r in ROWS)
          + " | s / sketch (p95) |")
    print("|---|" + "---:|" * (2 * len(ROWS) - 1) + "---:|")
    for method in methods:
        rs = [r for r in rows if r["method"] == method]

        def cell(key: str, digits: int) -> str:
            vals = [r[key] for r in rs if not math.isnan(r[key])]
            return f"{statistics.fmean(vals):.{digits}f} ({statistics.median(vals):.{digits}f})" if vals else "-"

        cells = []
        for stage in ROWS:
            if stage != "drawn":
                cells.append(cell(f"{stage}_3d_deg", 1))
            cells.append(cell(f"{stage}_2d_pct", 2))
        t = np.array([r["seconds"] for r in rs])
        print(f"| {method} | " + " | ".join(cells) + f" | {t.mean():.2f} ({np.percentile(t, 95):.2f}) |")
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        print(f"\nper sketch: {args.csv}")


if __name__ == "__main__":
    main()
