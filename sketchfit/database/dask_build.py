"""Database builds on a Dask cluster: ``sketchfit build-db --config C --scheduler ADDRESS | local:N``.

:func:`~sketchfit.database.build.build_database` runs its work as tasks through a
:data:`~sketchfit.database.build.TaskMap`: one per source clip (reading, retargeting,
frame selection, mirroring), then one per block of poses (placing the entries, then
describing them). :func:`dask_map` runs those tasks on a cluster's workers; the client
merges the results in a fixed order (clips in config order, every entry at the row its
trunk length gives it). The LSH keys and the first stage's projection are tasks too
(:mod:`~sketchfit.database.rowtasks`), which read their rows from the descriptors' scratch
file. The client sorts the LSH tables, fits the first stage's directions and writes the file
atomically. So the file has the same arrays, and the same checksum, as a build without Dask.

Every worker needs the source files at the paths the config names, and the output's
folder (where the scratch file lies), both at the same paths: folders all of them can read.
Only the client writes the database file. At most two tasks
per worker thread are in flight at a time: a block's descriptors (tens of MB at dense
views) are not piled up in the workers' memory. A task whose worker died runs again
elsewhere; on Ctrl-C the client cancels what is left and writes nothing.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable, Iterator

from ..cluster import distributed_module
from .tasks import run_windowed


def _run(fn: Callable, args: tuple):
    """A build task on a worker, with one torch thread (the worker runs one task at a time)."""
    import torch

    torch.set_num_threads(1)
    return fn(*args)


def dask_map(client, window: int | None = None):
    """A :data:`~sketchfit.database.build.TaskMap` that runs each task on ``client``'s cluster.

    Args:
        window: tasks in flight at once (default two per worker thread, at least 2).
    """
    distributed = distributed_module()

    def first_done(futures: list):
        return next(iter(distributed.wait(futures, return_when="FIRST_COMPLETED").done))

    def map_tasks(fn: Callable, args_list: list, stage: str, progress=None) -> Iterator[tuple[int, object]]:
        width = window or max(2, 2 * sum(client.nthreads().values()))
        run = uuid.uuid4().hex[:12]
        key = f"sketchfit-build-{stage.replace(' ', '-')}-{run}"

        def submit(i: int):
            return client.submit(_run, fn, args_list[i], key=f"{key}-{i}", pure=False, retries=1)

        yield from run_windowed(submit, first_done, lambda fs: client.cancel(fs, force=True), len(args_list), width,
                                stage, progress)

    return map_tasks
