"""Batch fitting: sketch files in, DESIGN.md result files (+ BVH, PNG, summary CSV) out.

Each sketch is fitted by the one :class:`~sketchfit.fitting.fitter.Fitter` (the path the UI
runs too) and written as DESIGN.md's result file, a BVH, a GLB and a PNG overlay
(:func:`write_outputs`).

:func:`run_fit` fits many: every output is written atomically, a sketch whose result
file already exists (and reads back) and was fitted with the same settings and database
is skipped, so a killed run resumes where it stopped (one fitted with other settings is
fitted again, the difference named: :func:`fitted_differently`); a sketch that fails is reported with its reason and the others go on; with
``jobs > 1`` sketches are spread over worker processes (each loads the database once and
runs torch on one thread). The summary CSV is rebuilt at the end from the result files
of all inputs, in input order, so a resumed run ends with the same summary as an
uninterrupted one (timings aside).
"""

from __future__ import annotations

import csv
import dataclasses
import glob
import io
import os
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path


from ..errors import ConfigError, FormatError, SketchfitError
from ..formats.atomic import write_atomic
from ..formats.records import FitResult
from ..formats.sketchfile import load_sketch
from ..refine.registry import load_plugins
from .evaluate import RESULT_SUFFIX, load_result
from .fitter import FitSettings
from .worker import (WorkerStartError, failure_reason, fit_one, load_db, process_database, start_worker,
                     write_character, write_outputs)


@dataclass(frozen=True)
class FitConfig(FitSettings):
    """A batch-fitting run (``sketchfit fit --config``; command-line flags override): the
    :class:`~sketchfit.fitting.fitter.FitSettings` (method, seed, top_k, time_budget_s,
    alternatives, refine) and

    Attributes:
        sketches: sketch files or glob patterns (relative to the config file).
        database: a database file (None: the default database, built on first use).
        out: output folder.
        jobs: worker processes.
        scheduler: a Dask scheduler to fit on instead (``local:N`` for a local cluster of N
            workers, or an address such as ``tcp://host:8786``; :mod:`sketchfit.fitting.dask_fit`),
            or None.
        rig: the user's character, a BVH or a glTF/GLB with a skin (:mod:`sketchfit.rig`):
            every fit is also written onto it as ``<stem>.rig.bvh`` or ``<stem>.rig.glb``, and
            results fitted earlier are written onto it again (the rig may be new).
        rig_map: a YAML joint map for the rig (default: the built-in maps, then its joint names).
    """

    sketches: tuple[str, ...] = ()
    database: str | None = None
    out: str = "fit_out"
    jobs: int = 1
    scheduler: str | None = None
    rig: str | None = None
    rig_map: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        if self.scheduler is not None:
            from ..cluster import check_scheduler

            check_scheduler(self.scheduler)  # before any work: empty, malformed, too many workers

    @property
    def settings(self) -> FitSettings:
        """The fitting settings alone."""
        return FitSettings(**{f.name: getattr(self, f.name) for f in dataclasses.fields(FitSettings)})


def load_fit_config(path: str | Path) -> FitConfig:
    """Read a fitting config; sketch patterns, database, out and plugin files (``.py``) are
    relative to the file."""
    from ..config import from_dict, read_document

    base = Path(path).resolve().parent

    def rel(p: str | None) -> str | None:
        return None if p is None else (p if Path(p).is_absolute() else os.path.normpath(base / p))

    doc = read_document(path)
    try:
        if isinstance(doc.get("plugins"), list):  # imported first: the stages they register are checked below
            doc["plugins"] = [rel(m) if isinstance(m, str) and m.endswith(".py") else m for m in doc["plugins"]]
            load_plugins([m for m in doc["plugins"] if isinstance(m, str)])
        cfg = from_dict(FitConfig, doc)
    except (ConfigError, ValueError) as e:
        raise ConfigError(f"{path}: {e}") from None

    return dataclasses.replace(cfg, sketches=tuple(rel(s) for s in cfg.sketches),
                               database=rel(cfg.database) if cfg.database else None, out=rel(cfg.out),
                               rig=rel(cfg.rig), rig_map=rel(cfg.rig_map))


def expand_sketches(patterns) -> list[Path]:
    """Sketch files from paths and glob patterns, in order, each once."""
    out: list[Path] = []
    for pat in patterns:
        hits = sorted(glob.glob(pat)) if any(c in pat for c in "*?[") else [pat]
        if not hits:
            raise ConfigError(f"no sketch file matches {pat!r}")
        for h in hits:
            p = Path(h)
            if p.is_dir():
                out += sorted(p.glob("*.json"))
            elif p not in out:
                out.append(p)
    seen: set[Path] = set()
    return [p for p in out if not (p in seen or seen.add(p))]


