"""Building a pose database from mocap sources (default: the DeepMimic clips inside pybullet).

:func:`build_database` runs the stages, each a function of the config that hands the next
a small frozen record: :func:`read_poses` (retarget every clip, keep representative
frames (:mod:`sketchfit.database.selection`), optionally add every pose's mirror image,
remove the root translation and heading, label categories) -> :class:`PoseSet`;
:func:`describe_entries` (render every pose from the configured views and describe the 7
part images and the whole body, :mod:`sketchfit.descriptor.describe`; sort the entries)
-> :class:`EntrySet`; :func:`build_lsh` (one index per part, when enabled).

Glossary: Q poses, P (pose, view) entries, D descriptor length.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.pose import remove_heading
from ..descriptor.arp import normalize
from ..descriptor.describe import pose_descriptors, stick_pixels
from ..errors import ConfigError, SketchfitError
from ..mocap.deepmimic import default_clip_paths, is_deepmimic_file
from ..mocap.jointmap import load_joint_map
from ..mocap.load import load_motion
from ..mocap.retarget import retarget
from ..render.frames import ImageFrame
from ..render.views import fixed_views, optimal_views
from .config import DatabaseConfig, LSHConfig, SourceConfig
from .lsh import RangeLSHIndex
from .selection import category_of, mirror_joints, mirror_rotations, propagate_labels, select_frames
from .table import PoseDatabase

MOTION_SUFFIXES = (".bvh", ".amc", ".txt")


def _source_files(src: SourceConfig) -> list[Path]:
    if src.path is None:
        return list(default_clip_paths())
    p = Path(src.path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise ConfigError(f"source path {p} does not exist")
    files = sorted(q for q in p.rglob("*") if q.suffix.lower() in MOTION_SUFFIXES
                   and (q.suffix.lower() != ".txt" or is_deepmimic_file(q)))  # other .txt files are not clips
    if not files:
        raise ConfigError(f"source folder {p} holds no .bvh, .amc or DeepMimic .txt file")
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
    """

    pose: torch.Tensor
    yaw: torch.Tensor
    pitch: torch.Tensor
    trunk_px: torch.Tensor
    descriptors: torch.Tensor


def read_poses(cfg: DatabaseConfig, progress: Callable[[str, int, int], None] | None = None) -> PoseSet:
    """Stage 1: every source clip retargeted, its representative frames kept (and mirrored),
    the heading removed; categories from clip names, propagated to unlabelled clips."""
    rots, joints, clip_of, frame_of, mirrored = [], [], [], [], []
    clip_names: list[str] = []
    clip_labels: list[str | None] = []
    files = [(s, f) for s in cfg.sources for f in _source_files(s)]
    for k, (src, f) in enumerate(files):
        if progress:
            progress("reading clips", k, len(files))
        try:
            jm = load_joint_map(src.map) if src.map else None
            motion = load_motion(f, asf=src.asf, unit_m=src.unit_m, fps=src.fps)
            cm = retarget(motion, jm)
        except SketchfitError as e:  # name the clip: a folder source has many
            if str(f) in str(e):
                raise
            raise SketchfitError(f"{f}: {e}") from None
        world = cm.joint_positions()
        keep = select_frames(world, cfg.selection, cm.fps)
        c = len(clip_names)
        clip_names.append(cm.name)
        clip_labels.append(src.category or category_of(cm.name, cfg.categories))
        r = cm.local_rotations_aa[keep]
        rots.append(r)
        joints.append(world[keep])
        clip_of += [c] * len(keep)
        frame_of += keep
        mirrored += [False] * len(keep)
        if cfg.mirror:
            rm = mirror_rotations(r)
            rots.append(rm)
            joints.append(mirror_joints(world[keep]))
            clip_of += [c] * len(keep)
            frame_of += keep
            mirrored += [True] * len(keep)
    if progress:
        progress("reading clips", len(files), len(files))
    rot = torch.from_numpy(np.concatenate(rots)).float()
    jnt = remove_heading(torch.from_numpy(np.concatenate(joints))).float()
    pose_clip = torch.tensor(clip_of, dtype=torch.int32)
    labels = propagate_labels(jnt.numpy(), clip_labels, pose_clip.numpy())
    categories = tuple(sorted({lab for lab in labels if lab is not None}))
    pose_cat = torch.tensor([categories.index(labels[c]) if labels[c] is not None else -1 for c in clip_of],
                            dtype=torch.int32)
    return PoseSet(rot, jnt, pose_clip, torch.tensor(frame_of, dtype=torch.int32), torch.tensor(mirrored), pose_cat,
                   tuple(clip_names), categories, tuple(f for _, f in files))


