"""The paper's Figures 10/11 on our data: PSO refinement score and runtime per swarm size.

N random entries of the default database are drawn as hand-like sketches
(``sketchfit.fitting.noise``, random place and size on the 720 px canvas, as in
``eval_retrieval.py``) and retrieved stroke by stroke (fixed order, exact scan). PSO
(:func:`sketchfit.refine.pipeline.refine`, method ``pso``) is then run for every particle count P
and iteration count I of a grid, seeded, as in the paper, with the candidates kept after
each stroke: the final top-20 first, then the top lists after strokes 6, 5, ..., 1
(duplicates dropped; particle i starts at seed i, so a swarm of P particles starts from
the first P distinct candidates). Score: the objective, the weighted mean dist2 of the
drawn parts (1 = perfect); the start score is the top-1 retrieval's. Runtime: the wall
time of the ``refine`` call (seed poses, objective, PSO). The same sketch uses the same
random seed in every cell, so a run with fewer iterations is a prefix of a longer one.

A PNG (Pillow only) plots the mean best score against the iteration, one line per
particle count: the curve is the best-so-far history of the longest run, the markers
the grid cells' mean final scores.

    python scripts/eval_refine_grid.py [--sketches 30] [--particles 10,20,50,100]
        [--iterations 10,20,30,50] [--seed 0] [--png /tmp/sketchfit_refine_grid.png] [--seeds union|final]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import torch

from sketchfit.core import skeleton as sk
from sketchfit.database.store import default_database
from sketchfit.fitting.fitter import refine_candidates
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.refine import PSO, RefineConfig
from sketchfit.render.frames import CanvasFrame
from sketchfit.retrieval import RetrievalSession, seed_candidates


def place(db, px: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Database joints (its image frame) -> a random place and size on the 720 px canvas."""
    return CanvasFrame(scale=rng.uniform(0.8, 1.5), image=db.frame).place(px) + rng.uniform(-60, 60, size=2)


def retrieve(db, strokes: list[np.ndarray], top_k: int = 20, seeds: str = "union"):
    """Fixed-order exact retrieval of 7 strokes -> ``({part name: stroke}, seed candidates)``.

    The candidates (``seeds="union"``) are the final top list, then the lists after strokes
    6, 5, ..., 1, without duplicate entries (the paper seeds PSO with the candidates kept
    after each stroke); ``seeds="final"``: the final top list only.
    """
    s = RetrievalSession(db, index="exact", top_k=top_k)
    lists = [s.add_stroke(st, part) for part, st in zip(sk.PART_NAMES, strokes)]
    return dict(zip(sk.PART_NAMES, strokes)), seed_candidates(lists if seeds == "union" else lists[-1:])


def database_sketch(db, entry: int, rng: np.random.Generator, noise: NoiseConfig | None = None,
                    seeds: str = "union"):
    """Entry ``entry`` drawn by hand on the canvas -> ``({part: stroke}, candidates)``."""
    px = place(db, db.entry_pixels(entry)[0].numpy(), rng)
    return retrieve(db, draw_strokes(px, rng, noise or NoiseConfig()), seeds=seeds)


def set_threads(n: int) -> str:
    """Set torch's thread count (0: leave the default); returns a line for the report."""
    if n > 0:
        torch.set_num_threads(n)
    return f"torch threads: {torch.get_num_threads()}, load average at start: {load_average()}"


def load_average() -> str:
    """The 1-minute load average (other processes on the machine skew the timings)."""
    try:
        with open("/proc/loadavg") as f:
            return f.read().split()[0]
    except OSError:
        return "?"


# ----------------------------------------------------------------------------- plot (Pillow only)

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font only
        return ImageFont.load_default()


