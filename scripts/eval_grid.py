"""Fit fidelity over a grid that cannot be tuned to: held-out sources x noise dial x drawing habits,
on a development split (tune on it) and a report split (only measure it).

Sources (each held out from the database it is fitted against; ``common.grid_sources``):

* ``studios``: clips of ``../shared/data`` (other actors, skeletons and exporters) against the
  default database. Development: CMU 131_01 and lambada; report: CMU 131_02, pirouette and the
  endorphin walk.
* ``loo``: a default clip against a database of the other default clips (leave one clip out).
  Development: walk, kick; report: dance_a, cartwheel, jump.
* ``unusual``: poses made unusual on purpose from the split's studio clips: mirrored left to
  right, and every limb joint turned by up to +-35 degrees per axis within its limits (the
  default database).

Noise dial: the synthesiser's hand (:class:`~sketchfit.fitting.noise.NoiseConfig`) times 0, 0.5,
1, 1.5 and 2 (2x: 2.4 % joint jitter, +-16 % bone lengths). Habits: ``plain`` (every stroke in
its chain's order) and ``habits`` (each stroke drawn from its other end with probability 1/2,
ends overshot or stopped short by N(0, 0.15) of the end bone). The same poses, views and hand
noise for every habit (the habits draw their randomness last), so habit columns are paired.

Every sketch goes through the product's ``Fitter`` (one torch thread; the library's default
method and counts unless ``--method``), with ``--alternatives`` depth alternatives, and is
scored: 3D mean bone-direction error (camera frame), PA-MPJPE (mm, 1.7 m figure), 2D joint
error (% of body height), 2D bone angle, and the decomposition (database floor, best of the
candidates, top-1, refined, the drawn joints' own 2D error, best of the depth alternatives).

    python scripts/eval_grid.py --split report [--per-clip 4] [--noise 0,0.5,1,1.5,2]
        [--habits plain,habits] [--sources studios,loo,unusual] [--csv out.csv] [--md out.md] [--png out.png]
        [--refine prior_weight=0.05] [--polish steps=100]
        [--budget 1.0]   # each fit's time budget (the app's), seconds
        [--no-orient]    # strokes taken as drawn (the code before issue 22's item 2)
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import statistics
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import torch
from common import SPLITS, Stopwatch, grid_sources

from sketchfit.fitting.decompose import bone_angle_2d_deg, decompose, err3d_deg, pa_mpjpe_mm
from sketchfit.fitting.evaluate import load_truth
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import load_sketch
from sketchfit.refine import RefineConfig

HABITS = {"plain": {}, "habits": {"reverse": 0.5, "overshoot": 0.15}}
METRICS = ("err3d", "pa_mm", "err2d", "bone2d", "floor3d", "best3d", "top1_3d", "drawn2d", "alt3d", "seconds")


def score(db, result, truth) -> dict[str, float]:
    d = decompose(db, result, truth)
    alts = [result.pose.joints_camera] + [a.pose.joints_camera for a in result.alternatives]
    return {"err3d": d.err3d["refined"], "pa_mm": pa_mpjpe_mm(result.pose.joints_camera, truth.joints_camera),
            "err2d": d.err2d["refined"],
            "bone2d": bone_angle_2d_deg(result.pose.joints_canvas, truth),
            "floor3d": d.err3d["floor"], "best3d": d.err3d["best"], "top1_3d": d.err3d["top1"],
            "drawn2d": d.err2d["drawn"], "alt3d": min(err3d_deg(a, truth) for a in alts)}


def mean(rows, key) -> float:
    v = [r[key] for r in rows if not math.isnan(r[key])]
    return statistics.fmean(v) if v else math.nan


def ratio(a: float, b: float) -> str:
    return f"{a / b:.2f}" if b > 0 else "-"


def table(rows, by: tuple[str, ...]) -> list[str]:
    head = ("| " + " | ".join(by) + " | n | floor 3D | best of 20 3D | top-1 3D | refined 3D | best of alts 3D | "
            "PA-MPJPE mm | refined 2D % | drawn 2D % | 2D / drawn | 2D bone deg | s / sketch |")
    out = [head, "|" + "---|" * len(by) + "---:|" * 12]
    groups = defaultdict(list)
    for r in rows:
        groups[tuple(r[k] for k in by)].append(r)
    for key in sorted(groups, key=lambda k: tuple(str(x) for x in k)):
        g = groups[key]
        out.append("| " + " | ".join(str(k) for k in key) + f" | {len(g)} | {mean(g, 'floor3d'):.1f} | "
                   f"{mean(g, 'best3d'):.1f} | {mean(g, 'top1_3d'):.1f} | **{mean(g, 'err3d'):.1f}** | "
                   f"{mean(g, 'alt3d'):.1f} | {mean(g, 'pa_mm'):.0f} | {mean(g, 'err2d'):.2f} | "
                   f"{mean(g, 'drawn2d'):.2f} | {ratio(mean(g, 'err2d'), mean(g, 'drawn2d'))} | "
                   f"{mean(g, 'bone2d'):.1f} | {mean(g, 'seconds'):.2f} |")
    return out


def plot(path: str, rows, title: str) -> None:
    """3D error and 2D error against the noise factor, one line per source x habit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    groups = defaultdict(list)
    for r in rows:
        groups[(r["source"], r["habit"])].append(r)
    for (src, habit), g in sorted(groups.items()):
        xs = sorted({r["noise"] for r in g})
        style = "-" if habit == "plain" else "--"
        for ax, key in zip(axes, ("err3d", "pa_mm", "err2d")):
            ax.plot(xs, [mean([r for r in g if r["noise"] == x], key) for x in xs], style, marker="o",
                    label=f"{src}, {habit}")
    xs = sorted({r["noise"] for r in rows})
    axes[2].plot(xs, [mean([r for r in rows if r["noise"] == x], "drawn2d") for x in xs], ":k", label="drawn joints")
    for ax, lab in zip(axes, ("3D bone error, deg", "PA-MPJPE, mm (1.7 m figure)", "2D joint error, % height")):
        ax.set_xlabel("noise (x the synthesiser's default hand)")
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", choices=tuple(SPLITS), default="dev")
    ap.add_argument("--sources", default="studios,loo,unusual")
    ap.add_argument("--per-clip", type=int, default=4, help="poses x views per clip (the same in every cell)")
    ap.add_argument("--noise", default="0,0.5,1,1.5,2")
    ap.add_argument("--habits", default="plain,habits")
    ap.add_argument("--method", default=None, help="default: the library's (FitSettings)")
    ap.add_argument("--alternatives", type=int, default=4)
    ap.add_argument("--seed", type=int, default=None, help="default: 11 (dev) or 23 (report)")
    ap.add_argument("--refine", default="", help="RefineConfig overrides, e.g. 'prior_weight=0.05,evidence_weight=30'")
    ap.add_argument("--polish", default="", help="Polish overrides, e.g. 'steps=100,plausibility=0'")
    ap.add_argument("--budget", type=float, default=None, help="time budget of each fit, seconds (default: none, "
                    "the counts decide)")
    ap.add_argument("--no-orient", action="store_true", help="take strokes as drawn (before issue 22's item 2)")
    ap.add_argument("--csv", default=None)
    ap.add_argument("--md", default=None)
    ap.add_argument("--png", default=None)
    args = ap.parse_args()
    torch.set_num_threads(1)
    if args.no_orient:
        import sketchfit.fitting.fitter as fitter_mod
        import sketchfit.retrieval.session as session_mod

        session_mod.orientations = lambda strokes: {k: False for k in strokes}
        fitter_mod.orient = lambda strokes: strokes
    seed = args.seed if args.seed is not None else {"dev": 11, "report": 23}[args.split]
    noise_levels = [float(v) for v in args.noise.split(",")]
    habits = args.habits.split(",")
    def overrides(text: str) -> dict:
        return {k: None if v == "none" else float(v) if "." in v or "e-" in v else int(v)
                for k, v in (kv.split("=") for kv in text.split(",") if kv)}

    refine = RefineConfig(**overrides(args.refine))
    refine = dataclasses.replace(refine, polish=dataclasses.replace(refine.polish, **overrides(args.polish)))
    settings = FitSettings(alternatives=args.alternatives, refine=refine, time_budget_s=args.budget,
                           **({"method": args.method} if args.method else {}))
    rows = []
    total = Stopwatch()
    with tempfile.TemporaryDirectory() as tmp:
        for src, db, clips in grid_sources(args.split, args.sources.split(","), seed):
            fitter = Fitter(db, settings)
            for f in noise_levels:
                for habit in habits:
                    out = Path(tmp) / f"{src}_{len(rows)}"
                    noise = dataclasses.replace(NoiseConfig(), **HABITS[habit]).scaled(f)
                    paths = synthesize(clips, out, count=args.per_clip * len(clips), seed=seed, noise=noise)
                    for p in paths:
                        sketch, truth = load_sketch(p), load_truth(out / "truth" / p.name)
                        with Stopwatch() as sw:
                            result = fitter.fit(sketch, str(p))
                        row = {"split": args.split, "source": src, "noise": f, "habit": habit, "stem": p.stem,
                               "seconds": sw.seconds, **score(db, result, truth)}
                        rows.append(row)
                    done = [r for r in rows if r["source"] == src and r["noise"] == f and r["habit"] == habit]
                    print(f"[{total.elapsed:6.0f} s] {src} noise {f:g} {habit}: 3D {mean(done, 'err3d'):.1f}"
                          f" (best of 20 {mean(done, 'best3d'):.1f}), 2D {mean(done, 'err2d'):.2f} % "
                          f"(drawn {mean(done, 'drawn2d'):.2f})", file=sys.stderr, flush=True)
    if args.csv:  # first: the rows are the expensive part
        with open(args.csv, "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    lines = [f"`python scripts/eval_grid.py --split {args.split}{' --no-orient' if args.no_orient else ''}` "
             f"(seed {seed}, {args.per_clip} per clip, method {settings.method}, {args.alternatives} alternatives, "
             f"{'no' if args.budget is None else f'a {args.budget:g} s'} time budget, "
             f"one torch thread): {len(rows)} fits", "", f"refine: {refine}", "",
             "Means. 3D: bone-direction error in the camera frame, degrees; 2D: joint error, % of body height.", "",
             "## By source, noise and habit", ""]
    lines += table(rows, ("source", "noise", "habit"))
    lines += ["", "## By noise and habit (all sources)", ""] + table(rows, ("noise", "habit"))
    lines += ["", "## By habit (all sources and noise levels)", ""] + table(rows, ("habit",))
    text = "\n".join(lines)
    print(text)
    if args.md:
        Path(args.md).write_text(text + "\n")
    if args.png:
        plot(args.png, rows, f"{args.split} split: error against drawing noise")


if __name__ == "__main__":
    main()
