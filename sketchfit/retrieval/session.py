"""Retrieval by partial matching (the paper's section 4, eq. 5), stroke by stroke.

After stroke i the distance to database entry j is
``D(i, j) = sum_{k <= i} w_k dist2(G_sketch(k), G_j(k))``: each drawn part against the
same part's image. :class:`RetrievalSession` keeps D accumulated, takes strokes one at a
time (with undo), and returns the top entries after each.

The sketch's own frame: its centre is the end of the trunk stroke (the pelvis), and
its scale is read against each entry separately: if the sketch were entry j, its trunk
would be entry j's projected trunk (stored in the database) times the sketch's scale.
So every entry is compared at its own implied scale, and a sketch may sit anywhere on
the canvas at any reasonable size: each stroke is described once per radius of a
geometric grid (steps of 10 %), and an entry between two grid radii is scored against
the descriptor interpolated between them (linear in log scale, renormalised: two dot
products, the same rows read). Quantising the scale to the nearest grid radius instead
cost 2-3 points of R_1 with light noise. The database keeps its entries sorted by
projected trunk length, so the entries between two grid radii are a contiguous run.

Scoring is lossless threshold pruning (Fagin-style): dist2 is at most 1, so an entry's
D is at most what its scored parts sum to plus the weights of the drawn parts it has
not been scored on. After each stroke the entries best scored so far are scored in full; the
``top_k``-th of their scores bounds the final ``top_k``-th from below, and only the
entries whose bound reaches it are scored further. The first stroke costs a pass over
one part; later strokes typically touch a few percent of the rows (``prune=False``
scores everything, for comparison: the same results).

Backends. ``exact`` starts from a full scan of the first stroke, so every entry takes
part. ``lsh`` lets in only the entries that some stroke's part index
(:class:`sketchfit.database.lsh.RangeLSHIndex`, one per part) puts in a bucket with that stroke,
queried at each radius for the rows compared at that radius; they compete by their
exact D, with the same pruning. Should the candidates allowed (category) be fewer than
``top_k``, that query scans every entry.

Orders. ``fixed`` (the paper's): stroke k is part k. ``free``: strokes in any order;
a stroke given without a part gets the part (among those not drawn yet) under which the
sketch's best database match scores highest. Until a trunk is drawn, the frame comes
from the first stroke and the typical geometry of its part (median over the database of
where the pelvis lies from the part's first joint, and of the trunk's length, relative to
the part's length); drawing the trunk re-anchors it, re-scoring every stroke.

Glossary: P entries, G radii (scale bins in use), D descriptor length.
"""

from __future__ import annotations

import math
import threading
import weakref
from dataclasses import dataclass, field

import numpy as np
import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..descriptor.arp import normalize
from ..descriptor.softbin import arp_from_polylines
from ..errors import SketchfitError
from ..formats.records import Candidate
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from ..render.polylines import chamfer, resample, stroke_length

#: the geometric grid of scales (sketch pixels per database pixel) entries are compared at
SCALE_GRID_STEP = 1.1
SCALE_RANGE = (0.15, 6.0)
_BLOCK_ROWS = 2048  # database rows widened to float32 at a time
_TERM_MAX = 1.0 + 1e-3  # a dist2 bound (correlations <= 1; float16 rows round)
_GATHER_ROWS = 4096  # scattered rows widened at a time
_LOCAL = threading.local()


