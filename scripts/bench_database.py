"""The 100k-entry database: build time, file size, load time and memory, per-stroke latency.

    python scripts/bench_database.py [--config configs/db_100k.yaml] [--out /tmp/sketchfit_db100k.npz]
                                     [--db EXISTING.npz] [--queries 10]

Load time and memory are measured in a fresh process, after its imports (resident
memory before and after ``load_database``, and after one sketch with each backend: the
database is memory-mapped, so memory grows with the rows a session reads). Per-stroke latency (``add_stroke``: stroke
descriptor at every radius in use, search, top 20) of
:class:`~sketchfit.retrieval.session.RetrievalSession` on hand-like sketches, with the exact
backend and, when the database has an LSH index, the LSH backend (its recall@20 against
the exact session after every stroke). Beside it, the reference a user would pick:
``faiss.IndexFlatIP`` over the drawn part's normalised vectors (float32), one query
(the stroke's descriptor at the median radius) per stroke: the part-scan half of a
stroke, without the per-entry scales. ``--db`` skips the build. This isolates the
retrieval session's search per backend (the product's ``Fitter`` runs the exact session,
then re-ranks and refines: ``bench_fit_time.py`` times the whole fit).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
from common import Stopwatch, timed

ROOT = Path(__file__).resolve().parents[1]

_LOADER = """
import json, sys, time
from sketchfit.render.frames import CanvasFrame
from sketchfit.database.store import load_database  # imports (torch) are not part of the load


def rss_mb():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


before = rss_mb()
t0 = time.perf_counter()
db = load_database(sys.argv[1])
t1 = time.perf_counter()
loaded = rss_mb() - before
# then one brute-force sketch (every part of every entry read once) and one LSH sketch
import numpy as np
from sketchfit.core import skeleton as sk
from sketchfit.retrieval import RetrievalSession
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
px = CanvasFrame(scale=1.2, image=db.frame).place(db.entry_pixels(7)[0].numpy())
strokes = draw_strokes(px, np.random.default_rng(0), NoiseConfig())
for index in ["exact"] + (["lsh"] if db.lsh is not None else []):
    s = RetrievalSession(db, index=index)
    for part, st in zip(sk.PART_NAMES, strokes):
        s.add_stroke(st, part)
print(json.dumps({"load_s": t1 - t0, "rss_mb": loaded, "rss_used_mb": rss_mb() - before,
                  "entries": db.num_entries}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(ROOT / "configs" / "db_100k.yaml"))
    ap.add_argument("--out", default="/tmp/sketchfit_db100k.npz")
    ap.add_argument("--queries", type=int, default=10)
    ap.add_argument("--db", default=None, help="an existing database file: skip the build")
    ap.add_argument("--threads", type=int, default=1, help="torch threads (1: what one busy core gives)")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    from sketchfit.core import skeleton as sk
    from sketchfit.database.build import build_database
    from sketchfit.database.config import load_database_config
    from sketchfit.database.store import load_database, save_database
    from sketchfit.fitting.noise import NoiseConfig, draw_strokes
    from sketchfit.render.frames import CanvasFrame
    from sketchfit.retrieval import RetrievalSession

    if args.db:
        path, build_s = args.db, float("nan")
        db = load_database(path)
    else:
        cfg = load_database_config(args.config)
        db, build_s = timed(build_database, cfg)
        path = save_database(db, args.out)
    size_mb = Path(path).stat().st_size / 1e6
    res = subprocess.run([sys.executable, "-c", _LOADER, str(path)], capture_output=True, text=True, check=True)
    load = json.loads(res.stdout.strip().splitlines()[-1])

    rng = np.random.default_rng(0)
    sketches = []
    for e in rng.choice(db.num_entries, size=args.queries, replace=False):
        px = CanvasFrame(scale=1.2, image=db.frame).place(db.entry_pixels(int(e))[0].numpy())
        sketches.append(draw_strokes(px, rng, NoiseConfig()))
    # (label, index, prune): brute force is the reference every other backend is compared with
    backends = [("exact (brute force)", "exact", False), ("exact, pruned", "exact", True)]
    if db.lsh is not None:
        backends.append(("lsh (pruned)", "lsh", True))
    ms: dict[str, list[float]] = {b[0]: [] for b in backends}
    tops: dict[str, list] = {b[0]: [] for b in backends}
    scored: dict[str, list[int]] = {b[0]: [] for b in backends}
    queries = []  # (part, descriptor at the median radius) per stroke, for faiss
    for strokes in sketches:
        for name, index, prune in backends:
            s = RetrievalSession(db, index=index, prune=prune)
            for part, stroke in zip(sk.PART_NAMES, strokes):
                with Stopwatch() as sw:
                    top = s.add_stroke(stroke, part)
                ms[name].append(sw.seconds * 1e3)
                tops[name].append({c.entry for c in top})
                scored[name].append(s.rows_scored)
                if name == backends[0][0]:
                    q = s.queries[-1].desc  # (G + 1, D)
                    queries.append((s.strokes[-1].part, q[q.shape[0] // 2].numpy()))
    print("Stage isolated: the database (build, load) and the retrieval session's search per backend\n")
    print("| entries | build s | file MB | load s (fresh process) | RSS MB after load | RSS MB after a brute-force "
          "and an LSH sketch |")
    print("|---:|---:|---:|---:|---:|---:|")
    print(f"| {db.num_entries:,} | {build_s:.1f} | {size_mb:.0f} | {load['load_s']:.2f} | {load['rss_mb']:.0f} "
          f"| {load['rss_used_mb']:.0f} |\n")
    ref = backends[0][0]
    print("| per stroke | mean ms | median ms | p95 ms | max ms | part rows scored | speed-up (mean) "
          "| recall@20 vs brute force |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, _, _ in backends:
        rec = np.mean([len(a & x) / len(x) for a, x in zip(tops[name], tops[ref])])
        print(f"| session, {name} | {np.mean(ms[name]):.1f} | {statistics.median(ms[name]):.1f} | "
              f"{np.percentile(ms[name], 95):.1f} | {max(ms[name]):.1f} | {np.mean(scored[name]) / db.num_entries:.1%} "
              f"| {np.mean(ms[ref]) / np.mean(ms[name]):.1f}x | {rec:.3f} |")
    print("\nmean ms by stroke (1 = trunk ... 7 = leg_r), and recall@20 by stroke:\n")
    print("| backend | " + " | ".join(str(i + 1) for i in range(sk.NUM_PARTS)) + " |")
    print("|---|" + "---:|" * sk.NUM_PARTS)
    for name, _, _ in backends:
        per = np.array(ms[name]).reshape(-1, sk.NUM_PARTS).mean(0)
        rec = np.array([len(a & x) / len(x) for a, x in zip(tops[name], tops[ref])]).reshape(-1, sk.NUM_PARTS).mean(0)
        print(f"| {name} | " + " | ".join(f"{m:.1f} ms, {r:.2f}" for m, r in zip(per, rec)) + " |")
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
                fms.append(timed(index.search, q[None], 20)[1] * 1e3)
            del index
        print(f"\nfaiss IndexFlatIP, one part, one radius (the part-scan half of a brute-force stroke): "
              f"median {statistics.median(fms):.1f} ms, p95 {np.percentile(fms, 95):.1f} ms")
    print("\ntargets: load <= 2 s, <= 1 GB; one stroke (descriptor + search + top-20) <= 20 ms")


if __name__ == "__main__":
    main()
