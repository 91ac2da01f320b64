"""Batch fitting: sketch files in, DESIGN.md result files (+ BVH, PNG, summary CSV) out.

:func:`fit_sketch` fits one sketch: retrieval (a :class:`~sketchfit.retrieval.session.RetrievalSession`
fed the strokes in their order; free-order sketches get their parts inferred), then
:func:`~sketchfit.refine.pipeline.refine` seeded with the final top list followed by the top
lists after the earlier strokes (the paper's candidates kept after each stroke).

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
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.pose import local_rotvecs
from ..errors import ConfigError, SketchfitError
from ..formats.atomic import write_atomic, write_json
from ..formats.glb import write_glb
from ..formats.sketch import Sketch, load_sketch
from ..mocap.bvh import write_bvh
from ..refine.pipeline import METHODS, RefineConfig, refine
from ..retrieval.session import RetrievalSession, seed_candidates
from .overlay import overlay_png


@dataclass(frozen=True)
class FitConfig:
    """A batch-fitting run (``sketchfit fit --config``; command-line flags override).

    Attributes:
        sketches: sketch files or glob patterns (relative to the config file).
        database: a database file (None: the default database, built on first use).
        out: output folder.
        method: ``none``, ``pso``, ``grad`` or ``pso+grad``.
        seed: random seed of the refinement (same seed, same poses).
        jobs: worker processes.
        top_k: candidates kept per stroke (and written to the result).
        time_budget_s: wall-clock budget of the refinement per sketch (None: the
            iteration counts of ``refine`` decide).
        alternatives: depth alternatives written to the result (0: none).
        refine: the refinement settings.
    """

    sketches: tuple[str, ...] = ()
    database: str | None = None
    out: str = "fit_out"
    method: str = "pso+grad"
    seed: int = 0
    jobs: int = 1
    top_k: int = 20
    time_budget_s: float | None = None
    alternatives: int = 0
    refine: RefineConfig = field(default_factory=RefineConfig)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {', '.join(METHODS)}, got {self.method!r}")
        if self.jobs < 1:
            raise ValueError(f"jobs must be >= 1, got {self.jobs}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.time_budget_s is not None and not self.time_budget_s > 0:
            raise ValueError(f"time_budget_s must be positive, got {self.time_budget_s}")
        if self.alternatives < 0:
            raise ValueError(f"alternatives must be >= 0, got {self.alternatives}")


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


def fit_sketch(db, sketch: Sketch, cfg: FitConfig, source: str = "") -> dict:
    """Fit one sketch; returns the DESIGN.md result record (plus extra keys)."""
    t0 = time.perf_counter()
    session = RetrievalSession(db, category=sketch.category, top_k=cfg.top_k,
                               canvas_px=float(max(sketch.canvas_width, sketch.canvas_height)),
                               order="free" if sketch.free_order else "fixed", index="exact")
    lists = []
    for s in sketch.strokes:
        lists.append(session.add_stroke(s.points, s.part))
    t_ret = time.perf_counter() - t0
    seeds = seed_candidates(lists)
    strokes = dict(session.drawn_strokes())
    rcfg = dataclasses.replace(cfg.refine, seed=cfg.seed)
    r = refine(db, strokes, seeds, cfg.method, rcfg, time_budget_s=cfg.time_budget_s,
               alternatives=cfg.alternatives, canvas_px=session.canvas_px)
    result = {
        "sketch": source,
        "candidates": [c.to_json() for c in lists[-1]],
        "pose": r.pose_dict(),
        "score": r.score,
        "method": cfg.method,
        "timing_ms": {"retrieval": 1e3 * t_ret, "refinement": 1e3 * r.seconds},
        "start_score": r.start_score,
        "part_scores": {sk.PART_NAMES[k]: s for k, s in enumerate(r.part_scores) if s == s},
        "parts": session.parts,
        "seed": cfg.seed,
        "evaluations": r.evaluations,
        "frozen_joints": list(r.frozen),
        "history": list(r.history),
    }
    if r.alternatives:
        result["alternatives"] = [{"flipped": list(fl), "score": s, "joint_rotations": local_rotvecs(p).tolist()}
                                  for p, s, fl in r.alternatives[1:]]
    return result


def write_outputs(sketch: Sketch, result: dict, out: Path, stem: str) -> None:
    """``<stem>.png``, ``.bvh``, ``.glb``, then ``<stem>.result.json`` last (its presence marks the sketch done)."""
    write_atomic(out / f"{stem}.png", overlay_png(sketch, result))
    write_bvh(out / f"{stem}.bvh", np.asarray(result["pose"]["joint_rotations"]))
    write_glb(out / f"{stem}.glb", np.asarray(result["pose"]["joints_camera"]))
    write_json(out / f"{stem}.result.json", result)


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
        result = fit_sketch(db, sketch, cfg, str(p))
        write_outputs(sketch, result, Path(out), p.stem)
        return path, None
    except (SketchfitError, ValueError, OSError) as e:
        return path, str(e)
    except Exception as e:  # noqa: BLE001 - one bad sketch must not stop a batch
        return path, f"{type(e).__name__}: {e}"


def _done(out: Path, stem: str) -> dict | None:
    f = out / f"{stem}.result.json"
    if not f.is_file():
        return None
    try:
        return json.loads(f.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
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
        top = (res.get("candidates") or [{}])[0]
        rows.append({"file": str(f), "status": "ok", "score": f"{res['score']:.6f}",
                     "start_score": f"{res.get('start_score', float('nan')):.6f}", "method": res["method"],
                     "retrieval_ms": f"{res['timing_ms']['retrieval']:.1f}",
                     "refinement_ms": f"{res['timing_ms']['refinement']:.1f}",
                     "top1_clip": top.get("clip", ""), "top1_frame": top.get("frame", ""), "error": ""})
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=SUMMARY_COLUMNS, restval="")
    w.writeheader()
    w.writerows(rows)
    summary = write_atomic(out / "summary.csv", buf.getvalue())
    return FitReport(n_done - len(failed), skipped, tuple(failed.items()), summary)
