"""Database builds here and on Dask workers: time per stage, the same bytes (issue 26, item 3).

    python scripts/bench_build.py --config configs/db_100k.yaml --out-dir DIR
                                  [--schedulers here,local:1,local:2] [--keep] [--json OUT.json]

Each build runs in its own fresh process, one after another: ``here`` is ``build-db``'s
default (tasks on one thread per core in this process), ``local:N`` a Dask ``LocalCluster``
of N single-threaded worker processes. Every stage is timed from its first progress report
to its last: reading clips, placing entries, describing poses, hashing (the 7 parts' LSH
keys, tasks since issue 26), fitting the first stage's directions (here, on a sample),
compacting (the first stage's projection, tasks), the graph index, and writing. The files
are compared byte for byte against the first one (SHA-256), each removed once hashed (``--keep`` keeps
them). Peak RSS is the building process's (a Dask worker's memory is its own).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

from common import load_average, markdown_table

ROOT = Path(__file__).resolve().parents[1]
GROUPS = (("reading clips", "reading"), ("placing entries", "placing"), ("describing poses", "describing"),
          ("hashing", "hashing"), ("fitting the first stage", "fitting"), ("compacting", "compacting"),
          ("graph index", "graph"))


def role_build(args) -> dict:
    """One build in this process: stage times, total, peak RSS."""
    from sketchfit.database.build import build_database
    from sketchfit.database.config import load_database_config
    from sketchfit.database.store import save_database

    cfg = load_database_config(args.config)
    spans: dict[str, list[float]] = {}

    def progress(stage: str, done: int, total: int) -> None:
        group = next((g for prefix, g in GROUPS if stage.startswith(prefix)), stage)
        now = time.perf_counter()
        span = spans.setdefault(group, [now, now])
        span[1] = now

    out = Path(args.role_out)
    t0 = time.perf_counter()
    if args.scheduler == "here":
        db = build_database(cfg, progress=progress, scratch=out.parent)
    else:
        from sketchfit.cluster import dask_client
        from sketchfit.database.dask_build import dask_map

        with dask_client(args.scheduler) as client:
            db = build_database(cfg, progress=progress, map_tasks=dask_map(client), scratch=out.parent)
    t_built = time.perf_counter()
    save_database(db, out)
    t_saved = time.perf_counter()
    stages = {g: b - a for g, (a, b) in spans.items()}
    stages["writing"] = t_saved - t_built
    return {"scheduler": args.scheduler, "entries": db.num_entries, "stages_s": stages,
            "build_s": t_built - t0, "total_s": t_saved - t0, "file_gb": out.stat().st_size / 1e9,
            "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6}


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 24):
            h.update(chunk)
    return h.hexdigest()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--out-dir", required=True)
    ap.add_argument("--schedulers", default="here,local:1,local:2")
    ap.add_argument("--keep", action="store_true")
    ap.add_argument("--json")
    ap.add_argument("--role", help=argparse.SUPPRESS)
    ap.add_argument("--scheduler", help=argparse.SUPPRESS)
    ap.add_argument("--role-out", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.role:
        print(json.dumps(role_build(args)))
        return
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs, first = [], None
    print(f"load average before: {load_average()}; cores: {os.cpu_count()}", flush=True)
    for sched in args.schedulers.split(","):
        path = out_dir / f"build-{sched.replace(':', '')}.npz"
        cmd = [sys.executable, __file__, "--role", "build", "--config", args.config, "--scheduler", sched,
               "--role-out", str(path), "--out-dir", str(out_dir)]
        done = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if done.returncode != 0:
            sys.exit(f"{sched}: build failed:\n{done.stderr[-3000:]}")
        r = json.loads(done.stdout.strip().splitlines()[-1])
        r["sha256"] = sha256(path)
        first = first or r["sha256"]
        r["same_bytes"] = r["sha256"] == first
        if not args.keep:
            path.unlink()
        runs.append(r)
        print(json.dumps(r), flush=True)
    groups = [g for _, g in GROUPS] + ["writing"]
    rows = [[r["scheduler"], f"{r['total_s']:.1f}", *[f"{r['stages_s'][g]:.1f}" if g in r["stages_s"] else "-"
                                                     for g in groups],
             f"{r['peak_rss_gb']:.2f}", "yes" if r["same_bytes"] else "NO"] for r in runs]
    print(f"\n{runs[0]['entries']:,} entries, {runs[0]['file_gb']:.2f} GB file; load average after: {load_average()}\n")
    print(markdown_table(["build", "total s", *[f"{g} s" for g in groups], "peak RSS GB (client)", "same bytes"], rows))
    if args.json:
        Path(args.json).write_text(json.dumps(runs, indent=1))


if __name__ == "__main__":
    main()
