"""Time to accuracy: 3D and 2D error against wall-clock seconds, per refinement method, on held-out sketches.

The held-out sets of ``eval_fidelity.py`` (another seed by default); every method is given
each budget of ``--budgets`` (the whole fit: retrieval, refinement; no depth alternatives)
with iteration counts far above what the budget allows, so the budget decides. Methods:
``pso``, ``grad``, ``pso+grad`` (today's defaults: re-ranked seeds, the 2D evidence term,
the sketch's own scale, 4 hypotheses) and ``paper pso+grad`` (the descriptor's order, the
ARP score alone, one pose). Printed: mean error and mean seconds per method and budget;
``--png`` draws 3D error against seconds.

    python scripts/eval_time_to_accuracy.py [--per-source 4] [--per-clip 3] [--budgets 0.25,0.5,1,2]
        [--png report/time_to_accuracy.png]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import torch
from eval_fidelity import cases

from sketchfit.fitting.evaluate import load_truth, score_pair
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.formats import load_sketch
from sketchfit.refine import PSO, Polish, RefineConfig

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]


def methods() -> dict[str, tuple[str, dict]]:
    """label -> (method, FitSettings keywords)."""
    long = {"pso": PSO(iterations=10_000)}
    today = RefineConfig(**long, polish=Polish(steps=10_000))
    paper = RefineConfig(**long, polish=Polish(steps=10_000, placement=False, hypotheses=1), evidence_weight=0.0)
    return {"pso": ("pso", {"refine": today}), "grad": ("grad", {"refine": today}),
            "pso+grad": ("pso+grad", {"refine": today}),
            "paper pso+grad": ("pso+grad", {"refine": paper, "rerank": None})}


def plot(path: str, series: dict[str, list[tuple[float, float]]], title: str) -> None:
    """Lines of (seconds, 3D error) per label, with Pillow."""
    from PIL import Image, ImageDraw, ImageFont

    w, h, left, right, top, bottom = 900, 560, 80, 30, 50, 70
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default(size=14)
    xs = [x for pts in series.values() for x, _ in pts]
    ys = [y for pts in series.values() for _, y in pts]
    x_hi, y_lo, y_hi = max(xs) * 1.05, min(ys) - 1.0, max(ys) + 1.0

    def sx(v: float) -> float:
        return left + (w - left - right) * v / x_hi

    def sy(v: float) -> float:
        return h - bottom - (h - top - bottom) * (v - y_lo) / (y_hi - y_lo)

    d.rectangle([left, top, w - right, h - bottom], outline="black")
    for k in range(6):
        yv = y_lo + (y_hi - y_lo) * k / 5
        d.line([(left, sy(yv)), (w - right, sy(yv))], fill=(230, 230, 230))
        d.text((left - 8, sy(yv)), f"{yv:.1f}", fill="black", font=font, anchor="rm")
        xv = x_hi * k / 5
        d.text((sx(xv), h - bottom + 8), f"{xv:.2f}", fill="black", font=font, anchor="mt")
    d.text((w / 2, h - 25), "seconds per sketch (mean)", fill="black", font=font, anchor="mm")
    d.text((w / 2, 22), title, fill="black", font=font, anchor="mm")
    d.text((12, top - 20), "3D error, deg", fill="black", font=font)
    for k, (label, pts) in enumerate(series.items()):
        col = COLOURS[k % len(COLOURS)]
        d.line([(sx(x), sy(y)) for x, y in pts], fill=col, width=3)
        for x, y in pts:
            d.ellipse([sx(x) - 4, sy(y) - 4, sx(x) + 4, sy(y) + 4], fill=col)
        d.line([(w - right - 190, top + 18 + 20 * k), (w - right - 160, top + 18 + 20 * k)], fill=col, width=3)
        d.text((w - right - 150, top + 18 + 20 * k), label, fill="black", font=font, anchor="lm")
    img.save(path)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--per-source", type=int, default=4)
    ap.add_argument("--loo", default="walk,kick,dance_a,cartwheel")
    ap.add_argument("--per-clip", type=int, default=3)
    ap.add_argument("--budgets", default="0.25,0.5,1,2")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--png", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    budgets = [float(b) for b in args.budgets.split(",")]
    rows: dict[tuple[str, float], list[tuple[float, float, float]]] = {}
    n = 0
    with tempfile.TemporaryDirectory() as d:
        for _, db, pairs in cases(args, Path(d)):
            for method, kw in methods().values():  # first-call allocations, not timed
                Fitter(db, FitSettings(method=method, time_budget_s=0.05, **kw)).fit(load_sketch(pairs[0][0]))
            for sketch_file, truth_file in pairs:
                sketch, truth = load_sketch(sketch_file), load_truth(truth_file)
                n += 1
                for label, (method, kw) in methods().items():
                    for b in budgets:
                        fitter = Fitter(db, FitSettings(method=method, seed=0, time_budget_s=b, **kw))
                        t0 = time.perf_counter()
                        r = fitter.fit(sketch)
                        seconds = time.perf_counter() - t0
                        s = score_pair(r, truth)
                        rows.setdefault((label, b), []).append((seconds, s.err3d_deg, s.err2d_pct))
    print(f"{n} held-out sketches (seed {args.seed}), one torch thread; the budget bounds each whole fit\n")
    print("| method | budget s | seconds (mean) | 3D deg (mean) | 2D % height (mean) |\n|---|---:|---:|---:|---:|")
    series: dict[str, list[tuple[float, float]]] = {}
    for (label, b), vals in rows.items():
        sec, e3, e2 = (statistics.fmean(v[i] for v in vals) for i in range(3))
        print(f"| {label} | {b:g} | {sec:.2f} | {e3:.1f} | {e2:.2f} |")
        series.setdefault(label, []).append((sec, e3))
    if args.png:
        plot(args.png, series, f"time to accuracy: {n} held-out sketches")
        print(f"\nplot: {args.png}")


if __name__ == "__main__":
    main()
