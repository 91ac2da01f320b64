"""Can any score we can compute pick the polished hypothesis nearest the truth? (issue 22, item 5)

The gradient polish refines H hypotheses side by side (the PSO's pose and the next retrieved
poses) and keeps one. This script runs the product's retrieval and re-ranking (``Fitter``),
the PSO stage (``refine(..., "pso")``), then the polish with ``--hypotheses`` hypotheses, and
records for every polished hypothesis what a choice may use (the fitness, the ARP score, the
2D evidence, the squared angle distance to the nearest retrieved pose, the learned prior's
negative log-likelihood) and what it may not (its 3D error). Each choice rule is then scored
offline on the same hypotheses: the 3D error of the hypothesis it picks, against the best of
the 20 retrieved candidates (an oracle over the data) and the best hypothesis (an oracle over
what was polished). It also reports the best of 4 alternatives picked from the hypotheses two
ways: the first 4 by the choice, and the most different 4 (farthest-point sampling on bone
directions, as :func:`~sketchfit.refine.depth.depth_alternatives` does).

This isolates the polish's choice: the product runs the same stages, but its pipeline also keeps
the PSO pose when the polish ends below it (here the polish's pick is taken as it is).

    python scripts/eval_hypothesis_choice.py [--split dev] [--sources studios,unusual]
        [--per-clip 12] [--noise 0,1,2] [--hypotheses 10] [--json out.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import grid_sources  # the same splits and sources as eval_grid.py

from sketchfit.core.kinematics import bone_directions
from sketchfit.database.poses import entry_poses
from sketchfit.fitting.decompose import candidate_errors, err3d_deg
from sketchfit.fitting.evaluate import load_truth
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import load_sketch
from sketchfit.refine import Fitness, Seeds, free_mask, pose_prior, refine
from sketchfit.refine.polish import wrap_angle

def bone_dirs(joints) -> np.ndarray:
    return bone_directions(torch.as_tensor(np.asarray(joints, np.float64))).numpy()


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((a * b).sum(-1), -1, 1))).mean())


def hypotheses_of(fitter: Fitter, db, sketch, truth, n_hyp: int, prior) -> dict:
    """One sketch's record: every polished hypothesis with what a choice may use and its 3D error."""
    retrieval = fitter.retrieve(sketch)
    obj = fitter.objective(retrieval)
    seeds = entry_poses(db, [c.entry for c in retrieval.seeds])
    cfg = fitter.refine_config
    swarm = refine(obj, seeds, "pso", cfg)
    fitness = Fitness(obj, cfg.evidence_weight, cfg.direction_share)
    free = free_mask(obj, seeds[0], cfg.freeze_threshold)
    polish = dataclasses.replace(cfg.polish, hypotheses=n_hyp)
    r = polish(fitness, Seeds.of(seeds).starting_at(swarm.pose, swarm.placement), free)
    joints_free = free.clone()
    joints_free[0] = False
    hyps = []
    for pose, fit, pl in [(r.pose, r.score, r.placement)] + list(r.runners_up):
        x, plb = pose[None], None if pl is None else pl[None]
        with torch.no_grad():
            d = wrap_angle(x[:, None] - seeds[None])[:, :, joints_free]
            joints = obj.joints(x)[0].numpy()
            hyps.append({"fit": float(fit), "score": float(obj(x, plb)[0]),
                         "evidence": float(obj.evidence(x, plb, direction_share=cfg.direction_share)[0]),
                         "d2": float((d ** 2).mean(-1).amin(-1)[0]) if bool(joints_free.any()) else 0.0,
                         "nll": float(prior.nll(x)[0]), "err3d": err3d_deg(joints, truth),
                         "dirs": bone_dirs(joints).round(5).tolist()})
    errs = [candidate_errors(db, c, truth, retrieval.canvas_px)[0] for c in retrieval.final]
    return {"hyps": hyps, "best20": float(min(errs)), "top1": float(errs[0])}


