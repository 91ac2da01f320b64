"""Time per sketch of the library default fit (``Fitter`` with ``FitSettings()``: pso+grad with its
counts, no time budget, no depth alternatives), one torch thread (``--threads``), and where the time goes.

Sketches of the shared clips (``../shared/data``, the report split's other studios) drawn by the
synthesiser's default hand, fitted against the default database after one warm-up fit. Printed
per sketch and in all: the whole fit, retrieval (the session and the re-ranking), the particle
swarm and the gradient polish (from the stages' own clocks), and the machine's load average
before and after (this machine's speed varies between runs: compare revisions side by side in
one run, e.g. with ``git stash`` between two calls).

    python scripts/bench_fit_time.py [--sketches 12] [--seed 11] [--threads 1]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import torch

from sketchfit.database import default_database
from sketchfit.fitting.fitter import Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import load_sketch
from sketchfit.refine import PSO, Polish

SHARED = Path(__file__).resolve().parents[1].parent / "shared" / "data"
FILES = ("cmu_bvh/131_02.bvh", "cmu_asf_amc/pirouette.amc", "asf_amc_endorphin/walking.amc")


def timed(cls, clock: dict[str, float]):
    """``cls.__call__`` wrapped to add its wall time to ``clock[cls.name]``; returns the original."""
    original = cls.__call__

    def call(self, *a, **k):
        t0 = time.perf_counter()
        try:
            return original(self, *a, **k)
        finally:
            clock[cls.name] = clock.get(cls.name, 0.0) + time.perf_counter() - t0

    cls.__call__ = call
    return original


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=12)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the library's choice for fits: 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    files = [SHARED / f for f in FILES if (SHARED / f).is_file()]
    if not files:
        raise SystemExit(f"no clips under {SHARED}: this benchmark needs ../shared/data")
    fitter = Fitter(default_database())
    with tempfile.TemporaryDirectory() as tmp:
        sketches = [load_sketch(p) for p in synthesize(files, tmp, count=args.sketches, seed=args.seed,
                                                        noise=NoiseConfig())]
    fitter.fit(sketches[0])  # the first fit pays one-time costs
    load0 = os.getloadavg()[0]
    clock: dict[str, float] = {}
    originals = {cls: timed(cls, clock) for cls in (PSO, Polish)}
    rows = []
    try:
        for s in sketches:
            clock.clear()
            t0 = time.perf_counter()
            fitter.retrieve(s)
            t_retrieve = time.perf_counter() - t0
            t0 = time.perf_counter()
            fitter.fit(s)
            rows.append((time.perf_counter() - t0, t_retrieve, clock.get("pso", 0.0), clock.get("grad", 0.0)))
    finally:
        for cls, original in originals.items():
            cls.__call__ = original
    print("fit s | retrieval s | pso s | polish s")
    for r in rows:
        print(" | ".join(f"{v:.3f}" for v in r))
    cols = list(zip(*rows))
    print(f"{len(rows)} sketches, {args.threads} thread(s): fit median {statistics.median(cols[0]):.3f} s, mean "
          f"{statistics.fmean(cols[0]):.3f} s (retrieval {statistics.fmean(cols[1]):.3f}, pso "
          f"{statistics.fmean(cols[2]):.3f}, polish {statistics.fmean(cols[3]):.3f}); load average "
          f"{load0:.2f} before, {os.getloadavg()[0]:.2f} after")


if __name__ == "__main__":
    main()
