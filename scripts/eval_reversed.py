"""The same strokes drawn forwards and with every stroke reversed: how far apart the fitted poses are.

Sketches of the shared clips (``../shared/data``) drawn by the synthesiser's hand (times
``--noise``) are fitted by the product's ``Fitter`` (library defaults) as drawn and with
every stroke's points in the opposite order; printed: the largest and the mean bone-angle
difference between the two fitted poses (camera frame), and how many differ at all.

    python scripts/eval_reversed.py [--count 20] [--noise 1.0] [--seed 5]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile

import numpy as np
import torch
from common import SPLITS, shared_files

from sketchfit.database import default_database
from sketchfit.fitting.decompose import bone_directions
from sketchfit.fitting.fitter import Fitter
from sketchfit.fitting.noise import NoiseConfig
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import Sketch, Stroke, load_sketch



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--noise", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=5)
    args = ap.parse_args()
    torch.set_num_threads(1)
    fitter = Fitter(default_database())
    worst, means, differ = [], [], 0
    with tempfile.TemporaryDirectory() as tmp:
        files = shared_files(SPLITS["report"]["studios"])
        for p in synthesize(files, tmp, count=args.count, seed=args.seed, noise=NoiseConfig().scaled(args.noise)):
            sketch = load_sketch(p)
            back = Sketch(sketch.canvas_width, sketch.canvas_height,
                          [Stroke(s.part, np.asarray(s.points)[::-1].copy()) for s in sketch.strokes])
            a, b = (torch.from_numpy(fitter.fit(s).pose.joints_camera) for s in (sketch, back))
            cos = (bone_directions(a) * bone_directions(b)).sum(-1).clamp(-1, 1)
            ang = torch.rad2deg(torch.arccos(cos))
            worst.append(float(ang.max()))
            means.append(float(ang.mean()))
            differ += bool(ang.max() > 1e-6)
    print(f"{len(worst)} sketches at {args.noise:g}x the default hand, every stroke reversed: fitted poses differ "
          f"by at most {max(worst):.3f} deg (a bone), mean {statistics.fmean(means):.3f} deg; "
          f"{differ} of {len(worst)} differ at all")


if __name__ == "__main__":
    main()