def rules(plausibility: float) -> dict:
    """Choice rules: a name -> a function of a record's hypotheses giving the index picked."""
    out = {"the polish's own choice (fit - plausibility d2)": lambda h: 0,
           "fitness alone": lambda h: int(np.argmax([x["fit"] for x in h]))}
    for lam in (10, 20, 50):
        out[f"fit - {lam} d2"] = lambda h, lam=lam: int(np.argmax([x["fit"] - lam * x["d2"] for x in h]))
    for mu in (0.01, 0.03, 0.1, 0.3):
        out[f"fit - {plausibility:g} d2 - {mu} nll (learned prior)"] = lambda h, mu=mu: int(np.argmax(
            [x["fit"] - plausibility * x["d2"] - mu * x["nll"] for x in h]))
    out["nearest the data (min d2)"] = lambda h: int(np.argmin([x["d2"] for x in h]))
    out["most likely under the prior (min nll)"] = lambda h: int(np.argmin([x["nll"] for x in h]))
    for ref in (0.01, 0.02):
        for lam in (5, 10, 20):  # the data's weight against the residual: rough drawings lean on the data
            out[f"noise-adaptive: fit - {lam} (e/{ref}) d2"] = lambda h, lam=lam, ref=ref: int(np.argmax(
                [x["fit"] - lam * min(y["evidence"] for y in h) / ref * x["d2"] for x in h]))
    out["bone-direction medoid of all"] = lambda h: int(np.argmin(
        [sum(angle_deg(np.asarray(a["dirs"]), np.asarray(b["dirs"])) for b in h) for a in h]))
    return out


def most_different(h: list[dict], k: int = 4) -> list[int]:
    picked, rest = [0], list(range(1, len(h)))
    d = [np.asarray(x["dirs"]) for x in h]
    while rest and len(picked) < k:
        i = max(rest, key=lambda i: min(angle_deg(d[i], d[p]) for p in picked))
        picked.append(i)
        rest.remove(i)
    return picked


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--split", default="dev")
    ap.add_argument("--sources", default="studios,unusual")
    ap.add_argument("--per-clip", type=int, default=12)
    ap.add_argument("--noise", default="0,1,2")
    ap.add_argument("--hypotheses", type=int, default=10)
    ap.add_argument("--json", default=None, help="also write the records here")
    args = ap.parse_args()
    torch.set_num_threads(1)
    seed = {"dev": 11, "report": 23}.get(args.split, 11)
    noise = [float(v) for v in args.noise.split(",")]
    recs = []
    for src, db, clips in grid_sources(args.split, args.sources.split(","), seed):
        fitter, prior = Fitter(db, FitSettings()), pose_prior(db)
        for f in noise:
            with tempfile.TemporaryDirectory() as tmp:
                paths = synthesize(clips, Path(tmp), count=args.per_clip * len(clips), seed=seed,
                                   noise=NoiseConfig().scaled(f))
                for p in paths:
                    rec = hypotheses_of(fitter, db, load_sketch(p), load_truth(Path(tmp) / "truth" / p.name),
                                        args.hypotheses, prior)
                    recs.append({"source": src, "noise": f, **rec})
            print(f"{src} noise {f}: {sum(r['source'] == src and r['noise'] == f for r in recs)} sketches", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(recs))
    levels = sorted({r["noise"] for r in recs})
    by = {f: [r for r in recs if r["noise"] == f] for f in levels}
    print(f"\n{args.split} split, {args.sources}, {args.hypotheses} hypotheses; 3D bone-direction error (deg), "
          f"means over {', '.join(f'{len(by[f])} sketches at {f:g}x' for f in levels)}; stage isolated: the "
          f"polish's choice among its hypotheses, after the product's retrieval (re-ranked) and PSO stage\n")
    print("| | " + " | ".join(f"{f:g}x" for f in levels) + " |\n|---|" + "---:|" * len(levels))

    def row(name, fn):
        print(f"| {name} | " + " | ".join(f"{np.mean([fn(r) for r in by[f]]):.1f}" for f in levels) + " |")

    row("top-1 retrieved", lambda r: r["top1"])
    row("best of the 20 candidates (oracle over the data)", lambda r: r["best20"])
    row("best polished hypothesis (oracle over the polish)", lambda r: min(x["err3d"] for x in r["hyps"]))
    for name, pick in rules(fitter.refine_config.polish.plausibility).items():
        row(name, lambda r, pick=pick: r["hyps"][pick(r["hyps"])]["err3d"])
    row("best of the first 4 by the choice", lambda r: min(x["err3d"] for x in r["hyps"][:4]))
    row("best of the 4 most different", lambda r: min(r["hyps"][i]["err3d"] for i in most_different(r["hyps"])))
    row("(the residual: the best hypothesis' 2D evidence, x1000)",
        lambda r: 1000 * min(x["evidence"] for x in r["hyps"]))


if __name__ == "__main__":
    main()
