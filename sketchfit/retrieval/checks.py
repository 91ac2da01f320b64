"""What a :class:`~sketchfit.retrieval.session.RetrievalSession` checks of what it is given:
strokes' points, its settings, the backend a database allows, a stroke's part."""

from __future__ import annotations

import math

import numpy as np
import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.sketch import stroke_budget


def check_points(points, k: int, canvas_px: float) -> torch.Tensor:
    """Stroke ``k``'s points as a fresh ``(N, 2)`` float64 tensor (N >= 2, real numbers, finite,
    within the input budget of :func:`~sketchfit.formats.sketch.stroke_budget`)."""
    if torch.is_tensor(points):
        if points.dtype == torch.bool or points.is_complex():
            raise ValueError(f"stroke {k + 1}: points must be real numbers, got a {points.dtype} tensor")
        pts = points.detach().to(torch.float64).clone()
    else:
        arr = np.asarray(points)
        if arr.dtype.kind not in "iuf":
            raise ValueError(f"stroke {k + 1}: points must be real numbers, got {arr.dtype}")
        pts = torch.tensor(arr, dtype=torch.float64)
    if pts.dim() != 2 or pts.shape[-1] != 2 or pts.shape[0] < 2:
        raise ValueError(f"stroke {k + 1}: points must be (N >= 2, 2), got {tuple(pts.shape)}")
    if not torch.isfinite(pts).all():
        raise ValueError(f"stroke {k + 1}: points hold NaN or infinite coordinates")
    why = stroke_budget(pts.numpy(), canvas_px)
    if why is not None:
        raise ValueError(f"stroke {k + 1}: {why}")
    return pts


def check_settings(weights, top_k: int, order: str) -> None:
    if len(weights) != sk.NUM_PARTS:
        raise ValueError(f"need {sk.NUM_PARTS} part weights, got {len(weights)}")
    if not all(math.isfinite(w) and w >= 0 for w in weights) or sum(weights) <= 0:
        raise ValueError(f"part weights must be finite, >= 0 and not all 0, got {tuple(weights)}")
    if top_k < 1:
        raise ValueError(f"top_k must be at least 1, got {top_k}")
    if order not in ("fixed", "free"):
        raise ValueError(f"order must be 'fixed' or 'free', got {order!r}")


def backend(db: PoseDatabase, index: str, prune: bool | None) -> tuple[str, bool]:
    """``(index, prune)`` with the defaults resolved: ``"auto"`` is LSH when the database has
    it, pruning is on for LSH. The database's entries must be sorted by trunk length (as
    built and loaded: each scale bin is then a run of rows)."""
    t = db.entry_trunk_px
    if t.numel() > 1 and not bool((t[1:] >= t[:-1]).all()):
        raise SketchfitError("the database's entries are not sorted by entry_trunk_px; rebuild it")
    if index == "auto":  # measured at 100k and 1M: the scan is faster than LSH, at higher (100k) or about the same (1M) recall
        index = "scan" if db.first_stage is not None else "lsh" if db.lsh is not None else "exact"
    if index not in ("exact", "lsh", "scan"):
        raise ValueError(f"index must be 'exact', 'lsh', 'scan' or 'auto', got {index!r}")
    if index == "lsh" and db.lsh is None:
        raise SketchfitError("this database has no LSH index; rebuild it with lsh enabled or use index='exact'")
    if index == "scan" and db.first_stage is None:
        raise SketchfitError("index='scan' needs a database with a first stage; rebuild it with first_stage enabled")
    return index, index == "lsh" if prune is None else prune


def stroke_part(order: str, k: int, part: str | None, remaining: list[str]) -> int | None:
    """The part of stroke ``k`` (0-based) given as ``part``: its index, or None to infer it (free order).

    Raises:
        SketchfitError: more than 7 strokes, a part out of the fixed order, a part drawn
            twice, an unknown part.
    """
    if k >= sk.NUM_PARTS:
        raise SketchfitError(f"all {sk.NUM_PARTS} strokes are drawn already")
    if part is not None and part not in sk.PART_NAMES:
        raise SketchfitError(f"unknown part {part!r}; the parts are {', '.join(sk.PART_NAMES)}")
    if order == "fixed":
        if part is not None and part != sk.PART_NAMES[k]:
            raise SketchfitError(f"stroke {k + 1} must be {sk.PART_NAMES[k]!r} (the fixed order is "
                                 f"{', '.join(sk.PART_NAMES)}), got {part!r}")
        return k
    if part is None:
        return None
    if part not in remaining:
        raise SketchfitError(f"stroke {k + 1}: part {part!r} is drawn already")
    return sk.PART_NAMES.index(part)
