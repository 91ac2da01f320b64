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
import statistics
import tempfile

import torch
from common import SHARED, SPLITS, Stopwatch, load_average, shared_files

from sketchfit.database import default_database
from sketchfit.fitting.fitter import Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import load_sketch
from sketchfit.refine import PSO, Polish



def timed(cls, clock: dict[str, float]):
    """``cls.__call__`` wrapped to add its wall time to ``clock[cls.name]``; returns the original."""
    original = cls.__call__

    def call(self, *a, **k):
        sw = Stopwatch()
        try:
            return original(self, *a, **k)
        finally:
            clock[cls.name] = clock.get(cls.name, 0.0) + sw.elapsed

    cls.__call__ = call
    return original


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=12)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the library's choice for fits: 1)")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    files = shared_files(SPLITS["report"]["studios"])
    if not files:
        raise SystemExit(f"no clips under {SHARED}: this benchmark needs ../shared/data")
    fitter = Fitter(default_database())
    with tempfile.TemporaryDirectory() as tmp:
        sketches = [load_sketch(p) for p in synthesize(files, tmp, count=args.sketches, seed=args.seed,
                                                        noise=NoiseConfig())]
    fitter.fit(sketches[0])  # the first fit pays one-time costs
    load0 = load_average()
    clock: dict[str, float] = {}
    originals = {cls: timed(cls, clock) for cls in (PSO, Polish)}
    rows = []
    try:
        for s in sketches:
            clock.clear()
            with Stopwatch() as retrieval:
                fitter.retrieve(s)
            with Stopwatch() as fit:
                fitter.fit(s)
            rows.append((fit.seconds, retrieval.seconds, clock.get("pso", 0.0), clock.get("grad", 0.0)))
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
          f"{load0} before, {load_average()} after")


if __name__ == "__main__":
    main()
