"""Torch's thread count for the command line and the app: one, unless ``OMP_NUM_THREADS`` (or
``SKETCHFIT_THREADS``) says otherwise.

A fit and a stroke's retrieval are many small tensor operations (a few poses, a few thousand
entries at a time): a second thread saves little when the machine is idle and costs several
times over when another process wants the cores, as the threads then wait on each other.
Measured on this 2-core machine (``scripts/bench_fit_time.py --threads N``, the library default
fit, 6 sketches; a stroke through the app's handler, 140 strokes), idle and with one other busy
process:

=====================  ==========  ==========  ===========  ===========
                       fit, idle   fit, busy   stroke idle  stroke busy
=====================  ==========  ==========  ===========  ===========
1 thread               0.94 s      0.96-1.14   15-17 ms     16 ms
2 threads (default)    1.20 s      3.8-4.0 s   14-34 ms     72-80 ms
=====================  ==========  ==========  ===========  ===========

Builds already run one torch thread per task, one task per core
(:func:`sketchfit.database.build.local_map`); ``--jobs`` and Dask workers one thread each.
"""

from __future__ import annotations

import os

import torch


def use_measured_threads() -> int:
    """Set torch's threads to 1 unless the environment chose (``SKETCHFIT_THREADS``, then
    ``OMP_NUM_THREADS``); returns the count in use."""
    told = os.environ.get("SKETCHFIT_THREADS")
    if told is not None:
        try:
            n = int(told)
        except ValueError:
            n = 0
        if n >= 1:
            torch.set_num_threads(n)
        return torch.get_num_threads()
    if os.environ.get("OMP_NUM_THREADS") is None:
        torch.set_num_threads(1)
    return torch.get_num_threads()
