"""Fit the seven part weights w of partial matching (the paper's eq. 6) and store them.

Draws C random database entries as hand-like sketches (``sketchfit.fitting.noise``, random place
and size on the 720 px canvas), describes each stroke in the sketch's own frame, and
solves ``A w = 1`` by non-negative least squares, A[c, k] being dist2 of copy c's stroke
k against its source entry's part k: faithful copies then score 1.

    python scripts/fit_weights.py [--copies 1500] [--seed 0] [--out configs/part_weights.yaml]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
import yaml

from sketchfit.core import skeleton as sk
from sketchfit.database.store import default_database
from sketchfit.descriptor.arp import dist2
from sketchfit.descriptor.softbin import arp_from_polylines
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.render.frames import CanvasFrame
from sketchfit.render.polylines import stroke_length
from sketchfit.retrieval import fit_part_weights


def copy_dist2(db, entry: int, rng: np.random.Generator, noise: NoiseConfig) -> np.ndarray:
    """dist2 of each stroke of a noisy copy of ``entry`` against the entry's parts, ``(7,)``."""
    px = db.entry_pixels(entry)[0].numpy()
    scale = rng.uniform(0.8, 1.5)
    px = CanvasFrame(scale=scale, image=db.frame).place(px) + rng.uniform(-60, 60, size=2)
    strokes = draw_strokes(px, rng, noise)
    trunk = torch.from_numpy(strokes[0])
    centre = (float(trunk[-1, 0]), float(trunk[-1, 1]))
    radius = db.frame.radius_px * stroke_length(trunk) / float(db.entry_trunk_px[entry])
    out = np.empty(sk.NUM_PARTS)
    for k, s in enumerate(strokes):
        d = arp_from_polylines([torch.from_numpy(s)], db.arp, centre, radius, canvas_px=720)
        out[k] = float(dist2(d.float(), db.descriptors[entry, k].float()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--copies", type=int, default=1500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "configs" / "part_weights.yaml")
    args = ap.parse_args()
    db = default_database()
    rng = np.random.default_rng(args.seed)
    entries = rng.choice(db.num_entries, size=args.copies, replace=False)
    a = np.stack([copy_dist2(db, int(e), rng, NoiseConfig()) for e in entries])
    w = fit_part_weights(torch.from_numpy(a))
    fitted = a @ np.array(w)
    print("| part | mean dist2 of a copy | weight |")
    print("|---|---:|---:|")
    for k, name in enumerate(sk.PART_NAMES):
        print(f"| {name} | {a[:, k].mean():.3f} | {w[k]:.4f} |")
    print(f"\nfaithful copies score {fitted.mean():.3f} +- {fitted.std():.3f} (target 1), sum of weights {sum(w):.3f}")
    args.out.write_text(yaml.safe_dump({
        "description": f"part weights of partial matching, fitted by scripts/fit_weights.py on {args.copies} "
                       f"noisy copies (seed {args.seed})",
        "weights": {name: round(float(x), 6) for name, x in zip(sk.PART_NAMES, w)},
    }, sort_keys=False))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
