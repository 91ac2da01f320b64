"""Dask clusters for batch work (``--scheduler``): fits (:mod:`sketchfit.fitting.dask_fit`)
and database builds (:mod:`sketchfit.database.dask_build`).

``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on this machine
(bound to 127.0.0.1, no dashboard); any other value is the address of a running
``dask.distributed`` scheduler (``tcp://host:8786``). Needs the ``dask`` extra
(``pip install -e ".[dask]"``).

What is checked before any work: ``local:N`` at most :func:`max_local_workers` (the cores this
process may run on: the work is CPU-bound, more workers only share them); an address is a
``tcp://`` (or ``tls://``) one whose port answers within :data:`CONNECT_TIMEOUT_S` (a refused port fails at
once, not after the client's whole timeout); an empty value is an error, not "fit here".
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket
import threading
from urllib.parse import urlsplit

from .errors import SketchfitError


def distributed_module():
    """``dask.distributed``, or an error that says how to install it."""
    try:
        import distributed
    except ImportError:
        raise SketchfitError("--scheduler needs Dask: pip install -e \".[dask]\" (or pip install "
                             "\"dask[distributed]\")") from None
    return distributed


#: seconds to wait for a scheduler's port to answer (and then for the client to connect)
CONNECT_TIMEOUT_S = 10.0


def max_local_workers() -> int:
    """The most workers ``local:N`` starts: the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def check_scheduler(scheduler: str) -> int | tuple[str, int]:
    """``local:N``'s worker count, or an address's ``(host, port)``, checked (see the module docstring).

    Raises:
        SketchfitError: empty, a malformed or too large ``local:N``, not a ``tcp://host:port``.
    """
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise SketchfitError("--scheduler is empty: give local:N or a scheduler's address (tcp://host:8786), "
                             "or leave it out to fit here")
    if scheduler.startswith("local:"):
        try:
            n = int(scheduler.split(":", 1)[1])
        except ValueError:
            n = 0
        if n < 1:
            raise SketchfitError(f"--scheduler local:N needs a whole number of workers >= 1, got {scheduler!r}")
        most = max_local_workers()
        if n > most:
            raise SketchfitError(f"--scheduler {scheduler}: at most {most} local workers on this machine "
                                 f"(its cores); use local:{most}, or a cluster's scheduler for more")
        return n
    parts = urlsplit(scheduler if "://" in scheduler else f"tcp://{scheduler}")
    try:
        port = parts.port
    except ValueError:
        port = None
    if parts.scheme not in ("tcp", "tls") or not parts.hostname or port is None:
        raise SketchfitError(f"--scheduler {scheduler!r}: expected local:N or tcp://host:port (or tls://host:port)")
    return parts.hostname, port


def connect(scheduler: str):
    """A client for ``scheduler`` (``local:N`` or an address) and the local cluster it started (or None).

    Raises:
        SketchfitError: see :func:`check_scheduler`; an unreachable scheduler, Dask not installed.
    """
    target = check_scheduler(scheduler)
    distributed = distributed_module()
    if isinstance(target, int):
        n = target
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
    try:  # the port first: a refused one is refused at once
        socket.create_connection(target, timeout=CONNECT_TIMEOUT_S).close()
    except OSError as e:
        raise SketchfitError(f"cannot reach the Dask scheduler at {scheduler}: {e.strerror or e}") from None
    try:
        return distributed.Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S:g}s"), None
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
