"""Run the paper's experiments and the held-out evaluations; write ``report/`` (markdown + PNGs).

    python scripts/report.py [--out report] [--quick] [--only table1,table1_light,table2,fig10,heldout,refine_heldout,database,fit]

Each experiment is one of the scripts beside this one, run in its own process with one
torch thread (several processes on a small machine otherwise oversubscribe the cores);
its printed markdown is saved as ``report/<name>.md`` and indexed in
``report/README.md`` with the command that made it, the time it took and the machine.
``--quick`` runs small sizes (minutes instead of about an hour) to check the pipeline.

Experiments: ``table1`` (retrieval accuracy per ARP resolution, the paper's Table 1,
with heavy hand-drawing noise; ``table1_light`` the same with light noise),
``table2`` (per-stroke query time, fixed order vs free hand, the paper's Table 2),
``fig10`` (PSO score and time per swarm size, the paper's Figures 10/11, with a PNG),
``heldout`` (retrieval of poses not in the database: 3D error against the oracle),
``refine_heldout`` (refinement of held-out poses at an equal time budget), ``database``
(the 103,680-entry database: build, load, memory, brute force vs LSH per stroke), ``fit``
(the batch CLI end to end: synth-sketches from the shared CMU clips when present, else
the default clips, fit with every method, score).
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import Stopwatch

from sketchfit.refine.registry import METHODS

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


def experiments(out: Path, quick: bool) -> dict[str, list[str]]:
    q = quick
    return {
        "table1": ["eval_retrieval.py", "--queries", "100" if q else "1000"],
        "table1_light": ["eval_retrieval.py", "--queries", "100" if q else "1000", "--noise", "light"],
        "table2": ["eval_query_time.py", "--per-category", "3" if q else "20"],
        "fig10": ["eval_refine_grid.py", "--sketches", "5" if q else "30", "--png", str(out / "fig10.png")]
        + (["--particles", "10,20", "--iterations", "10,20"] if q else []),
        "heldout": ["eval_heldout.py", "--queries", "10" if q else "40"],
        "refine_heldout": ["eval_refine_heldout.py", "--sketches", "3" if q else "25"],
        "database": ["bench_database.py", "--queries", "3" if q else "20"],
    }


def run_fit_experiment(out: Path, quick: bool) -> str:
    """synth-sketches -> fit (every method) -> score, through the command line."""
    shared = ROOT.parent / "shared" / "data" / "cmu_bvh"
    clips = sorted(str(p) for p in shared.glob("*.bvh")) if shared.is_dir() else []
    if not clips:
        from sketchfit.mocap.deepmimic import default_clip_paths

        clips = [str(p) for p in default_clip_paths()]
    n = "5" if quick else "20"
    lines = [f"{n} synthetic sketches of {', '.join(Path(c).name for c in clips)}; default database.\n"]
    with tempfile.TemporaryDirectory() as tmp:
        sk = Path(tmp) / "sketches"
        cli = [sys.executable, "-m", "sketchfit.cli"]
        subprocess.run([*cli, "synth-sketches", *clips, "--out", str(sk), "--count", n, "--seed", "0"], check=True,
                       env=_env(), capture_output=True)
        for method in METHODS:  # every method the registry names (a plugin's too, once imported)
            res = Path(tmp) / method
            subprocess.run([*cli, "fit", str(sk / "*.json"), "--out", str(res), "--method", method, "--quiet"],
                           env=_env(), capture_output=True)
            score = subprocess.run([*cli, "score", str(res), str(sk)], env=_env(), capture_output=True, text=True)
            lines.append(f"### {method}\n\n{score.stdout}\n")
    return "\n".join(lines)


def _env() -> dict:
    env = dict(os.environ, OMP_NUM_THREADS="1")
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "report"))
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--only", default=None, help="comma-separated experiment names")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    exps = experiments(out, args.quick)
    names = list(exps) + ["fit"]
    if args.only:
        names = [n for n in args.only.split(",") if n]
        unknown = set(names) - set(exps) - {"fit"}
        if unknown:
            raise SystemExit(f"unknown experiments: {', '.join(sorted(unknown))}")
    index = ["# sketchfit report", "",
             f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}; {'quick sizes' if args.quick else 'full sizes'}; "
             f"{time.strftime('%Y-%m-%d %H:%M')}.", "", "| experiment | command | seconds |", "|---|---|---:|"]
    for name in names:
        sw = Stopwatch()
        if name == "fit":
            text, cmd = run_fit_experiment(out, args.quick), "synth-sketches + fit (4 methods) + score"
        else:
            argv = [sys.executable, str(SCRIPTS / exps[name][0]), *exps[name][1:]]
            proc = subprocess.run(argv, env=_env(), capture_output=True, text=True)
            text = proc.stdout if proc.returncode == 0 else f"FAILED ({proc.returncode}):\n\n```\n{proc.stderr[-3000:]}\n```"
            cmd = "python scripts/" + " ".join(exps[name])
        seconds = sw.elapsed
        (out / f"{name}.md").write_text(f"# {name}\n\n`{cmd}`\n\n{text}\n", encoding="utf-8")
        index.append(f"| [{name}]({name}.md) | `{cmd}` | {seconds:.0f} |")
        print(f"{name}: {seconds:.0f} s", flush=True)
    (out / "README.md").write_text("\n".join(index) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