# ----------------------------------------------------------------------------- one sketch


def _fit_file(path: str, cfg: FitConfig, out: str, db=None) -> tuple[str, str | None]:
    """Fit one file (against ``db``, or this worker process's database) and write its outputs;
    returns (path, why it failed or None)."""
    p = Path(path)
    try:
        sketch = load_sketch(p)
        outcome = fit_one(db if db is not None else process_database(cfg.database), sketch, cfg.settings, str(p))
        if outcome.error is None:
            write_outputs(sketch, outcome.result, Path(out), p.stem, cfg.rig, cfg.rig_map)
        return path, outcome.error
    except WorkerStartError:
        raise  # the run's failure, not this sketch's: the parent stops the pool
    except Exception as e:  # noqa: BLE001 - one bad sketch must not stop a batch
        return path, failure_reason(e)


def _worker_init(db_path: str | None) -> None:
    """A pool worker's start (:func:`~sketchfit.fitting.worker.start_worker`); a database that
    does not load fails the first task (one line in the parent, not a traceback per worker)."""
    start_worker(db_path, keep_error=True)


# ----------------------------------------------------------------------------- many sketches


def _done(out: Path, stem: str) -> tuple[FitResult | None, str | None]:
    """The result a previous run wrote for ``stem`` (read by the reader ``sketchfit score``
    uses), or None and why not when there is a file that is not a readable result."""
    f = out / f"{stem}{RESULT_SUFFIX}"
    if not f.is_file():
        return None, None
    try:
        return load_result(f), None
    except (FormatError, OSError, UnicodeDecodeError) as e:
        return None, str(e)


