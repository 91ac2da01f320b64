"""How a build's tasks run: the :data:`TaskMap` interface, its loop (:func:`run_windowed`) and
the default map on threads here (:func:`local_map`); :mod:`.dask_build` has a cluster's."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor, as_completed

import torch

Progress = Callable[[str, int, int], None]
#: ``map_tasks(fn, args_list, stage, progress)``: ``fn(*args)`` for each args tuple, yielded
#: as ``(index, result)`` in any order (:func:`local_map`, or a Dask cluster's: :mod:`.dask_build`)
TaskMap = Callable[[Callable, list, str, "Progress | None"], "Iterator[tuple[int, object]]"]


def run_windowed(submit: Callable[[int], object], first_done: Callable[[list], object],
                 cancel: Callable[[list], None], total: int, width: int, stage: str,
                 progress: Progress | None = None) -> Iterator[tuple[int, object]]:
    """Tasks ``0 .. total - 1`` with at most ``width`` in flight (results are not piled up),
    yielded as ``(index, result)`` as they finish: the loop of every :data:`TaskMap`.

    Args:
        submit: ``submit(i)`` starts task i and returns its future (``.result()``);
        first_done: one finished future of a list of them; cancel: cancels futures (on an
            exception or Ctrl-C, those still in flight).
    """
    in_flight: dict = {}
    nxt = done = 0
    if progress:
        progress(stage, 0, total)
    try:
        while done < total:
            while nxt < total and len(in_flight) < width:
                in_flight[submit(nxt)] = nxt
                nxt += 1
            fut = first_done(list(in_flight))
            i = in_flight.pop(fut)
            done += 1
            if progress:
                progress(stage, done, total)
            yield i, fut.result()
    except BaseException:
        cancel(list(in_flight))
        raise


def local_map(threads: int | None = None) -> TaskMap:
    """The default :data:`TaskMap`: the tasks on ``threads`` threads here (default one per
    core, two in flight per thread), each torch operation on one thread, as a Dask worker
    runs them. Torch's kernels split their sums differently with more threads (one float16
    value in 8.6 billion differed at a million entries), so this keeps a build's bits
    independent of where its tasks ran. While the tasks run, torch's thread count is 1 for
    the whole process."""
    n = threads or os.cpu_count() or 1

    def map_tasks(fn: Callable, args_list: list, stage: str, progress: Progress | None = None):
        before = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            with ThreadPoolExecutor(max_workers=n) as pool:
                yield from run_windowed(lambda i: pool.submit(fn, *args_list[i]), lambda fs: next(as_completed(fs)),
                                        lambda fs: [f.cancel() for f in fs], len(args_list), 2 * n, stage, progress)
        finally:
            torch.set_num_threads(before)

    map_tasks.in_process = True  # its tasks read this process's arrays (rowtasks: no copies)
    return map_tasks
