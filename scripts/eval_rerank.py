"""Geometric re-ranking against the descriptor's ranking, on held-out sketches (no refinement).

This isolates the re-ranking stage: the product's exact session (``Fitter.session``) gives the
pool, and the re-ranking is run here with each weight triple given (the product runs one,
``RerankConfig()``, inside ``Fitter.retrieve``), to compare weights; nothing is refined.

For each sketch (the held-out sets of ``eval_fidelity.py``, ``common.fidelity_sets``, another
seed by default), the exact session's best ``--pool`` entries are re-ranked by
``sketchfit.retrieval.rerank.geometric_costs`` with the weights given; printed: the 3D
error (degrees) of the descriptor's top-1, of the re-ranked top-1, of the best of the
descriptor's top 20 and of the re-ranked top 20, the database floor, and the time a
re-ranking takes.

    python scripts/eval_rerank.py [--per-source 6] [--per-clip 5] [--pool 200] [--weights 1,0.3,0.5;1,0,0]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import torch
from common import Stopwatch, fidelity_sets

from sketchfit.fitting.decompose import decompose
from sketchfit.fitting.evaluate import load_truth
from sketchfit.fitting.fitter import FitSettings, Fitter, stroke_parts
from sketchfit.formats import load_sketch
from sketchfit.formats.records import FitResult, PoseRecord
from sketchfit.retrieval.rerank import RerankConfig, geometric_costs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-source", type=int, default=6)
    ap.add_argument("--loo", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--per-clip", type=int, default=5)
    ap.add_argument("--pool", type=int, default=200)
    ap.add_argument("--weights", default="1,0.3,0.5;1,0,0;0,0,1;1,0,0.5;1,0.3,0",
                    help="direction,length,position triples, ';'-separated")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(1)
    configs = [RerankConfig(args.pool, *map(float, w.split(","))) for w in args.weights.split(";")]
    out = {"descriptor top-1": [], "descriptor best of 20": [], "floor": []}
    for c in configs:
        out[f"re-ranked top-1 {c.direction:g},{c.length:g},{c.position:g}"] = []
        out[f"re-ranked best of 20 {c.direction:g},{c.length:g},{c.position:g}"] = []
    ms = []
    with tempfile.TemporaryDirectory() as d:
        for _, db, pairs in fidelity_sets(args, Path(d)):
            fitter = Fitter(db, FitSettings(top_k=args.pool))
            for sketch_file, truth_file in pairs:
                sketch, truth = load_sketch(sketch_file), load_truth(truth_file)
                session, lists = fitter.session(sketch)
                pool = lists[-1]
                strokes = stroke_parts(dict(session.drawn_strokes()))[0]
                dummy = PoseRecord(truth.joints_camera, truth.joints_canvas, truth.joints_camera)

                def err3d(cands) -> list[float]:
                    r = FitResult("", tuple(cands), dummy, 0.0, "none", 0.0, 0.0)
                    dec = decompose(db, r, truth)
                    return [dec.err3d["seed"], dec.err3d["best"], dec.err3d["floor"]]

                top1, best20, floor = err3d(pool[:20])
                out["descriptor top-1"].append(top1)
                out["descriptor best of 20"].append(best20)
                out["floor"].append(floor)
                for c in configs:
                    with Stopwatch() as sw:
                        costs = geometric_costs(db, strokes, pool, c)
                    ms.append(1e3 * sw.seconds)
                    order = torch.argsort(costs, stable=True).tolist()
                    t1, b20, _ = err3d([pool[i] for i in order[:20]])
                    key = f"{c.direction:g},{c.length:g},{c.position:g}"
                    out[f"re-ranked top-1 {key}"].append(t1)
                    out[f"re-ranked best of 20 {key}"].append(b20)
    n = len(out["floor"])
    print(f"{n} held-out sketches, pool {args.pool}; 3D error in degrees, mean (median); stage isolated: the "
          f"re-ranking of the product's exact session's pool (no refinement), one row per weight triple; the "
          f"product's: {RerankConfig()}\n")
    print("| candidate | 3D deg |\n|---|---:|")
    for k, v in out.items():
        print(f"| {k} | {statistics.fmean(v):.1f} ({statistics.median(v):.1f}) |")
    print(f"\nre-ranking {args.pool} candidates: {statistics.median(ms):.1f} ms (median, one thread)")


if __name__ == "__main__":
    main()
