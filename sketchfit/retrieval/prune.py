"""The score table and lossless threshold pruning (Fagin-style) over it.

After stroke i the distance to entry j is ``D(i, j) = sum_{k <= i} w_k dist2_k(j)``. A
:class:`ScoreTable` holds what has been summed so far, per entry, and which parts it
holds. dist2 is at most 1, so an entry's D is at most what its scored parts sum to plus
the weights of the drawn parts it has not been scored on (:meth:`Ranker.bound`). After
each stroke the entries best scored so far are scored in full; the ``top_k``-th of their
scores bounds the final ``top_k``-th from below, and only the entries whose bound reaches
it are scored further (:meth:`Ranker.ranked`). Without pruning every entry is scored in
full: the same top lists.

LSH: only the entries that some stroke's part index puts in a bucket with that stroke
(at each entry's nearer grid radius) compete, by their exact D, with the same pruning;
should the candidates allowed be fewer than ``top_k``, that query takes every entry.

Glossary: P entries, G grid bins, D descriptor length, K parts (7).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import torch

from ..core import skeleton as sk
from ..database.lsh import RangeLSHIndex
from .kernel import StrokeQuery, scan, score_rows
from .scale import ScaleGrid

_TERM_MAX = 1.0 + 1e-3  # a dist2 bound (correlations <= 1; float16 rows round)


@dataclass(eq=False)
class ScoreTable:
    """What has been scored for a list of strokes at one frame (kept while strokes are appended).

    Attributes:
        acc: ``(P,)`` float32, the sum of ``w_k dist2_k`` over the parts scored.
        have: ``(P,)`` uint8, bit k set when part k is in ``acc``.
        pool: LSH: ``(P,)`` bool, the entries some stroke's buckets gave (None before).
        hashed: LSH: the parts whose buckets are in the pool.
        rows_scored: the (entry, part) dist2 values computed since the last ranking began.
    """

    size: int
    acc: torch.Tensor = field(init=False)
    have: torch.Tensor = field(init=False)
    pool: torch.Tensor | None = None
    hashed: set = field(default_factory=set)
    rows_scored: int = 0

    def __post_init__(self) -> None:
        self.acc = torch.zeros(self.size)
        self.have = torch.zeros(self.size, dtype=torch.uint8)


class Ranker:
    """The best entries for one list of strokes at one frame, scored into a :class:`ScoreTable`.

    Built anew after every change of the strokes (its cached ranking goes with it); the
    table it fills may outlive it (one stroke appended at the same frame).

    Args:
        descriptors: ``(P, K + 1, D)`` float16, the database's descriptors.
        grid: the scale grid of the frame.
        strokes: ``(part, query)`` of every stroke, in drawing order.
        weights: the K part weights.
        mask: ``(P,)`` bool, the entries allowed (category), or None for all.
        lsh: the parts' LSH indexes (LSH mode), or None (exact mode).
        prune: threshold pruning (else every candidate is scored in full).
        top_k: the least number of entries a ranking is good for.
        table: the scores so far.
        lsh_queries: each stroke's descriptors ``(G + 1, D)`` the LSH indexes hash, when the
            rows scored are not those descriptors (a first stage); default the queries'.
        reader: reads scattered rows of ``descriptors`` from their file
            (:class:`~sketchfit.database.rowtasks.RowReader`: no mapped pages), or None.
    """

    def __init__(self, descriptors: torch.Tensor, grid: ScaleGrid, strokes: Sequence[tuple[int, StrokeQuery]],
                 weights: Sequence[float], mask: torch.Tensor | None, lsh: Sequence[RangeLSHIndex] | None,
                 prune: bool, top_k: int, table: ScoreTable, lsh_queries: Sequence[torch.Tensor] | None = None,
                 reader=None):
        self.reader = reader
        self.descriptors, self.grid, self.strokes = descriptors, grid, tuple(strokes)
        self.lsh_queries = tuple(lsh_queries) if lsh_queries is not None else tuple(q.desc for _, q in strokes)
        self.weights, self.mask, self.lsh, self.prune, self.top_k = weights, mask, lsh, prune, top_k
        self.table = table
        self.size = int(descriptors.shape[0])
        #: the parts drawn, one bit each (an entry is scored in full when its ``have`` equals it)
        self.bits = sum(1 << part for part, _ in self.strokes)
        self.num_scored = 0  # entries the last ranking scored in full
        self._slack: torch.Tensor | None = None
        self._ranked: tuple[torch.Tensor, torch.Tensor] | None = None
        self._ranked_k = 0

    @property
    def rows_scored(self) -> int:
        """(entry, part) dist2 values the last ranking computed."""
        return self.table.rows_scored

    def bound(self, rows: torch.Tensor) -> torch.Tensor:
        """Upper bounds of the D of entries ``rows`` ``(n,)``: scored parts plus the weights of the rest, ``(n,)``."""
        if self._slack is None:  # the weights missing for each combination of part bits, (2^K,)
            slack = torch.zeros(1 << sk.NUM_PARTS)
            bits = torch.arange(1 << sk.NUM_PARTS)
            for part, _ in self.strokes:
                slack += (self.weights[part] * _TERM_MAX) * ((bits & (1 << part)) == 0)
            self._slack = slack
        return self.table.acc[rows] + self._slack[self.table.have[rows].long()]

    def score(self, i: int, need: torch.Tensor) -> None:
        """Score stroke ``i`` against entries ``need`` ``(n,)`` (ascending, none scored on its
        part yet); many rows: a full scan, which scores every entry not scored on the part."""
        part, query = self.strokes[i]
        t = self.table
        part_db = self.descriptors[:, part]  # (P, D), contiguous rows
        if 4 * need.numel() > self.size:  # many rows: the streaming scan is faster
            term = scan(part_db, query, self.grid)
            need = torch.nonzero((t.have & (1 << part)) == 0).squeeze(1)
            terms = term[need]
        else:
            read = None if self.reader is None else lambda rows, out: self.reader.rows(part, rows, out)
            terms = score_rows(part_db, query, self.grid, need, read)
        t.acc.index_add_(0, need, self.weights[part] * terms)
        t.have[need] |= 1 << part
        t.rows_scored += int(need.numel())

    def complete(self, rows: torch.Tensor, tau: float | None = None) -> None:
        """Score the drawn parts not scored yet of entries ``rows`` (unique, ascending), part
        by part in drawing order; with ``tau``, an entry stops as soon as its bound falls
        below it (it cannot reach the top)."""
        for i, (part, _) in enumerate(self.strokes):
            if rows.numel() == 0:
                return
            need = rows[(self.table.have[rows] & (1 << part)) == 0]
            if need.numel():
                self.score(i, need)
            if tau is not None:
                rows = rows[self.bound(rows) >= tau]

    def lsh_pool(self) -> None:
        """LSH mode: add each new stroke's bucket-mates (its part's index) to the pool; the
        stroke at grid radius g asks for the rows whose nearer radius is g."""
        t = self.table
        if t.pool is None:
            t.pool = torch.zeros(self.size, dtype=torch.bool)
        for (part, _), desc in zip(self.strokes, self.lsh_queries):
            if part in t.hashed:
                continue
            runs = torch.tensor(self.grid.near_runs, dtype=torch.long)
            c = self.lsh[part].candidates(desc[runs[:, 2]], runs[:, 0], runs[:, 1])
            t.pool[c] = True
            t.hashed.add(part)

    def ranked(self, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The entries that can be among the best ``k`` (default and at least ``top_k``) and
        their exact D: ``(rows (n,), D (n,))``.

        The entries with the best scores so far are scored in full first; their
        ``top_k``-th score is a lower bound on the final ``top_k``-th, and only entries whose
        bound reaches it are scored further (part by part, dropped once their bound falls
        below it). Exact mode begins with a full scan of the first stroke (every entry takes
        part); LSH mode considers only the entries its buckets gave so far.
        """
        k = max(k or 0, self.top_k)
        if self._ranked is not None and self._ranked_k >= k:
            return self._ranked
        t = self.table
        t.rows_scored = 0
        allowed = self.mask
        if self.lsh is not None:
            self.lsh_pool()
            pool = t.pool if self.mask is None else t.pool & self.mask
            if int(pool.sum()) >= k:
                allowed = pool
            # else too few candidates: this query takes every entry, as exact mode
        cand = allowed.nonzero().squeeze(1) if allowed is not None else torch.arange(self.size)
        if self.prune and allowed is self.mask and not bool((t.have != 0).any()):
            self.score(0, torch.arange(self.size))  # every entry gets a bound
        if not self.prune:
            self.complete(cand)
        else:
            # seeds: the best scores known so far (the last strokes' leaders), not the loosest
            # bounds (entries never scored have the loosest, and would make a poor threshold)
            seeds = cand[torch.topk(t.acc[cand], min(cand.numel(), max(4 * k, 64))).indices.sort().values]
            self.complete(seeds)
            done = t.have[cand] == self.bits
            n = min(k, int(done.sum()))
            tau = float(torch.topk(t.acc[cand[done]], n).values[-1]) if n else -math.inf
            self.complete(cand[(self.bound(cand) >= tau) & ~done], tau)
        cand = cand[t.have[cand] == self.bits]
        self._ranked, self._ranked_k = (cand, t.acc[cand]), k
        self.num_scored = int(cand.numel())
        return self._ranked

    def scores(self) -> torch.Tensor:
        """D of every entry scored in full, ``(P,)`` (``-inf`` for the others): after a
        ranking, every entry in exact mode, the pool's in LSH mode."""
        self.ranked()
        t = self.table
        self.complete(torch.arange(self.size) if self.lsh is None else t.pool.nonzero().squeeze(1))
        done = t.have == self.bits
        if self.lsh is not None:  # entries an early query took in full (its pool too small) are not the pool's
            done &= t.pool
        return torch.where(done, t.acc, torch.full_like(t.acc, -math.inf))


