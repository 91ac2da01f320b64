"""The 100k-entry database: build time, file size, load time and memory, per-stroke latency.

    python scripts/bench_database.py [--config configs/db_100k.yaml] [--out /tmp/sketchfit_db100k.npz]
                                     [--db EXISTING.npz] [--queries 10]

Load time and memory are measured in a fresh process, after its imports (resident
memory before and after ``load_database``). Per-stroke latency (``add_stroke``: stroke
descriptor at every radius in use, search, top 20) of
:class:`~sketchfit.retrieval.RetrievalSession` on hand-like sketches, with the exact
backend and, when the database has an LSH index, the LSH backend (its recall@20 against
the exact session after every stroke). Beside it, the reference a user would pick:
``faiss.IndexFlatIP`` over the drawn part's normalised vectors (float32), one query
(the stroke's descriptor at the median radius) per stroke: the part-scan half of a
stroke, without the per-entry scales. ``--db`` skips the build.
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
    ap.add_argument("--db", default=None, help="an existing database file: skip the build")
    args = ap.parse_args()
    from sketchfit import skeleton as sk
    from sketchfit.database import build_database, load_database, load_database_config, save_database
    from sketchfit.retrieval import RetrievalSession, entry_pixels
    from sketchfit.synth import NoiseConfig, draw_strokes

    if args.db:
        path, build_s = args.db, float("nan")
        db = load_database(path)
    else:
        cfg = load_database_config(args.config)
        t0 = time.perf_counter()
        db = build_database(cfg)
        build_s = time.perf_counter() - t0
        path = save_database(db, args.out)
    size_mb = Path(path).stat().st_size / 1e6
    res = subprocess.run([sys.executable, "-c", _LOADER, str(path)], capture_output=True, text=True, check=True)
    load = json.loads(res.stdout.strip().splitlines()[-1])

    rng = np.random.default_rng(0)
    sketches = []
    for e in rng.choice(db.num_entries, size=args.queries, replace=False):
        px = (entry_pixels(db, int(e)).numpy() - 239.5) * 1.2 + 360.0
        sketches.append(draw_strokes(px, rng, NoiseConfig()))
    backends = ["exact"] + (["lsh"] if db.lsh is not None else [])
    ms: dict[str, list[float]] = {b: [] for b in backends}
    tops: dict[str, list] = {b: [] for b in backends}
    queries = []  # (part, descriptor at the median radius) per stroke, for faiss
    for strokes in sketches:
        for b in backends:
            s = RetrievalSession(db, index=b)
            for part, stroke in zip(sk.PART_NAMES, strokes):
                t = time.perf_counter()
                top = s.add_stroke(stroke, part)
                ms[b].append((time.perf_counter() - t) * 1e3)
                tops[b].append({c.entry for c in top})
                if b == "exact":
                    d = s._drawn[-1]
                    queries.append((d.part, d.query[d.query.shape[0] // 2].numpy()))
    print("| entries | build s | file MB | load s (fresh process) | load RSS MB |")
    print("|---:|---:|---:|---:|---:|")
    print(f"| {db.num_entries:,} | {build_s:.1f} | {size_mb:.0f} | {load['load_s']:.2f} | {load['rss_mb']:.0f} |\n")
    print("| per stroke | median ms | p95 ms | recall@20 vs exact |")
    print("|---|---:|---:|---:|")
    for b in backends:
        rec = np.mean([len(a & x) / len(x) for a, x in zip(tops[b], tops["exact"])])
        print(f"| session, {b} | {statistics.median(ms[b]):.1f} | {np.percentile(ms[b], 95):.1f} | {rec:.3f} |")
    try:
        import faiss
    except ImportError:
        print("| faiss IndexFlatIP | (pip install faiss-cpu) | | |")
    else:
        fms = []
        for k in range(sk.NUM_PARTS):
            index = faiss.IndexFlatIP(db.descriptors.shape[-1])
            index.add(np.ascontiguousarray(db.descriptors[:, k].float().numpy()))
            qs = [q for part, q in queries if part == k]
            index.search(qs[0][None], 20)  # warm-up
            for q in qs:
                t = time.perf_counter()
                index.search(q[None], 20)
                fms.append((time.perf_counter() - t) * 1e3)
            del index
        print(f"| faiss IndexFlatIP, one part, one radius | {statistics.median(fms):.1f} | "
              f"{np.percentile(fms, 95):.1f} | (exact) |")
    print("\ntargets: load <= 2 s, <= 1 GB; one stroke (descriptor + search + top-20) <= 20 ms")


if __name__ == "__main__":
    main()
