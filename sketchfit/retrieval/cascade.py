"""Retrieval by a scan of every entry's coarse first stage, then finer and exact re-scoring (``index="scan"``).

At a million entries the LSH buckets of the crowded parts let in a fifth of the database
(the trunk's descriptors crowd together, so random projections split them poorly), and
expanding and scoring those candidates is most of a stroke's time; a graph index searched
within a narrow run of rows misses (``report/scale.md``). This backend has no candidate
generator at all. Every entry competes on every stroke, in three tiers:

1. **prefix**: each drawn part's first ``prefix_dims`` first-stage coefficients of every
   entry (:meth:`~sketchfit.database.compact.FirstStage.prefix`: the top principal
   directions, 66 bytes a row at 32; twice as many for the first part of a table, which
   alone decides the first candidates) are scanned once, when the stroke is drawn, and
   summed into a table of every entry's approximate D (:class:`PrefixTable`);
2. **first stage**: its best ``candidates`` entries are scored on the full first stage
   (every drawn part; what was scored is kept while strokes are appended);
3. **exact**: the best ``survivors`` of those are re-scored from the full descriptors
   (:class:`~sketchfit.retrieval.prune.Rescorer`), and the top list holds exact scores.

A stroke then costs one short streaming scan of one part, two top-k selections and a few
thousand gathered rows, however the entries crowd: the time hardly varies from stroke to
stroke. Recall is set by the two cut-offs (``candidates``, ``survivors``) and how well the
prefix ranks, measured in ``report/scale.md``.

Glossary: P entries, m prefix dimensions, d first-stage dimensions.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from ..database.compact import FirstStage
from .kernel import StrokeQuery, scan_sliced, slice_runs
from .prune import Ranker, ScoreTable
from .scale import ScaleGrid

#: the defaults, tuned on the development sketches (seed 1) of the 100k and 1M databases
#: (``scripts/bench_scale.py --seed 1``); at 1M there: recall@20 0.979 against the exact session
PREFIX_DIMS = 32
#: the cut-offs at :data:`REFERENCE_ENTRIES` entries; a database of P entries keeps
#: ``f = (P / REFERENCE_ENTRIES) ** CUTOFF_EXPONENT`` times as many candidates, and
#: ``2 f`` times as many survivors, up to :data:`SURVIVORS` (:func:`cutoffs`): fewer entries,
#: fewer near-ties to keep. At 100k, 2,048 and 256 gave recall 0.988 against 0.996 for 4,096
#: and 512, in 17.5 ms a stroke against 22.2 (interleaved); at 1M, 256 survivors gave 0.981
#: against 0.983 for 512, 2 ms a later stroke less (the first stage ranks a million entries
#: about as well as a tenth of them: more survivors mostly re-read rows that stay out)
CANDIDATES, SURVIVORS = 4096, 256
REFERENCE_ENTRIES = 1_000_000
CUTOFF_EXPONENT = 0.3
#: while one part is drawn, both cut-offs grow by this factor: the first stroke tells fewer
#: entries apart, and each candidate is scored on one part only (1M development sketches,
#: the first stroke's recall@20 by boost 2, 4, 8: 0.86, 0.89, 0.92, its median 40, 48, 63 ms)
FIRST_STROKE_BOOST = 4.0
#: the first part scanned into a table (alone, it decides the first candidates) is scanned on
#: this many times ``prefix_dims`` directions
FIRST_PART_DIMS_FACTOR = 2


def cutoffs(entries: int) -> tuple[int, int]:
    """The scan's ``(candidates, survivors)`` for a database of ``entries`` entries (see
    :data:`CANDIDATES`); at least 64 and 32."""
    f = (max(1, entries) / REFERENCE_ENTRIES) ** CUTOFF_EXPONENT
    return max(64, round(CANDIDATES * f)), max(32, min(SURVIVORS, round(2 * SURVIVORS * f)))


def cut_prefixes(db, prefix_dims: int = PREFIX_DIMS) -> None:
    """Cut the scan's prefix rows of every part, and the trunk's wider ones (it is drawn first
    in fixed order: :data:`FIRST_PART_DIMS_FACTOR`): a pass over the first stage, 0.6-2 s at a
    million entries (a free-order sketch begun with another part cuts that part's wider rows
    on its first stroke). Nothing without a first stage."""
    if db.first_stage is None:
        return
    for part in range(len(db.first_stage.basis)):
        db.first_stage.prefix(part, prefix_dims)
    db.first_stage.prefix(0, prefix_dims * FIRST_PART_DIMS_FACTOR)


@dataclass(eq=False)
class PrefixTable:
    """Every entry's approximate D over the parts scanned so far (kept while strokes are appended).

    Attributes:
        acc: ``(P,)`` float32, the sum of ``w_k`` times each scanned part's prefix dist2.
        parts: the parts scanned.
    """

    size: int
    acc: torch.Tensor = field(init=False)
    parts: set = field(default_factory=set)
    runs: tuple | None = None  # the frame's grid cut into slices (kernel.slice_runs), once

    def __post_init__(self) -> None:
        self.acc = torch.zeros(self.size)


def top_rows(scores: torch.Tensor, n: int, stride: int = 64) -> torch.Tensor:
    """The rows of the ``n`` largest ``scores`` ``(P,)``, ascending: ``topk``'s, found faster.

    A partial sort of a million values costs milliseconds; a strided sample (every
    ``stride``-th) gives a threshold that about twice ``n`` values pass, and only those are
    sorted. Should fewer than ``n`` pass (an unlucky sample), it is ``topk`` over all; ties
    at the threshold are kept, so the rows are ``topk``'s whenever the ``n``-th value is unique.
    """
    p = scores.numel()
    m = (2 * n) // stride
    if m < 8 or p < 4 * n:
        return torch.topk(scores, n, sorted=False).indices.sort().values
    sample = scores[::stride]
    thresh = torch.topk(sample, min(m, sample.numel())).values[-1]
    passed = torch.nonzero(scores >= thresh).squeeze(1)
    if passed.numel() < n:
        return torch.topk(scores, n, sorted=False).indices.sort().values
    return passed[torch.topk(scores[passed], n, sorted=False).indices].sort().values


class PrefixCascade:
    """Tiers 1 and 2 of the module docstring, as the first ranker of a
    :class:`~sketchfit.retrieval.prune.Rescorer`: :meth:`ranked` gives the ``candidates``
    entries best by the prefix and their first-stage D.

    Args:
        stage: the database's first stage; grid: the frame's scale grid.
        strokes: ``(part, query)`` of every stroke (full descriptors), in drawing order;
            compact: the same queries in the first stage's space (:meth:`FirstStage.query`).
        weights: the 7 part weights; mask: ``(P,)`` bool, the entries allowed, or None.
        prefix_dims, candidates: see the module docstring; survivors: tier 3's count.
        prefix: tier 1's table; table: tier 2's scores (:class:`~sketchfit.retrieval.prune.ScoreTable`).
    """

    def __init__(self, stage: FirstStage, grid: ScaleGrid, strokes: Sequence[tuple[int, StrokeQuery]],
                 compact: Sequence[tuple[int, StrokeQuery]], weights: Sequence[float], mask: torch.Tensor | None,
                 prefix_dims: int, candidates: int, survivors: int, prefix: PrefixTable, table: ScoreTable):
        self.stage, self.grid, self.weights, self.mask = stage, grid, weights, mask
        # the first stroke tells fewer entries apart, and its candidates are scored on one part
        # only: it keeps more (FIRST_STROKE_BOOST)
        boost = FIRST_STROKE_BOOST if len({p for p, _ in strokes}) == 1 else 1.0
        self.prefix_dims, self.candidates, self.top_k = prefix_dims, int(candidates * boost), int(survivors * boost)
        self.prefix, self.table = prefix, table
        self.strokes = list(strokes)
        self.first = Ranker(stage.rows, grid, compact, weights, None, None, False, survivors, table)
        self.size = len(stage)
        self.num_scored = 0
        self._scanned = 0  # prefix rows the last ranking scanned

    @property
    def rows_scored(self) -> int:
        """(entry, part) values the last ranking computed: prefix rows scanned plus first-stage rows."""
        return self._scanned + self.table.rows_scored

    def ranked(self, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The best ``max(candidates, k)`` entries by the prefix (ascending) and their first-stage D."""
        t = self.prefix
        self._scanned = 0
        for part, q in self.strokes:
            if part not in t.parts:
                if t.runs is None:
                    t.runs = slice_runs(self.grid)
                # the first part scanned decides alone which entries go on: it gets more directions
                dims = self.prefix_dims * (FIRST_PART_DIMS_FACTOR if not t.parts else 1)
                query = StrokeQuery(self.stage.prefix_query(part, q.desc, dims), q.qq)
                rows = self.stage.prefix(part, dims)
                t.acc.add_(scan_sliced(rows, query, t.runs), alpha=self.weights[part])
                t.parts.add(part)
                self._scanned += self.size
        scores = t.acc if self.mask is None else torch.where(self.mask, t.acc, -math.inf)
        allowed = self.size if self.mask is None else int(self.mask.sum())
        n = min(max(self.candidates, k or 0, self.top_k), allowed)
        cand = top_rows(scores, n)
        self.table.rows_scored = 0
        self.first.complete(cand)
        self.num_scored = int(cand.numel())
        return cand, self.table.acc[cand]
