"""Nearest-neighbour search speed on this CPU: exact, tuned p-stable LSH, the paper's LSH, faiss.

    python scripts/bench_lsh.py [--n 100000] [--dim 540] [--clusters 2000] [--spread 0.5]
                                [--noise 0.3] [--recall 0.9] [--threads N]

Database: ``--n`` clustered unit vectors (float32): random Gaussian centres, each
member ``normalize(centre + spread * noise)``, so a member correlates about
``1 / (1 + spread^2)`` with its cluster mates. Queries: held-out noisy copies of
members (:func:`sketchfit.lab.tune.noisy_queries`, correlation about
``1 / sqrt(1 + noise^2)`` with the original). LSH is tuned by :func:`sketchfit.lab.tune.tune_lsh`
on its own (different) noisy queries for recall@20 >= ``--recall``.

Per method: the median time of 50 single-query searches (k = 20, after a warm-up),
the time per query of one batched call on 1,000 queries, mean candidates, recall@20
against :class:`sketchfit.lab.exact.ExactIndex` on those 1,000 queries, and the speed-ups
over exact search. faiss ``IndexFlatIP`` (exact, brute force) is added when ``faiss``
imports (``pip install faiss-cpu``; sketchfit does not depend on it). Prints a
markdown table. Takes about a minute.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

import numpy as np
import torch
from common import timed

from sketchfit.descriptor.arp import normalize
from sketchfit.lab.exact import ExactIndex, recall
from sketchfit.lab.lsh import LSHIndex
from sketchfit.lab.tune import noisy_queries, tune_lsh

K = 20


def clustered(n: int, dim: int, clusters: int, spread: float, seed: int = 0) -> torch.Tensor:
    gen = torch.Generator().manual_seed(seed)
    centres = torch.randn(clusters, dim, generator=gen)
    member = torch.randint(0, clusters, (n,), generator=gen)
    return normalize(centres[member] + spread * torch.randn(n, dim, generator=gen))


def time_single(fn: Callable[[torch.Tensor], object], queries: torch.Tensor, repeats: int = 50) -> float:
    """Median seconds of ``fn`` on one query at a time."""
    for i in range(5):
        fn(queries[i:i + 1])
    times = []
    for i in range(repeats):
        q = queries[i:i + 1]
        times.append(timed(fn, q)[1])
    return statistics.median(times)


def time_batch(fn: Callable[[torch.Tensor], object], queries: torch.Tensor) -> float:
    """Seconds per query of one call on all queries (best of 2)."""
    best = float("inf")
    for _ in range(2):
        best = min(best, timed(fn, queries)[1])
    return best / queries.shape[0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--dim", type=int, default=540)
    ap.add_argument("--clusters", type=int, default=2000)
    ap.add_argument("--spread", type=float, default=0.5)
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--recall", type=float, default=0.9)
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--threads", type=int, default=None, help="torch (and faiss) threads; default torch's")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()

    v = clustered(args.n, args.dim, args.clusters, args.spread)
    queries, _ = noisy_queries(v, args.queries, args.noise, torch.Generator().manual_seed(99))
    exact = ExactIndex(v)
    truth = exact.search(queries, K)[1]

    tuning, tune_s = timed(tune_lsh, v, target_recall=args.recall, k_nn=K, noise=args.noise)
    lsh, build_s = timed(LSHIndex, v, **tuning.index_kwargs())
    paper = LSHIndex(v, k=2, L=6, U=4.0)

    rows = []

    def add(name: str, params: str, search: Callable[[torch.Tensor], tuple], cands: float | None) -> None:
        found = torch.as_tensor(search(queries)[1]).long()
        rows.append((name, params, time_single(search, queries), time_batch(search, queries), cands,
                     recall(found, truth)))

    add("exact (torch, chunked matmul)", "", lambda q: exact.search(q, K), float(args.n))
    add("LSH tuned", f"k={tuning.k} L={tuning.L} U={tuning.U:.3g} probes={tuning.probes}",
        lambda q: lsh.search(q, K), float(np.mean([c.numel() for c in lsh.candidates(queries)])))
    add("LSH, the paper's parameters", "k=2 L=6 U=4", lambda q: paper.search(q, K),
        float(np.mean([c.numel() for c in paper.candidates(queries[:100])])))
    try:
        import faiss
    except ImportError:
        faiss = None
    if faiss is not None:
        faiss.omp_set_num_threads(threads)
        flat = faiss.IndexFlatIP(args.dim)
        flat.add(np.ascontiguousarray(v.numpy()))
        add("faiss IndexFlatIP", f"faiss {faiss.__version__}",
            lambda q: flat.search(np.ascontiguousarray(q.numpy()), K), float(args.n))

    base_single, base_batch = rows[0][2], rows[0][3]
    print(f"database: {args.n:,} x {args.dim} float32 unit vectors, {args.clusters} clusters, spread "
          f"{args.spread}; {args.queries} held-out queries (noise {args.noise}); k = {K}; "
          f"torch {torch.__version__}, {threads} threads")
    print(f"tuning (target recall {args.recall}): {tune_s:.1f} s, {tuning.configs_tried} (U, k, probes) "
          f"configurations; on its own queries recall {tuning.recall:.3f}, {tuning.mean_candidates:.0f} "
          f"candidates; index build {build_s:.2f} s")
    print()
    print("| method | params | ms/query (1 query, median of 50) | ms/query (batch of "
          f"{args.queries}) | mean candidates | recall@{K} | speed-up (1 query) | speed-up (batch) |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for name, params, single, batch, cands, rec in rows:
        c = f"{cands:,.0f} ({cands / args.n:.1%})" if cands is not None else "-"
        print(f"| {name} | {params} | {single * 1e3:.3f} | {batch * 1e3:.3f} | {c} | {rec:.3f} | "
              f"{base_single / single:.1f}x | {base_batch / batch:.1f}x |")


if __name__ == "__main__":
    main()
