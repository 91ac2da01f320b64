"""The paper's Figures 10/11 on our data: the product's PSO stage, score and runtime per swarm size.

This isolates the refinement's particle swarm stage (the figures' point: how score and time
grow with particles and iterations); everything before it is the product's. N random
entries of the default database are drawn as hand-like sketches (``sketchfit.fitting.noise``,
random place and size on the 720 px canvas, ``common.database_sketch``, as in ``eval_retrieval.py``) and retrieved by
the product's retrieval (``Fitter(db, FitSettings()).retrieve``: the exact session, stroke
by stroke in the fixed order, then the geometric re-ranking of the final candidates). PSO
is then run for every particle count P and iteration count I of a grid through the
product's refinement (``Fitter.refine`` with ``FitSettings(method="pso")`` and the
library's refinement settings, only the swarm's counts changed), seeded as the product
seeds it (``Retrieval.seeds``: the re-ranked final top-20 first, then the top lists after
strokes 6, 5, ..., 1, duplicates dropped; particle i starts at seed i, so a swarm of P
particles starts from the first P distinct candidates), against the product's objective
(``Fitter.objective``: in the frame of the re-ranked top-1). The product's default method
is ``pso+grad`` (20 particles x 30 iterations, then the gradient polish): the polish is not
run here.

Score: the objective, the weighted mean dist2 of the drawn parts (1 = perfect); the start
score is the re-ranked top-1's. The swarm maximises the fitness (the score less
``evidence_weight`` times the 2D evidence distance, ``RefineConfig``), so the plot shows the
fitness. Runtime: the wall time of the objective's setup and the ``refine`` call (seed
poses, PSO). The same sketch uses the same random seed in every cell, so a run with fewer
iterations is a prefix of a longer one.

A PNG (Pillow only) plots the mean best fitness against the iteration, one line per
particle count: the curve is the best-so-far history of the longest run, the markers
the grid cells' final fitness.

    python scripts/eval_refine_grid.py [--sketches 30] [--particles 10,20,50,100]
        [--iterations 10,20,30,50] [--seed 0] [--png /tmp/sketchfit_refine_grid.png] [--seeds union|final]
"""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
from common import Stopwatch, database_sketch, line_plot, load_average, markdown_table, set_threads

from sketchfit.database.store import default_database
from sketchfit.fitting.fitter import FitSettings, Fitter

STAGE_NOTE = ("stage isolated: the PSO stage of the product's refinement (no gradient polish), seeded and scored "
              "as the product does after its retrieval (exact session, re-ranked final candidates)")


def pso_fitter(db, particles: int, iterations: int, seed: int) -> Fitter:
    """The product's fitter running only its PSO stage, with ``particles`` x ``iterations``."""
    refine = FitSettings().refine
    return Fitter(db, FitSettings(method="pso", seed=seed, refine=dataclasses.replace(
        refine, pso=dataclasses.replace(refine.pso, particles=particles, iterations=iterations))))


def final_only(retrieval):
    """The retrieval with its final candidates as the only seeds (no earlier top lists)."""
    return dataclasses.replace(retrieval, lists=(), parts=())


