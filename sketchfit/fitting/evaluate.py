"""Scoring fitted poses against the ground truth of synthetic sketches: ``sketchfit score``.

:func:`score_results` pairs every result file ``RESULTS_DIR/<stem>.result.json``
(DESIGN.md, "Result file") with the truth file ``TRUTH_DIR/<stem>.json`` of the same
stem (written by :func:`sketchfit.fitting.synth.synthesize` into ``DIR/truth``; when
``TRUTH_DIR`` has a ``truth`` subfolder, that subfolder is read, so the folder
``synth-sketches`` wrote works as is). Only files directly in the folders count; other
files (``<stem>.bvh``, ``summary.csv``, ...) are ignored. Per sketch:

* ``err2d_px``: mean over the 16 joints of the distance between the result's
  ``pose.joints_canvas`` and the truth's ``joints_canvas``, canvas pixels;
  ``err2d_pct``: the same as a percentage of the truth's ``body_height_px``;
* ``err3d_deg``: mean over the 15 bones of :func:`sketchfit.core.skeleton.bones` of the angle
  between the bone's direction in the result's ``pose.joints_camera`` and in the
  truth's ``joints_camera`` (both in the sketch's camera frame), degrees;
  ``err3d_flip_deg``: the smaller of ``err3d_deg`` and the same error of the result
  mirrored in depth (camera z -> -z), i.e. the 3D error up to the one ambiguity an
  orthographic drawing cannot resolve (an extra column, not in DESIGN.md);
* ``score``, ``method`` and ``timing_ms`` (``retrieval + refinement``) of the result.

Every result and truth file found is read and checked, matched or not. Results without
a truth and truths without a result are listed in the report (and as
rows of the CSV with ``status`` ``no_truth`` / ``no_result`` and empty metrics). A
result or truth file that is not strict JSON, lacks a required key or has a value of the
wrong type or shape is a :class:`~sketchfit.errors.FormatError` naming the file and the
key (``walk_00012_003.result.json: pose.joints_canvas: expected 16 [x, y] lists (one per
canonical joint), got 15``): files are read through the records of
:mod:`sketchfit.formats.records` (``FitResult.from_json``, ``Truth.from_json``).
"""

from __future__ import annotations

import csv
import io
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.atomic import write_atomic
from ..formats.jsonio import read_json
from ..formats.records import FitResult, Truth
from ..mocap.retarget import bone_direction_errors_deg
from .decompose import decompose, err2d_pct

__all__ = ["CSV_COLUMNS", "METRICS", "RESULT_MAX_BYTES", "ScoreReport", "SketchScore", "load_result", "load_truth",
           "score_pair", "score_results"]

RESULT_SUFFIX = ".result.json"
#: the largest result or truth file read
RESULT_MAX_BYTES = 50 * 1024 * 1024

#: the per-sketch numbers summarised per method, in table order
METRICS = ("err2d_px", "err2d_pct", "err3d_deg", "err3d_flip_deg", "score", "timing_ms")
#: the error decomposition's numbers (:mod:`sketchfit.fitting.decompose`; NaN without a database)
DECOMPOSITION = ("floor_3d_deg", "best_3d_deg", "top1_3d_deg", "seed_3d_deg",
                 "floor_2d_pct", "best_2d_pct", "top1_2d_pct", "seed_2d_pct", "drawn_2d_pct")

#: the columns of :meth:`ScoreReport.to_csv`
CSV_COLUMNS = ("stem", "status", "method", "clip", "frame", "yaw_deg", "pitch_deg", "body_height_px",
               "err2d_px", "err2d_pct", "err3d_deg", "err3d_flip_deg", "score", "timing_ms",
               "retrieval_ms", "refinement_ms", *DECOMPOSITION, "result_file", "truth_file")


def load_result(path: str | Path) -> FitResult:
    """Read and check a result file (:meth:`~sketchfit.formats.records.FitResult.from_json`).

    Raises:
        FormatError: naming the file and the key at fault.
    """
    p = Path(path)
    return FitResult.from_json(read_json(p, RESULT_MAX_BYTES, what="result file"), p)


