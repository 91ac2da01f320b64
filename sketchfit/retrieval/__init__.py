"""Retrieval by partial matching, stroke by stroke: :class:`RetrievalSession`.

Modules, in the order they build on each other: :mod:`.scale` (the scale grid),
:mod:`.kernel` (one stroke against one part of the entries), :mod:`.prune` (the score
table and lossless threshold pruning), :mod:`.parts` (free-order part inference),
:mod:`.weights` (the part weights) and :mod:`.session` (the session).
"""

from __future__ import annotations

from .kernel import StrokeQuery
from .parts import PART_SAMPLES, placed_joints
from .rerank import RerankConfig, geometric_costs, rerank
from .scale import SCALE_GRID_STEP, SCALE_RANGE, ScaleGrid
from .record import Retrieval, seed_candidates
from .session import RetrievalSession, Stroke
from .weights import UNIFORM_WEIGHTS, fit_part_weights

__all__ = ["PART_SAMPLES", "SCALE_GRID_STEP", "SCALE_RANGE", "UNIFORM_WEIGHTS", "RerankConfig", "Retrieval", "RetrievalSession",
           "ScaleGrid",
           "Stroke", "StrokeQuery", "fit_part_weights", "geometric_costs", "placed_joints", "rerank",
           "seed_candidates"]