def describe_entries(joints: torch.Tensor, cfg: DatabaseConfig, frame: ImageFrame,
                     progress: Callable[[str, int, int], None] | None = None, batch: int = 512) -> EntrySet:
    """Stage 2: every pose ``(Q, 16, 3)`` seen from the configured views and described (7 parts
    and the whole body); entries sorted by projected trunk length (a sketch's scale bins are
    then contiguous runs of entries), descriptors part-major (each part's rows contiguous)."""
    q = joints.shape[0]
    if cfg.views.mode == "fixed":
        views_per_pose = None
        vs = fixed_views(cfg.views.yaws, cfg.views.pitches)
        nv = len(vs)
    else:
        views_per_pose = optimal_views(joints.double(), cfg.views.k)
        nv = cfg.views.k
    trunk = [sk.JOINT_INDEX[j] for j in dict(sk.PARTS)["trunk"]]
    descs, e_pose, e_yaw, e_pitch, e_trunk = [], [], [], [], []
    for start in range(0, q, batch):
        if progress:
            progress("describing poses", start, q)
        jb = joints[start:start + batch]
        if views_per_pose is None:
            d = pose_descriptors(jb, vs, cfg.descriptor, frame)  # (b, V, 8, D)
            px = stick_pixels(jb, vs, frame, heading=False)  # (b, V, 16, 2)
            yaw = torch.tensor(vs.yaw_deg).expand(jb.shape[0], nv)
            pitch = torch.tensor(vs.pitch_deg).expand(jb.shape[0], nv)
        else:
            d = torch.stack([pose_descriptors(jb[i:i + 1], views_per_pose[start + i], cfg.descriptor, frame)[0]
                             for i in range(jb.shape[0])])
            px = torch.stack([stick_pixels(jb[i:i + 1], views_per_pose[start + i], frame, heading=False)[0]
                              for i in range(jb.shape[0])])
            yaw = torch.tensor([views_per_pose[start + i].yaw_deg for i in range(jb.shape[0])])
            pitch = torch.tensor([views_per_pose[start + i].pitch_deg for i in range(jb.shape[0])])
        descs.append(normalize(d).reshape(-1, d.shape[-2], d.shape[-1]).half())
        e_pose.append(torch.arange(start, start + jb.shape[0], dtype=torch.int32).repeat_interleave(nv))
        e_yaw.append(yaw.reshape(-1).float())
        e_pitch.append(pitch.reshape(-1).float())
        e_trunk.append((px[:, :, trunk[1:]] - px[:, :, trunk[:-1]]).norm(dim=-1).sum(-1).reshape(-1).float())
    if progress:
        progress("describing poses", q, q)
    trunk_px = torch.cat(e_trunk)
    order = torch.argsort(trunk_px, stable=True)
    desc = torch.cat(descs)
    part_major = torch.empty(desc.shape[1], desc.shape[0], desc.shape[2], dtype=desc.dtype)
    for k in range(desc.shape[1]):
        part_major[k] = desc[order, k]
    del desc, descs
    return EntrySet(torch.cat(e_pose)[order], torch.cat(e_yaw)[order], torch.cat(e_pitch)[order], trunk_px[order],
                    part_major.permute(1, 0, 2))


def build_database(cfg: DatabaseConfig = DatabaseConfig(), progress: Callable[[str, int, int], None] | None = None,
                   batch: int = 512) -> PoseDatabase:
    """Build a database from the config's sources, stage by stage: :func:`read_poses`,
    :func:`describe_entries`, then (when enabled) :func:`build_lsh`.

    Args:
        progress: optional ``callback(stage, done, total)``.
        batch: poses described at a time.
    """
    t0 = time.perf_counter()
    frame = ImageFrame()
    poses = read_poses(cfg, progress)
    entries = describe_entries(poses.joints, cfg, frame, progress, batch)
    db = PoseDatabase(
        rotations_aa=poses.rotations_aa, joints=poses.joints, pose_clip=poses.clip, pose_frame=poses.frame,
        pose_mirrored=poses.mirrored, pose_category=poses.category, clip_names=poses.clip_names,
        categories=poses.categories, entry_pose=entries.pose, entry_yaw=entries.yaw, entry_pitch=entries.pitch,
        entry_trunk_px=entries.trunk_px, descriptors=entries.descriptors, config=cfg,
        info={"source_files": [str(f) for f in poses.files]}, frame=frame,
    )
    if cfg.lsh.enabled:
        db = dataclasses.replace(db, lsh=build_lsh(db.descriptors, cfg.lsh, progress))
    db.info["build_seconds"] = time.perf_counter() - t0
    return db


def build_lsh(descriptors: torch.Tensor, cfg: LSHConfig,
              progress: Callable[[str, int, int], None] | None = None) -> tuple[RangeLSHIndex, ...]:
    """One :class:`RangeLSHIndex` per part over ``descriptors`` ``(P, 8, D)`` (rows as stored)."""
    out = []
    for k in range(sk.NUM_PARTS):
        if progress:
            progress("hashing parts", k, sk.NUM_PARTS)
        out.append(RangeLSHIndex(descriptors[:, k].float(), cfg.k, cfg.L, cfg.U, seed=cfg.seed + k))
    if progress:
        progress("hashing parts", sk.NUM_PARTS, sk.NUM_PARTS)
    return tuple(out)