def load_truth(path: str | Path) -> Truth:
    """Read and check a truth file (:meth:`~sketchfit.formats.records.Truth.from_json`).

    Raises:
        FormatError: naming the file and the key at fault.
    """
    p = Path(path)
    return Truth.from_json(read_json(p, RESULT_MAX_BYTES, what="truth file"), p)


# ----------------------------------------------------------------------------- scoring


@dataclass(frozen=True)
class SketchScore:
    """The scores of one sketch's result against its truth (see the module docstring)."""

    stem: str
    method: str
    clip: str
    frame: int
    yaw_deg: float
    pitch_deg: float
    body_height_px: float
    err2d_px: float
    err2d_pct: float
    err3d_deg: float
    err3d_flip_deg: float
    score: float
    timing_ms: float
    retrieval_ms: float
    refinement_ms: float
    result_file: str = ""
    truth_file: str = ""
    floor_3d_deg: float = math.nan
    best_3d_deg: float = math.nan
    top1_3d_deg: float = math.nan
    seed_3d_deg: float = math.nan
    floor_2d_pct: float = math.nan
    best_2d_pct: float = math.nan
    top1_2d_pct: float = math.nan
    seed_2d_pct: float = math.nan
    drawn_2d_pct: float = math.nan

    def row(self) -> dict[str, Any]:
        """The CSV row (``status`` ``ok``)."""
        d = {k: getattr(self, k) for k in CSV_COLUMNS if k != "status"}
        d["status"] = "ok"
        return d


def score_pair(result: FitResult, truth: Truth, stem: str = "", result_file: str = "",
               truth_file: str = "", db: PoseDatabase | None = None) -> SketchScore:
    """The scores of one result against its truth (:func:`load_result`, :func:`load_truth`);
    with the database it was fitted against, its error decomposition too."""
    extra = {}
    if db is not None:
        d = decompose(db, result, truth)
        extra = {f"{stage}_3d_deg": d.err3d[stage] for stage in ("floor", "best", "top1", "seed")}
        extra |= {f"{stage}_2d_pct": d.err2d[stage] for stage in ("floor", "best", "top1", "seed", "drawn")}
    elif truth.joints_drawn is not None:
        extra["drawn_2d_pct"] = err2d_pct(truth.joints_drawn, truth)
    d2 = np.linalg.norm(result.pose.joints_canvas - truth.joints_canvas, axis=-1).mean()
    cam = result.pose.joints_camera
    e3 = bone_direction_errors_deg(cam[None], truth.joints_camera[None])[0].mean()
    flipped = cam * np.array([1.0, 1.0, -1.0])
    e3f = bone_direction_errors_deg(flipped[None], truth.joints_camera[None])[0].mean()
    return SketchScore(
        stem=stem, method=result.method, clip=truth.clip, frame=truth.frame, yaw_deg=truth.yaw_deg,
        pitch_deg=truth.pitch_deg, body_height_px=truth.body_height_px, err2d_px=float(d2),
        err2d_pct=float(100.0 * d2 / truth.body_height_px), err3d_deg=float(e3),
        err3d_flip_deg=float(min(e3, e3f)), score=result.score, timing_ms=result.timing_ms,
        retrieval_ms=result.retrieval_ms, refinement_ms=result.refinement_ms,
        result_file=result_file, truth_file=truth_file, **extra)


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return repr(v)
    return "" if v is None else str(v)


