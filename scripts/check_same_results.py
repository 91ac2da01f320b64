"""Same inputs, same results: record what the pipeline gives on fixed inputs, or check it still does.

    python scripts/check_same_results.py record [report/same_results.json.gz]
    python scripts/check_same_results.py check  [report/same_results.json.gz]

What is recorded (every run with one torch thread, fixed seeds, iteration budgets only, no
wall-clock budget, so that the numbers are deterministic):

* ``sketchfit fit`` through the command line (a subprocess per method: ``none``, ``pso``,
  ``grad``, ``pso+grad``; seed 0; the default refinement counts; 4 depth alternatives) on
  ``examples/*.json``, on 20 sketches synthesised by ``sketchfit synth-sketches`` (seed 0)
  from the CMU clips of ``../shared/data/cmu_bvh`` (the default clips without ``../shared``),
  and on 4 of those redrawn in free order (strokes shuffled, parts left to be inferred, two
  of them with a category): every result file's candidates, pose, scores, history,
  inferred parts, frozen joints and depth alternatives (timings left out);
* the paper's Table 1 row at 18x30 (default database, uniform weights, default hand-drawing
  noise, 100 queries, seed 0): per query the rank of the source entry and the top-5 entries
  with their scores, and the R_k row; the same queries through the LSH session of the
  default database built with ``lsh: {enabled: true}`` (top-20 per query);
* the CRC-32 of every array of the default database and of the LSH database;
* the UI's hint layer (JSON) after every stroke of two example sketches, and its torsos.

``check`` recomputes everything and compares: poses and joints to 1e-5, scores to 1e-6,
candidates (entries, poses, views) equal, ranks equal. It prints each difference and exits
1 when there is one; keys a run adds are listed apart (DESIGN.md: extra keys are welcome).
The computations through the package API (Table 1, the UI's hints) name the package's
current modules; the command-line part is the same command on both sides.
"""

from __future__ import annotations

import argparse
import gzip
import json
import math
import os
import random
import re
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "cmu_bvh"
METHODS = ("none", "pso", "grad", "pso+grad")
POSE_TOL, SCORE_TOL = 1e-5, 1e-6


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _cli(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "sketchfit.cli", *args], check=True, env=_env(),
                   stdout=subprocess.DEVNULL)


# ----------------------------------------------------------------------------- inputs


def make_inputs(tmp: Path) -> list[Path]:
    """The sketch files: the examples, 20 synthesised ones and 4 free-order redraws."""
    clips = sorted(str(p) for p in SHARED.glob("*.bvh")) if SHARED.is_dir() else []
    if not clips:
        import pybullet_data

        clips = sorted(str(p) for p in Path(pybullet_data.getDataPath()).glob("data/motions/humanoid3d_*.txt"))
    synth = tmp / "synth"
    _cli("synth-sketches", *clips, "--out", str(synth), "--count", "20", "--seed", "0")
    files = sorted(ROOT.glob("examples/*.json")) + sorted(synth.glob("*.json"))
    free = tmp / "free"
    free.mkdir()
    rng = random.Random(0)
    for i, src in enumerate(sorted(synth.glob("*.json"))[:4]):
        doc = json.loads(src.read_text())
        strokes = doc["strokes"]
        rng.shuffle(strokes)
        for k, s in enumerate(strokes):
            if k != 1:  # one named part, the others inferred
                s["part"] = None
        doc["order"] = "free"
        if i < 2:
            doc["category"] = ("dance", "walk")[i]
        out = free / f"free_{src.name}"
        out.write_text(json.dumps(doc))
        files.append(out)
    return files


# ----------------------------------------------------------------------------- records


def fit_records(tmp: Path, files: list[Path]) -> dict:
    cfg = tmp / "fit.yaml"
    # the settings the record was made with: the descriptor order, no 2D evidence term
    cfg.write_text("alternatives: 4\nseed: 0\nrerank: null\nrefine: {evidence_weight: 0, polish: {placement: false, hypotheses: 1}}\n")
    out = {}
    for method in METHODS:
        res = tmp / f"res_{method.replace('+', '_')}"
        _cli("fit", *map(str, files), "--config", str(cfg), "--out", str(res), "--method", method, "--quiet")
        for f in files:
            doc = json.loads((res / f"{f.stem}.result.json").read_text())
            doc.pop("timing_ms", None)
            doc.pop("sketch", None)
            out[f"{method}/{f.parent.name}/{f.stem}"] = doc
    return out


