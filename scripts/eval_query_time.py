"""The paper's Table 2 on our data: query time per stroke, fixed order vs free hand, exact vs LSH, per category.

    python scripts/eval_query_time.py [--db FILE] [--per-category 20] [--seed 0]

``--db``: a database file (default: the default database, built into the cache on first
use). The LSH columns need a database built with ``lsh: {enabled: true}``; they are left
out otherwise. For each category, ``--per-category`` random entries of it are drawn as
hand-like sketches (``sketchfit.fitting.noise``, default noise, random place and size on the
720 px canvas) and fed to one session per mode: fixed order (the paper's), and free hand
(the same strokes in a random order, parts left to the session to infer). A query is one
``add_stroke`` call, descriptor to top 20 included.

Columns: median and 95th-percentile milliseconds per stroke: exact (brute force, every
entry scored: the default), exact with pruning (``prune=True``: the same results), free
hand (exact), LSH; LSH recall@20 against the
exact session after each stroke (mean over strokes); the share of part rows LSH scored;
free-hand part accuracy (a stroke's inferred part is its own or its mirror twin: a
mirrored pose seen from behind draws the same image) and its top-1 agreement with the
fixed-order session's top-1 pose. Prints markdown.

This isolates the retrieval session's per-stroke query (the paper's Table 2 measures it):
the product's ``Fitter.retrieve`` runs the exact session once per stroke and re-ranks once
at the end (``scripts/eval_rerank.py`` times that: a few ms).
"""

from __future__ import annotations

import argparse

import numpy as np
from common import Stopwatch, place

from sketchfit.core import skeleton as sk
from sketchfit.database.store import default_database, load_database
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.retrieval import RetrievalSession


def timed(session: RetrievalSession, strokes, order, named: bool, out: list[float]):
    tops = []
    for k in order:
        with Stopwatch() as sw:
            tops.append(session.add_stroke(strokes[k], sk.PART_NAMES[k] if named else None))
        out.append(sw.seconds * 1e3)
    return tops


def mirror_name(name: str) -> str:
    return sk.PART_NAMES[sk.PART_MIRROR[sk.PART_NAMES.index(name)]]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None)
    ap.add_argument("--per-category", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    args = ap.parse_args()
    import torch

    torch.set_num_threads(args.threads)
    db = load_database(args.db) if args.db else default_database()
    has_lsh = db.lsh is not None
    rng = np.random.default_rng(args.seed)
    cats = db.entry_category().numpy()
    print(f"database: {db.num_entries:,} entries, {db.num_poses:,} poses, LSH: {'yes' if has_lsh else 'no'}; "
          f"stage isolated: the retrieval session's per-stroke query (no re-ranking, no refinement)\n")
    head = ["category", "sketches", "fixed exact ms (p95)", "fixed exact, pruned ms (p95)", "free exact ms (p95)"]
    if has_lsh:
        head += ["fixed LSH ms (p95)", "free LSH ms (p95)", "LSH recall@20", "LSH scored"]
    head += ["free: parts right", "free: same top-1 pose"]
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    rows = []
    names = list(db.categories) + ["all"]
    for ci, name in enumerate(names):
        pool = np.arange(db.num_entries) if name == "all" else np.flatnonzero(cats == ci)
        if name == "all":
            r = {k: sum((x[k] for x in rows), []) for k in rows[0]}
        else:
            r = {"fb": [], "fe": [], "xe": [], "fl": [], "xl": [], "rec": [], "frac": [], "parts": [], "same": []}
            for e in rng.choice(pool, size=min(args.per_category, pool.size), replace=False):
                px = place(db, db.entry_pixels(int(e))[0].numpy(), rng)
                strokes = draw_strokes(px, rng, NoiseConfig())
                fixed_order, free_order = list(range(sk.NUM_PARTS)), list(rng.permutation(sk.NUM_PARTS))
                timed(RetrievalSession(db, index="exact", prune=False), strokes, fixed_order, True, r["fb"])
                ex = RetrievalSession(db, index="exact", prune=True)
                tops_e = timed(ex, strokes, fixed_order, True, r["fe"])
                fr = RetrievalSession(db, index="exact", order="free")
                tops_f = timed(fr, strokes, free_order, False, r["xe"])
                r["parts"] += [got in (sk.PART_NAMES[k], mirror_name(sk.PART_NAMES[k]))
                               for k, got in zip(free_order, fr.parts)]
                r["same"].append(tops_f[-1][0].pose_id == tops_e[-1][0].pose_id)
                if has_lsh:
                    ls = RetrievalSession(db, index="lsh")
                    for k in fixed_order:
                        with Stopwatch() as sw:
                            top = ls.add_stroke(strokes[k], sk.PART_NAMES[k])
                        r["fl"].append(sw.seconds * 1e3)
                        r["rec"].append(len({c.entry for c in top} & {c.entry for c in tops_e[k]}) / len(tops_e[k]))
                        r["frac"].append(ls.rows_scored / db.num_entries)
                    timed(RetrievalSession(db, index="lsh", order="free"), strokes, free_order, False, r["xl"])
            rows.append(r)

        def ms(v):
            return f"{np.median(v):.1f} ({np.percentile(v, 95):.1f})"

        cells = [name, str(len(r["same"])), ms(r["fb"]), ms(r["fe"]), ms(r["xe"])]
        if has_lsh:
            cells += [ms(r["fl"]), ms(r["xl"]), f"{np.mean(r['rec']):.3f}", f"{np.mean(r['frac']):.1%}"]
        cells += [f"{np.mean(r['parts']):.1%}", f"{np.mean(r['same']):.1%}"]
        print("| " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
