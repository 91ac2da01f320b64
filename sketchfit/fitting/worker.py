"""The one worker: what a process that fits sketches does, whoever started it.

Three kinds of process fit sketches away from the one that asked: the worker pool of
``sketchfit fit --jobs N`` (:mod:`sketchfit.fitting.batch`), the Dask workers of
``--scheduler`` (:mod:`sketchfit.fitting.dask_fit`) and the app's low-priority fitting
processes (:mod:`sketchfit.ui.fitproc`). They differ in how work reaches them (a pool's
task, a Dask task, a pipe) and are the same inside, all written here:

* :func:`start_worker`: Ctrl-C is the parent's, the worker ends with its parent, an
  optional lower CPU priority, one torch thread (a worker is one of several on the
  machine), and the database loaded once per process (:func:`process_database`).
* :func:`fit_one`: one sketch through the :class:`~sketchfit.fitting.fitter.Fitter`, its
  failure as a :class:`FitOutcome` instead of an exception: one bad sketch never ends a
  worker or a batch.
* :func:`failure_reason`: the one wording of a failure, in the summary CSV, on the
  command line and on the app's page alike.
* :func:`write_outputs`: the files of one fitted sketch, the result file last.
"""

from __future__ import annotations

import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from ..errors import SketchfitError
from ..formats.atomic import write_atomic, write_json
from ..formats.records import FitResult
from ..formats.sketch import Sketch
from ..mocap.bvh import write_bvh
from ..render.mannequin import alternative_clips, write_glb
from .fitter import FitSettings, Fitter
from .overlay import overlay_png

#: this process's database (:func:`process_database`), the path it came from, and why it
#: did not load (kept by :func:`start_worker` to report with the first task)
_DB = None
_DB_PATH: str | None = None
_START_ERROR: str | None = None


class WorkerStartError(SketchfitError):
    """A worker could not start (its database did not load)."""


def load_db(path: str | None):
    """The database of a file, or the default one (None)."""
    from ..database.store import default_database, load_database

    return load_database(path) if path else default_database()


def process_database(path: str | None):
    """This process's database, loaded from ``path`` on first use and kept (a worker fits many
    sketches against one database); another path loads that one instead.

    Raises:
        WorkerStartError: :func:`start_worker` could not load it (the first task says why).
    """
    global _DB, _DB_PATH
    if _START_ERROR is not None:
        raise WorkerStartError(_START_ERROR)
    if _DB is None or _DB_PATH != path:
        _DB, _DB_PATH = load_db(path), path
    return _DB


def failure_reason(e: BaseException) -> str:
    """A failed fit in words: our errors, bad values and files by their message; anything
    else (a bug) with its type, so that it is not mistaken for a problem of the input."""
    text = str(e)
    if isinstance(e, (SketchfitError, ValueError, OSError)) and text:
        return text
    return f"the fit failed: {type(e).__name__}{': ' + text if text else ''}"


def die_with_parent(signal_on_death: bool = True) -> None:
    """End this worker when the process that started it goes (even by SIGKILL): the kernel's
    parent-death signal where there is one (Linux; it comes when the *thread* that started the
    worker ends: ``signal_on_death=False`` for workers started from short-lived threads), and a
    thread watching the parent's pid."""
    parent = os.getppid()
    if signal_on_death and sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, daemon=True, name="sketchfit-parent-watch").start()


def start_worker(db_path: str | None, niceness: int = 0, parent_death_signal: bool = True,
                 keep_error: bool = False):
    """Make this process a fitting worker (see the module docstring) and load its database.

    Args:
        db_path: the database file (None: the default database).
        niceness: added to the process's nice value (the app's fitting processes: 10).
        parent_death_signal: see :func:`die_with_parent`.
        keep_error: keep a database that does not load as the reason every task then fails
            with (:class:`WorkerStartError`: a pool's initializer must not raise) instead of
            raising it here.

    Returns:
        The database, or None when it did not load and ``keep_error`` is set.
    """
    global _START_ERROR
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops its workers
    die_with_parent(parent_death_signal)
    if niceness:
        try:
            os.nice(niceness)
        except (AttributeError, OSError):
            pass
    torch.set_num_threads(1)
    _START_ERROR = None
    try:
        return process_database(db_path)
    except Exception as e:  # noqa: BLE001 - one line for the parent, not a traceback per worker
        if not keep_error:
            raise
        _START_ERROR = failure_reason(e)
        return None


@dataclass(frozen=True)
class FitOutcome:
    """What :func:`fit_one` gives: the result, or why there is none (never both)."""

    result: FitResult | None = None
    error: str | None = None


def fit_one(db, sketch: Sketch, settings: FitSettings, name: str, **fit_options) -> FitOutcome:
    """Fit one sketch with the :class:`~sketchfit.fitting.fitter.Fitter`; ``fit_options`` go
    to :meth:`~sketchfit.fitting.fitter.Fitter.fit` (``watch``, ``hold``). A failure is the
    outcome's ``error`` (:func:`failure_reason`), never an exception."""
    try:
        return FitOutcome(result=Fitter(db, settings).fit(sketch, name, **fit_options))
    except Exception as e:  # noqa: BLE001 - one bad sketch must not stop a worker
        return FitOutcome(error=failure_reason(e))


def write_outputs(sketch: Sketch, result: FitResult, out: Path, stem: str, rig: str | None = None,
                  rig_map: str | None = None) -> None:
    """``<stem>.png``, ``.bvh``, ``.glb``, with ``rig`` the pose on the user's character
    (``<stem>.rig.bvh`` or ``.rig.glb``: :mod:`sketchfit.rig.character`), then
    ``<stem>.result.json`` last (its presence marks the sketch done)."""
    write_atomic(out / f"{stem}.png", overlay_png(sketch, result))
    write_bvh(out / f"{stem}.bvh", result.pose.joint_rotations)
    write_glb(out / f"{stem}.glb", result.pose.joint_rotations, alternatives=alternative_clips(result.alternatives))
    if rig is not None:
        write_character(result, out, stem, rig, rig_map)
    write_json(out / f"{stem}.result.json", result.to_json())


def write_character(result: FitResult, out: Path, stem: str, rig: str, rig_map: str | None = None) -> Path:
    """The fitted pose on the user's character (the rig read once per process), written beside the result."""
    from ..rig.character import character_for, write_character_pose

    return write_character_pose(out, stem, character_for(rig, rig_map), result.pose.joint_rotations)
