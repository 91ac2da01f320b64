"""Our PSO (:class:`sketchfit.refine.pso.PSO`) side by side with pyswarms' ``LocalBestPSO``.

This isolates the PSO implementation: the product's PSO stage against pyswarms on the very
function the product's swarm maximises, after the product's retrieval. Both maximise the
product's fitness (``Fitness(Fitter.objective(retrieval), evidence_weight, direction_share)``
with the library's refinement settings: the weighted mean dist2 of the drawn parts less the
weighted 2D evidence distance; a batched torch callable on ``(B, 16, 3)`` float64 poses) on the
same sketches (random database entries drawn by hand, ``common.database_sketch``, retrieved by
``Fitter.retrieve``: the exact session in the fixed order, then the geometric re-ranking),
seeded with the product's seeds (``Retrieval.seeds``: the re-ranked final candidates, then the
top lists after the earlier strokes), with the same swarm: P particles started at the same
positions (our initialisation: seeds, then jittered seeds, replicated from the same
random seed), zero initial velocity, the same w, c1, c2, the same per-angle velocity
clamp (a share of each angle's range) and the same joint limits as box bounds
(clamped: ``bh_strategy="nearest"``), over the same angles (``free_mask(objective, seeds[0],
freeze_threshold)``, as the product: every angle with a range that moves a drawn part not
already matched at the freezing threshold; the other angles are left out of pyswarms'
search space and filled in from the particle's start; a sketch with no free angle, which the
swarm would not move, is skipped). pyswarms minimises, so its cost is ``-fitness``, evaluated
once per iteration on the whole swarm (numpy in, one batched torch call, numpy out). Same
evaluation budget: ours runs I iterations after scoring the start swarm, P (I + 1)
evaluations; pyswarms evaluates at the top of each iteration, so it runs I + 1 iterations.

Differences that remain: pyswarms' "ring" is a neighbourhood in position space (each
iteration a KD-tree finds every particle's k nearest particles, itself included; k = 2
is itself and one neighbour, k = 3 itself and two), ours a fixed ring of indices
{i-1, i, i+1}; ours zeroes the velocity of an angle that hits its bound, pyswarms keeps
it (its "zero" strategy tests the already clamped position and never fires).

Ours also runs with ``topology="nearest"`` (pyswarms' neighbourhoods: each particle's k
nearest particles in angle space, itself included) to separate the topology from the rest.

Reported: mean final fitness, how often each beats ours, wall time of the optimiser call,
the part of it spent in the objective, and (``--profile``) where pyswarms' own time goes.

    /work/venv/bin/pip install pyswarms   # benchmark only, not a project dependency
    python scripts/bench_pyswarms.py [--sketches 20] [--particles 50] [--iterations 30] [--k 2,3]
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import logging
import math
import pstats

import numpy as np
import torch
from common import Stopwatch, database_sketch, load_average, markdown_table, set_threads

from sketchfit.core import skeleton as sk
from sketchfit.core.pose import clamp_pose, pose_limits
from sketchfit.database.poses import entry_poses
from sketchfit.database.store import default_database
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.refine import PSO, Fitness, Seeds, free_mask

STAGE_NOTE = ("stage isolated: the PSO implementation (ours, the product's stage, against pyswarms) on the "
              "product's fitness, seeds and free angles after the product's retrieval (exact session, re-ranked)")


class Timed:
    """The objective with a stopwatch and a counter; no autograd."""

    def __init__(self, fn):
        self.fn, self.seconds, self.calls, self.evaluations = fn, 0.0, 0, 0

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        with torch.no_grad(), Stopwatch() as sw:
            out = self.fn(x)
        self.seconds += sw.seconds
        self.calls += 1
        self.evaluations += x.shape[0]
        return out


def run_pso(obj, seeds: torch.Tensor, cfg: PSO, free: torch.Tensor, seed: int):
    """Our swarm stage from ``seeds`` (the first the start), its generator seeded by ``seed``."""
    return cfg(obj, Seeds.of(seeds), free, torch.Generator().manual_seed(seed), None)


def initial_swarm(seeds: torch.Tensor, cfg: PSO, free: torch.Tensor, seed: int) -> torch.Tensor:
    """The start positions ``(P, 16, 3)`` of :class:`sketchfit.refine.pso.PSO` (same code, same random draws)."""
    gen = torch.Generator().manual_seed(int(seed))
    n = cfg.particles
    x = clamp_pose(seeds[torch.arange(n) % seeds.shape[0]].clone())
    x = torch.where(free, x, clamp_pose(seeds[:1].clone()))  # frozen angles: the start pose's, for everyone
    jitter = torch.randn(n, sk.NUM_JOINTS, 3, generator=gen, dtype=seeds.dtype) * math.radians(cfg.init_spread_deg)
    jitter[: seeds.shape[0]] = 0
    return clamp_pose(x + jitter * free.to(seeds.dtype))


def run_pyswarms(obj: Timed, start: torch.Tensor, free: torch.Tensor, cfg: PSO, k: int, seed: int):
    """pyswarms LocalBestPSO from ``start`` ``(P, 16, 3)`` over the ``free`` angles -> (fitness, pose, seconds,
    best fitness after each iteration)."""
    from pyswarms.single import LocalBestPSO

    lo, hi = pose_limits(start.dtype)
    lo_f, hi_f = lo[free].numpy(), hi[free].numpy()
    vmax = (cfg.velocity_clamp * (hi - lo).clamp_max(2 * math.pi))[free].numpy()
    template = start.clone()

    def cost(pos: np.ndarray) -> np.ndarray:
        full = template.clone()
        full[:, free] = torch.from_numpy(pos)
        f = obj(full)
        return (-torch.where(torch.isfinite(f), f, torch.full_like(f, -math.inf))).numpy()

    np.random.seed(seed)
    sw = Stopwatch()
    opt = LocalBestPSO(n_particles=cfg.particles, dimensions=int(free.sum()),
                       options={"c1": cfg.c1, "c2": cfg.c2, "w": cfg.inertia, "k": k, "p": 2},
                       bounds=(lo_f, hi_f), bh_strategy="nearest", velocity_clamp=(-vmax, vmax),
                       vh_strategy="unmodified", init_pos=start[:, free].numpy().copy())
    opt.swarm.velocity = np.zeros_like(opt.swarm.velocity)  # ours starts at rest
    best_cost, best_pos = opt.optimize(cost, iters=cfg.iterations + 1, verbose=False)
    dt = sw.elapsed
    pose = template[0].clone()
    pose[free] = torch.from_numpy(best_pos)
    history = np.maximum.accumulate(-np.asarray(opt.cost_history, dtype=np.float64))
    return -float(best_cost), pose, dt, tuple(history.tolist())


def profile_pyswarms(obj: Timed, start, free, cfg, k: int, seed: int) -> None:
    """Where one pyswarms run spends its time (cumulative seconds of its main steps, under cProfile)."""
    pr = cProfile.Profile()
    pr.enable()
    run_pyswarms(obj, start, free, cfg, k, seed)
    pr.disable()
    stats = pstats.Stats(pr).stats

    def cum(name: str, where: str) -> float:
        return sum(v[3] for (file, _, fn), v in stats.items() if fn == name and where in file.replace("\\", "/"))

    total = cum("optimize", "single/local_best.py")
    steps = [("cost(): our fitness + numpy <-> torch", "cost", "bench_pyswarms.py"),
             ("  of which the fitness itself", "__call__", "sketchfit/refine/objective.py"),
             ("compute_gbest (KD-tree neighbours)", "compute_gbest", "topology/ring.py"),
             ("compute_velocity", "compute_velocity", "topology/ring.py"),
             ("compute_position (bounds)", "compute_position", "topology/ring.py"),
             ("compute_pbest", "compute_pbest", "backend/operators.py"),
             ("_populate_history", "_populate_history", "base/base_single.py")]
    print(f"\nWhere one pyswarms run ({cfg.particles} particles x {cfg.iterations + 1} iterations, k = {k}) spends "
          f"its time (cProfile, cumulative; optimize() = {total:.3f} s; LocalBestPSO() construction: "
          f"{cum('__init__', 'single/local_best.py'):.3f} s)\n")
    print("| step | s | share of optimize() |")
    print("|---|---:|---:|")
    accounted = 0.0
    for label, name, where in steps:
        t = cum(name, where)
        accounted += t if not label.startswith(" ") else 0.0
        print(f"| {label} | {t:.3f} | {100 * t / max(total, 1e-12):.0f}% |")
    print(f"| rest of optimize() | {total - accounted:.3f} | {100 * (total - accounted) / max(total, 1e-12):.0f}% |")


def time_to_score(rows, curves, start_best, score, shares=(0.5, 0.9)) -> None:
    """Seconds each optimiser takes to reach a given score, per sketch: the start swarm's best
    plus ``share`` of the way to the worst final score of all optimisers on that sketch (a
    score every optimiser reaches); the iteration it first gets there times its mean seconds
    per iteration."""
    print("\nTime to a given fitness (per sketch: the start's best + share x the way to the lowest final fitness of "
          "all optimisers; median seconds over sketches, the iteration reached times the mean seconds per iteration)\n")
    print("| optimiser | " + " | ".join(f"to {100 * s:.0f} % (s)" for s in shares) + " | ours faster by (at 90 %) |")
    print("|---|" + "---:|" * len(shares) + "---:|")
    med = {}
    for row in rows:
        cells = []
        for share in shares:
            ts = []
            for n, (hist, per_it) in enumerate(curves[row]):
                floor = min(score[r][n] for r in rows)
                target = start_best[n] + share * (floor - start_best[n])
                it = next((i for i, v in enumerate(hist) if v >= target - 1e-12), len(hist) - 1)
                ts.append((it + 1) * per_it)
            med[(row, share)] = float(np.median(ts))
            cells.append(f"{med[(row, share)]:.3f}")
        speed = "-" if row == "ours" else f"{med[(row, shares[-1])] / max(med[('ours', shares[-1])], 1e-12):.2f}x"
        print(f"| {row} | " + " | ".join(cells) + f" | {speed} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=20)
    ap.add_argument("--particles", type=int, default=50)
    ap.add_argument("--iterations", type=int, default=30)
    ap.add_argument("--k", default="2,3", help="pyswarms neighbourhood sizes to run (k counts the particle itself)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    ap.add_argument("--profile", action=argparse.BooleanOptionalAction, default=True,
                    help="profile one pyswarms run (on the first sketch)")
    args = ap.parse_args()
    try:
        import pyswarms  # noqa: F401
    except ImportError:
        raise SystemExit("pyswarms is not installed: /work/venv/bin/pip install pyswarms") from None
    threads = set_threads(args.threads)
    logging.getLogger("pyswarms").setLevel(logging.WARNING)
    ks = [int(v) for v in args.k.split(",")]
    db = default_database()
    product = Fitter(db, FitSettings(method="pso"))  # its retrieval, objective and refinement settings
    rc = product.refine_config
    rng = np.random.default_rng(args.seed)
    rows = ["ours"] + [f"ours, nearest k={k}" for k in ks] + [f"pyswarms k={k}" for k in ks]
    score = {r: [] for r in rows}
    wall = {r: [] for r in rows}
    obj_s = {r: [] for r in rows}
    evals = {r: [] for r in rows}
    curves = {r: [] for r in rows}  # per sketch: (best fitness after each iteration, seconds per iteration)
    start_best, top1, skipped, free_angles = [], [], 0, []
    profile_args = None
    for n, e in enumerate(rng.choice(db.num_entries, size=args.sketches, replace=False)):
        retrieval = product.retrieve(database_sketch(db, int(e), rng))
        objective = product.objective(retrieval)
        base = Fitness(objective, rc.evidence_weight, rc.direction_share)
        seeds = entry_poses(db, [c.entry for c in retrieval.seeds])
        free = free_mask(objective, seeds[0], rc.freeze_threshold)
        if not bool(free.any()):  # every drawn part matched already: the product's swarm has nothing to move
            skipped += 1
            continue
        free_angles.append(int(free.sum()))
        cfg = dataclasses.replace(rc.pso, particles=args.particles, iterations=args.iterations)
        seed = args.seed + n
        start = initial_swarm(seeds, cfg, free, seed)
        with torch.no_grad():
            s0 = base(start)
            top1.append(float(s0[0]))
            start_best.append(float(s0.max()))
        if profile_args is None:  # warm-up of both, not timed
            run_pso(Timed(base), seeds, PSO(particles=args.particles, iterations=2), free, 0)
            run_pyswarms(Timed(base), start, free, PSO(particles=args.particles, iterations=2), ks[0], 0)
            profile_args = (base, start, free, cfg)
        obj = Timed(base)
        with Stopwatch() as sw:
            r = run_pso(obj, seeds, cfg, free, seed)
        wall["ours"].append(sw.seconds)
        curves["ours"].append((r.history, wall["ours"][-1] / len(r.history)))
        score["ours"].append(r.score)
        obj_s["ours"].append(obj.seconds)
        evals["ours"].append(obj.evaluations)
        for k in ks:  # our swarm with pyswarms' neighbourhoods (the k nearest in angle space)
            obj = Timed(base)
            with Stopwatch() as sw:
                r = run_pso(obj, seeds, dataclasses.replace(cfg, topology="nearest", neighbours=k), free, seed)
            label = f"ours, nearest k={k}"
            wall[label].append(sw.seconds)
            curves[label].append((r.history, wall[label][-1] / len(r.history)))
            score[label].append(r.score)
            obj_s[label].append(obj.seconds)
            evals[label].append(obj.evaluations)
        for k in ks:
            obj = Timed(base)
            s, pose, dt, hist = run_pyswarms(obj, start, free, cfg, k, seed)
            with torch.no_grad():
                check = float(base(pose[None])[0])
            if abs(check - s) > 1e-9:
                raise SystemExit(f"pyswarms' best cost does not match its best position: {s} vs {check}")
            label = f"pyswarms k={k}"
            score[label].append(s)
            wall[label].append(dt)
            curves[label].append((hist, dt / len(hist)))
            obj_s[label].append(obj.seconds)
            evals[label].append(obj.evaluations)
    ours = np.array(score["ours"])
    print(f"{len(ours)} sketches of database entries ({skipped} more skipped: no free angle), the product's retrieval "
          f"(re-ranked), seeds and fitness (evidence weight {rc.evidence_weight:g}, freeze threshold "
          f"{rc.freeze_threshold}); {args.particles} particles x {args.iterations} iterations, "
          f"{np.mean(free_angles):.1f} free angles on average; {threads}, at the end: {load_average()}\n")
    print(f"{STAGE_NOTE}\n")
    print(f"start fitness: re-ranked top-1 {np.mean(top1):.4f}, best particle of the start swarm "
          f"{np.mean(start_best):.4f}\n")
    table = []
    for row in rows:
        s, w, o = np.array(score[row]), np.array(wall[row]), np.array(obj_s[row])
        cmp = "-" if row == "ours" else \
            f"{int((s > ours + 1e-9).sum())} / {int((abs(s - ours) <= 1e-9).sum())} / {int((s < ours - 1e-9).sum())}"
        speed = "-" if row == "ours" else f"{w.mean() / np.mean(wall['ours']):.2f}x"
        table.append([row, f"{s.mean():.4f}", cmp, f"{w.mean():.3f}", f"{o.mean():.3f}", f"{(w - o).mean():.3f}",
                      f"{np.mean(evals[row]):.0f}", speed])
    print(markdown_table(["optimiser", "mean final fitness", "better / same / worse than ours", "mean wall (s)",
                          "in fitness (s)", "outside fitness (s)", "evaluations", "ours faster by"], table))
    time_to_score(rows, curves, start_best, score)
    if args.profile and profile_args is not None:
        base, start, free, cfg = profile_args
        profile_pyswarms(Timed(base), start, free, cfg, ks[0], args.seed)


if __name__ == "__main__":
    main()
