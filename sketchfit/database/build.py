"""Building a pose database from mocap sources (default: the DeepMimic clips inside pybullet).

:func:`build_database` runs the stages, each a function of the config that hands the next
a small frozen record: :func:`read_poses` (retarget every clip, keep representative
frames (:mod:`sketchfit.database.selection`), optionally add every pose's mirror image,
remove the root translation and heading, label categories) -> :class:`PoseSet`;
:func:`describe_entries` (render every pose from the configured views and describe the 7
part images and the whole body with the build's :class:`~sketchfit.descriptor.descriptor.Descriptor`;
sort the entries)
-> :class:`EntrySet`; :func:`build_lsh` (one index per part, when enabled).

Glossary: Q poses, P (pose, view) entries, D descriptor length.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.pose import remove_heading
from ..descriptor.describe import NUM_IMAGES, stick_pixels
from ..descriptor.descriptor import DEFAULT_DESCRIPTOR, Descriptor, descriptor_for
from ..errors import ConfigError, SketchfitError
from ..mocap.deepmimic import default_clip_paths
from ..mocap.jointmap import load_joint_map
from ..mocap.load import known_extensions, load_motion, motion_files
from ..mocap.retarget import retarget
from ..plugins import load_plugins
from ..render.frames import ImageFrame
from ..render.views import ViewSet, fixed_views, optimal_views
from .compact import build_first_stage
from .config import DatabaseConfig, LSHConfig, SourceConfig
from .lsh import RangeLSHIndex
from .rowtasks import RowFile, hash_parts
from .tasks import Progress, TaskMap, local_map
from .selection import category_of, mirror_joints, mirror_rotations, propagate_labels, select_frames
from .table import PoseDatabase


def _source_files(src: SourceConfig) -> list[Path]:
    if src.path is None:
        return list(default_clip_paths())
    p = Path(src.path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise ConfigError(f"source path {p} does not exist")
    files = motion_files(p)  # the files load_motion reads: other .txt or .json files are not clips
    if not files:
        raise ConfigError(f"source folder {p} holds no motion file (of {', '.join(known_extensions())}; "
                          "a plugin adds formats)")
    return files


@dataclass(frozen=True, eq=False)
class PoseSet:
    """The first stage's output: the representative poses of every source clip.

    Attributes:
        rotations_aa: ``(Q, 16, 3)`` float32 canonical local rotations (row 0 the root, heading kept).
        joints: ``(Q, 16, 3)`` float32 joint positions, pelvis at the origin, heading removed.
        clip, frame: ``(Q,)`` int32 source clip and frame; mirrored: ``(Q,)`` bool.
        category: ``(Q,)`` int32 index into ``categories`` (-1: none).
        clip_names, categories: names; files: the source files read, in order.
    """

    rotations_aa: torch.Tensor
    joints: torch.Tensor
    clip: torch.Tensor
    frame: torch.Tensor
    mirrored: torch.Tensor
    category: torch.Tensor
    clip_names: tuple[str, ...]
    categories: tuple[str, ...]
    files: tuple[Path, ...]


@dataclass(frozen=True, eq=False)
class EntrySet:
    """The second stage's output: every (pose, view) entry, sorted by projected trunk length.

    Attributes:
        pose: ``(P,)`` int32; yaw, pitch: ``(P,)`` float32 degrees; trunk_px: ``(P,)`` float32.
        descriptors: ``(P, 8, D)`` float16, a view of part-major storage ``(8, P, D)``.
        row_file: where that storage lies in a file workers can open (a scratch file kept
            for the build's later tasks), or None.
    """

    pose: torch.Tensor
    yaw: torch.Tensor
    pitch: torch.Tensor
    trunk_px: torch.Tensor
    descriptors: torch.Tensor
    row_file: RowFile | None = None


@dataclass(frozen=True, eq=False)
class ClipPoses:
    """One clip's share of stage 1 (:func:`read_clip`): its kept frames (and their mirror
    images), world joints with the heading still in, and its category from the config."""

    name: str
    label: str | None
    rotations_aa: np.ndarray
    joints: np.ndarray
    frame: np.ndarray
    mirrored: np.ndarray


def read_clip(src: SourceConfig, path: Path, cfg: DatabaseConfig) -> ClipPoses:
    """One source clip retargeted, its representative frames kept (and mirrored).

    Raises:
        SketchfitError: naming the clip.
    """
    load_plugins(cfg.plugins)  # a worker process gets the config, not the readers the client imported
    try:
        jm = load_joint_map(src.map) if src.map else None
        motion = load_motion(path, asf=src.asf, unit_m=src.unit_m, fps=src.fps)
        cm = retarget(motion, jm)
    except SketchfitError as e:  # name the clip: a folder source has many
        if str(path) in str(e):
            raise
        raise SketchfitError(f"{path}: {e}") from None
    world = cm.joint_positions()
    keep = select_frames(world, cfg.selection, cm.fps)
    r, w = cm.local_rotations_aa[keep], world[keep]
    frames, mirrored = np.asarray(keep, dtype=np.int32), np.zeros(len(keep), dtype=bool)
    if cfg.mirror:
        r, w = np.concatenate([r, mirror_rotations(r)]), np.concatenate([w, mirror_joints(w)])
        frames, mirrored = np.concatenate([frames, frames]), np.concatenate([mirrored, ~mirrored])
    return ClipPoses(cm.name, src.category or category_of(cm.name, cfg.categories), r, w, frames, mirrored)


def source_files(cfg: DatabaseConfig) -> list[tuple[SourceConfig, Path]]:
    """Every ``(source, clip file)`` of the config, in build order (its plugins imported
    first: they may register the readers of its files)."""
    load_plugins(cfg.plugins)
    return [(s, f) for s in cfg.sources for f in _source_files(s)]


#: descriptors this large go to a memory-mapped scratch file (when a folder is given)
SPILL_BYTES = 1 << 30
def merge_clips(clips: list[ClipPoses], files: list[Path]) -> PoseSet:
    """Stage 1's merge, in clip order: the heading removed, categories propagated to unlabelled clips."""
    counts = [c.rotations_aa.shape[0] for c in clips]
    rot = torch.from_numpy(np.concatenate([c.rotations_aa for c in clips])).float()
    jnt = remove_heading(torch.from_numpy(np.concatenate([c.joints for c in clips]))).float()
    pose_clip = torch.from_numpy(np.repeat(np.arange(len(clips), dtype=np.int32), counts))
    clip_labels = [c.label for c in clips]
    labels = propagate_labels(jnt.numpy(), clip_labels, pose_clip.numpy())
    categories = tuple(sorted({lab for lab in labels if lab is not None}))
    cat_of_clip = np.array([categories.index(lab) if lab is not None else -1 for lab in labels], dtype=np.int32)
    return PoseSet(rot, jnt, pose_clip, torch.from_numpy(np.concatenate([c.frame for c in clips])),
                   torch.from_numpy(np.concatenate([c.mirrored for c in clips])),
                   torch.from_numpy(cat_of_clip[pose_clip.numpy()]), tuple(c.name for c in clips), categories,
                   tuple(files))


