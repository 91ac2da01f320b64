"""Free hand: are the parts of shuffled, unlabelled strokes recognised, and is the fit the same?

Sketches of a split's other-studio clips (``../shared/data``; ``--split dev``: CMU 131_01 and
lambada, tuned on; ``report``: CMU 131_02, pirouette, the endorphin walk, only measured) drawn by the synthesiser's hand times ``--noise`` (with ``--habits``: each
stroke from its other end with probability 1/2, ends overshot or stopped short) are given with
their strokes shuffled and their parts left out. Printed per noise level, per stroke: the share
of parts named right, and right or as the mirror twin (an arm for the other arm, a leg for the
other leg), by

* ``session``: the retrieval session's inference stroke by stroke (the code before issue 22's
  item 6, :mod:`sketchfit.retrieval.parts`);
* ``joins``: :func:`sketchfit.retrieval.labels.label_strokes` on the whole sketch;
* ``fitter``: what the product's ``Fitter`` fits free-hand sketches with (``FitResult.parts``).

With ``--fit``, also the 3D bone-direction difference (degrees, camera frame) between the
free-hand fit and the fixed-order fit of the same strokes (mean, and the share within 2 deg),
and the same for the nearer of the free-hand fit and its first depth alternative, the whole
figure mirrored in depth (the strokes' joins cannot tell a figure seen from the front from one
seen from behind); then per labelling the fit chose (right, every side swapped, some sides
swapped, wrong) how many sketches and that nearer difference.

    python scripts/eval_free_hand.py [--split report] [--count 20] [--noise 1,2] [--habits] [--fit]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import tempfile

import numpy as np
import torch
from common import SHARED, SPLITS, shared_files

from sketchfit.core import skeleton as sk
from sketchfit.database import default_database
from sketchfit.fitting.decompose import bone_directions
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import Sketch, Stroke, load_sketch
from sketchfit.retrieval import RetrievalSession
from sketchfit.retrieval.labels import label_strokes

HABITS = {"reverse": 0.5, "overshoot": 0.15}


def agreement(got, want) -> tuple[int, int]:
    """Strokes named right, and right or as the mirror twin."""
    right = sum(g == w for g, w in zip(got, want))
    twin = sum(g in (w, sk.PART_MIRROR[w]) for g, w in zip(got, want))
    return right, twin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", choices=tuple(SPLITS), default="report")
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--noise", default="1,2")
    ap.add_argument("--seed", type=int, default=29)
    ap.add_argument("--habits", action="store_true")
    ap.add_argument("--fit", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(1)
    db = default_database()
    fitter = Fitter(db)
    free_fitter = Fitter(db, FitSettings(alternatives=1))  # its first alternative: the mirror twin
    files = shared_files(SPLITS[args.split]["studios"])
    if not files:
        raise SystemExit(f"no clips under {SHARED}")
    rng = np.random.default_rng(args.seed)
    print("Stage isolated for the session and joins columns: the part labelling alone (the session's stroke by "
          "stroke inference, the code before issue 22's item 6, and the joins the product's Fitter labels with); the "
          "fitter columns: the product's Fitter.fit\n")
    print("| noise | habits | sketches | session right | session right or twin | joins right | joins right or twin "
          "| fitter right or twin | free vs fixed fit, mean deg | within 2 deg | the fit or its mirror twin vs fixed, "
          "mean deg | within 2 deg |")
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for f in (float(v) for v in args.noise.split(",")):
        noise = NoiseConfig().scaled(f)
        if args.habits:
            noise = dataclasses.replace(noise, **HABITS)
        tally = {"session": [0, 0], "joins": [0, 0], "fitter": [0, 0]}
        diffs, twin_diffs, n, kinds = [], [], 0, {"right": [], "full twin": [], "partial twin": [], "wrong": []}
        with tempfile.TemporaryDirectory() as tmp:
            for p in synthesize(files, tmp, count=args.count, seed=args.seed, noise=noise):
                sketch = load_sketch(p)
                order = rng.permutation(len(sketch.strokes))
                strokes = [sketch.strokes[i] for i in order]
                want = [sk.PART_NAMES.index(s.part) for s in strokes]
                pts = [torch.from_numpy(np.array(s.points, dtype=np.float64)) for s in strokes]
                # the retrieval session's own part inference: the code before issue 22's item 6, as a baseline
                session = RetrievalSession(db, order="free", index="exact",
                                           canvas_px=float(max(sketch.canvas_width, sketch.canvas_height)))
                for q in pts:
                    session.add_stroke(q)
                got = [sk.PART_NAMES.index(name) for name in session.parts]
                for name, g in (("session", got), ("joins", list(label_strokes(pts).parts))):
                    r, t = agreement(g, want)
                    tally[name][0] += r
                    tally[name][1] += t
                free = Sketch(sketch.canvas_width, sketch.canvas_height, [Stroke(None, s.points) for s in strokes],
                              free_order=True)
                fit = free_fitter.fit(free) if args.fit else None
                if fit is not None:
                    r, t = agreement([sk.PART_NAMES.index(x) for x in fit.parts], want)
                    tally["fitter"][0] += r
                    tally["fitter"][1] += t
                    fixed = torch.from_numpy(fitter.fit(sketch).pose.joints_camera)
                    readings = [fit.pose] + [a.pose for a in fit.alternatives[:1]]  # the first: the twin
                    d = []
                    for x in readings:  # the fit, and the whole figure mirrored in depth
                        cos = (bone_directions(torch.from_numpy(x.joints_camera)) * bone_directions(fixed)).sum(-1)
                        d.append(float(torch.rad2deg(torch.arccos(cos.clamp(-1, 1))).mean()))
                    diffs.append(d[0])
                    twin_diffs.append(min(d))
                    got = [sk.PART_NAMES.index(x) for x in fit.parts]
                    kind = ("right" if got == want else "full twin" if got == [sk.PART_MIRROR[w] for w in want]
                            else "partial twin" if agreement(got, want)[1] == len(want) else "wrong")
                    kinds[kind].append(twin_diffs[-1])
                n += 1
        total = n * sk.NUM_PARTS
        share = {k: (v[0] / total, v[1] / total) for k, v in tally.items()}
        fit_cols = (f"{share['fitter'][1]:.1%} | {statistics.fmean(diffs):.2f} | "
                    f"{sum(d <= 2.0 for d in diffs) / len(diffs):.0%} | {statistics.fmean(twin_diffs):.2f} | "
                    f"{sum(d <= 2.0 for d in twin_diffs) / len(twin_diffs):.0%}") if diffs else "- | - | - | - | -"
        print(f"| {f:g} | {'yes' if args.habits else 'no'} | {n} | {share['session'][0]:.1%} | "
              f"{share['session'][1]:.1%} | {share['joins'][0]:.1%} | {share['joins'][1]:.1%} | {fit_cols} |",
              flush=True)
        if diffs:  # the free-hand fit's labelling, and how far its pose is from the fixed-order fit's
            print("    " + "; ".join(f"{k}: {len(v)} sketches, {statistics.fmean(v):.2f} deg, {sum(d <= 2 for d in v)} "
                                     f"within 2" for k, v in kinds.items() if v), flush=True)


if __name__ == "__main__":
    main()