# ----------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=30)
    ap.add_argument("--particles", default="10,20,50,100")
    ap.add_argument("--iterations", default="10,20,30,50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", default="/tmp/sketchfit_refine_grid.png")
    ap.add_argument("--seeds", choices=("union", "final"), default="union",
                    help="PSO seeds: the product's (the final candidates, then the top lists after every stroke, "
                         "as the paper), or the final top-20 only")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (0: torch's default). 1 by default: the swarm's small tensor ops gain "
                         "little from a second thread and slow down many-fold when another process holds a core")
    args = ap.parse_args()
    threads = set_threads(args.threads)
    ps = [int(v) for v in args.particles.split(",")]
    its = [int(v) for v in args.iterations.split(",")]
    db = default_database()
    product = Fitter(db, FitSettings(method="pso"))  # its retrieval: the product's (settings of retrieval only)
    rng = np.random.default_rng(args.seed)
    entries = rng.choice(db.num_entries, size=args.sketches, replace=False)
    score = {(p, i): [] for p in ps for i in its}
    fit = {(p, i): [] for p in ps for i in its}
    secs = {(p, i): [] for p in ps for i in its}
    curves = {p: [] for p in ps}
    starts, start_fit, n_seeds, reranked = [], [], [], 0
    for n, e in enumerate(entries):
        retrieval = product.retrieve(database_sketch(db, int(e), rng))
        reranked += retrieval.top.entry != retrieval.lists[-1][0].entry
        if args.seeds == "final":
            retrieval = final_only(retrieval)
        n_seeds.append(len(retrieval.seeds))
        if n == 0:  # warm-up (first-call allocations), not timed
            warm = pso_fitter(db, max(ps), 2, 0)
            warm.refine(warm.objective(retrieval), retrieval)
        for p in ps:
            for i in its:
                cell = pso_fitter(db, p, i, args.seed + n)
                with Stopwatch() as sw:
                    r = cell.refine(cell.objective(retrieval), retrieval)
                secs[(p, i)].append(sw.seconds)
                score[(p, i)].append(r.score)
                h = np.array(r.history)  # the start's fitness, then the swarm's best after 0..I iterations
                fit[(p, i)].append(float(max(h.max(), h[0])))
                if i == max(its):
                    curves[p].append(np.maximum.accumulate(np.maximum(h[1:], h[0])))
        starts.append(r.start_score)
        start_fit.append(float(r.history[0]))
    start, f0 = float(np.mean(starts)), float(np.mean(start_fit))
    cfg = product.refine_config
    print(f"{args.sketches} sketches of database entries (default database, {db.num_entries} entries); the product's "
          f"retrieval (Fitter.retrieve: fixed order, exact, re-ranked; the re-ranking changed the top-1 of "
          f"{reranked} of them); seeds: {args.seeds}, {np.mean(n_seeds):.1f} distinct seed candidates on average; "
          f"the product's refinement settings (evidence weight {cfg.evidence_weight:g}, freeze threshold "
          f"{cfg.freeze_threshold}), method pso; {threads}\n")
    print(f"{STAGE_NOTE}\n")
    print(f"start score (re-ranked top-1, objective): {start:.4f}; its fitness: {f0:.4f}\n")
    head = ["particles \\ iterations"] + [str(i) for i in its]

    def grid(cell) -> str:
        return markdown_table(head, [[p] + [cell(p, i) for i in its] for p in ps])

    print(f"Mean final score (start {start:.4f})\n")
    print(grid(lambda p, i: f"{np.mean(score[(p, i)]):.4f}"))
    print("\nShare of sketches whose score improved over the start\n")
    print(grid(lambda p, i: f"{100 * np.mean(np.array(score[(p, i)]) > np.array(starts) + 1e-9):.0f}%"))
    print(f"\nMean final fitness, what the swarm maximises (start {f0:.4f})\n")
    print(grid(lambda p, i: f"{np.mean(fit[(p, i)]):.4f}"))
    print("\nMean runtime per sketch (s)\n")
    print(grid(lambda p, i: f"{np.mean(secs[(p, i)]):.3f}"))
    if (50, 30) in secs:
        t = np.mean(secs[(50, 30)])
        print(f"\n50 x 30: {t:.3f} s per sketch (target <= 1 s; the paper: 7-8 minutes)"
              f"{'' if t <= 1 else '  ** over target **'}")
    mean_curves = {f"{p} particles": list(enumerate(np.mean(np.stack(c), 0))) for p, c in curves.items()}
    cells = {f"{p} particles": [(i, float(np.mean(fit[(p, i)]))) for i in its] for p in ps}
    line_plot(args.png, mean_curves, markers=cells, reference=("start (re-ranked top-1)", f0),
              title=f"product's PSO stage, {args.sketches} sketches of database entries: mean fitness vs iterations",
              x_label="PSO iterations", y_label="mean best fitness")
    print(f"\nplot: {args.png} (load average at the end: {load_average()})")


if __name__ == "__main__":
    main()
