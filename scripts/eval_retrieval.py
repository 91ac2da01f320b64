"""The paper's Table 1 on our data: retrieval accuracy for several ARP resolutions.

For each resolution M x N a database of the default clips is built; Q random entries are
drawn as hand-like sketches (``sketchfit.fitting.noise``, random place and size on the 720 px
canvas), fed stroke by stroke to a :class:`~sketchfit.retrieval.session.RetrievalSession`, and
the rank of the source entry after the 7th stroke is recorded. R_k is the share of
queries whose source is among the top k; MQR the mean rank (1 = first). "R_1 up to
twins" also counts a top-1 entry whose stick figure is the source's up to 2 % of the
figure's height (mean 2D joint distance, both in the database's frame): mirrored poses
half a gait cycle apart, neighbouring frames, which noise can swap.

This isolates the descriptor's retrieval (the paper's Table 1 measures it: the rank of the
source entry in a bare session's scores, no re-ranking, no refinement); the product re-ranks
the session's best entries by their geometry (``Fitter.retrieve``), which ranks by fit to the
strokes rather than by the source's identity.

    python scripts/eval_retrieval.py [--queries 1000] [--resolutions 9x10,12x20,18x30,36x40] [--weights fitted]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from pathlib import Path

import numpy as np
import torch
import yaml
from common import Stopwatch, place

from sketchfit.core import skeleton as sk
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig
from sketchfit.descriptor.arp import ARPConfig
from sketchfit.fitting.noise import NO_NOISE, NoiseConfig, draw_strokes
from sketchfit.retrieval import RetrievalSession

KS = (1, 5, 10, 20, 30)


def load_weights(name: str) -> tuple[float, ...]:
    if name == "uniform":
        return tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    path = Path(__file__).resolve().parents[1] / "configs" / "part_weights.yaml"
    w = yaml.safe_load(path.read_text())["weights"]
    return tuple(float(w[p]) for p in sk.PART_NAMES)


def run(db, queries: int, weights, seed: int, noise: NoiseConfig) -> dict:
    rng = np.random.default_rng(seed)
    entries = rng.choice(db.num_entries, size=queries, replace=False)
    ranks, twins, stroke_ms = [], [], []
    for e in entries:
        px = db.entry_pixels(int(e))[0].numpy()
        px = place(db, px, rng)
        s = RetrievalSession(db, weights=weights)
        for part, stroke in zip(sk.PART_NAMES, draw_strokes(px, rng, noise)):
            with Stopwatch() as sw:
                s.add_stroke(stroke, part)
            stroke_ms.append(sw.seconds * 1e3)
        scores = s.scores()
        ranks.append(int((scores > scores[int(e)]).sum()) + 1)
        top1 = int(scores.argmax())
        pair = db.entry_pixels(torch.tensor([int(e), top1]))
        height = float(pair[0, :, 1].max() - pair[0, :, 1].min())
        twins.append(ranks[-1] == 1 or float((pair[0] - pair[1]).norm(dim=-1).mean()) <= 0.02 * height)
    r = np.array(ranks)
    return {**{f"R_{k}": float((r <= k).mean()) for k in KS}, "MQR": float(r.mean()),
            "twins": float(np.mean(twins)), "stroke_ms": statistics.median(stroke_ms)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--queries", type=int, default=1000)
    ap.add_argument("--resolutions", default="9x10,12x20,18x30,36x40")
    ap.add_argument("--weights", choices=("fitted", "uniform", "both"), default="both")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--noise", choices=("none", "light", "default"), default="default",
                    help="hand-drawing noise of the queries (light: 3%% proportions, 0.4%% jitter, 0.8%% wobble)")
    args = ap.parse_args()
    noise = {"none": NO_NOISE, "light": NoiseConfig(proportion=0.03, jitter=0.004, wobble=0.008),
             "default": NoiseConfig()}[args.noise]
    weight_sets = ("uniform", "fitted") if args.weights == "both" else (args.weights,)
    print(f"{args.queries} queries per resolution ({args.noise} noise), default clips (mirrored, 24 views); "
          "stage isolated: the descriptor's retrieval (bare RetrievalSession, no re-ranking), as the paper's Table 1\n")
    print("| M x N | weights | entries | " + " | ".join(f"R_{k}" for k in KS) + " | MQR | R_1 up to twins | ms / stroke |")
    print("|---|---|---:|" + "---:|" * (len(KS) + 3))
    for res in args.resolutions.split(","):
        m, n = (int(v) for v in res.lower().split("x"))
        cfg = dataclasses.replace(DatabaseConfig(), descriptor=ARPConfig(radial=m, angular=n))
        db = build_database(cfg)
        for wname in weight_sets:
            out = run(db, args.queries, load_weights(wname), args.seed, noise)
            cells = " | ".join(f"{100 * out[f'R_{k}']:.1f}%" for k in KS)
            print(f"| {m}x{n} | {wname} | {db.num_entries} | {cells} | {out['MQR']:.2f} | {100 * out['twins']:.1f}% "
                  f"| {out['stroke_ms']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