def _nice_step(span: float, ticks: int = 6) -> float:
    raw = span / max(ticks, 1)
    mag = 10 ** np.floor(np.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def plot(path: str, curves: dict[int, np.ndarray], cells: dict[int, dict[int, float]], start: float,
         title: str) -> None:
    """Score vs iterations: ``curves[P]`` mean best score after 0..I iterations, ``cells[P][I]`` markers."""
    from PIL import Image, ImageDraw

    w, h = 960, 620
    left, right, top, bottom = 100, 30, 60, 80
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    f_small, f_big = _font(16), _font(20)
    x_max = max(len(c) - 1 for c in curves.values())
    ys = np.concatenate([c for c in curves.values()] + [np.array([start])])
    y_lo, y_hi = float(ys.min()), float(ys.max())
    pad = 0.06 * max(y_hi - y_lo, 1e-3)
    y_lo, y_hi = y_lo - pad, y_hi + pad
    step = _nice_step(y_hi - y_lo)
    y_lo, y_hi = np.floor(y_lo / step) * step, np.ceil(y_hi / step) * step

    def sx(v: float) -> float:
        return left + (w - left - right) * v / max(x_max, 1)

    def sy(v: float) -> float:
        return h - bottom - (h - top - bottom) * (v - y_lo) / (y_hi - y_lo)

    # grid, ticks and labels
    y = y_lo
    while y <= y_hi + 1e-9:
        d.line([(left, sy(y)), (w - right, sy(y))], fill=(225, 225, 225))
        d.line([(left - 6, sy(y)), (left, sy(y))], fill="black")
        d.text((left - 10, sy(y)), f"{y:.3f}", fill="black", font=f_small, anchor="rm")
        y += step
    xstep = _nice_step(x_max, 5) if x_max >= 5 else 1
    x = 0.0
    while x <= x_max + 1e-9:
        d.line([(sx(x), top), (sx(x), h - bottom)], fill=(235, 235, 235))
        d.line([(sx(x), h - bottom), (sx(x), h - bottom + 6)], fill="black")
        d.text((sx(x), h - bottom + 10), f"{x:g}", fill="black", font=f_small, anchor="mt")
        x += xstep
    d.rectangle([left, top, w - right, h - bottom], outline="black")
    d.text(((left + w - right) / 2, h - 30), "PSO iterations", fill="black", font=f_big, anchor="mm")
    d.text((w / 2, 25), title, fill="black", font=f_big, anchor="mm")
    lab = Image.new("RGB", (300, 30), "white")
    ImageDraw.Draw(lab).text((150, 15), "mean score (dist2)", fill="black", font=f_big, anchor="mm")
    lab = lab.rotate(90, expand=True)
    img.paste(lab, (12, int((top + h - bottom) / 2 - lab.height / 2)))

    # start score, curves, markers
    for xx in range(left, w - right, 14):
        d.line([(xx, sy(start)), (min(xx + 7, w - right), sy(start))], fill=(120, 120, 120), width=2)
    for k, (p, curve) in enumerate(sorted(curves.items())):
        col = COLOURS[k % len(COLOURS)]
        d.line([(sx(i), sy(v)) for i, v in enumerate(curve)], fill=col, width=3)
        for it, v in cells.get(p, {}).items():
            d.ellipse([sx(it) - 5, sy(v) - 5, sx(it) + 5, sy(v) + 5], fill=col, outline="black")

    # legend (lower right, where curves are lowest late on)
    items = [(f"{p} particles", COLOURS[k % len(COLOURS)], False) for k, p in enumerate(sorted(curves))]
    items.append(("start (top-1 retrieval)", (120, 120, 120), True))
    lw, lh = 250, 26 * len(items) + 12
    x0, y0 = w - right - lw - 12, h - bottom - lh - 12
    d.rectangle([x0, y0, x0 + lw, y0 + lh], fill="white", outline="black")
    for i, (text, col, dashed) in enumerate(items):
        yy = y0 + 19 + 26 * i
        if dashed:
            d.line([(x0 + 10, yy), (x0 + 20, yy)], fill=col, width=2)
            d.line([(x0 + 30, yy), (x0 + 40, yy)], fill=col, width=2)
        else:
            d.line([(x0 + 10, yy), (x0 + 40, yy)], fill=col, width=3)
        d.text((x0 + 52, yy), text, fill="black", font=f_small, anchor="lm")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    img.save(path)


# ----------------------------------------------------------------------------- main


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=30)
    ap.add_argument("--particles", default="10,20,50,100")
    ap.add_argument("--iterations", default="10,20,30,50")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--png", default="/tmp/sketchfit_refine_grid.png")
    ap.add_argument("--seeds", choices=("union", "final"), default="union",
                    help="PSO seeds: the top lists after every stroke (the paper), or the final top-20 only")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (0: torch's default). 1 by default: the swarm's small tensor ops gain "
                         "little from a second thread and slow down many-fold when another process holds a core")
    args = ap.parse_args()
    threads = set_threads(args.threads)
    ps = [int(v) for v in args.particles.split(",")]
    its = [int(v) for v in args.iterations.split(",")]
    db = default_database()
    rng = np.random.default_rng(args.seed)
    entries = rng.choice(db.num_entries, size=args.sketches, replace=False)
    score = {(p, i): [] for p in ps for i in its}
    secs = {(p, i): [] for p in ps for i in its}
    curves = {p: [] for p in ps}
    starts, retrieval_scores, n_seeds = [], [], []
    for n, e in enumerate(entries):
        strokes, cands = database_sketch(db, int(e), rng, seeds=args.seeds)
        retrieval_scores.append(cands[0].score)
        n_seeds.append(len(cands))
        if n == 0:  # warm-up (first-call allocations), not timed
            refine_candidates(db, strokes, cands, "pso", RefineConfig(pso=PSO(particles=max(ps), iterations=2)))
        for p in ps:
            for i in its:
                t0 = time.perf_counter()
                r, _ = refine_candidates(db, strokes, cands, "pso",
                                         RefineConfig(pso=PSO(particles=p, iterations=i), seed=args.seed + n))
                secs[(p, i)].append(time.perf_counter() - t0)
                score[(p, i)].append(r.score)
                if i == max(its):
                    # history: start score, then the swarm's best after 0..I iterations
                    curves[p].append(np.maximum.accumulate(np.array(r.history)[1:].clip(min=r.start_score)))
        starts.append(r.start_score)
    start = float(np.mean(starts))
    print(f"{args.sketches} sketches of database entries (default database, {db.num_entries} entries), "
          f"fixed order, exact retrieval; seeds: {args.seeds}, {np.mean(n_seeds):.1f} distinct seed candidates "
          f"on average; {threads}\n")
    print(f"start score (top-1 retrieval, objective): {start:.4f}; retrieval's D of the top-1: "
          f"{np.mean(retrieval_scores):.4f}\n")
    head = "| particles \\ iterations | " + " | ".join(str(i) for i in its) + " |"
    rule = "|---|" + "---:|" * len(its)
    print("Mean final score (start " + f"{start:.4f})\n")
    print(head)
    print(rule)
    for p in ps:
        print(f"| {p} | " + " | ".join(f"{np.mean(score[(p, i)]):.4f}" for i in its) + " |")
    print("\nShare of sketches whose score improved over the start\n")
    print(head)
    print(rule)
    for p in ps:
        print(f"| {p} | " + " | ".join(f"{100 * np.mean(np.array(score[(p, i)]) > np.array(starts) + 1e-9):.0f}%"
                                       for i in its) + " |")
    print("\nMean runtime per sketch (s)\n")
    print(head)
    print(rule)
    for p in ps:
        print(f"| {p} | " + " | ".join(f"{np.mean(secs[(p, i)]):.3f}" for i in its) + " |")
    if (50, 30) in secs:
        t = np.mean(secs[(50, 30)])
        print(f"\n50 x 30: {t:.3f} s per sketch (target <= 1 s; the paper: 7-8 minutes)"
              f"{'' if t <= 1 else '  ** over target **'}")
    mean_curves = {p: np.mean(np.stack(c), 0) for p, c in curves.items()}
    cells = {p: {i: float(np.mean(score[(p, i)])) for i in its} for p in ps}
    plot(args.png, mean_curves, cells, start,
         f"PSO refinement, {args.sketches} sketches of database entries: mean score vs iterations")
    print(f"\nplot: {args.png} (load average at the end: {load_average()})")


if __name__ == "__main__":
    main()
