"""Retrieval at scale: the LSH session with a first stage against the exact session, and
faiss side by side (issue 15, items 3 and 4).

    python scripts/bench_scale.py --db DB.npz [--queries 20] [--survivors 256] [--faiss]
                                  [--json OUT.json]

Every measurement runs in its own fresh process, one torch thread each, one after another:

* ``exact``: the exact session (brute force, no pruning) on every sketch: the reference
  top 20 after each stroke;
* ``lsh``: load the database (time, resident memory), then the LSH session (two stages
  when the database has a first stage) on the same sketches: time per stroke (descriptor,
  search, top 20), resident memory after every sketch, recall@20 against ``exact``;
* the yardstick, in this process before and after: one raw float32 scan of
  100,000 x 540 values (``X @ q``, X resident), the median of 20;
* ``faiss`` (``--faiss``): IndexFlatIP, IndexHNSWFlat and IndexIVFPQ (each at the settings
  that reach recall@20 >= 0.95 against IndexFlatIP, where one does) on the trunk's
  descriptors of every entry (float32), queried with each sketch's trunk stroke described
  at its middle grid radius; beside it, our first stroke (which compares every entry at its
  own scale) against the exact session's first stroke.

Resident memory is the process's VmRSS (/proc/self/status), after its imports and in all.
This isolates the retrieval session's search at scale (no re-ranking, no refinement).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from common import Stopwatch

ROOT = Path(__file__).resolve().parents[1]


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


def raw_scan_ms(repeats: int = 20) -> float:
    """The yardstick: one float32 scan of 100,000 x 540 values (a matrix-vector product), ms."""
    import torch

    x = torch.randn(100_000, 540)
    q = torch.randn(540)
    out = torch.empty(100_000)
    torch.mv(x, q, out=out)
    ts = []
    for _ in range(repeats):
        with Stopwatch() as sw:
            torch.mv(x, q, out=out)
        ts.append(sw.seconds * 1e3)
    return statistics.median(ts)


def make_sketches(db_path: str, n: int, out: str) -> None:
    """n hand-like sketches of random entries (canvas strokes), saved to ``out`` (.npz)."""
    from sketchfit.database.store import load_database
    from sketchfit.fitting.noise import NoiseConfig, draw_strokes
    from sketchfit.render.frames import CanvasFrame

    db = load_database(db_path)
    rng = np.random.default_rng(0)
    arrays = {}
    for i, e in enumerate(rng.choice(db.num_entries, size=n, replace=False)):
        px = CanvasFrame(scale=1.2, image=db.frame).place(db.entry_pixels(int(e))[0].numpy())
        for k, s in enumerate(draw_strokes(px, rng, NoiseConfig())):
            arrays[f"s{i}_{k}"] = np.asarray(s, dtype=np.float64)
    np.savez(out, n=np.array([n]), **arrays)


def load_sketches(path: str) -> list[list[np.ndarray]]:
    z = np.load(path)
    return [[z[f"s{i}_{k}"] for k in range(7)] for i in range(int(z["n"][0]))]


def role_session(args) -> dict:
    """One backend in this (fresh) process: load, then every sketch stroke by stroke."""
    import torch

    torch.set_num_threads(1)
    from sketchfit.core import skeleton as sk
    from sketchfit.database.store import load_database
    from sketchfit.retrieval import RetrievalSession

    base = rss_mb()
    with Stopwatch() as sw:
        db = load_database(args.db)
    load_s = sw.seconds
    after_load = rss_mb()
    import dataclasses

    if args.keep_pages:  # the pages read stay resident (to see what letting them go costs)
        db = dataclasses.replace(db, release_pages=None)
    if args.no_graph:  # the crowded parts back on their LSH buckets (the same file, side by side)
        db = dataclasses.replace(db, graph=None)
    with Stopwatch() as sw:  # the graphs are read into faiss on first use: here, as the app's warm-up does
        for g in db.graph or ():
            if g is not None:
                g.index()
    graph_s = sw.seconds
    graph_parts = [sk.PART_NAMES[k] for k, g in enumerate(db.graph or ()) if g is not None]
    sketches = load_sketches(args.sketches)
    ms, tops, rss, scored, first = [], [], [], [], []
    for strokes in sketches:
        s = RetrievalSession(db, index=args.role, prune=args.role == "lsh", survivors=args.survivors)
        for part, st in zip(sk.PART_NAMES, strokes):
            with Stopwatch() as sw:
                top = s.add_stroke(st, part)
            ms.append(sw.seconds * 1e3)
            tops.append([c.entry for c in top])
            scored.append(s.rows_scored)
            if part == "trunk":
                q = s.queries[-1].desc
                first.append(q[q.shape[0] // 2].tolist())
        rss.append(rss_mb())
    return {"role": args.role, "entries": db.num_entries, "load_s": load_s, "graph_load_s": graph_s,
            "graph_parts": graph_parts, "rss_base_mb": base,
            "rss_load_mb": after_load, "rss_mb": rss, "ms": ms, "tops": tops, "rows_scored": scored,
            "two_stage": bool(args.role == "lsh" and db.first_stage is not None and args.survivors > 0),
            "first_queries": first}


def role_faiss(args) -> dict:
    """faiss indexes over the trunk's descriptors, queried with each sketch's trunk stroke."""
    import faiss

    from sketchfit.database.store import load_database

    db = load_database(args.db)
    ref = json.loads(Path(args.reference).read_text())
    queries = np.asarray(ref["first_queries"], dtype=np.float32)
    x = np.ascontiguousarray(db.descriptors[:, 0].float().numpy())  # (P, D) the trunk part
    db.release_pages()
    n, d = x.shape
    k = 20
    out = {"entries": n, "dim": d, "rows": []}

    def timed(index, label, build_s, params=""):
        index.search(queries[:1], k)
        ts, found = [], []
        for q in queries:
            with Stopwatch() as sw:
                _, ids = index.search(q[None], k)
            ts.append(sw.seconds * 1e3)
            found.append(ids[0])
        return label, params, build_s, ts, found

    faiss.omp_set_num_threads(1)
    with Stopwatch() as sw:
        flat = faiss.IndexFlatIP(d)
        flat.add(x)
    row = timed(flat, "IndexFlatIP", sw.seconds)
    truth = [set(f.tolist()) for f in row[4]]
    rows = [row]
    faiss.omp_set_num_threads(2)  # builds on both cores, queries on one
    with Stopwatch() as sw:
        hnsw = faiss.IndexHNSWFlat(d, 32, faiss.METRIC_INNER_PRODUCT)
        hnsw.hnsw.efConstruction = 64
        hnsw.add(x)
    build = sw.seconds
    faiss.omp_set_num_threads(1)
    for ef in (16, 32, 64, 128, 256, 512):
        hnsw.hnsw.efSearch = ef
        rows.append(timed(hnsw, "IndexHNSWFlat", build, f"M=32, efConstruction=64, efSearch={ef}"))
    del hnsw
    nlist = 1 << int(round(np.log2(np.sqrt(n))))  # 256 at 100k, 1024 at 1M
    for m in (54, 108):
        faiss.omp_set_num_threads(2)
        with Stopwatch() as sw:
            quantizer = faiss.IndexFlatIP(d)
            ivf = faiss.IndexIVFPQ(quantizer, d, nlist, m, 8, faiss.METRIC_INNER_PRODUCT)
            ivf.train(x[np.linspace(0, n - 1, min(n, 64 * nlist)).astype(np.int64)])
            ivf.add(x)
        build = sw.seconds
        faiss.omp_set_num_threads(1)
        for nprobe in (8, 32, 128):
            ivf.nprobe = nprobe
            rows.append(timed(ivf, "IndexIVFPQ", build, f"nlist={nlist}, m={m}, 8 bits, nprobe={nprobe}"))
        refine = faiss.IndexRefineFlat(ivf, faiss.swig_ptr(x))
        for nprobe, kf in ((32, 4), (32, 16), (128, 16)):
            ivf.nprobe = nprobe
            refine.k_factor = kf
            rows.append(timed(refine, "IndexIVFPQ + IndexRefineFlat", build,
                              f"nlist={nlist}, m={m}, nprobe={nprobe}, k_factor={kf}"))
        del refine, ivf
    for label, params, build_s, ts, found in rows:
        rec = float(np.mean([len(truth[i] & set(f.tolist())) / k for i, f in enumerate(found)]))
        out["rows"].append({"index": label, "params": params, "build_s": build_s, "median_ms": statistics.median(ts),
                            "p95_ms": float(np.percentile(ts, 95)), "recall": rec})
    return out


def run_role(role: str, args, extra: list[str]) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        out = fh.name
    cmd = [sys.executable, __file__, "--role", role, "--db", args.db, "--sketches", args.sketches,
           "--survivors", str(args.survivors), "--role-out", out, *extra]
    if args.keep_pages:
        cmd.append("--keep-pages")
    subprocess.run(cmd, check=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    try:
        return json.loads(Path(out).read_text())
    finally:
        os.unlink(out)


def recall(tops: list[list[int]], ref: list[list[int]]) -> list[float]:
    return [len(set(a) & set(b)) / len(b) for a, b in zip(tops, ref)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", required=True)
    ap.add_argument("--queries", type=int, default=20, help="sketches (7 strokes each)")
    ap.add_argument("--survivors", type=int, default=256)
    ap.add_argument("--faiss", action="store_true", help="also the faiss table (item 4)")
    ap.add_argument("--json", help="write every number measured here")
    ap.add_argument("--keep-pages", action="store_true", help="do not let the mapped pages go after each stroke")
    ap.add_argument("--skip-exact", help="a --json of an earlier run on the same database and sketches: "
                    "its exact reference instead of running it again")
    ap.add_argument("--no-graph", action="store_true", help="also the LSH session without the file's graph indexes "
                    "(crowded parts on their buckets), side by side")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--sketches", help=argparse.SUPPRESS)
    ap.add_argument("--reference", help=argparse.SUPPRESS)
    ap.add_argument("--role-out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        result = role_faiss(args) if args.role == "faiss" else role_session(args)
        Path(args.role_out).write_text(json.dumps(result))
        return
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        args.sketches = str(Path(tmp) / "sketches.npz")
        make_sketches(args.db, args.queries, args.sketches)
        load_avg = os.getloadavg()
        scan = [raw_scan_ms()]
        if args.skip_exact:
            exact = json.loads(Path(args.skip_exact).read_text())["exact"]
            assert len(exact["tops"]) == 7 * args.queries, "the earlier run had other sketches"
        else:
            exact = run_role("exact", args, [])
        scan.append(raw_scan_ms())
        lsh = run_role("lsh", args, [])
        scan.append(raw_scan_ms())
        plain = None
        if args.no_graph:
            plain = run_role("lsh", args, ["--no-graph"])
            scan.append(raw_scan_ms())
        fa = None
        if args.faiss:
            ref_file = Path(tmp) / "ref.json"
            ref_file.write_text(json.dumps(exact))
            fa = run_role("faiss", args, ["--reference", str(ref_file)])
    size_gb = Path(args.db).stat().st_size / 1e9
    ref_scan = statistics.median(scan)
    rec = recall(lsh["tops"], exact["tops"])
    n = lsh["entries"]
    print(f"database {args.db}: {n:,} entries, {size_gb:.2f} GB; {args.queries} sketches x 7 strokes; "
          f"load average before: {load_avg[0]:.2f}; stage isolated: the retrieval session's search\n")
    print("raw float32 scan of 100,000 x 540 (X @ q, median of 20; before, between and after): "
          + ", ".join(f"{s:.1f}" for s in scan) + f" ms -> yardstick {ref_scan:.1f} ms\n")
    print("| per stroke | median ms | p95 ms | max ms | median / scan | max / scan | recall@20 vs exact "
          "| part rows scored | load s | RSS MB after load | RSS MB after all sketches |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    label = "lsh" + (", two stages" if lsh["two_stage"] else "")
    if lsh.get("graph_parts"):
        label += f", graph index for {', '.join(lsh['graph_parts'])} (read in {lsh['graph_load_s']:.2f} s)"
    backends = [("exact (brute force)", exact), (label, lsh)]
    if plain is not None:
        backends.append(("lsh, two stages, no graph index (every part on its buckets)", plain))
    for name, r in backends:
        rc = recall(r["tops"], exact["tops"])
        print(f"| {name} | {statistics.median(r['ms']):.1f} | {np.percentile(r['ms'], 95):.1f} | {max(r['ms']):.1f} "
              f"| {statistics.median(r['ms']) / ref_scan:.2f} | {max(r['ms']) / ref_scan:.2f} | {np.mean(rc):.3f} "
              f"| {np.mean(r['rows_scored']) / n:.2%} | {r['load_s']:.2f} | {r['rss_load_mb']:.0f} "
              f"| {max(r['rss_mb']):.0f} |")
    print("\nRSS is the whole process (its imports alone: "
          f"{lsh['rss_base_mb']:.0f} MB); by stroke (1 = trunk ... 7 = leg_r), median ms and recall@20:\n")
    print("| backend | " + " | ".join(str(i + 1) for i in range(7)) + " |")
    print("|---|" + "---:|" * 7)
    for name, r in [("exact", exact), ("lsh", lsh)] + ([("lsh, no graph", plain)] if plain is not None else []):
        per = np.median(np.array(r["ms"]).reshape(-1, 7), axis=0)
        rc = np.array(recall(r["tops"], exact["tops"])).reshape(-1, 7).mean(0)
        print(f"| {name} | " + " | ".join(f"{m:.1f}, {x:.2f}" for m, x in zip(per, rc)) + " |")
    report = {"db": args.db, "entries": n, "file_gb": size_gb, "scan_ms": scan, "load_avg": load_avg,
              "survivors": args.survivors, "keep_pages": args.keep_pages, "exact": exact,
              "lsh": {k: v for k, v in lsh.items() if k != "first_queries"}, "recall": rec}
    if plain is not None:
        report["lsh_no_graph"] = {k: v for k, v in plain.items() if k != "first_queries"}
    if fa is not None:
        first = np.array(lsh["ms"]).reshape(-1, 7)[:, 0]
        first_rec = np.array(rec).reshape(-1, 7)[:, 0]
        print(f"\nfaiss on the trunk's {fa['entries']:,} x {fa['dim']} float32 vectors, one thread, "
              f"{args.queries} queries (recall@20 against IndexFlatIP):\n")
        print("| index | settings | build s | median ms | p95 ms | recall@20 |")
        print("|---|---|---:|---:|---:|---:|")
        for r in fa["rows"]:
            print(f"| {r['index']} | {r['params']} | {r['build_s']:.1f} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} "
                  f"| {r['recall']:.3f} |")
        print(f"| sketchfit first stroke (lsh{', two stages' if lsh['two_stage'] else ''}) | every entry at its own "
              f"scale | - | {statistics.median(first):.2f} | {np.percentile(first, 95):.2f} | "
              f"{first_rec.mean():.3f} (vs the exact session) |")
        report["faiss"] = fa
    if args.json:
        Path(args.json).write_text(json.dumps(report))


if __name__ == "__main__":
    main()
