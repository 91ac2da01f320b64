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
wrong type or shape is a :class:`ResultFormatError` (a
:class:`~sketchfit.errors.SketchfitError`) naming the file and the key
(``walk_00012_003.result.json: pose.joints_canvas: expected 16 [x, y] pairs, got 15``).
"""

from __future__ import annotations

import csv
import io
import json
import math
import statistics
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core import skeleton as sk
from ..errors import SketchfitError
from ..formats.atomic import write_atomic
from ..mocap.retarget import bone_direction_errors_deg

__all__ = ["CSV_COLUMNS", "METRICS", "ResultFormatError", "ScoreReport", "SketchScore", "load_result",
           "load_truth", "score_pair", "score_results"]

RESULT_SUFFIX = ".result.json"
MAX_FILE_BYTES = 50 * 1024 * 1024

#: the per-sketch numbers summarised per method, in table order
METRICS = ("err2d_px", "err2d_pct", "err3d_deg", "err3d_flip_deg", "score", "timing_ms")

#: the columns of :meth:`ScoreReport.to_csv`
CSV_COLUMNS = ("stem", "status", "method", "clip", "frame", "yaw_deg", "pitch_deg", "body_height_px",
               "err2d_px", "err2d_pct", "err3d_deg", "err3d_flip_deg", "score", "timing_ms",
               "retrieval_ms", "refinement_ms", "result_file", "truth_file")


class ResultFormatError(SketchfitError):
    """A result or truth file cannot be scored; the message reads ``path: key: reason``.

    Attributes:
        path: the file; key: the key path at fault (or ``None``); reason: the bare reason.
    """

    def __init__(self, reason: str, path: str | Path | None = None, key: str | None = None):
        self.path = None if path is None else str(path)
        self.key = key
        self.reason = reason
        super().__init__("".join(f"{p}: " for p in (self.path, key) if p) + reason)


# ----------------------------------------------------------------------------- reading


def _read_json(path: Path) -> Any:
    def no_dupes(pairs):
        out = {}
        for k, v in pairs:
            if k in out:
                raise ResultFormatError(f"not valid JSON: duplicate key {k!r}", path)
            out[k] = v
        return out

    def no_constants(name):
        raise ResultFormatError(f"not valid JSON: {name} is not a JSON number", path)

    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise ResultFormatError(f"file is larger than {MAX_FILE_BYTES // 2**20} MiB", path)
        text = path.read_bytes().decode("utf-8-sig")
    except OSError as e:
        raise ResultFormatError(f"cannot read: {e.strerror or e}", path) from None
    except UnicodeDecodeError as e:
        raise ResultFormatError(f"not UTF-8 text (byte {e.start})", path) from None
    try:
        return json.loads(text, object_pairs_hook=no_dupes, parse_constant=no_constants)
    except json.JSONDecodeError as e:
        raise ResultFormatError(f"not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}", path) from None
    except (RecursionError, ValueError) as e:
        if isinstance(e, ResultFormatError):
            raise
        raise ResultFormatError(f"not valid JSON: {e}", path) from None


def _kind(v: Any) -> str:
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f"the string {v[:30]!r}"
    if isinstance(v, list):
        return f"a list of {len(v)}"
    if isinstance(v, dict):
        return "an object"
    return repr(v)


def _get(obj: Any, key: str, where: str | None, path: Path) -> Any:
    if not isinstance(obj, dict):
        raise ResultFormatError(f"expected an object, got {_kind(obj)}", path, where)
    if key not in obj:
        raise ResultFormatError(f"missing key {key!r}", path, where)
    return obj[key]


def _number(v: Any, key: str, path: Path, *, nonneg: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ResultFormatError(f"expected a number, got {_kind(v)}", path, key)
    try:
        f = float(v)
    except OverflowError:
        f = math.inf
    if not math.isfinite(f):
        raise ResultFormatError("expected a finite number", path, key)
    if nonneg and f < 0:
        raise ResultFormatError(f"expected a number >= 0, got {f:g}", path, key)
    return f


def _array(v: Any, width: int, key: str, path: Path) -> np.ndarray:
    what = "[x, y]" if width == 2 else "[x, y, z]"
    n = sk.NUM_JOINTS
    if not isinstance(v, list):
        raise ResultFormatError(f"expected {n} {what} lists, got {_kind(v)}", path, key)
    if len(v) != n:
        raise ResultFormatError(f"expected {n} {what} lists (one per canonical joint), got {len(v)}", path, key)
    for i, row in enumerate(v):
        if not isinstance(row, list) or len(row) != width:
            raise ResultFormatError(f"expected {what}, got {_kind(row)}", path, f"{key}[{i}]")
        for k, c in enumerate(row):
            _number(c, f"{key}[{i}][{k}]", path)
    return np.asarray(v, dtype=np.float64)


def _read_object(path: Path) -> dict:
    doc = _read_json(path)
    if not isinstance(doc, dict):
        raise ResultFormatError(f"expected a JSON object, got {_kind(doc)}", path)
    return doc


def _joint_names(v: Any, key: str, path: Path) -> None:
    if v != list(sk.JOINT_NAMES):
        raise ResultFormatError(f"expected the 16 canonical joints in order ({', '.join(sk.JOINT_NAMES)}), "
                                f"got {_kind(v) if not isinstance(v, list) else v}", path, key)


def load_result(path: str | Path) -> dict:
    """Read and check a result file; the values scoring needs, as a dict.

    Returns:
        ``{"method", "score", "timing_ms", "retrieval_ms", "refinement_ms", "joints_camera" (16, 3),
        "joints_canvas" (16, 2)}``.

    Raises:
        ResultFormatError: naming the file and the key at fault.
    """
    p = Path(path)
    doc = _read_object(p)
    sketch = _get(doc, "sketch", None, p)
    if not isinstance(sketch, str):
        raise ResultFormatError(f"expected the sketch file's path, got {_kind(sketch)}", p, "sketch")
    if not isinstance(_get(doc, "candidates", None, p), list):
        raise ResultFormatError(f"expected a list, got {_kind(doc['candidates'])}", p, "candidates")
    pose = _get(doc, "pose", None, p)
    if not isinstance(pose, dict):
        raise ResultFormatError(f"expected an object, got {_kind(pose)}", p, "pose")
    _joint_names(_get(pose, "joint_names", "pose", p), "pose.joint_names", p)
    cam = _array(_get(pose, "joints_camera", "pose", p), 3, "pose.joints_camera", p)
    can = _array(_get(pose, "joints_canvas", "pose", p), 2, "pose.joints_canvas", p)
    for k in ("root_orientation", "joint_rotations"):
        if not isinstance(_get(pose, k, "pose", p), list):
            raise ResultFormatError(f"expected a list, got {_kind(pose[k])}", p, f"pose.{k}")
    score = _number(_get(doc, "score", None, p), "score", p)
    method = _get(doc, "method", None, p)
    if not isinstance(method, str) or not method.strip():
        raise ResultFormatError(f"expected the method's name, got {_kind(method)}", p, "method")
    timing = _get(doc, "timing_ms", None, p)
    if not isinstance(timing, dict):
        raise ResultFormatError(f"expected an object, got {_kind(timing)}", p, "timing_ms")
    ret = _number(_get(timing, "retrieval", "timing_ms", p), "timing_ms.retrieval", p, nonneg=True)
    ref = _number(_get(timing, "refinement", "timing_ms", p), "timing_ms.refinement", p, nonneg=True)
    return {"method": method, "score": score, "timing_ms": ret + ref, "retrieval_ms": ret,
            "refinement_ms": ref, "joints_camera": cam, "joints_canvas": can}


def load_truth(path: str | Path) -> dict:
    """Read and check a truth file (see :mod:`sketchfit.fitting.synth`).

    Returns:
        ``{"clip", "frame", "yaw_deg", "pitch_deg", "body_height_px", "joints_camera" (16, 3),
        "joints_canvas" (16, 2)}``.

    Raises:
        ResultFormatError: naming the file and the key at fault.
    """
    p = Path(path)
    doc = _read_object(p)
    clip = _get(doc, "clip", None, p)
    if not isinstance(clip, str):
        raise ResultFormatError(f"expected the clip's name, got {_kind(clip)}", p, "clip")
    frame = _get(doc, "frame", None, p)
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise ResultFormatError(f"expected a frame index >= 0, got {_kind(frame)}", p, "frame")
    out = {"clip": clip, "frame": frame}
    for k in ("yaw_deg", "pitch_deg"):
        out[k] = _number(_get(doc, k, None, p), k, p)
    out["body_height_px"] = _number(_get(doc, "body_height_px", None, p), "body_height_px", p)
    if out["body_height_px"] <= 0:
        raise ResultFormatError(f"expected a positive size, got {out['body_height_px']:g}", p, "body_height_px")
    _joint_names(_get(doc, "joint_names", None, p), "joint_names", p)
    out["joints_camera"] = _array(_get(doc, "joints_camera", None, p), 3, "joints_camera", p)
    out["joints_canvas"] = _array(_get(doc, "joints_canvas", None, p), 2, "joints_canvas", p)
    return out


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

    def row(self) -> dict[str, Any]:
        """The CSV row (``status`` ``ok``)."""
        d = {k: getattr(self, k) for k in CSV_COLUMNS if k != "status"}
        d["status"] = "ok"
        return d


def score_pair(result: dict, truth: dict, stem: str = "", result_file: str = "", truth_file: str = "") -> SketchScore:
    """The scores of one result against its truth (the dicts of :func:`load_result` and :func:`load_truth`)."""
    d2 = np.linalg.norm(result["joints_canvas"] - truth["joints_canvas"], axis=-1).mean()
    cam = result["joints_camera"]
    e3 = bone_direction_errors_deg(cam[None], truth["joints_camera"][None])[0].mean()
    flipped = cam * np.array([1.0, 1.0, -1.0])
    e3f = bone_direction_errors_deg(flipped[None], truth["joints_camera"][None])[0].mean()
    return SketchScore(
        stem=stem, method=result["method"], clip=truth["clip"], frame=truth["frame"], yaw_deg=truth["yaw_deg"],
        pitch_deg=truth["pitch_deg"], body_height_px=truth["body_height_px"], err2d_px=float(d2),
        err2d_pct=float(100.0 * d2 / truth["body_height_px"]), err3d_deg=float(e3),
        err3d_flip_deg=float(min(e3, e3f)), score=result["score"], timing_ms=result["timing_ms"],
        retrieval_ms=result["retrieval_ms"], refinement_ms=result["refinement_ms"],
        result_file=result_file, truth_file=truth_file)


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
    """

    rows: tuple[SketchScore, ...]
    missing_truth: tuple[str, ...] = ()
    missing_results: tuple[str, ...] = ()
    results_dir: str = ""
    truth_dir: str = ""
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
            for m in METRICS:
                vals = [getattr(r, m) for r in rs]
                entry[m] = {"mean": float(statistics.fmean(vals)), "median": float(statistics.median(vals))}
            out[method] = entry
        return out

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(self.summary)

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
        for what, stems in (("results without truth", self.missing_truth),
                            ("truths without a result", self.missing_results)):
            if stems:
                more = f", ... and {len(stems) - max_listed} more" if len(stems) > max_listed else ""
                lines.append("")
                lines.append(f"{len(stems)} {what}: " + ", ".join(stems[:max_listed]) + more)
        return "\n".join(lines) + "\n"


def _folder(p: Path, what: str) -> Path:
    if not p.exists():
        raise SketchfitError(f"{p}: no such {what} folder")
    if not p.is_dir():
        raise SketchfitError(f"{p}: is a file, not a {what} folder")
    return p


def score_results(results_dir: str | Path, truth_dir: str | Path) -> ScoreReport:
    """Score every result file of ``results_dir`` against the truth of the same stem in ``truth_dir``.

    Raises:
        SketchfitError: a folder is missing; ResultFormatError: a result or truth file
            cannot be scored (naming the file and the key).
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
    res = {stem: load_result(q) for stem, q in sorted(results.items())}
    tru = {stem: load_truth(q) for stem, q in sorted(truths.items())}
    rows = [score_pair(res[s], tru[s], s, str(results[s]), str(truths[s])) for s in sorted(res.keys() & tru.keys())]
    return ScoreReport(tuple(rows), tuple(sorted(results.keys() - truths.keys())),
                       tuple(sorted(truths.keys() - results.keys())), str(rdir), str(tdir))
