"""A progress bar for long builds, on stderr: the ``progress(stage, done, total)`` callback that
:func:`sketchfit.database.build.build_database` and friends take."""

from __future__ import annotations

import sys
from typing import Callable


def progress_bar() -> Callable[[str, int, int], None]:
    """A tqdm callback ``(stage, done, total)``: one bar per stage, closed when it is done."""
    from tqdm import tqdm

    bars: dict = {}

    def update(stage: str, done: int, total: int) -> None:
        bar = bars.get(stage)
        if bar is None:
            bar = bars[stage] = tqdm(total=total, desc=stage, unit="", leave=True, file=sys.stderr)
        bar.n = done
        bar.refresh()
        if done >= total:
            bar.close()

    return update