@dataclass(frozen=True)
class ScoreReport:
    """Scores of a folder of results.

    Attributes:
        rows: one :class:`SketchScore` per matched stem, sorted by stem.
        missing_truth: stems of result files without a truth file, sorted.
        missing_results: stems of truth files without a result file, sorted.
        results_dir, truth_dir: the folders read (``truth_dir`` after the ``truth/`` lookup).
        unreadable: ``(file, reason)`` of every result or truth file that could not be read
            (the others are scored all the same).
    """

    rows: tuple[SketchScore, ...]
    missing_truth: tuple[str, ...] = ()
    missing_results: tuple[str, ...] = ()
    results_dir: str = ""
    truth_dir: str = ""
    unreadable: tuple[tuple[str, str], ...] = ()
    summary: dict[str, dict[str, Any]] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "summary", self._summarise())

    def _summarise(self) -> dict[str, dict[str, Any]]:
        groups: dict[str, list[SketchScore]] = {}
        for r in self.rows:
            groups.setdefault(r.method, []).append(r)
        out: dict[str, dict[str, Any]] = {}
        for method in sorted(groups):
            rs = groups[method]
            entry: dict[str, Any] = {"count": len(rs)}
            for m in METRICS + DECOMPOSITION:
                vals = [getattr(r, m) for r in rs if not math.isnan(getattr(r, m))]
                entry[m] = ({"mean": float(statistics.fmean(vals)), "median": float(statistics.median(vals))} if vals
                            else {"mean": math.nan, "median": math.nan})
            out[method] = entry
        return out

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(self.summary)

    def _decomposition_markdown(self) -> list[str]:
        """Per method, where the error comes from (:mod:`sketchfit.fitting.decompose`), when scored
        with a database."""
        lines = []
        for method, e in self.summary.items():
            if math.isnan(e["floor_3d_deg"]["mean"]):
                continue
            lines += ["", f"Error decomposition, {method} ({e['count']} sketches; mean / median):", "",
                      "| stage | 3D deg | 2D % height |", "|---|---:|---:|"]
            lines += [f"| {a} | {b} | {c} |" for a, b, c in _decomposition_rows(e)]
        return lines

    def to_dict(self) -> dict[str, Any]:
        """Everything as plain JSON values: summary, rows and the unmatched stems."""
        return {"results_dir": self.results_dir, "truth_dir": self.truth_dir, "summary": self.summary,
                "rows": [r.row() for r in self.rows], "missing_truth": list(self.missing_truth),
                "missing_results": list(self.missing_results)}

    def csv_text(self) -> str:
        """Per-sketch rows (:data:`CSV_COLUMNS`): the scored sketches, then the unmatched ones."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(CSV_COLUMNS)
        for r in self.rows:
            row = r.row()
            w.writerow([_fmt(row[c]) for c in CSV_COLUMNS])
        for status, stems in (("no_truth", self.missing_truth), ("no_result", self.missing_results)):
            for s in stems:
                w.writerow([s, status] + [""] * (len(CSV_COLUMNS) - 2))
        for file, _ in self.unreadable:
            name = Path(file).name
            stem = name[: -len(RESULT_SUFFIX)] if name.endswith(RESULT_SUFFIX) else Path(file).stem
            row = dict.fromkeys(CSV_COLUMNS, "")
            row.update(stem=stem, status="unreadable",
                       **{("result_file" if name.endswith(RESULT_SUFFIX) else "truth_file"): file})
            w.writerow([row[c] for c in CSV_COLUMNS])
        return buf.getvalue()

    def to_csv(self, path: str | Path) -> Path:
        """Write :meth:`csv_text` to ``path`` atomically."""
        p = Path(path)
        try:
            return write_atomic(p, self.csv_text())
        except OSError as e:
            raise SketchfitError(f"{p}: cannot write: {e.strerror or e}") from None

    def markdown(self, max_listed: int = 20) -> str:
        """The per-method summary as a Markdown table (mean / median of each metric), then
        the unmatched stems (the first ``max_listed`` of each kind; all are in the CSV)."""
        heads = {"err2d_px": "2D px", "err2d_pct": "2D % height", "err3d_deg": "3D deg",
                 "err3d_flip_deg": "3D deg, depth flip allowed", "score": "score", "timing_ms": "time ms"}
        lines = []
        if self.summary:
            lines.append("Per method, mean / median over the sketches:")
            lines.append("")
            lines.append("| method | n | " + " | ".join(heads[m] for m in METRICS) + " |")
            lines.append("|---|---:|" + "---:|" * len(METRICS))
            for method, e in self.summary.items():
                cells = []
                for m in METRICS:
                    digits = 3 if m == "score" else 1 if m == "timing_ms" else 2
                    cells.append(f"{e[m]['mean']:.{digits}f} / {e[m]['median']:.{digits}f}")
                lines.append(f"| {method} | {e['count']} | " + " | ".join(cells) + " |")
        else:
            lines.append("No result matched a truth file.")
        lines += self._decomposition_markdown()
        for what, stems in (("results without truth", self.missing_truth),
                            ("truths without a result", self.missing_results)):
            if stems:
                more = f", ... and {len(stems) - max_listed} more" if len(stems) > max_listed else ""
                lines.append("")
                lines.append(f"{len(stems)} {what}: " + ", ".join(stems[:max_listed]) + more)
        if self.unreadable:
            lines.append("")
            lines.append(f"{len(self.unreadable)} files could not be read (not scored):")
            lines += [f"- {reason}" for _, reason in self.unreadable[:max_listed]]
        return "\n".join(lines) + "\n"


def _decomposition_rows(entry: dict) -> list[tuple[str, str, str]]:
    """``(stage, 3D cell, 2D cell)`` of one method's summary, mean / median."""
    def cell(m: str, digits: int) -> str:
        v = entry[m]
        return "-" if math.isnan(v["mean"]) else f"{v['mean']:.{digits}f} / {v['median']:.{digits}f}"

    names = {"floor": "database floor (best pose x view in 3D)", "best": "best of the candidates",
             "top1": "top-1 of the descriptor ranking", "seed": "the seed refined from",
             "refined": "refined", "drawn": "the drawn joints (the sketch's own error)"}
    rows = []
    for stage in ("floor", "best", "top1", "seed", "refined", "drawn"):
        c3 = cell("err3d_deg", 1) if stage == "refined" else "-" if stage == "drawn" else cell(f"{stage}_3d_deg", 1)
        c2 = cell("err2d_pct", 2) if stage == "refined" else cell(f"{stage}_2d_pct", 2)
        rows.append((names[stage], c3, c2))
    return rows


