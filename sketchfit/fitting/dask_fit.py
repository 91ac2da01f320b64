"""Batch fitting on a Dask cluster: ``sketchfit fit ... --scheduler ADDRESS | local:N``.

One task per sketch. Every worker loads the database once, from a path every worker can
read (a worker plugin: :class:`DatabasePlugin`); the client reads the sketch files and
sends the sketches, so the workers need only the database. Results stream back as tasks
finish, and the client writes each one's outputs atomically, as a local run does
(:func:`~sketchfit.fitting.worker.write_outputs`). So resume, per-sketch failures, the summary
and the exit codes are those of :func:`~sketchfit.fitting.batch.run_fit`. A worker that dies
during a task has the task run again elsewhere (Dask's own rescheduling, plus one retry).
On Ctrl-C the client cancels what is left; nothing is half-written, because only the client
writes.

``local:N`` starts a ``LocalCluster`` of N single-threaded worker processes on this machine;
any other value is the address of a running ``dask.distributed`` scheduler
(``tcp://host:8786``). Needs the ``dask`` extra (``pip install -e ".[dask]"``).
"""

from __future__ import annotations

import uuid
from pathlib import Path

from ..cluster import dask_client, distributed_module
from ..errors import SketchfitError
from ..formats.sketchfile import load_sketch
from .worker import failure_reason, fit_one, process_database, write_outputs


def database_path(path: str | None) -> str:
    """The database file every worker loads: the given one, or the default database's file
    (built here first if it is not there yet)."""
    if path:
        return str(Path(path).resolve())
    from ..database.store import default_database, default_database_path

    if not default_database_path().is_file():
        default_database()
    return str(default_database_path())


try:  # the plugin's base class, where Dask is installed (it is optional)
    from distributed import WorkerPlugin as _PluginBase
except ImportError:  # pragma: no cover - without the extra, --scheduler says how to install it
    _PluginBase = object


class DatabasePlugin(_PluginBase):
    """A Dask worker plugin: load the database from ``path`` once per worker process, with one
    torch thread (the worker's tasks run one at a time): :func:`~sketchfit.fitting.worker.process_database`."""

    name = "sketchfit-database"

    def __init__(self, path: str):
        self.path = path

    def setup(self, worker=None) -> None:
        import torch

        torch.set_num_threads(1)
        process_database(self.path)


def fit_task(name: str, sketch, settings, db_path: str):
    """One sketch on a worker: ``("ok", result)`` or ``("error", reason)`` (a bad sketch is
    the sketch's failure, not the run's)."""
    try:
        db = process_database(db_path)  # loaded by the plugin; a worker that joined without it loads it now
    except Exception as e:  # noqa: BLE001 - the sketch's failure, said as every worker says it
        return "error", failure_reason(e)
    outcome = fit_one(db, sketch, settings, name)
    return ("ok", outcome.result) if outcome.error is None else ("error", outcome.error)


def fit_on_dask(todo: list[Path], cfg, out: Path, record) -> None:
    """Fit ``todo`` on ``cfg.scheduler``'s workers; the client writes each result as it comes
    and records it (see the module docstring)."""
    distributed = distributed_module()
    db_path = database_path(cfg.database)
    futures = {}
    run = uuid.uuid4().hex[:12]
    with dask_client(cfg.scheduler) as client:
        try:
            client.register_plugin(DatabasePlugin(db_path), name=DatabasePlugin.name)
            for f in todo:
                try:
                    sketch = load_sketch(f)
                except (SketchfitError, ValueError, OSError) as e:
                    record(str(f), str(e))
                    continue
                fut = client.submit(fit_task, str(f), sketch, cfg.settings, db_path,
                                    key=f"sketchfit-fit-{run}-{len(futures)}", pure=False, retries=1)
                futures[fut] = (f, sketch)
            for fut in distributed.as_completed(list(futures)):
                f, sketch = futures[fut]
                try:
                    status, value = fut.result()
                except Exception as e:  # noqa: BLE001 - a task that failed on every try: the sketch's failure
                    record(str(f), failure_reason(e))
                    continue
                if status == "ok":
                    try:
                        write_outputs(sketch, value, out, f.stem, cfg.rig, cfg.rig_map)
                    except OSError as e:
                        record(str(f), str(e))
                        continue
                    record(str(f), None)
                else:
                    record(str(f), value)
        except BaseException:
            client.cancel(list(futures), force=True)
            raise
