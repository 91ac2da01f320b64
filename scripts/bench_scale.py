"""Retrieval at scale: the scan and LSH sessions against the exact session, and faiss side by
side (issues 15 and 26).

    python scripts/bench_scale.py --db DB.npz [--queries 20] [--seed 0] [--index scan,lsh]
                                  [--survivors N] [--candidates N] [--prefix-dims 32]
                                  [--faiss] [--json OUT.json]

Every measurement runs in its own fresh process, one torch thread each, one after another:

* ``exact``: the exact session (brute force, no pruning) on every sketch: the reference
  top 20 after each stroke;
* each backend of ``--index``: load the database (time, resident memory), then the session
  on the same sketches: ``scan`` (every entry's first-stage prefix scanned, the best re-scored:
  :mod:`sketchfit.retrieval.cascade`), ``lsh`` (two stages when the database has a first
  stage): time per stroke (descriptor, search, top 20), resident memory after every sketch,
  recall@20 against ``exact``, plain and with ties counted (:func:`tie_recall`: entries within
  float16's resolution of the exact 20th are interchangeable);
* the yardstick, in this process before, between and after: one raw float32 scan of
  100,000 x 540 values (``X @ q``, X resident), the median of 20; and beside the strokes, in
  each backend's process, 5 times after every sketch (this machine's memory bandwidth moves
  by 2x within minutes: the ratios beside the strokes compare like with like);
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

    x = torch.full((100_000, 540), 0.5)
    q = torch.randn(540)
    out = torch.empty(100_000)
    torch.mv(x, q, out=out)
    ts = []
    for _ in range(repeats):
        with Stopwatch() as sw:
            torch.mv(x, q, out=out)
        ts.append(sw.seconds * 1e3)
    return statistics.median(ts)


def make_sketches(db_path: str, n: int, out: str, seed: int = 0) -> None:
    """n hand-like sketches of random entries (canvas strokes), saved to ``out`` (.npz); seed 0
    is the reported set, others are for tuning (``--seed 1``: the development set)."""
    from sketchfit.database.store import load_database
    from sketchfit.fitting.noise import NoiseConfig, draw_strokes
    from sketchfit.render.frames import CanvasFrame

    db = load_database(db_path)
    rng = np.random.default_rng(seed)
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
    from sketchfit.retrieval.session import warm_up as warm_retrieval

    base = rss_mb()
    with Stopwatch() as sw:
        db = load_database(args.db)
    load_s = sw.seconds
    after_load = rss_mb()
    import dataclasses

    if args.keep_pages:  # the pages read stay resident (to see what letting them go costs)
        db = dataclasses.replace(db, release_pages=None)
    if args.no_graph or args.role != "lsh":  # the crowded parts back on their LSH buckets (the same file, side
        db = dataclasses.replace(db, graph=None)  # by side); only LSH sessions use graphs
    with Stopwatch() as sw:  # the graphs are read into faiss on first use: here, as the app's warm-up does
        for g in db.graph or ():
            if g is not None:
                g.index()
    graph_s = sw.seconds
    graph_parts = [sk.PART_NAMES[k] for k, g in enumerate(db.graph or ()) if g is not None]
    # the scan's prefix rows cut and one made-up stroke ranked before the timed ones, as the app's warm-up does
    prefix_s = warm_retrieval(db, args.prefix_dims) if args.role == "scan" else 0.0
    sketches = load_sketches(args.sketches)
    ms, tops, scores, rss, scored, first, beside = [], [], [], [], [], [], []
    for strokes in sketches:
        s = RetrievalSession(db, index=args.role, prune=args.role != "exact", survivors=args.survivors,
                             candidates=args.candidates, prefix_dims=args.prefix_dims)
        for part, st in zip(sk.PART_NAMES, strokes):
            with Stopwatch() as sw:
                top = s.add_stroke(st, part)
            ms.append(sw.seconds * 1e3)
            tops.append([c.entry for c in top])
            scores.append([c.score for c in top])
            scored.append(s.rows_scored)
            if part == "trunk":
                q = s.queries[-1].desc
                first.append(q[q.shape[0] // 2].tolist())
        rss.append(rss_mb())
        if args.role != "exact":  # the yardstick beside the strokes: this process, after every sketch
            beside.append(raw_scan_ms(5))
    return {"role": args.role, "scan_beside_ms": beside, "entries": db.num_entries, "load_s": load_s,
            "graph_load_s": graph_s,
            "graph_parts": graph_parts, "rss_base_mb": base, "prefix_s": prefix_s,
            "rss_load_mb": after_load, "rss_mb": rss, "ms": ms, "tops": tops, "scores": scores, "rows_scored": scored,
            "two_stage": bool(s.two_stage), "survivors": s.survivors, "candidates": s.candidates,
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
           "--prefix-dims", str(args.prefix_dims), "--role-out", out, *extra]
    for flag, v in (("--survivors", args.survivors), ("--candidates", args.candidates)):
        if v is not None:
            cmd += [flag, str(v)]
    if args.keep_pages:
        cmd.append("--keep-pages")
    subprocess.run(cmd, check=True, env=dict(os.environ, OMP_NUM_THREADS="1"))
    try:
        return json.loads(Path(out).read_text())
    finally:
        os.unlink(out)


def recall(tops: list[list[int]], ref: list[list[int]]) -> list[float]:
    return [len(set(a) & set(b)) / len(b) for a, b in zip(tops, ref)]


#: float16's unit roundoff: a stored descriptor value is off by up to this share of itself
FLOAT16_ROUNDOFF = 2.0 ** -11


def tie_recall(scores: list[list[float]], ref_scores: list[list[float]]) -> list[float]:
    """recall@20 that counts ties: the share of the exact top 20's places held by entries whose
    exact D is within the database's own resolution of the exact 20th. A correlation of
    float16 unit descriptors is off by up to ``FLOAT16_ROUNDOFF`` (the sum of ``|x_i q_i|`` is at
    most 1), so D, a sum of weighted correlations, is off by up to that times the weights drawn
    (stroke i of 7 equal weights: ``i / 7``); entries closer than that are not told apart by the
    data, and which of them come back is arbitrary (ann-benchmarks' "epsilon recall", with the
    epsilon the data's rounding instead of 1 %). Per stroke, in the order of the lists."""
    out = []
    for i, (got, ref) in enumerate(zip(scores, ref_scores)):
        tol = FLOAT16_ROUNDOFF * ((i % 7) + 1) / 7
        kth = ref[-1]
        out.append(min(len(ref), sum(1 for v in got if v >= kth - tol)) / len(ref))
    return out


def backend_label(r: dict) -> str:
    if r["role"] == "scan":
        return (f"scan (prefix {r['prefix_dims']} dims, {r['candidates']} candidates, {r['survivors']} survivors; "
                f"warm-up {r['prefix_s']:.2f} s)")
    label = "lsh" + (", two stages" if r["two_stage"] else "")
    if r.get("graph_parts"):
        label += f", graph index for {', '.join(r['graph_parts'])} (read in {r['graph_load_s']:.2f} s)"
    return label


def print_tables(n: int, exact: dict, backends: list[tuple[str, dict]], ref_scan: float) -> None:
    print("| per stroke | median ms | p95 ms | max ms | median / scan | max / scan | recall@20 vs exact "
          "| recall@20, ties counted | first stroke: recall, ties counted | part rows scored | load s "
          "| RSS MB after load | RSS MB after all sketches |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, r in backends:
        rc = np.array(recall(r["tops"], exact["tops"]))
        tc = np.array(tie_recall(r["scores"], exact["scores"]))
        print(f"| {name} | {statistics.median(r['ms']):.1f} | {np.percentile(r['ms'], 95):.1f} | {max(r['ms']):.1f} "
              f"| {statistics.median(r['ms']) / ref_scan:.2f} | {max(r['ms']) / ref_scan:.2f} | {rc.mean():.3f} "
              f"| {tc.mean():.3f} | {rc[0::7].mean():.3f}, {tc[0::7].mean():.3f} "
              f"| {np.mean(r['rows_scored']) / n:.2%} | {r['load_s']:.2f} | {r['rss_load_mb']:.0f} "
              f"| {max(r['rss_mb']):.0f} |")
    print("\nThe yardstick beside the strokes (the same scan, 5 times after every sketch in the backend's own "
          "process: the machine as the strokes had it):\n")
    print("| per stroke | yardstick median ms (min-max) | median / scan beside | max / scan beside |")
    print("|---|---:|---:|---:|")
    for name, r in backends:
        if r.get("scan_beside_ms"):
            b = r["scan_beside_ms"]
            ref = statistics.median(b)
            print(f"| {name.split(' (')[0]} | {ref:.1f} ({min(b):.1f}-{max(b):.1f}) | "
                  f"{statistics.median(r['ms']) / ref:.2f} | {max(r['ms']) / ref:.2f} |")
    print(f"\nRSS is the whole process (its imports alone: {backends[-1][1]['rss_base_mb']:.0f} MB); by stroke "
          "(1 = trunk ... 7 = leg_r), median ms, recall@20 and recall@20 with ties counted:\n")
    print("| backend | " + " | ".join(str(i + 1) for i in range(7)) + " |")
    print("|---|" + "---:|" * 7)
    for name, r in backends:
        per = np.median(np.array(r["ms"]).reshape(-1, 7), axis=0)
        rc = np.array(recall(r["tops"], exact["tops"])).reshape(-1, 7).mean(0)
        tc = np.array(tie_recall(r["scores"], exact["scores"])).reshape(-1, 7).mean(0)
        print(f"| {name.split(' (')[0]} | " + " | ".join(f"{m:.1f}, {x:.2f}, {t:.2f}" for m, x, t in zip(per, rc, tc))
              + " |")


def print_faiss(fa: dict, args, r: dict, exact: dict) -> None:
    first = np.array(r["ms"]).reshape(-1, 7)[:, 0]
    first_rec = np.array(recall(r["tops"], exact["tops"])).reshape(-1, 7)[:, 0]
    first_tie = np.array(tie_recall(r["scores"], exact["scores"])).reshape(-1, 7)[:, 0]
    print(f"\nfaiss on the trunk's {fa['entries']:,} x {fa['dim']} float32 vectors, one thread, "
          f"{args.queries} queries (recall@20 against IndexFlatIP):\n")
    print("| index | settings | build s | median ms | p95 ms | recall@20 |")
    print("|---|---|---:|---:|---:|---:|")
    for row in fa["rows"]:
        print(f"| {row['index']} | {row['params']} | {row['build_s']:.1f} | {row['median_ms']:.2f} "
              f"| {row['p95_ms']:.2f} | {row['recall']:.3f} |")
    print(f"| sketchfit first stroke ({backend_label(r).split(' (')[0]}) | every entry at its own scale | - "
          f"| {statistics.median(first):.2f} | {np.percentile(first, 95):.2f} | {first_rec.mean():.3f} "
          f"({first_tie.mean():.3f} with ties counted; vs the exact session) |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", required=True)
    ap.add_argument("--queries", type=int, default=20, help="sketches (7 strokes each)")
    ap.add_argument("--seed", type=int, default=0, help="the sketches' seed: 0 reports, 1 is the development set")
    ap.add_argument("--index", default="scan,lsh", help="the backends measured, side by side (scan, lsh)")
    ap.add_argument("--survivors", type=int, default=None,
                    help="entries re-scored exactly (default: the session's, by backend and size)")
    ap.add_argument("--candidates", type=int, default=None,
                    help="scan: entries scored on the whole first stage (default: the session's, by size)")
    ap.add_argument("--prefix-dims", type=int, default=32, help="scan: first-stage coefficients scanned")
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
        result.setdefault("survivors", args.survivors)
        result.setdefault("candidates", args.candidates)
        result["prefix_dims"] = args.prefix_dims
        Path(args.role_out).write_text(json.dumps(result))
        return
    import torch

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        args.sketches = str(Path(tmp) / "sketches.npz")
        make_sketches(args.db, args.queries, args.sketches, args.seed)
        load_avg = os.getloadavg()
        scan = [raw_scan_ms()]
        if args.skip_exact:
            exact = json.loads(Path(args.skip_exact).read_text())["exact"]
            assert len(exact["tops"]) == 7 * args.queries, "the earlier run had other sketches"
        else:
            exact = run_role("exact", args, [])
        scan.append(raw_scan_ms())
        runs = []
        for index in args.index.split(","):
            runs.append(run_role(index, args, []))
            scan.append(raw_scan_ms())
            if index == "lsh" and args.no_graph:
                runs.append(dict(run_role("lsh", args, ["--no-graph"]), no_graph=True))
                scan.append(raw_scan_ms())
        fa = None
        if args.faiss:
            ref_file = Path(tmp) / "ref.json"
            ref_file.write_text(json.dumps(exact))
            fa = run_role("faiss", args, ["--reference", str(ref_file)])
    size_gb = Path(args.db).stat().st_size / 1e9
    ref_scan = statistics.median(scan)
    n = exact["entries"]
    print(f"database {args.db}: {n:,} entries, {size_gb:.2f} GB; {args.queries} sketches x 7 strokes (seed "
          f"{args.seed}); load average before: {load_avg[0]:.2f}; stage isolated: the retrieval session's search\n")
    print("raw float32 scan of 100,000 x 540 (X @ q, median of 20; before, between and after): "
          + ", ".join(f"{s:.1f}" for s in scan) + f" ms -> yardstick {ref_scan:.1f} ms\n")
    backends = [("exact (brute force)", exact)] + [
        (backend_label(r) + (", no graph index (every part on its buckets)" if r.get("no_graph") else ""), r)
        for r in runs]
    print_tables(n, exact, backends, ref_scan)
    report = {"db": args.db, "entries": n, "file_gb": size_gb, "scan_ms": scan, "load_avg": load_avg,
              "seed": args.seed, "keep_pages": args.keep_pages, "exact": exact,
              "runs": [{k: v for k, v in r.items() if k != "first_queries"} for r in runs]}
    if fa is not None:
        print_faiss(fa, args, runs[0], exact)
        report["faiss"] = fa
    if args.json:
        Path(args.json).write_text(json.dumps(report))


if __name__ == "__main__":
    main()
