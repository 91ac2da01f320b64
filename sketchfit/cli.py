"""The ``sketchfit`` command line.

Exit codes: 0 success; 1 some inputs failed (each named on stderr); 2 usage, config or
input error (one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import SketchfitError
from .progress import progress_bar
from .render.frames import DEFAULT_CANVAS_PX


#: what a command that reads motion files says it takes (the formats are sketchfit.mocap.load.READERS)
MOTION_FILES_HELP = "of a registered format (built in: .bvh, .amc, DeepMimic .txt/.json; --plugin adds formats)"


def _add_plugin_arg(p: argparse.ArgumentParser, registers: str) -> None:
    p.add_argument("--plugin", action="append", metavar="MODULE", help="import a module or a .py file first (it "
                   f"registers {registers}); repeatable")


def _add_motion_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--asf", help="skeleton of an .amc (default: the .asf beside it)")
    p.add_argument("--map", dest="joint_map", help="YAML joint map (default: the built-in map that fits)")
    p.add_argument("--unit-m", type=float, help="metres per file unit (default: inferred)")
    p.add_argument("--fps", type=float, help="frame rate of an .amc (default 120)")
    _add_plugin_arg(p, "mocap readers: sketchfit.mocap.register_reader")


def cmd_inspect(args: argparse.Namespace) -> int:
    from .core import skeleton as sk
    from .mocap.jointmap import builtin_map_for, load_joint_map
    from .mocap.load import load_motion
    from .mocap.retarget import retarget, retarget_report
    from .plugins import load_plugins

    load_plugins(args.plugin or ())
    motion = load_motion(args.file, asf=args.asf, unit_m=args.unit_m, fps=args.fps)
    jm = load_joint_map(args.joint_map) if args.joint_map else builtin_map_for(motion.skeleton)
    skel = motion.skeleton
    out = sys.stdout
    print(f"file:      {motion.path}", file=out)
    if "asf" in motion.info:
        print(f"skeleton:  {motion.info['asf']}", file=out)
    print(f"format:    {motion.source_format}", file=out)
    print(f"units:     {motion.unit_name} ({motion.unit_m:g} m per unit)", file=out)
    print(f"joints:    {skel.num_joints}: {', '.join(skel.joint_names)}", file=out)
    print(f"frames:    {motion.num_frames} at {motion.fps:.2f} fps ({motion.duration_s:.2f} s)", file=out)
    print(f"map:       {jm.name}" + (f" ({jm.description})" if jm.description else ""), file=out)
    idx = jm.resolve(skel)
    for cname, src in zip(sk.JOINT_NAMES, idx):
        names = [skel.joint_names[i] for i in src]
        where = names[0] if len(names) == 1 else "mean(" + ", ".join(names) + ")"
        print(f"  {cname:<11s} <- {where}", file=out)
    used = {i for s in idx for i in s}
    unmapped = [n for i, n in enumerate(skel.joint_names) if i not in used]
    print(f"unmapped:  {len(unmapped)} source joints: {', '.join(unmapped) if unmapped else '-'}", file=out)
    cm = retarget(motion, jm)
    rep = retarget_report(cm)
    print(f"retarget:  bone-direction error mean {rep['mean_deg']:.2f} deg, max {rep['max_deg']:.2f} deg", file=out)
    outside = sk.limit_violations(cm.local_rotations_aa)
    frac = outside.any(axis=2).any(axis=1).mean()
    print(f"limits:    {100 * frac:.1f}% of frames have a joint outside the skeleton's limits", file=out)
    if args.sheet:
        from .render.sheet import contact_sheet

        path = contact_sheet(cm, args.sheet, count=args.frames)
        print(f"sheet:     {path}", file=out)
    return 0


def cmd_build_db(args: argparse.Namespace) -> int:
    import dataclasses

    from .database.build import build_database
    from .database.config import DatabaseConfig, load_database_config
    from .database.store import default_database_path, save_database

    cfg = load_database_config(args.config) if args.config else DatabaseConfig()
    if args.plugin:
        cfg = dataclasses.replace(cfg, plugins=cfg.plugins + tuple(str(Path(m).resolve()) if m.endswith(".py") else m
                                                                   for m in args.plugin))
    out = Path(args.out) if args.out else default_database_path()
    out.parent.mkdir(parents=True, exist_ok=True)
    progress = None if args.quiet else progress_bar()
    if args.scheduler is not None:
        from .cluster import dask_client
        from .database.dask_build import dask_map

        with dask_client(args.scheduler) as client:
            db = build_database(cfg, progress=progress, map_tasks=dask_map(client), scratch=out.parent)
    else:
        db = build_database(cfg, progress=progress, scratch=out.parent)
    save_database(db, out)
    size_mb = out.stat().st_size / 1e6
    print(f"database: {out} ({size_mb:.1f} MB)")
    print(f"poses:    {db.num_poses} from {len(db.clip_names)} clips ({'with' if cfg.mirror else 'no'} mirror images)")
    print(f"entries:  {db.num_entries} (pose, view), descriptors {tuple(db.descriptors.shape[1:])}")
    print(f"categories: {', '.join(db.categories) or '-'}")
    print(f"built in: {db.info['build_seconds']:.1f} s")
    return 0


def cmd_rig(args: argparse.Namespace) -> int:
    import numpy as np

    from .rig import pose_rig
    from .rig.character import load_character, write_character_pose

    mapping = load_character(args.rig, args.rig_map)
    print(mapping.report())
    rest = pose_rig(mapping, np.zeros((16, 3)))
    print(f"posed as our rest pose (arms down): worst bone {rest.errors_deg.max():.4f} deg")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        print(f"wrote {write_character_pose(out, 'rest', mapping, np.zeros((16, 3)))}")
    return 0


def cmd_inspect_db(args: argparse.Namespace) -> int:
    import time

    from .core.skeleton import PART_NAMES
    from .database.store import load_database, verify_database

    t0 = time.perf_counter()
    db = load_database(args.database)
    opened = time.perf_counter() - t0
    fs = db.first_stage
    print(f"database: {args.database} ({Path(args.database).stat().st_size / 1e6:.1f} MB, opened in {opened:.2f} s)")
    print(f"poses:    {db.num_poses} from {len(db.clip_names)} clips; entries {db.num_entries}, "
          f"descriptors {tuple(db.descriptors.shape[1:])}")
    graphs = [n for n, g in zip(PART_NAMES, db.graph or ()) if g is not None]
    print(f"indexes:  LSH {'per part' if db.lsh is not None else 'none'}; first stage "
          f"{f'{fs.dims} components' if fs is not None else 'none'}; graph index "
          f"{'for ' + ', '.join(graphs) if graphs else 'none'}")
    if not args.verify:
        return 0
    t0 = time.perf_counter()
    problems = verify_database(args.database)
    took = time.perf_counter() - t0
    for line in problems:
        print(f"damaged:  {line}", file=sys.stderr)
    print(f"verified: {'every array and index is sound' if not problems else f'{len(problems)} problem(s)'} "
          f"({took:.1f} s)")
    return 1 if problems else 0


def cmd_fit(args: argparse.Namespace) -> int:
    import dataclasses

    from .fitting.batch import FitConfig, display, load_fit_config, run_fit

    cfg = load_fit_config(args.config) if args.config else FitConfig()
    over = {}
    if args.sketches:
        over["sketches"] = tuple(args.sketches)
    for key in ("out", "database", "method", "seed", "jobs", "time_budget_s", "scheduler", "rig", "rig_map"):
        v = getattr(args, key)
        if v is not None:
            over[key] = v
    if args.plugin:
        over["plugins"] = cfg.plugins + tuple(args.plugin)
    swarm = {k: getattr(args, k) for k in ("particles", "iterations") if getattr(args, k) is not None}
    if swarm:
        over["refine"] = dataclasses.replace(cfg.refine, pso=dataclasses.replace(cfg.refine.pso, **swarm))
    cfg = dataclasses.replace(cfg, **over)
    if not cfg.sketches:
        raise SketchfitError("no sketch files: give them on the command line or as `sketches:` in --config")
    if cfg.rig is not None:
        from .rig.character import character_for

        print(character_for(cfg.rig, cfg.rig_map).report())
    bar = None
    if not args.quiet:
        from tqdm import tqdm

        bar = tqdm(desc="fitting", unit="sketch", file=sys.stderr)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.total = total
            bar.n = done
            bar.refresh()

    def on_error(path: str, err: str) -> None:
        name = display(path)
        print(f"sketchfit: {display(err) if display(err).startswith(name) else f'{name}: {display(err)}'}",
              file=sys.stderr)

    def on_notice(path: str, message: str) -> None:
        print(f"sketchfit: {path}: {message}", file=sys.stderr)

    try:
        report = run_fit(cfg, progress, on_error, on_notice)
    finally:
        if bar is not None:
            bar.close()
    if report.interrupted:
        print("sketchfit: interrupted: the summary lists what was fitted", file=sys.stderr)
    print(f"fitted:   {report.done} ({report.skipped} already done, {len(report.failed)} failed)")
    print(f"summary:  {report.summary}")
    return 130 if report.interrupted else 1 if report.failed else 0


def cmd_synth_sketches(args: argparse.Namespace) -> int:
    from .config import load_config
    from .fitting.noise import NO_NOISE, NoiseConfig
    from .fitting.synth import synthesize
    from .plugins import load_plugins

    load_plugins(args.plugin or ())
    if args.noise == "none":
        noise = NO_NOISE
    else:
        noise = load_config(args.noise, NoiseConfig) if args.noise else NoiseConfig()
    paths = synthesize(args.motion_files, args.out, count=args.count, seed=args.seed, noise=noise,
                       joint_map=args.joint_map, asf=args.asf, unit_m=args.unit_m, fps=args.fps,
                       canvas_px=args.canvas)
    print(f"sketches: {len(paths)} in {args.out} (truth in {Path(args.out) / 'truth'})")
    return 0


def cmd_score(args: argparse.Namespace) -> int:
    from .fitting.evaluate import score_results

    db = None if args.no_decomposition else _score_database(args)
    report = score_results(args.results, args.truth, db)
    for _, reason in report.unreadable:
        print(f"sketchfit: {reason}", file=sys.stderr)
    print(report.markdown())
    if args.csv:
        report.to_csv(args.csv)
        print(f"\nper sketch: {args.csv}")
    return 1 if report.unreadable else 0


def _score_database(args: argparse.Namespace):
    """The database the error decomposition needs: ``--database``, else the one the results
    name (the first result that names an existing file), else the default database."""
    from .database import default_database, load_database
    from .fitting.evaluate import RESULT_SUFFIX, load_result

    if args.database:
        return load_database(args.database)
    for f in sorted(Path(args.results).glob(f"*{RESULT_SUFFIX}")):
        named = load_result(f).database
        if named and named != "default" and Path(named).is_file():
            return load_database(named)
        break
    return default_database()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="sketchfit", description="Sketch-based character posing.")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("inspect", help="summary of a mocap file (+ contact sheet)")
    p.add_argument("file", help=f"a motion file {MOTION_FILES_HELP}")
    p.add_argument("--sheet", metavar="OUT.png", help="write a contact sheet of a few frames")
    p.add_argument("--frames", type=int, default=6, help="frames on the contact sheet (default 6)")
    _add_motion_args(p)
    p.set_defaults(func=cmd_inspect)
    p = sub.add_parser("inspect-db", help="summary of a database file; --verify checks every byte")
    p.add_argument("database", help="a database .npz")
    p.add_argument("--verify", action="store_true", help="check every array's CRC and the large tables' values "
                   "(opening checks the small arrays and the large ones' edges only)")
    p.set_defaults(func=cmd_inspect_db)
    p = sub.add_parser("rig", help="what --rig would map on a character (BVH, glTF/GLB), and our rest pose on it")
    p.add_argument("rig", help="a BVH, or a glTF/GLB with a skin")
    p.add_argument("--rig-map", dest="rig_map", metavar="MAP", help="a YAML joint map (default: the built-in maps, "
                   "then the rig's joint names)")
    p.add_argument("--out", help="also write the character in our rest pose into this folder (rest.rig.bvh/.glb)")
    p.set_defaults(func=cmd_rig)
    p = sub.add_parser("build-db", help="build a pose database (default: the embedded one)")
    p.add_argument("--config", help="database build config (YAML/TOML), e.g. configs/db_default.yaml")
    p.add_argument("--out", help="output .npz (default: the default database in the user cache)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--scheduler", help="build on Dask: local:N (a local cluster of N workers) or a scheduler's "
                   "address (tcp://host:8786); every worker must read the config's source files")
    _add_plugin_arg(p, "mocap readers the sources need, as a config's plugins: do; in every worker too")
    p.set_defaults(func=cmd_build_db)
    p = sub.add_parser("fit", help="fit sketch files: result JSON, BVH, PNG per sketch and summary.csv")
    p.add_argument("sketches", nargs="*", help="sketch files or glob patterns (override the config's)")
    p.add_argument("--config", help="fitting config (YAML/TOML), e.g. configs/fit_default.yaml")
    p.add_argument("--out", help="output folder (default fit_out)")
    p.add_argument("--database", help="database file (default: the built-in database)")
    p.add_argument("--method", help="none, pso, grad, pso+grad (the default), another registered method, or "
                   "stage names joined by + (sketchfit.refine.registry)")
    _add_plugin_arg(p, "stages the method may name; in every worker too")
    p.add_argument("--seed", type=int)
    p.add_argument("--jobs", type=int, help="worker processes")
    p.add_argument("--scheduler", help="fit on Dask: local:N (a local cluster of N workers) or a scheduler's address "
                                       "(tcp://host:8786); needs the dask extra")
    p.add_argument("--time-budget-s", dest="time_budget_s", type=float, help="refinement seconds per sketch")
    p.add_argument("--particles", type=int, help="particles of the swarm (refine.pso.particles)")
    p.add_argument("--iterations", type=int, help="iterations of the swarm (refine.pso.iterations)")
    p.add_argument("--rig", help="your character: a BVH, or a glTF/GLB with a skin; each fit is also written onto it "
                                 "in its own format (<stem>.rig.bvh or <stem>.rig.glb)")
    p.add_argument("--rig-map", dest="rig_map", metavar="MAP", help="a YAML joint map for --rig (default: the built-in "
                   "maps, then the rig's joint names; the report printed says what was mapped)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_fit)
    p = sub.add_parser("synth-sketches", help="synthetic sketch files (+ ground truth) from mocap frames")
    p.add_argument("motion_files", nargs="+", help=f"motion files {MOTION_FILES_HELP}, or folders of them")
    p.add_argument("--out", required=True, help="output folder (sketches; ground truth in OUT/truth)")
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--canvas", type=int, default=DEFAULT_CANVAS_PX,
                   help=f"canvas size in pixels (default {DEFAULT_CANVAS_PX})")
    p.add_argument("--noise", help="hand-drawing noise: a YAML of sketchfit.fitting.noise.NoiseConfig fields "
                                   "(e.g. configs/noise_default.yaml), or 'none' for exact strokes")
    _add_motion_args(p)
    p.set_defaults(func=cmd_synth_sketches)
    p = sub.add_parser("score", help="compare fit results with ground truth")
    p.add_argument("results", help="folder of <stem>.result.json files")
    p.add_argument("truth", help="folder of <stem>.json truth files (or a synth-sketches output folder)")
    p.add_argument("--csv", help="also write the per-sketch table as CSV")
    p.add_argument("--database", help="the database the results were fitted against, for the error decomposition "
                                      "(default: the one the results name, else the built-in database)")
    p.add_argument("--no-decomposition", action="store_true",
                   help="scores only: no error decomposition (no database is read)")
    p.set_defaults(func=cmd_score)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .threads import use_measured_threads

    use_measured_threads()  # one torch thread unless told: measured faster, idle or busy (threads.py)
    try:
        return int(args.func(args) or 0)
    except SketchfitError as e:
        print(f"sketchfit: error: {e}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as e:
        print(f"sketchfit: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("sketchfit: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