class _API:
    """The package names this script needs. (The record was made before the restructuring, by
    this script as of commit a29e8da, whose _API took the same functions from the flat layout;
    the computations are the same.)"""

    def __init__(self):
        import torch

        torch.set_num_threads(1)
        from sketchfit.core import skeleton as sk
        from sketchfit.database import DatabaseConfig, LSHConfig, build_database, default_database
        from sketchfit.fitting.noise import NoiseConfig, draw_strokes
        from sketchfit.formats import load_sketch
        from sketchfit.render.frames import CanvasFrame
        from sketchfit.retrieval import RetrievalSession
        from sketchfit.ui import handlers

        def place(db, entry, scale, offset):
            return CanvasFrame(scale=scale, image=db.frame).place(db.entry_pixels(entry)[0].numpy()) + offset

        self.sk, self.DatabaseConfig, self.LSHConfig = sk, DatabaseConfig, LSHConfig
        self.build_database, self.default_database = build_database, default_database
        self.NoiseConfig, self.draw_strokes, self.load_sketch = NoiseConfig, draw_strokes, load_sketch
        self.RetrievalSession, self.place, self.H = RetrievalSession, place, handlers


def array_checksums(db) -> dict:
    """CRC-32 of every array a database holds (its descriptors part-major, its LSH index's arrays)."""
    import zlib

    import numpy as np

    arrays = {k: getattr(db, k).numpy() for k in ("rotations_aa", "joints", "pose_clip", "pose_frame",
                                                 "pose_mirrored", "pose_category", "entry_pose", "entry_yaw",
                                                 "entry_pitch", "entry_trunk_px")}
    arrays["descriptors"] = db.descriptors.permute(1, 0, 2).contiguous().numpy()
    for k, index in enumerate(db.lsh or ()):
        for name, a in index.to_arrays().items():
            arrays[f"lsh{k}.{name}"] = a
    return {k: f"{zlib.crc32(memoryview(np.ascontiguousarray(a)).cast('B')):08x}" for k, a in sorted(arrays.items())}


def table1_records(api: _API, queries: int = 100, lsh_queries: int = 100) -> dict:
    import dataclasses

    import numpy as np
    import torch

    sk = api.sk
    db = api.default_database()
    lsh_db = api.build_database(dataclasses.replace(api.DatabaseConfig(), lsh=api.LSHConfig(enabled=True)))
    out = {"arrays_default": array_checksums(db), "arrays_lsh": array_checksums(lsh_db)}
    rng = np.random.default_rng(0)
    entries = rng.choice(db.num_entries, size=queries, replace=False)
    weights = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    rows, sketches = [], []
    for e in entries:
        px = api.place(db, int(e), rng.uniform(0.8, 1.5), rng.uniform(-60, 60, size=2))
        strokes = api.draw_strokes(px, rng, api.NoiseConfig())
        sketches.append(strokes)
        s = api.RetrievalSession(db, weights=weights)
        for part, stroke in zip(sk.PART_NAMES, strokes):
            s.add_stroke(stroke, part)
        scores = s.scores()
        top = torch.topk(scores, 5)
        rows.append({"entry": int(e), "rank": int((scores > scores[int(e)]).sum()) + 1,
                     "top5": top.indices.tolist(), "top5_scores": top.values.tolist()})
    r = np.array([x["rank"] for x in rows])
    out["table1_18x30"] = {f"R_{k}": float((r <= k).mean()) for k in (1, 5, 10, 20, 30)}
    out["table1_18x30"]["MQR"] = float(r.mean())
    out["table1_queries"] = rows
    lsh_rows = []
    for strokes in sketches[:lsh_queries]:
        s = api.RetrievalSession(lsh_db, weights=weights, index="lsh")
        tops = [[c.entry for c in s.add_stroke(stroke, part)] for part, stroke in zip(sk.PART_NAMES, strokes)]
        lsh_rows.append({"top20_per_stroke": tops, "scores": [c.score for c in s.top()]})
    out["lsh_queries"] = lsh_rows
    return out


def ui_records(api: _API) -> dict:
    import numpy as np

    db, H = api.default_database(), api.H
    out = {"torsos_any": H.torsos(db, "any"), "torsos_walk": H.torsos(db, "walk")}
    for f in sorted(ROOT.glob("examples/*.json"))[:2]:
        sketch = api.load_sketch(f)
        state, layers = None, []
        for k in range(len(sketch.strokes)):
            strokes = [np.asarray(s.points) for s in sketch.strokes[:k + 1]]
            state = H.update_strokes(db, state, strokes, "any", False)
            doc = json.loads(H.hints(db, state.state, "any"))
            doc.pop("message", None)  # holds the time the hints took
            layers.append(doc)
        out[f.stem] = layers
    return out


