"""The LSH session's trade-off on a database: recall@20 against the exact session, and
the share of entries let in, for a grid of (k, U, L).

    python scripts/tune_session_lsh.py [--db FILE] [--sketches 40] [--grid 12:2.0:16,14:2.0:16,...]
                                       [--target 0.95]

The retrieval session in LSH mode (:class:`sketchfit.retrieval.RetrievalSession`,
``index="lsh"``) lets an entry compete once some stroke's part index puts it in a bucket
with that stroke; among those, the top 20 are exact (threshold pruning is lossless). So
after stroke n its recall is that of the exact top 20 within the union of the buckets of
strokes 1..n, which this script measures without building an index per setting: hand-like
sketches of random entries (``sketchfit.fitting.noise`` default noise, random place and size) are
run through an exact session once (top 20 after every stroke, each stroke's descriptors
at the session's radii), then for every (k, U, L) the bucket-mates are found with the
hash functions of :class:`sketchfit.database.lsh.RangeLSHIndex` (the same draws: seed + part,
first k functions of the first L tables). Prints markdown: recall and the share of
entries in the pool after each stroke, and the setting with the fewest entries let in
(mean over strokes) whose recall reaches ``--target`` after every stroke, as the
``lsh:`` block of a build config. This isolates the LSH session's candidate pool (the
product's ``Fitter`` uses the exact session; LSH serves the large databases and the UI's hints).
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from common import place

from sketchfit.core import skeleton as sk
from sketchfit.database.lsh import bucket_keys, draw_functions, hash_pairs, project_codes
from sketchfit.database.store import default_database, load_database
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.retrieval import RetrievalSession


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--db", default=None, help="database file (default: the default database)")
    ap.add_argument("--sketches", type=int, default=40)
    ap.add_argument("--grid", default="10:2.0:16,12:2.0:16,14:2.0:16,16:2.5:16,12:1.4:32,8:1.4:16",
                    help="comma-separated k:U:L settings")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lsh-seed", type=int, default=0, help="the build's lsh.seed")
    ap.add_argument("--target", type=float, default=0.95, help="recall@20 to reach after every stroke")
    args = ap.parse_args()
    torch.set_num_threads(1)
    db = load_database(args.db) if args.db else default_database()
    grid = [(int(k), float(u), int(n)) for k, u, n in (g.split(":") for g in args.grid.split(","))]
    p, dim = db.num_entries, db.descriptors.shape[-1]
    rng = np.random.default_rng(args.seed)

    runs = []  # per sketch: (query per stroke (G + 1, D), (start, stop, radius) runs, exact top 20 per stroke)
    for e in rng.choice(p, size=args.sketches, replace=False):
        px = place(db, db.entry_pixels(int(e))[0].numpy(), rng)
        s = RetrievalSession(db, index="exact")
        tops = [{c.entry for c in s.add_stroke(st, part)} for part, st in zip(sk.PART_NAMES, draw_strokes(px, rng, NoiseConfig()))]
        runs.append(([q.desc.clone() for q in s.queries], list(s.grid.near_runs), tops))

    k_max = max(k for k, _, _ in grid)
    l_max = max(n for _, _, n in grid)
    funcs = [draw_functions(dim, k_max, l_max, args.lsh_seed + part) for part in range(sk.NUM_PARTS)]
    proj = [db.descriptors[:, part].float() @ funcs[part][0].float().reshape(l_max * k_max, dim).T
            for part in range(sk.NUM_PARTS)]  # (P, Lmax kmax) each

    def keys(x_proj: torch.Tensor, part: int, k: int, U: float, n_t: int) -> torch.Tensor:
        g, r, a = funcs[part]
        sel = x_proj.reshape(-1, l_max, k_max)[:, :n_t, :k].reshape(x_proj.shape[0], -1)
        off = (U * r[:n_t, :k]).float().reshape(-1)
        codes = project_codes(sel, off, U, (n_t, k))[0]
        return bucket_keys(hash_pairs(codes, a[:n_t, :k]))  # (N, n_t)

    print(f"database: {p:,} entries; {args.sketches} sketches; recall@20 against the exact session "
          "and the share of entries let in, after strokes 1..7; stage isolated: the LSH session's candidate pool\n")
    print("| k | U | L | " + " | ".join(f"stroke {i + 1}" for i in range(sk.NUM_PARTS)) + " | mean recall |")
    print("|---:|---:|---:|" + "---|" * sk.NUM_PARTS + "---:|")
    best = None
    for k, U, n_t in grid:
        ent = [keys(proj[part], part, k, U, n_t) for part in range(sk.NUM_PARTS)]
        rec, frac = np.zeros(sk.NUM_PARTS), np.zeros(sk.NUM_PARTS)
        for queries, bounds, tops in runs:
            pool = torch.zeros(p, dtype=torch.bool)
            for part in range(sk.NUM_PARTS):
                g_, _, _ = funcs[part]
                qp = queries[part] @ g_.float().reshape(l_max * k_max, dim).T
                qk = keys(qp, part, k, U, n_t)  # (G, n_t)
                for a, b, g in bounds:  # rows [a, b) are asked for with the stroke at grid radius g
                    pool[a:b] |= (ent[part][a:b] == qk[g]).any(1)
                rec[part] += len(tops[part] & set(pool.nonzero().squeeze(1).tolist())) / len(tops[part])
                frac[part] += float(pool.float().mean())
        rec, frac = rec / len(runs), frac / len(runs)
        cells = " | ".join(f"{r:.3f} ({f:.1%})" for r, f in zip(rec, frac))
        print(f"| {k} | {U:g} | {n_t} | {cells} | {rec.mean():.3f} |", flush=True)
        if rec.min() >= args.target and (best is None or frac.mean() < best[0]):
            best = (frac.mean(), k, U, n_t)
    if best is None:
        print(f"\nno setting reaches recall {args.target} after every stroke: widen the grid (smaller k, larger U or L)")
    else:
        print(f"\nfewest candidates at recall >= {args.target} after every stroke ({best[0]:.1%} of the entries "
              f"on average):\n\n    lsh: {{enabled: true, k: {best[1]}, U: {best[2]:g}, L: {best[3]}}}")
    print("\nThe LSH session's top 20 are the pool's best by exact score, so its recall@20 is the share "
          "of the exact top 20 inside the pool.")


if __name__ == "__main__":
    main()
