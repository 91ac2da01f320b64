"""Dask clusters for batch work (``--scheduler``): fits (:mod:`sketchfit.fitting.dask_fit`)
and database builds (:mod:`sketchfit.database.dask_build`).

``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on this machine
(bound to 127.0.0.1, no dashboard); any other value is the address of a running
``dask.distributed`` scheduler (``tcp://host:8786``). Needs the ``dask`` extra
(``pip install -e ".[dask]"``).
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading

from .errors import SketchfitError


def distributed_module():
    """``dask.distributed``, or an error that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise SketchfitError("--scheduler needs Dask: pip install -e \".[dask]\" (or pip install "
                             "\"dask[distributed]\")") from None
    return distributed


def connect(scheduler: str):
    """A client for ``scheduler`` (``local:N`` or an address) and the local cluster it started (or None).

    Raises:
        SketchfitError: a malformed ``local:N``, an unreachable scheduler, Dask not installed.
    """
    distributed = distributed_module()
    if scheduler.startswith("local:"):
        try:
            n = int(scheduler.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise SketchfitError(f"--scheduler local:N needs a whole number of workers >= 1, got {scheduler!r}")
        # the workers start with Ctrl-C ignored (an ignored signal stays ignored in a child):
        # a terminal's SIGINT reaches the whole process group, and the client, which handles
        # it, closes the cluster; otherwise every worker prints its own traceback
        main = threading.current_thread() is threading.main_thread()
        before = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               dashboard_address=None, host="127.0.0.1",
                                               silence_logs=logging.ERROR)  # not a task cancelled on Ctrl-C
        finally:
            if main:
                signal.signal(signal.SIGINT, before)
        return distributed.Client(cluster), cluster
    try:
        return distributed.Client(scheduler, timeout="20s"), None
    except OSError as e:
        raise SketchfitError(f"cannot reach the Dask scheduler at {scheduler}: {e}") from None


@contextlib.contextmanager
def dask_client(scheduler: str):
    """A client for ``scheduler`` (see :func:`connect`), closed on the way out, with the local
    cluster it started."""
    client, cluster = connect(scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