def _flat(doc: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in doc.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _database_file(name: str | None) -> Path:
    from ..database.store import default_database_path

    return (default_database_path() if name in (None, "", "default") else Path(name)).resolve()


def fitted_differently(result: FitResult, cfg: FitConfig) -> str | None:
    """How ``result`` was fitted otherwise than ``cfg`` would fit it now: the settings that
    differ (``refine.pso.particles: 20 -> 40``) and the database, or None when it is the same.
    A result without recorded settings (older files) is compared by method and seed."""
    want = cfg.settings.to_json()
    if result.settings is not None:
        old, new = _flat(result.settings), _flat(want)
        diffs = [f"{k}: {old.get(k)} -> {new.get(k)}" for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    else:
        diffs = [f"{k}: {a} -> {b}" for k, a, b in (("method", result.method, cfg.method), ("seed", result.seed, cfg.seed))
                 if a != b]
    if result.database is not None and _database_file(result.database) != _database_file(cfg.database):
        diffs.append(f"database: {result.database} -> {cfg.database or 'default'}")
    if not diffs:
        return None
    return "; ".join(diffs[:4]) + (f" and {len(diffs) - 4} more" if len(diffs) > 4 else "")


SUMMARY_COLUMNS = ("file", "status", "score", "start_score", "method", "retrieval_ms", "refinement_ms",
                   "top1_clip", "top1_frame", "error")


@dataclass(frozen=True)
class FitReport:
    done: int
    skipped: int
    failed: tuple[tuple[str, str], ...]
    summary: Path
    interrupted: bool = False


def check_output_names(files: list[Path], out: Path) -> None:
    """Refuse, before any work, inputs whose outputs would overwrite each other: outputs are
    named by the input's stem, so ``a/walk.json`` and ``b/walk.json`` (or ``walk.json`` and
    ``walk.sketch``) would both write ``walk.result.json``.

    Raises:
        ConfigError: naming both inputs and the output they share.
    """
    seen: dict[str, Path] = {}
    for f in files:
        key = f.stem
        if key in seen:
            raise ConfigError(f"{display(seen[key])} and {display(f)} would both write "
                              f"{display(out / (key + RESULT_SUFFIX))}: outputs are named by the file's stem; "
                              "rename one, or fit them into separate --out folders")
        seen[key] = f


def display(path: str | Path) -> str:
    """A path as text that always encodes (bytes that are not UTF-8 shown as ``\\xNN``)."""
    return os.fsencode(str(path)).decode("utf-8", "backslashreplace")


def run_fit(cfg: FitConfig, progress: Callable[[int, int], None] | None = None,
            on_error: Callable[[str, str], None] | None = None,
            on_notice: Callable[[str, str], None] | None = None) -> FitReport:
    """Fit every sketch of ``cfg`` (see the module docstring).

    Args:
        progress: called with (done, total) as sketches finish.
        on_error: called with (file, reason) for each sketch that fails.
        on_notice: called with (file, message) for what the user should know but is not a
            failure (an earlier result file that does not read back, fitted again).

    Raises:
        ConfigError: no sketches, or two inputs whose outputs would collide.
        SketchfitError: the worker processes could not start (e.g. a bad database).
    """
    files = expand_sketches(cfg.sketches)
    if not files:
        raise ConfigError("no sketch files given")
    if cfg.rig is not None:  # a rig that cannot be posed fails the run before any fit
        from ..rig.character import character_for

        character_for(cfg.rig, cfg.rig_map)
    out = Path(cfg.out)
    check_output_names(files, out)
    made = not out.exists()
    out.mkdir(parents=True, exist_ok=True)
    try:
        return _run_fit(cfg, files, out, progress, on_error, on_notice)
    except SketchfitError:  # nothing could be fitted (no workers, no scheduler): no empty folder left
        if made and not any(out.iterdir()):
            out.rmdir()
        raise


def _run_fit(cfg: FitConfig, files: list[Path], out: Path, progress, on_error, on_notice) -> FitReport:
    results = {}
    for f in files:  # finished earlier: skipped, read once; unreadable or fitted otherwise: fitted again
        results[f], why = _done(out, f.stem)
        if why is not None and on_notice:
            on_notice(display(f), f"the earlier result does not read back ({why}); fitting it again")
        other = fitted_differently(results[f], cfg) if results[f] is not None else None
        if other is not None:
            results[f] = None
            if on_notice:
                on_notice(display(f), f"fitted before with other settings ({other}); fitting it again")
    todo = [f for f in files if results[f] is None]
    skipped = len(files) - len(todo)
    if cfg.rig is not None:  # fitted earlier: the (perhaps new) character takes their poses too
        for f in files:
            if results[f] is not None:
                write_character(results[f], out, f.stem, cfg.rig, cfg.rig_map)
    failed: dict[str, str] = {}
    n_done = 0
    if progress:
        progress(0, len(todo))

    def record(path: str, err: str | None) -> None:
        nonlocal n_done
        n_done += 1
        if err is not None:
            failed[path] = err
            if on_error:
                on_error(path, err)
        if progress:
            progress(n_done, len(todo))

    interrupted = False
    if todo:
        try:
            if cfg.scheduler is not None:
                from .dask_fit import fit_on_dask

                fit_on_dask(todo, cfg, out, record)
            elif cfg.jobs == 1 or len(todo) == 1:
                db = load_db(cfg.database)  # here, not this process's worker database: nothing kept
                for f in todo:
                    record(*_fit_file(str(f), cfg, str(out), db))
            else:
                _fit_in_pool(todo, cfg, out, record)
        except KeyboardInterrupt:
            interrupted = True
    rows = []
    for f in files:
        res = results[f] if results[f] is not None else _done(out, f.stem)[0]
        if res is None:
            cut_short = interrupted and str(f) not in failed
            rows.append({"file": display(f), "status": "interrupted" if cut_short else "failed",
                         "error": failed.get(str(f), "not fitted: interrupted" if interrupted else "no result")})
            continue
        top = res.candidates[0] if res.candidates else None
        rows.append({"file": display(f), "status": "ok", "score": f"{res.score:.6f}",
                     "start_score": f"{res.start_score:.6f}", "method": res.method,
                     "retrieval_ms": f"{res.retrieval_ms:.1f}", "refinement_ms": f"{res.refinement_ms:.1f}",
                     "top1_clip": top.clip if top else "", "top1_frame": top.frame if top else "", "error": ""})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, restval="")
    w.writeheader()
    w.writerows(rows)
    summary = write_atomic(out / "summary.csv", buf.getvalue())
    return FitReport(n_done - len(failed), skipped, tuple(failed.items()), summary, interrupted)


def _fit_in_pool(todo: list[Path], cfg: FitConfig, out: Path, record) -> None:
    """Fit ``todo`` on ``cfg.jobs`` worker processes, recording each as it finishes. On Ctrl-C
    (KeyboardInterrupt) or a worker that cannot start, queued work is cancelled and the
    workers are stopped before the exception goes on."""
    import multiprocessing as mp
    from concurrent.futures import as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = ProcessPoolExecutor(cfg.jobs, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                               initargs=(cfg.database,))
    try:
        futures = [pool.submit(_fit_file, str(f), cfg, str(out)) for f in todo]
        for fut in as_completed(futures):
            try:
                record(*fut.result())
            except BrokenProcessPool as e:  # a worker died (killed, out of memory): say which sketches
                raise SketchfitError(f"a worker process died ({e}); the sketches it had are not fitted: "
                                     "run again to resume") from None
    except BaseException:
        _stop_pool(pool)
        raise
    pool.shutdown(wait=True)


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the workers now (they hold no file half-written: every
    output is written atomically)."""
    procs = list(getattr(pool, "_processes", {}).values())  # the executor has no public kill
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    for p in procs:
        p.join(timeout=5)
        if p.is_alive():
            p.kill()
