"""Free-order part inference: which part a stroke traces, and the frame one stroke implies.

The sketch's frame is its centre (the pelvis: the end of the trunk stroke) and its trunk
length. Until a trunk is drawn, it comes from the first stroke and the typical geometry of
its part (:class:`PartGeometry`: median over the database of where the pelvis lies from
the part's first joint, and of the trunk's length, relative to the part's length).

A stroke given without a part gets the part (among those not drawn yet) it lies closest
to in the best database matches placed on the canvas (:func:`placed_joints`), or, for a
first stroke, the part whose database polylines it matches best in shape
(:func:`infer_part`). Once several strokes are inferred they are relabelled jointly
(:func:`assign_parts`).

Glossary: S sampled entries, C candidates, J = 16 joints, K parts (7), n points per polyline.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..formats.records import Candidate
from ..render.frames import CanvasFrame
from ..render.polylines import chamfer, resample, stroke_length

#: points per polyline when strokes are compared with database parts (free order)
PART_SAMPLES = 24

_GEOMETRY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class PartGeometry:
    """Typical part geometry of a database, from a sample of its entries (free order).

    Attributes:
        anchors: ``(K, 3)`` float64 per part: median pelvis offset from the part's first
            joint (x, y) and median trunk length, both over the part's length.
        shapes: ``(S, K, n, 2)`` float64 every part of the sampled entries, resampled to
            n = :data:`PART_SAMPLES` points.
    """

    anchors: torch.Tensor
    shapes: torch.Tensor


def part_geometry(db: PoseDatabase, n: int = 2048) -> PartGeometry:
    """:class:`PartGeometry` of ``db`` from about ``n`` entries evenly spread, computed once per database."""
    if db not in _GEOMETRY:
        pick = torch.linspace(0, db.num_entries - 1, min(db.num_entries, n)).round().long().unique()
        px = db.entry_pixels(pick)  # (S, J, 2)
        pelvis = px[:, sk.JOINT_INDEX["pelvis"]]
        trunk = db.entry_trunk_px[pick].double()
        anchors, shapes = [], []
        for _, chain in sk.PARTS:
            j = [sk.JOINT_INDEX[c] for c in chain]
            length = (px[:, j[1:]] - px[:, j[:-1]]).norm(dim=-1).sum(-1).clamp_min(1e-3)
            off = (pelvis - px[:, j[0]]) / length[:, None]
            anchors.append(torch.cat([off.median(0).values, (trunk / length).median()[None]]))
            shapes.append(resample(px[:, j], PART_SAMPLES))
        _GEOMETRY[db] = PartGeometry(torch.stack(anchors), torch.stack(shapes, dim=1))
    return _GEOMETRY[db]


def frame_for(db: PoseDatabase, points: torch.Tensor, part: int) -> tuple[tuple[float, float], float]:
    """``(centre, trunk length)`` in canvas pixels implied by one stroke ``(N, 2)`` of ``part``:
    a trunk ends at the pelvis; another part is placed by the database's typical geometry.

    Raises:
        ValueError: the stroke has no length.
    """
    length = stroke_length(points)
    if length <= 1e-6:
        raise ValueError(f"the {sk.PART_NAMES[part]} stroke has no length")
    if part == 0:
        return (float(points[-1, 0]), float(points[-1, 1])), length  # the trunk ends at the pelvis
    a = part_geometry(db).anchors[part]
    c = points[0] + length * a[:2]
    return (float(c[0]), float(c[1])), length * float(a[2])


def placed_joints(db: PoseDatabase, candidates: list[Candidate], canvas: CanvasFrame | None = None) -> torch.Tensor:
    """Retrieved entries' joints where the sketch has them on the canvas, ``(C, J, 2)`` float64:
    each entry's pelvis on its candidate's ``centre``, scaled by its ``scale``
    (:meth:`~sketchfit.render.frames.CanvasFrame.place`)."""
    if not candidates:
        return torch.zeros(0, sk.NUM_JOINTS, 2, dtype=torch.float64)
    canvas = canvas or CanvasFrame(image=db.frame)
    px = db.entry_pixels([c.entry for c in candidates])
    out = torch.empty_like(px)
    for centre in dict.fromkeys(c.centre for c in candidates):  # one session: one centre
        sel = [i for i, c in enumerate(candidates) if c.centre == centre]
        scale = torch.tensor([candidates[i].scale for i in sel], dtype=torch.float64)[:, None, None]
        out[sel] = canvas.moved(centre).place(px[sel], scale)
    return out


def _part_polylines(placed: torch.Tensor, part: int) -> torch.Tensor:
    """``(C, J, 2)`` placed joints -> ``(C, n, 2)`` their ``part`` polylines, resampled."""
    return resample(placed[:, [sk.JOINT_INDEX[c] for c in sk.PARTS[part][1]]], PART_SAMPLES)


def infer_part(db: PoseDatabase, points: torch.Tensor, remaining: Sequence[int],
               top: Callable[[], list[Candidate]] | None = None, number: int = 1) -> int:
    """The part a stroke ``(N, 2)`` traces, among parts ``remaining``.

    With strokes drawn (``top`` gives the session's best 20 matches), the matches are
    placed on the canvas (:func:`placed_joints`) and the stroke is the remaining part of
    theirs it lies closest to (symmetric chamfer distance, the best of the matches). The
    first stroke (``top`` None) has no frame yet: it is the part whose database polylines
    (a sample of entries) it matches best in shape, after moving and scaling each onto
    the stroke (its start on theirs, the same length; the stroke taken from either end).

    Raises:
        ValueError: the stroke (number ``number``) has no length.
    """
    remaining = list(remaining)
    stroke = resample(points, PART_SAMPLES)
    if stroke_length(points) <= 1e-6:
        raise ValueError(f"stroke {number} has no length")
    if top is not None:
        placed = placed_joints(db, top())
        cost = [chamfer(stroke[None], _part_polylines(placed, k)).min() for k in remaining]
        return remaining[int(torch.stack(cost).argmin())]
    shapes = part_geometry(db).shapes[:, remaining]  # (S, R, n, 2)
    length = (shapes[..., 1:, :] - shapes[..., :-1, :]).norm(dim=-1).sum(-1).clamp_min(1e-6)  # (S, R)
    scale = stroke_length(points) / length
    err = []
    for s in (stroke, stroke.flip(0)):  # drawn from either end
        moved = (shapes - shapes[..., :1, :]) * scale[..., None, None] + s[0]
        err.append((moved - s).norm(dim=-1).mean(-1) / stroke_length(points))  # (S, R)
    return remaining[int(torch.minimum(*err).min(0).values.argmin())]


def assign_parts(strokes: Sequence[torch.Tensor], parts: Sequence[int], placed: torch.Tensor) -> list[int]:
    """The parts of strokes jointly: for each of the placed matches, the assignment of
    strokes to ``parts`` with the least total chamfer distance (Hungarian); the best
    match's assignment wins.

    Args:
        strokes: S strokes ``(N_i, 2)``, S <= len(parts).
        parts: the parts they may take.
        placed: ``(C, J, 2)`` the best matches' joints on the canvas (:func:`placed_joints`).

    Returns:
        the part of each stroke.
    """
    from scipy.optimize import linear_sum_assignment

    lines = torch.stack([resample(p, PART_SAMPLES) for p in strokes])  # (S, n, 2)
    cost = torch.stack([chamfer(lines[None, :], _part_polylines(placed, k)[:, None]) for k in parts],
                       dim=-1)  # (C, S, parts)
    best, labels = math.inf, None
    for c in range(cost.shape[0]):
        rows, cols = linear_sum_assignment(cost[c].numpy())
        total = float(cost[c].numpy()[rows, cols].sum())
        if total < best:
            best, labels = total, [parts[j] for j in cols]
    return labels
