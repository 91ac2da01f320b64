"""The 100k-entry database: build time, file size, load time and memory, per-stroke latency.

    python scripts/bench_database.py [--config configs/db_100k.yaml] [--out /tmp/sketchfit_db100k.npz]

Load time and memory are measured in a fresh process, after its imports (resident
memory before and after ``load_database``). The per-stroke latency is the exact backend of
:class:`~sketchfit.retrieval.RetrievalSession` on a hand-like sketch.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

_LOADER = """
import json, sys, time
from sketchfit.database import load_database  # imports (torch) are not part of the load


def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


before = rss_mb()
t0 = time.perf_counter()
db = load_database(sys.argv[1])
t1 = time.perf_counter()
print(json.dumps({"load_s": t1 - t0, "rss_mb": rss_mb() - before, "entries": db.num_entries}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(ROOT / "configs" / "db_100k.yaml"))
    ap.add_argument("--out", default="/tmp/sketchfit_db100k.npz")
    ap.add_argument("--queries", type=int, default=10)
    args = ap.parse_args()
    from sketchfit import skeleton as sk
    from sketchfit.database import build_database, load_database_config, save_database
    from sketchfit.retrieval import RetrievalSession, entry_pixels
    from sketchfit.synth import NoiseConfig, draw_strokes

    cfg = load_database_config(args.config)
    t0 = time.perf_counter()
    db = build_database(cfg)
    build_s = time.perf_counter() - t0
    save_database(db, args.out)
    size_mb = Path(args.out).stat().st_size / 1e6
    res = subprocess.run([sys.executable, "-c", _LOADER, args.out], capture_output=True, text=True, check=True)
    load = json.loads(res.stdout.strip().splitlines()[-1])

    rng = np.random.default_rng(0)
    stroke_ms = []
    for e in rng.choice(db.num_entries, size=args.queries, replace=False):
        px = (entry_pixels(db, int(e)).numpy() - 239.5) * 1.2 + 360.0
        s = RetrievalSession(db)
        for part, stroke in zip(sk.PART_NAMES, draw_strokes(px, rng, NoiseConfig())):
            t = time.perf_counter()
            s.add_stroke(stroke, part)
            stroke_ms.append((time.perf_counter() - t) * 1e3)
    print("| entries | build s | file MB | load s (fresh process) | load RSS MB | stroke ms median | stroke ms p95 |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    p95 = float(np.percentile(stroke_ms, 95))
    print(f"| {db.num_entries:,} | {build_s:.1f} | {size_mb:.0f} | {load['load_s']:.2f} | {load['rss_mb']:.0f} | "
          f"{statistics.median(stroke_ms):.1f} | {p95:.1f} |")
    print("\ntargets: load <= 2 s, <= 1 GB; one stroke (descriptor + search + top-20) <= 20 ms with LSH")


if __name__ == "__main__":
    main()