def read_poses(cfg: DatabaseConfig, progress: Progress | None = None, map_tasks: TaskMap | None = None) -> PoseSet:
    """Stage 1: every source clip retargeted, its representative frames kept (and mirrored),
    the heading removed; categories from clip names, propagated to unlabelled clips.
    One task per clip (:func:`read_clip`), merged in clip order (:func:`merge_clips`)."""
    files = source_files(cfg)
    clips: list = [None] * len(files)
    for i, clip in (map_tasks or local_map())(read_clip, [(src, f, cfg) for src, f in files], "reading clips", progress):
        clips[i] = clip
    return merge_clips(clips, [f for _, f in files])


def _views(joints: torch.Tensor, cfg: DatabaseConfig) -> ViewSet | list[ViewSet]:
    """The configured views: one set for every pose (fixed), or each pose's own (optimal)."""
    if cfg.views.mode == "fixed":
        return fixed_views(cfg.views.yaws, cfg.views.pitches)
    return optimal_views(joints.double(), cfg.views.k)


def _block_views(views: ViewSet | list[ViewSet], start: int, stop: int) -> ViewSet | list[ViewSet]:
    return views if isinstance(views, ViewSet) else views[start:stop]


def _block_pixels(jb: torch.Tensor, views, frame: ImageFrame) -> torch.Tensor:
    """``(B, V, 16, 2)`` pixels of a block of poses in their views."""
    if isinstance(views, ViewSet):
        return stick_pixels(jb, views, frame, heading=False)
    return torch.stack([stick_pixels(jb[i:i + 1], v, frame, heading=False)[0] for i, v in enumerate(views)])