def _folder(p: Path, what: str) -> Path:
    if not p.exists():
        raise SketchfitError(f"{p}: no such {what} folder")
    if not p.is_dir():
        raise SketchfitError(f"{p}: is a file, not a {what} folder")
    return p


def score_results(results_dir: str | Path, truth_dir: str | Path, db: PoseDatabase | None = None) -> ScoreReport:
    """Score every result file of ``results_dir`` against the truth of the same stem in ``truth_dir``
    (with ``db``, the database the results were fitted against, their error decomposition too).

    A result or truth file that cannot be read (not strict JSON, a key missing or of the
    wrong type) does not stop the scoring: it is listed in ``unreadable`` with the reason
    (naming the file and the key), and its stem is neither scored nor counted as unmatched.

    Raises:
        SketchfitError: a folder is missing.
    """
    rdir = _folder(Path(results_dir), "results")
    tdir = _folder(Path(truth_dir), "truth")
    if (tdir / "truth").is_dir():
        tdir = tdir / "truth"
    results = {q.name[: -len(RESULT_SUFFIX)]: q for q in sorted(rdir.iterdir())
               if q.name.endswith(RESULT_SUFFIX) and not q.name.startswith(".") and q.is_file()}
    truths = {q.name[: -len(".json")]: q for q in sorted(tdir.iterdir())
              if q.name.endswith(".json") and not q.name.endswith(RESULT_SUFFIX) and not q.name.startswith(".")
              and q.is_file()}
    # every file is checked, matched or not, so that a broken file is never passed over
    bad: list[tuple[str, str]] = []

    def read(files: dict[str, Path], reader) -> dict:
        out = {}
        for stem, q in sorted(files.items()):
            try:
                out[stem] = reader(q)
            except (SketchfitError, OSError, UnicodeDecodeError) as e:
                bad.append((str(q), str(e) if str(q) in str(e) else f"{q}: {e}"))
        return out

    res, tru = read(results, load_result), read(truths, load_truth)
    rows = [score_pair(res[s], tru[s], s, str(results[s]), str(truths[s]), db) for s in sorted(res.keys() & tru.keys())]
    return ScoreReport(tuple(rows), tuple(sorted(res.keys() - truths.keys())),
                       tuple(sorted(tru.keys() - results.keys())), str(rdir), str(tdir), tuple(bad))