def _buffers(dim: int, dtype: torch.dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """``(_GATHER_ROWS, dim)`` buffers (database dtype, float32) kept per thread: fresh large
    tensors cost their page faults on every call."""
    key = (dim, dtype)
    if getattr(_LOCAL, "key", None) != key:
        _LOCAL.key = key
        _LOCAL.bufs = (torch.empty(_GATHER_ROWS, dim, dtype=dtype), torch.empty(_GATHER_ROWS, dim))
    return _LOCAL.bufs


#: points per polyline when strokes are compared with database parts (free order)
PART_SAMPLES = 24

_GEOMETRY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


@dataclass(frozen=True)
class _PartGeometry:
    """Typical part geometry of a database, from a sample of its entries (free order).

    Attributes:
        anchors: ``(7, 3)`` per part: median pelvis offset from the part's first joint
            (x, y) and median trunk length, both over the part's length.
        shapes: ``(S, 7, n, 2)`` every part of the sampled entries, resampled to n points.
    """

    anchors: torch.Tensor
    shapes: torch.Tensor


def _part_geometry(db: PoseDatabase, n: int = 2048) -> _PartGeometry:
    """:class:`_PartGeometry` of ``db``, computed once per database."""
    if db not in _GEOMETRY:
        pick = torch.linspace(0, db.num_entries - 1, min(db.num_entries, n)).round().long().unique()
        px = db.entry_pixels(pick)  # (S, 16, 2)
        pelvis = px[:, sk.JOINT_INDEX["pelvis"]]
        trunk = db.entry_trunk_px[pick].double()
        anchors, shapes = [], []
        for _, chain in sk.PARTS:
            j = [sk.JOINT_INDEX[c] for c in chain]
            length = (px[:, j[1:]] - px[:, j[:-1]]).norm(dim=-1).sum(-1).clamp_min(1e-3)
            off = (pelvis - px[:, j[0]]) / length[:, None]
            anchors.append(torch.cat([off.median(0).values, (trunk / length).median()[None]]))
            shapes.append(resample(px[:, j], PART_SAMPLES))
        _GEOMETRY[db] = _PartGeometry(torch.stack(anchors), torch.stack(shapes, dim=1))
    return _GEOMETRY[db]


def placed_joints(db: PoseDatabase, candidates: list[Candidate], canvas: CanvasFrame | None = None) -> torch.Tensor:
    """Retrieved entries' joints where the sketch has them on the canvas, ``(C, 16, 2)`` float64:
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


@dataclass
class _Drawn:
    points: torch.Tensor  # (N, 2) float64 canvas pixels
    part: int
    inferred: bool = False  # the session chose the part (free order): it may relabel it
    query: torch.Tensor | None = None  # (G + 1, D) at the session's grid radii
    qq: torch.Tensor | None = None  # (G, 3) norms and dot products of neighbouring query rows


@dataclass
class _Scores:
    """What a session has scored, for its strokes at its current frame (P entries)."""

    size: int
    acc: torch.Tensor = None  # (P,) sum of w_k dist2_k over the parts scored
    have: torch.Tensor = None  # (P,) uint8, bit k set when part k is in acc
    slack: torch.Tensor | None = None  # (128,) weights of the drawn parts missing, per part bits
    pool: torch.Tensor | None = None  # LSH: (P,) bool, entries some stroke's buckets gave
    hashed: set = field(default_factory=set)  # LSH: parts whose buckets are in the pool
    ranked: tuple[torch.Tensor, torch.Tensor] | None = None  # the last _ranked() result
    ranked_k: int = 0  # ... good for the best ranked_k
    rows_scored: int = 0

    def __post_init__(self) -> None:
        self.acc = torch.zeros(self.size)
        self.have = torch.zeros(self.size, dtype=torch.uint8)


@dataclass
class RetrievalSession:
    """Incremental partial-matching retrieval over a database.

    Args:
        db: the database.
        weights: the 7 part weights w (default equal, summing to 1).
        category: restrict results to one category (None / "any": all).
        top_k: results per query.
        canvas_px: canvas size (strokes far outside it are errors).
        index: ``"exact"`` scores every entry; ``"lsh"`` only the entries that some stroke's
            part index puts in a bucket with it (needs a database built with LSH); ``"auto"``:
            LSH when the database has it.
        order: ``"fixed"`` (stroke k is part k) or ``"free"`` (any order, parts inferred).
        prune: skip the entries whose score bound cannot reach the best ``top_k`` (the
            same results). Default (None): on for LSH, off for exact, where the bounds of
            entries skipped loosen with every stroke until a full scan of an older part
            is due: about as slow as scanning the new part (measured at 100k entries).
    """

    db: PoseDatabase
    weights: tuple[float, ...] = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    category: str | None = None
    top_k: int = 20
    canvas_px: float = float(DEFAULT_CANVAS_PX)
    index: str = "auto"
    order: str = "fixed"
    prune: bool | None = None
    _drawn: list[_Drawn] = field(default_factory=list, init=False)
    _centre: tuple[float, float] | None = field(default=None, init=False)
    _trunk_len: float | None = field(default=None, init=False)
    _bin: torch.Tensor | None = field(default=None, init=False)  # (P,) scale bin of each entry
    _radii: torch.Tensor | None = field(default=None, init=False)  # (G + 1,) grid radii, canvas px
    _runs: list[tuple[int, int]] | None = field(default=None, init=False)  # rows of bin g (sorted db)
    _alpha: torch.Tensor | None = field(default=None, init=False)  # (P,) place between radii g, g + 1
    _implied: torch.Tensor | None = field(default=None, init=False)  # (P,) each entry's scale
    _near: torch.Tensor | None = field(default=None, init=False)  # (P,) each entry's nearest grid radius
    _near_runs: list | None = field(default=None, init=False)  # sorted db: (start, stop, radius) runs of _near
    _rows: torch.Tensor | None = field(default=None, init=False)  # unsorted db: entries grouped by bin
    _mask: torch.Tensor | None = field(default=None, init=False)
    _sc: _Scores | None = field(default=None, init=False)
    _num_scored: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if len(self.weights) != sk.NUM_PARTS:
            raise ValueError(f"need {sk.NUM_PARTS} part weights, got {len(self.weights)}")
        if not all(math.isfinite(w) and w >= 0 for w in self.weights) or sum(self.weights) <= 0:
            raise ValueError(f"part weights must be finite, >= 0 and not all 0, got {tuple(self.weights)}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be at least 1, got {self.top_k}")
        if self.order not in ("fixed", "free"):
            raise ValueError(f"order must be 'fixed' or 'free', got {self.order!r}")
        self._mask = self.db.category_mask(self.category)
        if self.index == "auto":
            self.index = "lsh" if self.db.lsh is not None else "exact"
        if self.index not in ("exact", "lsh"):
            raise ValueError(f"index must be 'exact', 'lsh' or 'auto', got {self.index!r}")
        if self.prune is None:
            self.prune = self.index == "lsh"
        if self.index == "lsh" and self.db.lsh is None:
            raise SketchfitError("this database has no LSH index; rebuild it with lsh enabled or use index='exact'")
        t = self.db.entry_trunk_px
        self._sorted = bool((t[1:] >= t[:-1]).all()) if t.numel() > 1 else True

    # -------------------------------------------------------------- strokes

    @property
    def num_strokes(self) -> int:
        return len(self._drawn)

    @property
    def parts(self) -> list[str]:
        """The part of each stroke drawn (inferred ones included), in drawing order."""
        return [sk.PART_NAMES[d.part] for d in self._drawn]

    def drawn_strokes(self) -> list[tuple[str, torch.Tensor]]:
        """``(part, (N, 2) points)`` of every stroke drawn, in drawing order (inferred parts included)."""
        return [(sk.PART_NAMES[d.part], d.points) for d in self._drawn]

    def remaining_parts(self) -> list[str]:
        drawn = {d.part for d in self._drawn}
        return [n for k, n in enumerate(sk.PART_NAMES) if k not in drawn]

    def next_part(self) -> str | None:
        """The part the next stroke must be (fixed order); None when all are drawn or in free order."""
        if self.order == "free" or len(self._drawn) >= sk.NUM_PARTS:
            return None
        return sk.PART_NAMES[len(self._drawn)]

    def entry_scale(self, entry: int) -> float:
        """Sketch pixels per database pixel at which ``entry`` is compared."""
        if self._bin is None:
            raise SketchfitError("no stroke drawn yet")
        return float(self._implied[entry])

    def canvas_frame(self, entry: int) -> CanvasFrame:
        """Where entry ``entry`` sits on the canvas if the sketch is it: the sketch's centre,
        the entry's scale (its ARP radius on the canvas is the frame's ``radius_px``)."""
        return CanvasFrame(self.canvas_px, self.canvas_px, self._centre, self.entry_scale(entry), image=self.db.frame)

    # -------------------------------------------------------------- frame

    def _frame_for(self, points: torch.Tensor, part: int) -> tuple[tuple[float, float], float]:
        """(centre, trunk length) implied by one stroke of ``part``."""
        length = stroke_length(points)
        if length <= 1e-6:
            raise ValueError(f"the {sk.PART_NAMES[part]} stroke has no length")
        if part == 0:
            return (float(points[-1, 0]), float(points[-1, 1])), length  # the trunk ends at the pelvis
        a = _part_geometry(self.db).anchors[part]
        c = points[0] + length * a[:2]
        return (float(c[0]), float(c[1])), length * float(a[2])

    def _set_frame(self, centre: tuple[float, float], trunk_len: float) -> None:
        if (centre, trunk_len) == (self._centre, self._trunk_len):
            return
        self._centre, self._trunk_len = centre, trunk_len
        lo, hi = SCALE_RANGE
        implied = (trunk_len / self.db.entry_trunk_px.clamp_min(1e-3)).clamp(lo, hi)  # (P,)
        step = math.log(SCALE_GRID_STEP)
        # entry j sits between grid radii c_j and c_j + 1 (alpha_j of the way, in log scale):
        # its score interpolates the stroke's descriptors at the two (see _combine)
        t = torch.log(implied / lo) / step
        base = torch.floor(t)
        g_lo = int(base.min())
        self._implied = implied
        self._alpha = (t - base).float()
        self._bin = (base - g_lo).long()
        g_count = int(self._bin.max()) + 1 if self._bin.numel() else 1
        self._radii = lo * torch.exp(torch.arange(g_lo, g_lo + g_count + 1, dtype=torch.float64) * step) \
            * self.db.frame.radius_px
        self._near = self._bin + (self._alpha >= 0.5).long()  # the nearer grid radius (LSH queries)
        counts = torch.bincount(self._bin, minlength=g_count)
        if self._sorted:  # the scale falls along the rows: each bin is one run of rows (no sort)
            ends = torch.cumsum(counts.flip(0), 0).tolist()
            starts = [0] + ends[:-1]
            self._runs = [(starts[g_count - 1 - g], ends[g_count - 1 - g]) for g in range(g_count)]
            self._rows = None
            vals, n_counts = torch.unique_consecutive(self._near, return_counts=True)
            ends = torch.cumsum(n_counts, 0).tolist()
            self._near_runs = [(a, b, int(v)) for a, b, v in zip([0] + ends[:-1], ends, vals.tolist())]
        else:
            self._rows = torch.argsort(self._bin, stable=True)
            bounds = [0] + counts.cumsum(0).tolist()
            self._runs = list(zip(bounds[:-1], bounds[1:]))
            self._near_runs = None
        for d in self._drawn:
            d.query = d.qq = None
        self._sc = None

    def _frame_stroke(self) -> _Drawn | None:
        for d in self._drawn:
            if d.part == 0:
                return d
        return self._drawn[0] if self._drawn else None

    def _refresh_frame(self) -> None:
        d = self._frame_stroke()
        if d is None:
            self._centre = self._trunk_len = self._bin = self._radii = self._runs = self._rows = None
            self._near = self._near_runs = self._alpha = self._implied = None
        else:
            self._set_frame(*self._frame_for(d.points, d.part))
        if self._sc is not None:
            self._sc.ranked = self._sc.slack = None

    # -------------------------------------------------------------- scoring

    def _query(self, d: _Drawn) -> torch.Tensor:
        if d.query is None:
            # float32 points: twice as fast as float64, and far finer than the float16 database
            d.query = normalize(arp_from_polylines([d.points.float()], self.db.arp, self._centre, self._radii,
                                                   canvas_px=self.canvas_px)).float()
        return d.query

    def _pair_dots(self, d: _Drawn) -> torch.Tensor:
        """``(G, 3)``: ``|q_c|^2, |q_(c+1)|^2, q_c . q_(c+1)`` of the stroke's descriptors at
        neighbouring grid radii (norms are 1, or 0 where the stroke lies outside the radius)."""
        if d.qq is None:
            q = self._query(d)
            n2 = (q * q).sum(1)
            d.qq = torch.stack([n2[:-1], n2[1:], (q[:-1] * q[1:]).sum(1)], dim=1)
        return d.qq

    @staticmethod
    def _combine(dots: torch.Tensor, alpha: torch.Tensor, qq: torch.Tensor) -> torch.Tensor:
        """dist2 against the stroke described at an entry's own radius, from its dist2 at the
        grid radii around it (``dots`` ``(2, n)``): the descriptor interpolated between the
        two, ``(1 - a) q_c + a q_(c+1)``, renormalised (its norm from ``qq``: see
        :meth:`_pair_dots`; ``(3,)`` or ``(n, 3)``)."""
        b = 1.0 - alpha
        qq = qq.reshape(-1, 3)
        norm2 = b * b * qq[:, 0] + alpha * alpha * qq[:, 1] + 2.0 * alpha * b * qq[:, 2]
        return (b * dots[0] + alpha * dots[1]) / norm2.clamp_min(1e-12).sqrt()

    def _scan(self, d: _Drawn) -> torch.Tensor:
        """dist2 of stroke ``d`` against its part of every entry, each at its own scale, ``(P,)``
        (brute force)."""
        q, qq = self._query(d), self._pair_dots(d)
        part_db = self.db.descriptors[:, d.part]  # (P, D) float16, contiguous rows
        dots = torch.empty(2, self.db.num_entries)  # each entry against the two radii around it
        # float16 rows are widened a block at a time into one reused buffer (cache-sized,
        # and no fresh pages to fault in per call)
        buf = torch.empty(_BLOCK_ROWS, part_db.shape[1])
        for g, (a, b) in enumerate(self._runs):
            q2 = q[g:g + 2]  # (2, D): the radii around bin g
            for s in range(a, b, _BLOCK_ROWS):
                e = min(s + _BLOCK_ROWS, b)
                block = buf[:e - s]
                if self._rows is None:
                    block.copy_(part_db[s:e])
                    torch.mm(q2, block.T, out=dots[:, s:e])  # (2, D) @ (D, n): as fast as one mv
                else:
                    rows = self._rows[s:e]
                    block.copy_(part_db.index_select(0, rows))
                    dots[:, rows] = q2 @ block.T
        return self._combine(dots, self._alpha, qq[self._bin])

    def _drawn_bits(self) -> int:
        """The parts drawn, one bit each (an entry is scored in full when its ``have`` equals it)."""
        return sum(1 << d.part for d in self._drawn)

    def _state(self) -> _Scores:
        if self._sc is None:
            self._sc = _Scores(self.db.num_entries)
        return self._sc

    def _bound(self, rows: torch.Tensor) -> torch.Tensor:
        """Upper bounds of the D of entries ``rows``: scored parts plus the weights of the rest."""
        sc = self._state()
        if sc.slack is None:  # the weights missing for each combination of part bits
            slack = torch.zeros(1 << sk.NUM_PARTS)
            bits = torch.arange(1 << sk.NUM_PARTS)
            for d in self._drawn:
                slack += (self.weights[d.part] * _TERM_MAX) * ((bits & (1 << d.part)) == 0)
            sc.slack = slack
        return sc.acc[rows] + sc.slack[sc.have[rows].long()]

    def _score_rows(self, d: _Drawn, need: torch.Tensor) -> None:
        """Score stroke ``d`` against entries ``need`` (ascending, none scored on its part yet)."""
        sc = self._state()
        q, qq = self._query(d), self._pair_dots(d)
        if 4 * need.numel() > self.db.num_entries:  # many rows: the streaming scan is faster
            term = self._scan(d)
            need = torch.nonzero((sc.have & (1 << d.part)) == 0).squeeze(1)
            t = term[need]
        else:
            t = torch.empty(need.numel())
            part_db = self.db.descriptors[:, d.part]
            half, full = _buffers(part_db.shape[1], part_db.dtype)
            for s in range(0, need.numel(), _GATHER_ROWS):  # through buffers this thread reuses
                rows = need[s:s + _GATHER_ROWS]
                n = rows.numel()
                torch.index_select(part_db, 0, rows, out=half[:n])
                block = full[:n].copy_(half[:n])
                bins = self._bin[rows]
                g, counts = torch.unique_consecutive(bins, return_counts=True)
                if g.numel() <= 64:  # rows of one bin are runs (sorted database): one matmul per bin
                    dots = torch.empty(2, n)
                    start = 0
                    for gi, c in zip(g.tolist(), counts.tolist()):
                        torch.mm(q[gi:gi + 2], block[start:start + c].T, out=dots[:, start:start + c])
                        start += c
                else:
                    dots = torch.stack([(block * q.index_select(0, bins)).sum(1),
                                        (block * q.index_select(0, bins + 1)).sum(1)])
                t[s:s + n] = self._combine(dots, self._alpha[rows], qq[bins])
        sc.acc.index_add_(0, need, self.weights[d.part] * t)
        sc.have[need] |= 1 << d.part
        sc.rows_scored += int(need.numel())

    def _complete(self, rows: torch.Tensor, tau: float | None = None) -> None:
        """Score the drawn parts not scored yet of entries ``rows`` (unique, ascending), part
        by part in drawing order; with ``tau``, an entry stops as soon as its bound falls
        below it (it cannot reach the top)."""
        sc = self._state()
        for d in self._drawn:
            if rows.numel() == 0:
                return
            need = rows[(sc.have[rows] & (1 << d.part)) == 0]
            if need.numel():
                self._score_rows(d, need)
            if tau is not None:
                rows = rows[self._bound(rows) >= tau]

    def _lsh_pool(self) -> None:
        """LSH mode: add each new stroke's bucket-mates (its part's index, every radius) to the pool."""
        sc = self._state()
        if sc.pool is None:
            sc.pool = torch.zeros(self.db.num_entries, dtype=torch.bool)
        for d in self._drawn:
            if d.part in sc.hashed:
                continue
            q = self._query(d)
            if self._rows is None:  # the stroke at grid radius g asks for the rows nearest to g
                runs = torch.tensor(self._near_runs, dtype=torch.long)
                c = self.db.lsh[d.part].candidates(q[runs[:, 2]], runs[:, 0], runs[:, 1])
            else:  # unsorted rows: every query over all rows, kept where the entry's radius is g's
                n = self.db.num_entries
                c = torch.cat([x[self._near[x] == g] for g in range(q.shape[0])
                               for x in [self.db.lsh[d.part].candidates(q[g:g + 1], [0], [n])]])
            sc.pool[c] = True
            sc.hashed.add(d.part)

    def _ranked(self, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The entries that can be among the best ``k`` (default and at least ``top_k``) and
        their exact D: ``(rows, D)``.

        Threshold pruning, lossless: a part's dist2 is at most 1, so an entry's score is at
        most what its scored parts sum to plus the weights of its parts not scored yet.
        The entries with the best scores so far are scored in full first; their
        ``top_k``-th score is a lower bound on the final ``top_k``-th, and only entries whose
        bound reaches it are scored further (part by part, dropped once their bound falls
        below it). Exact mode begins with a full scan of the first stroke (every entry takes
        part); LSH mode considers only the entries its buckets gave so far.
        """
        sc = self._state()
        k = max(k or 0, self.top_k)
        if sc.ranked is not None and sc.ranked_k >= k:
            return sc.ranked
        sc.rows_scored = 0
        bits = self._drawn_bits()
        allowed = self._mask
        if self.index == "lsh":
            self._lsh_pool()
            pool = sc.pool if self._mask is None else sc.pool & self._mask
            if int(pool.sum()) >= k:
                allowed = pool
            # else too few candidates: this query takes every entry, as exact mode
        if allowed is not None:
            cand = allowed.nonzero().squeeze(1)
        else:
            cand = torch.arange(self.db.num_entries)
        if self.prune and allowed is self._mask and not bool((sc.have != 0).any()):
            self._score_rows(self._drawn[0], torch.arange(self.db.num_entries))  # every entry gets a bound
        if not self.prune:
            self._complete(cand)
        else:
            # seeds: the best scores known so far (the last strokes' leaders), not the loosest
            # bounds (entries never scored have the loosest, and would make a poor threshold)
            seeds = cand[torch.topk(sc.acc[cand], min(cand.numel(), max(4 * k, 64))).indices.sort().values]
            self._complete(seeds)
            done = sc.have[cand] == bits
            n = min(k, int(done.sum()))
            tau = float(torch.topk(sc.acc[cand[done]], n).values[-1]) if n else -math.inf
            self._complete(cand[(self._bound(cand) >= tau) & ~done], tau)
        cand = cand[sc.have[cand] == bits]
        sc.ranked, sc.ranked_k = (cand, sc.acc[cand]), k
        self._num_scored = int(cand.numel())
        return sc.ranked

    def scores(self) -> torch.Tensor:
        """D after the strokes so far, ``(P,)``: every entry in exact mode; in LSH mode the
        entries any stroke's buckets gave (``-inf`` for the others)."""
        if not self._drawn:
            raise SketchfitError("no stroke drawn yet")
        self._ranked()
        sc = self._state()
        rows = (torch.arange(self.db.num_entries) if self.index == "exact" else sc.pool.nonzero().squeeze(1))
        self._complete(rows)
        return torch.where(sc.have == self._drawn_bits(), sc.acc, torch.full_like(sc.acc, -math.inf))

    @property
    def num_scored(self) -> int:
        """How many entries the last query scored in full (the rest were pruned or not candidates)."""
        self._ranked()
        return self._num_scored

    @property
    def rows_scored(self) -> int:
        """How many (entry, part) dist2 values the last query computed."""
        self._ranked()
        return self._state().rows_scored

    # -------------------------------------------------------------- strokes

    def _check_points(self, points, k: int) -> torch.Tensor:
        pts = (points.detach().to(torch.float64).clone() if torch.is_tensor(points)
               else torch.tensor(np.asarray(points, dtype=np.float64)))
        if pts.dim() != 2 or pts.shape[-1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"stroke {k + 1}: points must be (N >= 2, 2), got {tuple(pts.shape)}")
        if not torch.isfinite(pts).all():
            raise ValueError(f"stroke {k + 1}: points hold NaN or infinite coordinates")
        return pts

    def _push(self, pts: torch.Tensor, part: int) -> None:
        self._drawn.append(_Drawn(pts, part))
        try:
            self._refresh_frame()
            self._query(self._drawn[-1])  # raises for strokes far outside the canvas
        except BaseException:
            self._drawn.pop()
            self._refresh_frame()
            raise

    def _relabel(self) -> None:
        """Re-assign the inferred strokes' parts jointly: for each of the top matches, the
        assignment of strokes to its free parts with the least total chamfer distance
        (Hungarian); the best match's assignment wins. Fixes early guesses (a first stroke
        is judged by shape alone) once later strokes show where the body is."""
        from scipy.optimize import linear_sum_assignment

        for _ in range(2):
            free = [i for i, d in enumerate(self._drawn) if d.inferred]
            if len(free) < 2:
                return
            named = {d.part for d in self._drawn if not d.inferred}
            parts = [k for k in range(sk.NUM_PARTS) if k not in named]
            placed = placed_joints(self.db, self.top(20))  # (C, 16, 2)
            strokes = torch.stack([resample(self._drawn[i].points, PART_SAMPLES) for i in free])  # (S, n, 2)
            cost = torch.stack([
                chamfer(strokes[None, :], resample(placed[:, [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]],
                                                    PART_SAMPLES)[:, None])
                for k in parts], dim=-1)  # (C, S, parts)
            best, labels = math.inf, None
            for c in range(cost.shape[0]):
                rows, cols = linear_sum_assignment(cost[c].numpy())
                total = float(cost[c].numpy()[rows, cols].sum())
                if total < best:
                    best, labels = total, [parts[j] for j in cols]
            if labels == [self._drawn[i].part for i in free]:
                return
            for i, k in zip(free, labels):
                d = self._drawn[i]
                if d.part != k:
                    d.part, d.query, d.qq = k, None, None
            self._sc = None
            self._refresh_frame()

    def _infer_part(self, pts: torch.Tensor) -> int:
        """The part a stroke traces, among those not drawn yet.

        With strokes drawn, the top matches are placed on the canvas (:func:`placed_joints`)
        and the stroke is the undrawn part of theirs it lies closest to (symmetric chamfer
        distance, the best of the top 20). The first stroke has no frame yet: it is the part
        whose database polylines (a sample of entries) it matches best in shape, after
        moving and scaling each onto the stroke (its start on theirs, the same length).
        """
        remaining = [sk.PART_NAMES.index(n) for n in self.remaining_parts()]
        stroke = resample(pts, PART_SAMPLES)
        if stroke_length(pts) <= 1e-6:
            raise ValueError(f"stroke {len(self._drawn) + 1} has no length")
        if self._drawn:
            placed = placed_joints(self.db, self.top(20))
            cost = []
            for k in remaining:
                j = [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]
                cost.append(chamfer(stroke[None], resample(placed[:, j], PART_SAMPLES)).min())
            return remaining[int(torch.stack(cost).argmin())]
        shapes = _part_geometry(self.db).shapes[:, remaining]  # (S, R, n, 2)
        length = (shapes[..., 1:, :] - shapes[..., :-1, :]).norm(dim=-1).sum(-1).clamp_min(1e-6)  # (S, R)
        scale = stroke_length(pts) / length
        moved = (shapes - shapes[..., :1, :]) * scale[..., None, None] + stroke[0]
        err = (moved - stroke).norm(dim=-1).mean(-1) / stroke_length(pts)  # (S, R), as drawn: start to end
        return remaining[int(err.min(0).values.argmin())]

    def add_stroke(self, points, part: str | None = None) -> list[Candidate]:
        """Add the next stroke (canvas pixels, ``(N, 2)``) and return the top entries.

        In fixed order ``part`` may be left out (it is the next part); in free order it is
        any part not drawn yet, or None to infer it (see :attr:`parts`).

        Raises:
            SketchfitError: more than 7 strokes, a part out of the fixed order, a part
                drawn twice, an unknown part.
            ValueError: fewer than 2 points, NaN/inf, points far outside the canvas.
        """
        k = len(self._drawn)
        if k >= sk.NUM_PARTS:
            raise SketchfitError(f"all {sk.NUM_PARTS} strokes are drawn already")
        if part is not None and part not in sk.PART_NAMES:
            raise SketchfitError(f"unknown part {part!r}; the parts are {', '.join(sk.PART_NAMES)}")
        if self.order == "fixed":
            if part is not None and part != sk.PART_NAMES[k]:
                raise SketchfitError(f"stroke {k + 1} must be {sk.PART_NAMES[k]!r} (the fixed order is "
                                     f"{', '.join(sk.PART_NAMES)}), got {part!r}")
            part_id = k
        elif part is not None:
            if part not in self.remaining_parts():
                raise SketchfitError(f"stroke {k + 1}: part {part!r} is drawn already")
            part_id = sk.PART_NAMES.index(part)
        else:
            part_id = None
        pts = self._check_points(points, k)
        if part_id is None:
            self._push(pts, self._infer_part(pts))
            self._drawn[-1].inferred = True
            self._relabel()
        else:
            self._push(pts, part_id)
        return self.top()

    def add_sketch(self, sketch) -> list[Candidate]:
        """Add every stroke of a :class:`~sketchfit.formats.sketch.Sketch` (parts None: inferred)."""
        out: list[Candidate] = []
        for s in sketch.strokes:
            out = self.add_stroke(s.points, s.part)
        return out

    def undo(self) -> list[Candidate]:
        """Remove the last stroke; returns the new top entries (empty when no stroke is left)."""
        if not self._drawn:
            raise SketchfitError("nothing to undo")
        self._drawn.pop()
        self._sc = None  # (holds the part removed)
        self._refresh_frame()
        return self.top() if self._drawn else []

    def clear(self) -> None:
        self._drawn.clear()
        self._sc = None
        self._refresh_frame()

    # -------------------------------------------------------------- results

    def top(self, k: int | None = None) -> list[Candidate]:
        """The best ``k`` entries (default ``top_k``), best first, within the category."""
        k = k or self.top_k
        rows, best = self._ranked(k)
        vals, idx = torch.topk(best, min(k, best.numel()))
        out = []
        for v, e in zip(vals.tolist(), rows[idx].tolist()):
            p = int(self.db.entry_pose[e])
            out.append(Candidate(
                entry=e, pose_id=p, clip=self.db.clip_names[int(self.db.pose_clip[p])],
                frame=int(self.db.pose_frame[p]), mirrored=bool(self.db.pose_mirrored[p]),
                yaw_deg=float(self.db.entry_yaw[e]), pitch_deg=float(self.db.entry_pitch[e]),
                score=float(v), scale=self.entry_scale(e), centre=self._centre))
        return out


def fit_part_weights(dist2_per_part: torch.Tensor) -> tuple[float, ...]:
    """Least-squares part weights (the paper's eq. 6): faithful copies should score 1.

    Args:
        dist2_per_part: ``(C, 7)`` dist2 of each part of C faithful copies against their
            source entries.

    Returns:
        7 non-negative weights minimising ``|A w - 1|^2``.
    """
    from scipy.optimize import nnls

    a = dist2_per_part.double().numpy()
    if a.ndim != 2 or a.shape[1] != sk.NUM_PARTS or a.shape[0] < sk.NUM_PARTS:
        raise ValueError(f"need (C >= 7, 7) dist2 values, got {tuple(a.shape)}")
    w, _ = nnls(a, [1.0] * a.shape[0])
    return tuple(float(x) for x in w)


def seed_candidates(top_lists) -> list[Candidate]:
    """The seeds of the paper's PSO from the top lists after each stroke: the final list
    first, then the lists after the earlier strokes, latest first; each entry once."""
    seen: set[int] = set()
    out = []
    for lst in reversed(list(top_lists)):
        for c in lst:
            if c.entry not in seen:
                seen.add(c.entry)
                out.append(c)
    return out