def block_trunks(jb: torch.Tensor, views, frame: ImageFrame) -> np.ndarray:
    """``(b V,)`` float32 projected trunk lengths of a block's entries (pose-major)."""
    trunk = [sk.JOINT_INDEX[j] for j in dict(sk.PARTS)["trunk"]]
    px = _block_pixels(jb, views, frame)
    return (px[:, :, trunk[1:]] - px[:, :, trunk[:-1]]).norm(dim=-1).sum(-1).reshape(-1).float().numpy()


def block_descriptors(jb: torch.Tensor, views, descriptor: Descriptor, frame: ImageFrame) -> np.ndarray:
    """``(b V, 8, D)`` float16 normalised descriptors of a block's entries (pose-major)."""
    if isinstance(views, ViewSet):
        d = descriptor.describe_poses(jb, views, frame)  # (b, V, 8, D)
    else:
        d = torch.stack([descriptor.describe_poses(jb[i:i + 1], v, frame)[0] for i, v in enumerate(views)])
    return d.reshape(-1, d.shape[-2], d.shape[-1]).half().numpy()


def describe_entries(joints: torch.Tensor, cfg: DatabaseConfig, frame: ImageFrame,
                     progress: Progress | None = None, batch: int = 512, *, map_tasks: TaskMap | None = None,
                     scratch: str | Path | None = None, descriptor: Descriptor | None = None,
                     cleanup: contextlib.ExitStack | None = None) -> EntrySet:
    """Stage 2: every pose ``(Q, 16, 3)`` seen from the configured views and described (7 parts
    and the whole body); entries sorted by projected trunk length (a sketch's scale bins are
    then contiguous runs of entries), descriptors part-major (each part's rows contiguous).

    Two passes over blocks of ``batch`` poses, each block a task: the entries' projected
    trunks (cheap) give every entry its row, then each block's descriptors are written to
    their rows as they come. The result does not depend on the order tasks finish in.

    Args:
        scratch: a folder for descriptors of :data:`SPILL_BYTES` or more: a memory-mapped
            file there, unlinked at once (the space is freed with the database), so that a
            million entries (8.6 GB) need not fit in memory; None keeps them in memory.
        descriptor: what describes the entries (default the ARP of ``cfg.descriptor``);
            its length is the D of the descriptors.
        cleanup: the scratch file is unlinked when this closes (and is the result's
            ``row_file`` till then, for tasks on other workers), not at once.
    """
    map_tasks = map_tasks or local_map()
    descriptor = descriptor or Descriptor(cfg.descriptor)
    q = joints.shape[0]
    views = _views(joints, cfg)
    nv = len(views.yaw_deg) if isinstance(views, ViewSet) else cfg.views.k
    blocks = [(s, min(s + batch, q)) for s in range(0, q, batch)]
    args = [(joints[a:b], _block_views(views, a, b), frame) for a, b in blocks]
    trunks: list = [None] * len(blocks)
    for i, t in map_tasks(block_trunks, args, "placing entries", progress):
        trunks[i] = t
    trunk_px = torch.from_numpy(np.concatenate(trunks))
    order = torch.argsort(trunk_px, stable=True)
    row_of = torch.empty_like(order)
    row_of[order] = torch.arange(order.numel())
    p, dim = q * nv, descriptor.length
    row_file = None
    if scratch is None or NUM_IMAGES * p * dim * 2 < SPILL_BYTES:
        part_major = np.empty((NUM_IMAGES, p, dim), dtype=np.float16)
    else:
        fd, tmp = tempfile.mkstemp(prefix=".descriptors-", suffix=".npy", dir=scratch)
        os.close(fd)
        try:
            part_major = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16, shape=(NUM_IMAGES, p, dim))
        finally:  # the mapping keeps the space until the database goes
            if cleanup is None:
                os.unlink(tmp)
            else:
                cleanup.callback(os.unlink, tmp)
                row_file = RowFile.of(part_major)
    args = [(joints[a:b], _block_views(views, a, b), descriptor, frame) for a, b in blocks]
    for i, d in map_tasks(block_descriptors, args, "describing poses", progress):
        rows = row_of[blocks[i][0] * nv:blocks[i][1] * nv].numpy()
        for k in range(NUM_IMAGES):
            part_major[k, rows] = d[:, k]
    if isinstance(views, ViewSet):
        yaw = torch.tensor(views.yaw_deg, dtype=torch.float32).repeat(q)
        pitch = torch.tensor(views.pitch_deg, dtype=torch.float32).repeat(q)
    else:
        yaw = torch.tensor([y for v in views for y in v.yaw_deg], dtype=torch.float32)
        pitch = torch.tensor([y for v in views for y in v.pitch_deg], dtype=torch.float32)
    e_pose = torch.arange(q, dtype=torch.int32).repeat_interleave(nv)
    if row_file is not None:
        part_major.flush()  # the workers read the file
    return EntrySet(e_pose[order], yaw[order], pitch[order], trunk_px[order],
                    torch.from_numpy(part_major).permute(1, 0, 2), row_file)