class Rescorer:
    """A ranking by a database's first stage (:class:`~sketchfit.database.compact.FirstStage`),
    re-scored exactly: the :class:`Ranker` over the compact rows finds its best ``survivors``
    entries (LSH pool, pruning and all, with approximate dist2), and the exact ranker scores
    just those from the full descriptors; the ranking is theirs, by exact D.

    The full descriptors are read only for the survivors' rows; with ``release`` (the
    database's :attr:`~sketchfit.database.table.PoseDatabase.release_pages`, told after each
    ranking how many bytes it read), the process lets go of the pages it read every few
    strokes, so resident memory stays that of the compact rows however many strokes are drawn.

    Args:
        first: the ranker over the first stage (its ``top_k``: the survivors).
        exact: a ranker over the full descriptors (no LSH, no pruning), same strokes and grid.
        release: called after each ranking, or None.
    """

    def __init__(self, first: Ranker, exact: Ranker, release=None):
        self.first, self.exact, self.release = first, exact, release
        self.top_k = exact.top_k
        self.num_scored = 0
        self._ranked: tuple[torch.Tensor, torch.Tensor] | None = None
        self._ranked_k = 0

    @property
    def rows_scored(self) -> int:
        """(entry, part) dist2 values the last ranking computed: first stage plus exact."""
        return self.first.rows_scored + self.exact.rows_scored

    def ranked(self, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The survivors (at least ``k``, default and at least ``top_k``) and their exact D:
        ``(rows (n,) ascending, D (n,))``."""
        k = max(k or 0, self.top_k)
        if self._ranked is not None and self._ranked_k >= k:
            return self._ranked
        m = max(k, self.first.top_k)
        rows, approx = self.first.ranked(m)
        keep = rows[torch.topk(approx, min(m, rows.numel())).indices].sort().values
        self.exact.table.rows_scored = 0
        try:
            self.exact.complete(keep)
        finally:
            if self.release is not None:
                d = self.exact.descriptors
                self.release(self.exact.table.rows_scored * d.shape[-1] * d.element_size())
        self._ranked, self._ranked_k = (keep, self.exact.table.acc[keep]), k
        self.num_scored = int(keep.numel())
        return self._ranked

    def scores(self) -> torch.Tensor:
        """Exact D of every entry of the LSH pool, ``(P,)`` (``-inf`` for the others): slow,
        it reads the full descriptors of the whole pool."""
        self.ranked()
        pool = self.first.table.pool
        rows = pool.nonzero().squeeze(1) if pool is not None else torch.arange(self.exact.size)
        if self.first.mask is not None:
            rows = rows[self.first.mask[rows]]
        try:
            self.exact.complete(rows)
        finally:
            if self.release is not None:
                self.release()
        t = self.exact.table
        out = torch.full_like(t.acc, -math.inf)
        out[rows] = t.acc[rows]
        return out
