"""The scoring kernel: one stroke against one part of the database's entries.

A stroke is described once per grid radius (:class:`StrokeQuery`); entry j, between grid
radii c and c + 1 (``alpha`` of the way, :class:`~sketchfit.retrieval.scale.ScaleGrid`), is
compared with the descriptor interpolated between the two, ``(1 - a) q_c + a q_(c+1)``,
renormalised. Its dist2 (the correlation: descriptors are normalised) is then two dot
products with the same float16 row and the norms of :attr:`StrokeQuery.qq`
(:func:`combine`). Two ways to compute it, the same numbers: :func:`scan` streams every row
of the part (the rows of one bin are a contiguous run), :func:`score_rows` gathers the
rows asked for. :func:`reference_scores` is the slow float64 definition they are tested
against.

Glossary: P entries, G grid bins (G + 1 radii), D descriptor length, n rows scored.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import torch

from ..descriptor.arp import ARPConfig
from ..descriptor.descriptor import Descriptor, as_descriptor
from .scale import SCALE_GRID_STEP, ScaleGrid, falls_below

_BLOCK_VALUES = 2048 * 540  # float16 values widened to float32 at a time (full scan): 4.4 MB
_GATHER_ROWS = 4096  # scattered rows widened at a time
_LOCAL = threading.local()


@dataclass(frozen=True, eq=False)
class StrokeQuery:
    """One stroke described at every radius of a scale grid.

    Attributes:
        desc: ``(G + 1, D)`` float32 normalised descriptors, one per grid radius.
        qq: ``(G, 3)`` float32 ``|q_c|^2, |q_(c+1)|^2, q_c . q_(c+1)`` of neighbouring
            radii (norms are 1, or 0 where the stroke lies outside the radius).
    """

    desc: torch.Tensor
    qq: torch.Tensor

    @classmethod
    def describe(cls, points: torch.Tensor, descriptor: Descriptor | ARPConfig, centre: tuple[float, float],
                 radii: torch.Tensor, canvas_px: float) -> StrokeQuery:
        """The query of a stroke ``(N, 2)`` (canvas pixels) at ``centre`` and grid ``radii`` ``(G + 1,)``,
        described by the database's ``descriptor``
        (:attr:`~sketchfit.database.table.PoseDatabase.descriptor`; ARP settings: the default one over them).

        Raises:
            ValueError: points far outside the canvas.
        """
        # float32 points: twice as fast as float64, and far finer than the float16 database
        q = as_descriptor(descriptor).describe_polylines([points.float()], centre, radii, canvas_px).float()
        n2 = (q * q).sum(1)
        return cls(q, torch.stack([n2[:-1], n2[1:], (q[:-1] * q[1:]).sum(1)], dim=1))


def combine(dots: torch.Tensor, alpha: torch.Tensor, qq: torch.Tensor) -> torch.Tensor:
    """dist2 against the stroke described at an entry's own radius, from its dot products
    with the stroke at the grid radii around it: the descriptor interpolated between the
    two, ``(1 - a) q_c + a q_(c+1)``, renormalised.

    Args:
        dots: ``(2, n)`` each entry's dot products with ``q_c`` and ``q_(c+1)``.
        alpha: ``(n,)`` float32, each entry's place between the two radii.
        qq: ``(n, 3)`` (or ``(3,)``) the pair dots of each entry's radii (:attr:`StrokeQuery.qq`).

    Returns:
        ``(n,)`` float32.
    """
    b = 1.0 - alpha
    return (b * dots[0] + alpha * dots[1]) / _interp_norm(alpha, qq.reshape(-1, 3))


def _interp_norm(alpha: torch.Tensor, qq: torch.Tensor) -> torch.Tensor:
    """``|(1 - a) q_c + a q_(c+1)|`` from the pair dots ``qq`` ``(n, 3)`` (:attr:`StrokeQuery.qq`), ``(n,)``."""
    b = 1.0 - alpha
    return (b * b * qq[:, 0] + alpha * alpha * qq[:, 1] + 2.0 * alpha * b * qq[:, 2]).clamp_min(1e-12).sqrt()


def scan(part_db: torch.Tensor, query: StrokeQuery, grid: ScaleGrid) -> torch.Tensor:
    """dist2 of a stroke against its part of every entry, each at its own scale (brute force).

    Args:
        part_db: ``(P, D)`` float16, the part's descriptors (contiguous rows, sorted as
            the grid's).

    Returns:
        ``(P,)`` float32.
    """
    q = query.desc
    out = torch.empty(part_db.shape[0])
    widen = _Widener(part_db)
    dots = torch.empty(2, widen.rows)
    # each block's dist2 is formed while it is in cache: the rows of a block lie in one bin, so
    # its radii pair and their dots are one
    for g, (a, b) in enumerate(grid.runs):
        q2 = q[g:g + 2]  # (2, D): the radii around bin g
        qq = query.qq[g]
        for s, e, block in widen.blocks(a, b):
            d = dots[:, :e - s]
            torch.mm(q2, block.T, out=d)  # (2, D) @ (D, n): as fast as one mv
            out[s:e] = combine(d, grid.alpha[s:e], qq)
    return out


class _Widener:
    """Rows ``[a, b)`` of float16 ``part_db`` as float32 blocks in one reused buffer (cache-sized,
    and no fresh pages to fault in per block): :func:`scan`'s and :func:`scan_sliced`'s loop."""

    def __init__(self, part_db: torch.Tensor):
        self.part_db = part_db
        self.rows = max(256, _BLOCK_VALUES // max(1, part_db.shape[1]))
        self.buf = torch.empty(self.rows, part_db.shape[1])

    def blocks(self, a: int, b: int):
        """``(start, stop, block)`` for each block of rows ``[a, b)`` (the block is valid until the next)."""
        for s in range(a, b, self.rows):
            e = min(s + self.rows, b)
            block = self.buf[:e - s]
            block.copy_(self.part_db[s:e])
            yield s, e, block


def slice_runs(grid: ScaleGrid, slices: int = 4) -> tuple[list[tuple[int, int, int]], torch.Tensor]:
    """Each bin's run of rows cut into ``slices`` by the entries' place between its two radii
    (``alpha`` falls along a run): ``[(start, stop, bin)]`` and each slice's mean place ``(S,)``
    float32 (what :func:`scan_sliced` compares it at; a grid's slices are cut once)."""
    cuts = torch.arange(slices - 1, 0, -1, dtype=torch.float32) / slices  # alpha thresholds, falling
    out, places = [], []
    for g, (a, b) in enumerate(grid.runs):
        if b <= a:
            continue
        ends = falls_below(grid.alpha[a:b], cuts) + [b - a]
        start = 0
        for end in ends:
            if end > start:
                out.append((a + start, a + end, g))
                places.append(float(grid.alpha[a + start:a + end].mean()))
                start = end
    return out, torch.tensor(places, dtype=torch.float32)


def scan_sliced(part_db: torch.Tensor, query: StrokeQuery, runs: tuple[list[tuple[int, int, int]], torch.Tensor]
                ) -> torch.Tensor:
    """A coarser :func:`scan`: the rows of each slice of :func:`slice_runs` compared with the
    stroke interpolated at the slice's mean place, renormalised as :func:`combine` does: one
    matrix-vector product per block instead of two and a per-entry interpolation, with each
    entry's place off by at most half a slice. For ranking candidates that are then scored in
    full (:mod:`~sketchfit.retrieval.cascade`).

    Args:
        part_db: ``(P, D)`` float16 rows; query: the stroke (its ``desc`` ``(G + 1, D)`` in
            the rows' space, its ``qq`` the norms of the full descriptors); runs: the grid's slices.

    Returns:
        ``(P,)`` float32.
    """
    spans, t = runs
    out = torch.empty(part_db.shape[0])
    if not spans:
        return out
    g = torch.tensor([s[2] for s in spans])
    norm = _interp_norm(t, query.qq[g])
    qs = (((1.0 - t)[:, None] * query.desc[g] + t[:, None] * query.desc[g + 1]) / norm[:, None]).contiguous()  # (S, D)
    widen = _Widener(part_db)
    for (a, b, _), q in zip(spans, qs):
        for s, e, block in widen.blocks(a, b):
            torch.mv(block, q, out=out[s:e])
    return out


def _buffers(dim: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``(_GATHER_ROWS, dim)`` buffers (database dtype, float32) kept per thread: fresh large
    tensors cost their page faults on every call."""
    key = (dim, dtype)
    if getattr(_LOCAL, "key", None) != key:
        _LOCAL.key = key
        _LOCAL.bufs = (torch.empty(_GATHER_ROWS, dim, dtype=dtype), torch.empty(_GATHER_ROWS, dim))
    return _LOCAL.bufs


def score_rows(part_db: torch.Tensor, query: StrokeQuery, grid: ScaleGrid, rows: torch.Tensor,
               read=None) -> torch.Tensor:
    """dist2 of a stroke against its part of entries ``rows`` (what :func:`scan` gives them).

    Args:
        part_db: ``(P, D)`` float16, the part's descriptors.
        rows: ``(n,)`` long, ascending (the rows of one bin are then consecutive: one
            matrix product per bin).
        read: ``read(rows, out)`` puts those rows of ``part_db`` in ``out[:n]`` and returns it
            (a file's reader: :class:`~sketchfit.database.rowtasks.RowReader`); default a
            gather from ``part_db``.

    Returns:
        ``(n,)`` float32.
    """
    q, qq = query.desc, query.qq
    out = torch.empty(rows.numel())
    half, full = _buffers(part_db.shape[1], part_db.dtype)
    for s in range(0, rows.numel(), _GATHER_ROWS):  # through buffers this thread reuses
        chunk = rows[s:s + _GATHER_ROWS]
        n = chunk.numel()
        if read is None:
            torch.index_select(part_db, 0, chunk, out=half[:n])
        else:
            read(chunk, half)
        block = full[:n].copy_(half[:n])
        bins = grid.bin[chunk]
        g, counts = torch.unique_consecutive(bins, return_counts=True)
        dots = torch.empty(2, n)
        start = 0
        for gi, c in zip(g.tolist(), counts.tolist()):
            torch.mm(q[gi:gi + 2], block[start:start + c].T, out=dots[:, start:start + c])
            start += c
        out[s:s + n] = combine(dots, grid.alpha[chunk], qq[bins])
    return out


def reference_scores(part_db: torch.Tensor, query: StrokeQuery, grid: ScaleGrid,
                     radius_px: float, rows: torch.Tensor | None = None) -> torch.Tensor:
    """The definition :func:`scan` and :func:`score_rows` compute, slowly, in float64.

    For each entry: where its own radius (its implied scale times ``radius_px``) lies
    between the grid radii around it, in log scale (not the grid's float32 ``alpha``),
    the stroke's descriptor interpolated there, ``(1 - a) q_c + a q_(c+1)``, renormalised,
    and its dot product with the entry's float16 row widened to float64.

    Args:
        part_db: ``(P, D)`` float16; radius_px: the image frame's ARP radius (image pixels);
        rows: ``(n,)`` the entries (default all).

    Returns:
        ``(n,)`` float64.
    """
    rows = torch.arange(part_db.shape[0]) if rows is None else rows
    q = query.desc.double()
    c = grid.bin[rows]
    own = grid.implied[rows].double() * radius_px  # (n,) the entries' own radii, canvas pixels
    a = (torch.log(own / grid.radii[c]) / math.log(SCALE_GRID_STEP))[:, None]
    qi = (1 - a) * q[c] + a * q[c + 1]  # (n, D)
    qi = qi / qi.norm(dim=1, keepdim=True).clamp_min(1e-12)
    return (qi * part_db[rows].double()).sum(1)