def build_database(cfg: DatabaseConfig = DatabaseConfig(), progress: Progress | None = None,
                   batch: int = 512, *, map_tasks: TaskMap | None = None,
                   scratch: str | Path | None = None, descriptor: str = DEFAULT_DESCRIPTOR) -> PoseDatabase:
    """Build a database from the config's sources, stage by stage: :func:`read_poses`,
    :func:`describe_entries`, then (when enabled) :func:`build_lsh` and
    :func:`~sketchfit.database.compact.build_first_stage`.

    Args:
        progress: optional ``callback(stage, done, total)``.
        batch: poses described at a time (one task each).
        map_tasks: how the per-clip and per-block tasks run (default :func:`local_map`:
            threads here; :func:`sketchfit.database.dask_build.dask_map`: a Dask cluster).
            Results are merged in a fixed order: the same arrays either way.
        scratch: a folder for descriptors too large for memory (see :func:`describe_entries`).
        descriptor: the registered descriptor (:func:`~sketchfit.descriptor.descriptor.register_descriptor`)
            that describes the entries, over ``cfg.descriptor``; a variant's name is recorded in
            ``info["descriptor"]`` (:attr:`~sketchfit.database.table.PoseDatabase.descriptor`).
    """
    t0 = time.perf_counter()
    load_plugins(cfg.plugins)  # they may register the descriptor too
    desc = descriptor_for(descriptor, cfg.descriptor)
    frame = ImageFrame()
    poses = read_poses(cfg, progress, map_tasks)
    with contextlib.ExitStack() as cleanup:  # tasks elsewhere read a scratch file by its name: kept till the end
        elsewhere = map_tasks is not None and not getattr(map_tasks, "in_process", False)
        entries = describe_entries(poses.joints, cfg, frame, progress, batch, map_tasks=map_tasks, scratch=scratch,
                                   descriptor=desc, cleanup=cleanup if elsewhere else None)
        cfg = cfg.resolved(int(entries.pose.numel()))  # "auto" indexes, by the entries' count
        db = _indexed(_table(poses, entries, cfg, frame, descriptor), progress, map_tasks, entries.row_file)
    db.info["build_seconds"] = time.perf_counter() - t0
    return db