def record_all(only: str | None = None) -> dict:
    out = {}
    if only in (None, "fit"):
        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d)
            out["fit"] = fit_records(tmp, make_inputs(tmp))
    if only in (None, "retrieval", "ui"):
        api = _API()
        if only in (None, "retrieval"):
            out["retrieval"] = table1_records(api)
        if only in (None, "ui"):
            out["ui"] = ui_records(api)
    return out


# ----------------------------------------------------------------------------- comparison


def _tol(path: str) -> float:
    last = path.rsplit(".", 1)[-1]
    if any(w in path for w in ("pose.", "joint_rotations", "euler", "joints_", "lines", "torsos", "fit")):
        return POSE_TOL
    if "score" in last or "history" in path or "scale" in last or "centre" in path:
        return SCORE_TOL
    return SCORE_TOL


def compare(a, b, path: str = "", out: list | None = None, limit: int = 50) -> list[str]:
    """Differences between two JSON values, as ``path: what``."""
    out = [] if out is None else out
    if len(out) >= limit:
        return out
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in b:
                out.append(f"{path}.{k}: missing in this run")
            elif k in a:
                compare(a[k], b[k], f"{path}.{k}" if path else k, out, limit)
            # a key only this run has is an addition (DESIGN.md: extra keys are welcome): see added_keys
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{path}: {len(a)} items recorded, {len(b)} now")
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                compare(x, y, f"{path}[{i}]", out, limit)
    elif isinstance(a, float) or isinstance(b, float):
        if not (isinstance(a, (int, float)) and isinstance(b, (int, float))):
            out.append(f"{path}: {a!r} recorded, {b!r} now")
        elif not (math.isclose(a, b, rel_tol=0, abs_tol=_tol(path)) or (math.isnan(a) and math.isnan(b))):
            out.append(f"{path}: {a!r} recorded, {b!r} now (|d| = {abs(a - b):.2e}, tolerance {_tol(path):g})")
    elif a != b:
        out.append(f"{path}: {a!r} recorded, {b!r} now")
    return out


def added_keys(a, b, path: str = "", out: set | None = None) -> set[str]:
    """Keys this run writes that the record does not have (their paths, list indices dropped)."""
    out = set() if out is None else out
    if isinstance(a, dict) and isinstance(b, dict):
        for k in b:
            p = f"{path}.{k}" if path else k
            if k not in a:
                out.add(p)
            else:
                added_keys(a[k], b[k], p, out)
    elif isinstance(a, list) and isinstance(b, list):
        for x, y in zip(a, b):
            added_keys(x, y, path, out)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mode", choices=("record", "check"))
    ap.add_argument("path", nargs="?", default=str(ROOT / "report" / "same_results.json.gz"))
    ap.add_argument("--only", choices=("fit", "retrieval", "ui"), help="check one part only (quicker)")
    args = ap.parse_args()
    if args.only and args.mode == "record":
        ap.error("record writes every part")
    now = record_all(args.only)
    if args.mode == "record":
        with gzip.open(args.path, "wt", encoding="utf-8") as fh:
            fh.write(json.dumps(now, separators=(",", ":")) + "\n")
        print(f"recorded {len(now['fit'])} fit results, {len(now['retrieval']['table1_queries'])} Table 1 queries, "
              f"{len(now['retrieval']['lsh_queries'])} LSH sessions, UI hints of {len(now['ui']) - 2} sketches "
              f"into {args.path}")
        return 0
    with gzip.open(args.path, "rt", encoding="utf-8") as fh:
        recorded = {k: v for k, v in json.load(fh).items() if k in now}
    diffs = compare(recorded, now)
    if diffs:
        print(f"DIFFERENT: {len(diffs)}{'+' if len(diffs) >= 50 else ''} differences", *diffs, sep="\n  ")
        return 1
    said = []
    if "fit" in now:
        said.append(f"{len(recorded['fit'])} fit results ({len(METHODS)} methods)")
    if "retrieval" in now:
        r = recorded["retrieval"]
        said.append(f"Table 1 18x30 {r['table1_18x30']}, {len(r['lsh_queries'])} LSH sessions, "
                    f"{len(r['arrays_lsh'])} database arrays")
    if "ui" in now:
        said.append("UI hints")
    print(f"same results: {', '.join(said)}; poses to {POSE_TOL:g}, scores to {SCORE_TOL:g}")
    extra = {re.sub(r"^fit\.[^.]+\.", "fit.*.", k) for k in added_keys(recorded, now)}
    if extra:
        print(f"keys this run adds (extra keys are welcome): {', '.join(sorted(extra))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
