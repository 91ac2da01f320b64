"""Server-side latency of one stroke in the sketching UI: the page's stroke list in, the hint layer out.

    python scripts/bench_ui.py [--db FILE] [--strokes 21]

Times :func:`sketchfit.ui.handlers.update_strokes` (retrieval) plus
:func:`sketchfit.ui.handlers.hints` (the 20 shadow poses as JSON) for each stroke of
hand-like sketches of random entries, on the default database unless ``--db``; prints
the median and the maximum (target: <= 150 ms per stroke).
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from common import Stopwatch

from sketchfit.database.store import default_database, load_database
from sketchfit.fitting.noise import NoiseConfig, draw_strokes
from sketchfit.render.frames import CanvasFrame
from sketchfit.ui import handlers as H


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--db", default=None)
    ap.add_argument("--strokes", type=int, default=21)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    db = load_database(args.db) if args.db else default_database()
    rng = np.random.default_rng(args.seed)
    times, first = [], True
    while len(times) < args.strokes:
        e = int(rng.integers(db.num_entries))
        px = CanvasFrame(scale=rng.uniform(0.9, 1.4), image=db.frame).place(db.entry_pixels(e)[0].numpy())
        strokes = draw_strokes(px, rng, NoiseConfig())
        state = None
        for k in range(1, 8):
            with Stopwatch() as sw:
                state = H.update_strokes(db, state, strokes[:k])
                H.hints(db, state.state)
            ms = 1e3 * sw.seconds
            if first:
                first = False  # the first call warms caches up: not a stroke a user waits for twice
                continue
            times.append(ms)
    times = times[: args.strokes]
    print(f"database: {db.num_entries:,} entries; {len(times)} strokes")
    print("| per stroke (server) | median ms | max ms |")
    print("|---|---:|---:|")
    print(f"| retrieval + hint layer | {statistics.median(times):.1f} | {max(times):.1f} |")


if __name__ == "__main__":
    main()