def _table(poses: PoseSet, entries: EntrySet, cfg: DatabaseConfig, frame: ImageFrame, descriptor: str) -> PoseDatabase:
    """The database of the entries, before its indexes."""
    info = {"source_files": [str(f) for f in poses.files]}
    if descriptor != DEFAULT_DESCRIPTOR:  # the default's files stay as they were
        info["descriptor"] = descriptor
    db = PoseDatabase(
        rotations_aa=poses.rotations_aa, joints=poses.joints, pose_clip=poses.clip, pose_frame=poses.frame,
        pose_mirrored=poses.mirrored, pose_category=poses.category, clip_names=poses.clip_names,
        categories=poses.categories, entry_pose=entries.pose, entry_yaw=entries.yaw, entry_pitch=entries.pitch,
        entry_trunk_px=entries.trunk_px, descriptors=entries.descriptors, config=cfg,
        info=info, frame=frame,
    )
    return db


def _indexed(db: PoseDatabase, progress: Progress | None, map_tasks: TaskMap | None,
             row_file: RowFile | None) -> PoseDatabase:
    """``db`` with the indexes its config asks for: LSH, the first stage, graphs (tasks of ``map_tasks``)."""
    cfg = db.config
    if cfg.lsh.enabled:
        db = dataclasses.replace(db, lsh=build_lsh(db.descriptors, cfg.lsh, progress, map_tasks, row_file))
    if cfg.first_stage.enabled:
        db = dataclasses.replace(db, first_stage=build_first_stage(db.descriptors, cfg.first_stage, progress,
                                                                   map_tasks, row_file))
    if cfg.graph.enabled:
        db = build_graphs(db, progress, map_tasks)
    return db


def graph_task(coeffs: np.ndarray) -> np.ndarray:
    """One part's graph (a build task: here on a thread, or on a Dask worker): the serialised
    HNSW of its ``(P, d)`` float16 first-stage coefficients, built on one thread."""
    from .graph import GraphIndex

    return GraphIndex.build_blob(torch.from_numpy(coeffs), threads=1)


def build_graphs(db: PoseDatabase, progress: Progress | None = None, map_tasks: TaskMap | None = None) -> PoseDatabase:
    """``db`` with a graph index for each crowded part (:func:`~sketchfit.database.graph.crowded_parts`
    over its LSH index); the shares measured go to ``info["graph_parts"]`` (``{part name: share}``).
    One task per part (:func:`graph_task`), each on one thread: the same database gives the
    same graphs, byte for byte, wherever they were built."""
    from .graph import GraphIndex, crowded_parts

    cfg = db.config.graph
    crowded = sorted(crowded_parts(db.lsh, db.descriptors, cfg.max_share, cfg.sample).items())
    graphs: list = [None] * sk.NUM_PARTS
    args = [(np.ascontiguousarray(db.first_stage.rows[:, k, :-1].numpy()),) for k, _ in crowded]
    for i, blob in (map_tasks or local_map())(graph_task, args, "graph index", progress):
        k = crowded[i][0]
        graphs[k] = GraphIndex.of_stage(db.first_stage, k, blob, cfg.k)
    crowded = dict(crowded)
    info = dict(db.info, graph_parts={sk.PART_NAMES[k]: round(v, 6) for k, v in sorted(crowded.items())})
    return dataclasses.replace(db, graph=tuple(graphs) if crowded else None, info=info)


def build_lsh(descriptors: torch.Tensor, cfg: LSHConfig, progress: Progress | None = None,
              map_tasks: TaskMap | None = None, row_file: RowFile | None = None) -> tuple[RangeLSHIndex, ...]:
    """One :class:`RangeLSHIndex` per part over ``descriptors`` ``(P, 8, D)`` (rows as stored),
    the keys hashed by tasks of ``map_tasks`` (default threads here; ``row_file``: where the
    descriptors lie in a file, for tasks elsewhere: :mod:`~sketchfit.database.rowtasks`)."""
    params = [(cfg.part(k), cfg.L, cfg.U, cfg.seed + k) for k in range(sk.NUM_PARTS)]
    return hash_parts(descriptors, params, map_tasks or local_map(), row_file, progress)
