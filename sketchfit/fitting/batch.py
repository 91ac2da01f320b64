"""Batch fitting: sketch files in, DESIGN.md result files (+ BVH, PNG, summary CSV) out.

Each sketch is fitted by the one :class:`~sketchfit.fitting.fitter.Fitter` (the path the UI
runs too) and written as DESIGN.md's result file, a BVH, a GLB and a PNG overlay
(:func:`write_outputs`).

:func:`run_fit` fits many: every output is written atomically, a sketch whose result
file already exists (and reads back) is skipped, so a killed run resumes where it
stopped; a sketch that fails is reported with its reason and the others go on; with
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
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import torch

from ..errors import ConfigError, FormatError, SketchfitError
from ..formats.atomic import write_atomic, write_json
from ..formats.glb import write_glb
from ..formats.jsonio import read_json
from ..formats.records import FitResult
from ..formats.sketch import Sketch
from ..formats.sketchfile import load_sketch
from ..mocap.bvh import write_bvh
from .evaluate import RESULT_MAX_BYTES
from .fitter import FitSettings, Fitter
from .overlay import overlay_png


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
    """

    sketches: tuple[str, ...] = ()
    database: str | None = None
    out: str = "fit_out"
    jobs: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")

    @property
    def settings(self) -> FitSettings:
        """The fitting settings alone."""
        return FitSettings(**{f.name: getattr(self, f.name) for f in dataclasses.fields(FitSettings)})


def load_fit_config(path: str | Path) -> FitConfig:
    """Read a fitting config; sketch patterns, database and out are relative to the file."""
    from ..config import load_config

    cfg = load_config(path, FitConfig)
    base = Path(path).resolve().parent

    def rel(p: str | None) -> str | None:
        return None if p is None else (p if Path(p).is_absolute() else os.path.normpath(base / p))

    return dataclasses.replace(cfg, sketches=tuple(rel(s) for s in cfg.sketches),
                               database=rel(cfg.database) if cfg.database else None, out=rel(cfg.out))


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


def write_outputs(sketch: Sketch, result: FitResult, out: Path, stem: str) -> None:
    """``<stem>.png``, ``.bvh``, ``.glb``, then ``<stem>.result.json`` last (its presence marks the sketch done)."""
    write_atomic(out / f"{stem}.png", overlay_png(sketch, result))
    write_bvh(out / f"{stem}.bvh", result.pose.joint_rotations)
    write_glb(out / f"{stem}.glb", result.pose.joints_camera)
    write_json(out / f"{stem}.result.json", result.to_json())


# ----------------------------------------------------------------------------- many sketches

_WORKER_DB = None


def _load_db(path: str | None):
    from ..database.store import default_database, load_database

    return load_database(path) if path else default_database()


def _worker_init(db_path: str | None) -> None:
    global _WORKER_DB
    torch.set_num_threads(1)
    _WORKER_DB = _load_db(db_path)


def _fit_file(path: str, cfg: FitConfig, out: str, db=None) -> tuple[str, str | None]:
    """Fit one file; returns (path, error message or None)."""
    db = db if db is not None else _WORKER_DB
    p = Path(path)
    try:
        sketch = load_sketch(p)
        result = Fitter(db, cfg.settings).fit(sketch, str(p))
        write_outputs(sketch, result, Path(out), p.stem)
        return path, None
    except (SketchfitError, ValueError, OSError) as e:
        return path, str(e)
    except Exception as e:  # noqa: BLE001 - one bad sketch must not stop a batch
        return path, f"{type(e).__name__}: {e}"


def _done(out: Path, stem: str) -> FitResult | None:
    """The result a previous run wrote for ``stem``, or None (none, or not a readable result: fit again)."""
    f = out / f"{stem}.result.json"
    if not f.is_file():
        return None
    try:
        return FitResult.from_json(read_json(f, RESULT_MAX_BYTES, what="result file"), f)
    except FormatError:
        return None


SUMMARY_COLUMNS = ("file", "status", "score", "start_score", "method", "retrieval_ms", "refinement_ms",
                   "top1_clip", "top1_frame", "error")


@dataclass(frozen=True)
class FitReport:
    done: int
    skipped: int
    failed: tuple[tuple[str, str], ...]
    summary: Path


def run_fit(cfg: FitConfig, progress: Callable[[int, int], None] | None = None,
            on_error: Callable[[str, str], None] | None = None) -> FitReport:
    """Fit every sketch of ``cfg`` (see the module docstring)."""
    files = expand_sketches(cfg.sketches)
    if not files:
        raise ConfigError("no sketch files given")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    results = {f: _done(out, f.stem) for f in files}  # finished earlier: skipped, read once
    todo = [f for f in files if results[f] is None]
    skipped = len(files) - len(todo)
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

    if todo:
        if cfg.jobs == 1 or len(todo) == 1:
            db = _load_db(cfg.database)
            for f in todo:
                record(*_fit_file(str(f), cfg, str(out), db))
        else:
            import multiprocessing as mp

            with ProcessPoolExecutor(cfg.jobs, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                     initargs=(cfg.database,)) as pool:
                futures = [pool.submit(_fit_file, str(f), cfg, str(out)) for f in todo]
                for fut in futures:
                    record(*fut.result())
    rows = []
    for f in files:
        res = results[f] if results[f] is not None else _done(out, f.stem)
        if res is None:
            rows.append({"file": str(f), "status": "failed", "error": failed.get(str(f), "no result")})
            continue
        top = res.candidates[0] if res.candidates else None
        rows.append({"file": str(f), "status": "ok", "score": f"{res.score:.6f}",
                     "start_score": f"{res.start_score:.6f}", "method": res.method,
                     "retrieval_ms": f"{res.retrieval_ms:.1f}", "refinement_ms": f"{res.refinement_ms:.1f}",
                     "top1_clip": top.clip if top else "", "top1_frame": top.frame if top else "", "error": ""})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, restval="")
    w.writeheader()
    w.writerows(rows)
    summary = write_atomic(out / "summary.csv", buf.getvalue())
    return FitReport(n_done - len(failed), skipped, tuple(failed.items()), summary)
