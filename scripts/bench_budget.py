"""Do fits end within their time budget? The whole fit, retrieval and depth alternatives included.

For ``--sketches`` held-out sketches (the shared CMU and endorphin clips, drawn with the
synthesiser's default noise) against the default database, every budget of ``--budgets``
is given to ``Fitter.fit`` (the library and ``sketchfit fit``) and to the page's fit
(``ui.live.fit_stream`` in a thread: the same fit, streamed, plus the downloads it writes), with the UI's
presets (their method, ``grad``, or ``--method``; 4 depth alternatives). Printed: wall time over budget, median / p95
/ max, per path and budget, and the machine's load. One torch thread.

    python scripts/bench_budget.py [--sketches 50] [--budgets 0.5,1.0]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import torch
from common import SHARED, Stopwatch, load_average

from sketchfit.database import default_database
from sketchfit.fitting.evaluate import load_truth
from sketchfit.fitting.fitter import Fitter
from sketchfit.fitting.synth import synthesize
from sketchfit.formats import load_sketch
from sketchfit.ui import handlers as H
from sketchfit.ui.live import fit_stream
from sketchfit.ui.presets import default_presets



def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sketches", type=int, default=50)
    ap.add_argument("--budgets", default="0.5,1.0")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--method", default=None, help="the method (default: the UI presets')")
    args = ap.parse_args()
    torch.set_num_threads(1)
    db = default_database()
    presets = default_presets()
    if args.method:
        presets = dataclasses.replace(presets, method=args.method)
    files = sorted(SHARED.glob("cmu_bvh/*.bvh")) + sorted(SHARED.glob("cmu_asf_amc/*.amc")) \
        + sorted(SHARED.glob("asf_amc_endorphin/*.amc"))
    rows = []
    with tempfile.TemporaryDirectory() as d:
        paths = synthesize(files, Path(d) / "sk", count=args.sketches, seed=args.seed)
        sketches = [load_sketch(p) for p in paths]
        assert all(load_truth(Path(d) / "sk" / "truth" / p.name) for p in paths)
        for budget in (float(b) for b in args.budgets.split(",")):
            fitter = Fitter(db, presets.fit_settings(presets.method, budget))
            lib, ui = [], []
            for i, sketch in enumerate(sketches):
                with Stopwatch() as sw:
                    fitter.fit(sketch)
                lib.append(sw.seconds / budget)
                state = H.update_strokes(db, None, [np.asarray(s.points) for s in sketch.strokes], "any", False, presets)
                with Stopwatch() as sw:
                    for _ in fit_stream(db, state, presets.method, budget, out_dir=str(Path(d) / f"ui{i}")):
                        pass
                ui.append(sw.seconds / budget)
            for name, r in (("library (Fitter.fit)", lib), ("UI page (fit_stream)", ui)):
                r = np.array(r)
                rows.append((name, budget, np.median(r), np.percentile(r, 95), r.max()))
    print(f"{args.sketches} held-out sketches, default database, {presets.method}, {presets.alternatives} depth "
          f"alternatives, one torch thread; load average at the end {load_average()}\n")
    print("| path | budget s | wall / budget, median | p95 | max |\n|---|---:|---:|---:|---:|")
    for name, b, med, p95, mx in rows:
        print(f"| {name} | {b:g} | {med:.3f} | {p95:.3f} | {mx:.3f} |")


if __name__ == "__main__":
    main()
