"""Retrieval by partial matching (the paper's section 4, eq. 5), stroke by stroke.

After stroke i the distance to database entry j is
``D(i, j) = sum_{k <= i} w_k dist2(G_sketch(k), G_j(k))``: each drawn part against the
same part's image. :class:`RetrievalSession` keeps D accumulated, takes strokes one at a
time (with undo), and returns the top entries after each.

The sketch's own frame: its centre is the end of the trunk stroke (the pelvis), and
its scale is read against each entry separately: if the sketch were entry j, its trunk
would be entry j's projected trunk (stored in the database) times the sketch's scale.
So every entry is compared at its own implied scale (quantised to a geometric grid of
radii, each stroke described once per radius in use), and a sketch may sit anywhere on
the canvas at any reasonable size. The database keeps its entries sorted by projected
trunk length, so the entries of one radius are a contiguous run of rows.

Backends. ``exact`` scores every entry (one pass over the drawn part's rows per
stroke). ``lsh`` asks the database's prefix index for the strokes drawn: with unit part
descriptors, ``D`` after n strokes is the inner product of the n query descriptors side
by side with the entry's first n descriptors side by side
(:func:`sketchfit.database.prefix_vectors`), so one p-stable LSH query per radius gives
the candidates, re-ranked by the exact D. Should the candidates allowed (category) be
fewer than ``top_k``, that query falls back to the exact scan.

Orders. ``fixed`` (the paper's): stroke k is part k. ``free``: strokes in any order;
a stroke given without a part gets the part (among those not drawn yet) under which the
sketch's best database match scores highest. Until a trunk is drawn, the frame comes
from the first stroke and the typical geometry of its part (median over the database of
where the pelvis lies from the part's first joint, and of the trunk's length, relative to
the part's length); drawing the trunk re-anchors it, re-scoring every stroke. Free-order
sketches that are a prefix of the fixed order use the prefix index as fixed order does;
other subsets query the 7-part index with zeros for the parts not drawn.

Glossary: P entries, G radii (scale bins in use), D descriptor length.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np
import torch

from . import skeleton as sk
from .database import PoseDatabase
from .describe import stick_pixels
from .descriptor import arp_from_polylines, normalize
from .errors import SketchfitError
from .views import ViewSet

#: the geometric grid of scales (sketch pixels per database pixel) entries are compared at
SCALE_GRID_STEP = 1.1
SCALE_RANGE = (0.15, 6.0)
_BLOCK_ROWS = 2048  # database rows widened to float32 at a time


@dataclass(frozen=True)
class Candidate:
    """One retrieved entry."""

    entry: int
    pose_id: int
    clip: str
    frame: int
    mirrored: bool
    yaw_deg: float
    pitch_deg: float
    score: float
    scale: float
    centre: tuple[float, float] = (0.0, 0.0)  # canvas pixel where the entry's pelvis sits

    def to_dict(self) -> dict:
        return {"pose_id": self.pose_id, "entry": self.entry, "clip": self.clip, "frame": self.frame,
                "mirrored": self.mirrored, "view": {"yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg},
                "score": self.score, "scale": self.scale, "centre_px": list(self.centre)}


def entry_pixels(db: PoseDatabase, entry: int) -> torch.Tensor:
    """Entry ``entry``'s 2D joints in the database's 480 px frame, ``(16, 2)`` float64."""
    return entries_pixels(db, torch.tensor([int(entry)]))[0]


def entries_pixels(db: PoseDatabase, entries: torch.Tensor) -> torch.Tensor:
    """:func:`entry_pixels` of many entries at once, ``(E, 16, 2)`` float64 (one projection per view)."""
    entries = torch.as_tensor(entries, dtype=torch.long).reshape(-1)
    out = torch.empty(entries.shape[0], sk.NUM_JOINTS, 2, dtype=torch.float64)
    views = torch.stack([db.entry_yaw[entries], db.entry_pitch[entries]], dim=1)
    uniq, inverse = torch.unique(views, dim=0, return_inverse=True)
    for v in range(uniq.shape[0]):
        sel = (inverse == v).nonzero().squeeze(1)
        poses = db.entry_pose[entries[sel]].long()
        vs = ViewSet((float(uniq[v, 0]),), (float(uniq[v, 1]),))
        out[sel] = stick_pixels(db.joints[poses].double(), vs, db.frame, heading=False)[:, 0]
    return out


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
        px = entries_pixels(db, pick)  # (S, 16, 2)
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


def placed_joints(db: PoseDatabase, candidates: list[Candidate]) -> torch.Tensor:
    """Retrieved entries' joints where the sketch has them on the canvas, ``(C, 16, 2)`` float64:
    each entry's pelvis on its candidate's ``centre``, scaled by its ``scale``."""
    if not candidates:
        return torch.zeros(0, sk.NUM_JOINTS, 2, dtype=torch.float64)
    px = entries_pixels(db, torch.tensor([c.entry for c in candidates]))
    scale = torch.tensor([c.scale for c in candidates], dtype=torch.float64)[:, None, None]
    centre = torch.tensor([c.centre for c in candidates], dtype=torch.float64)[:, None, :]
    return centre + (px - px[:, sk.JOINT_INDEX["pelvis"], None]) * scale


def stroke_length(points: torch.Tensor) -> float:
    return float((points[1:] - points[:-1]).norm(dim=-1).sum())


def resample(polylines: torch.Tensor, n: int) -> torch.Tensor:
    """Polylines ``(..., N, 2)`` -> ``n`` points each, evenly spaced along their length."""
    seg = (polylines[..., 1:, :] - polylines[..., :-1, :]).norm(dim=-1)  # (..., N-1)
    cum = torch.cat([torch.zeros_like(seg[..., :1]), seg.cumsum(-1)], dim=-1)  # (..., N)
    total = cum[..., -1:].clamp_min(1e-12)
    t = torch.linspace(0, 1, n, dtype=polylines.dtype) * total  # (..., n)
    i = torch.searchsorted(cum.contiguous(), t.contiguous(), right=True).clamp(1, polylines.shape[-2] - 1)
    c0, c1 = cum.gather(-1, i - 1), cum.gather(-1, i)
    w = ((t - c0) / (c1 - c0).clamp_min(1e-12)).clamp(0, 1)[..., None]
    idx = i[..., None].expand(*i.shape, 2)
    p0, p1 = polylines.gather(-2, idx - 1), polylines.gather(-2, idx)
    return p0 + w * (p1 - p0)


def _chamfer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric mean closest-point distance between point sets ``(..., n, 2)`` and ``(..., m, 2)``."""
    d = torch.cdist(a, b)
    return 0.5 * (d.min(-1).values.mean(-1) + d.min(-2).values.mean(-1))


@dataclass
class _Drawn:
    points: torch.Tensor  # (N, 2) float64 canvas pixels
    part: int
    inferred: bool = False  # the session chose the part (free order): it may relabel it
    query: torch.Tensor | None = None  # (G, D) at the session's radii
    term: torch.Tensor | None = None  # (P,) unweighted dist2 against every entry (exact scans)


@dataclass
class RetrievalSession:
    """Incremental partial-matching retrieval over a database.

    Args:
        db: the database.
        weights: the 7 part weights w (default equal, summing to 1).
        category: restrict results to one category (None / "any": all).
        top_k: results per query.
        canvas_px: canvas size (strokes far outside it are errors).
        index: ``"exact"`` scores every entry; ``"lsh"`` the candidates of the database's
            prefix LSH index (needs a database built with LSH); ``"auto"``: LSH when the
            database has it.
        order: ``"fixed"`` (stroke k is part k) or ``"free"`` (any order, parts inferred).
    """

    db: PoseDatabase
    weights: tuple[float, ...] = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    category: str | None = None
    top_k: int = 20
    canvas_px: float = 720.0
    index: str = "auto"
    order: str = "fixed"
    _drawn: list[_Drawn] = field(default_factory=list, init=False)
    _centre: tuple[float, float] | None = field(default=None, init=False)
    _trunk_len: float | None = field(default=None, init=False)
    _bin: torch.Tensor | None = field(default=None, init=False)  # (P,) scale bin of each entry
    _radii: torch.Tensor | None = field(default=None, init=False)  # (G,) ARP radius of each bin, canvas px
    _runs: list[tuple[int, int]] | None = field(default=None, init=False)  # rows of bin g (sorted db)
    _rows: torch.Tensor | None = field(default=None, init=False)  # unsorted db: entries grouped by bin
    _mask: torch.Tensor | None = field(default=None, init=False)
    _scores: torch.Tensor | None = field(default=None, init=False)
    _num_scored: int = field(default=0, init=False)
    _acc: torch.Tensor | None = field(default=None, init=False)  # LSH: (P,) D of the parts in _have
    _have: torch.Tensor | None = field(default=None, init=False)  # LSH: (P,) uint8 part bits

    def __post_init__(self) -> None:
        if len(self.weights) != sk.NUM_PARTS:
            raise ValueError(f"need {sk.NUM_PARTS} part weights, got {len(self.weights)}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be at least 1, got {self.top_k}")
        if self.order not in ("fixed", "free"):
            raise ValueError(f"order must be 'fixed' or 'free', got {self.order!r}")
        self._mask = self.db.category_mask(self.category)
        if self.index == "auto":
            self.index = "lsh" if self.db.lsh is not None else "exact"
        if self.index not in ("exact", "lsh"):
            raise ValueError(f"index must be 'exact', 'lsh' or 'auto', got {self.index!r}")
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
        return float(self._radii[self._bin[entry]]) / self.db.frame.radius_px

    def entry_frame(self, entry: int) -> tuple[tuple[float, float], float]:
        """``((cx, cy), R)``: where entry ``entry`` sits on the canvas if the sketch is it."""
        return self._centre, self.entry_scale(entry) * self.db.frame.radius_px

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
        bins = torch.round(torch.log(implied / lo) / step).long()
        used, inverse, counts = torch.unique(bins, return_inverse=True, return_counts=True)
        self._bin = inverse
        self._radii = lo * torch.exp(used.double() * step) * self.db.frame.radius_px
        if self._sorted:  # bins descend along the rows: bin g is one run
            ends = torch.cumsum(counts.flip(0), 0).tolist()
            starts = [0] + ends[:-1]
            g_count = len(ends)
            self._runs = [(starts[g_count - 1 - g], ends[g_count - 1 - g]) for g in range(g_count)]
            self._rows = None
        else:
            self._rows = torch.argsort(inverse, stable=True)
            bounds = [0] + counts.cumsum(0).tolist()
            self._runs = list(zip(bounds[:-1], bounds[1:]))
        for d in self._drawn:
            d.query = d.term = None
        self._acc = self._have = None

    def _frame_stroke(self) -> _Drawn | None:
        for d in self._drawn:
            if d.part == 0:
                return d
        return self._drawn[0] if self._drawn else None

    def _refresh_frame(self) -> None:
        d = self._frame_stroke()
        if d is None:
            self._centre = self._trunk_len = self._bin = self._radii = self._runs = self._rows = None
        else:
            self._set_frame(*self._frame_for(d.points, d.part))
        self._scores = None

    # -------------------------------------------------------------- scoring

    def _query(self, d: _Drawn) -> torch.Tensor:
        if d.query is None:
            d.query = normalize(arp_from_polylines([d.points], self.db.arp, self._centre, self._radii,
                                                   canvas_px=self.canvas_px)).float()
        return d.query

    def _term(self, d: _Drawn) -> torch.Tensor:
        """dist2 of the stroke against its part of every entry, each at its own radius, (P,)."""
        if d.term is None:
            q = self._query(d)
            part_db = self.db.descriptors[:, d.part]  # (P, D) float16, contiguous rows
            term = torch.empty(self.db.num_entries)
            # float16 rows are widened a block at a time into one reused buffer (cache-sized,
            # and no fresh pages to fault in per call)
            buf = torch.empty(_BLOCK_ROWS, part_db.shape[1])
            for g in range(q.shape[0]):
                a, b = self._runs[g]
                for s in range(a, b, _BLOCK_ROWS):
                    e = min(s + _BLOCK_ROWS, b)
                    block = buf[:e - s]
                    if self._rows is None:
                        block.copy_(part_db[s:e])
                        torch.mv(block, q[g], out=term[s:e])
                    else:
                        rows = self._rows[s:e]
                        block.copy_(part_db.index_select(0, rows))
                        term[rows] = block @ q[g]
            d.term = term
        return d.term

    def _exact_scores(self) -> torch.Tensor:
        total = torch.zeros(self.db.num_entries)
        for d in self._drawn:
            total += self.weights[d.part] * self._term(d)
        self._num_scored = self.db.num_entries
        return total

    def _lsh_candidates(self) -> torch.Tensor:
        parts = sorted(d.part for d in self._drawn)
        by_part = {d.part: self._query(d) for d in self._drawn}
        n = len(parts)
        if parts == list(range(n)):  # a prefix of the fixed order
            index, width = self.db.lsh[n - 1], n
        else:  # any other subset: the 7-part index, zeros for the parts not drawn
            index, width = self.db.lsh[sk.NUM_PARTS - 1], sk.NUM_PARTS
        g_count, dim = self._radii.shape[0], self.db.descriptors.shape[-1]
        q = torch.zeros(g_count, width, dim)
        for k, qk in by_part.items():
            q[:, k] = self.weights[k] * qk
        q = q.reshape(g_count, -1)
        q = q / q.norm(dim=1, keepdim=True).clamp_min(1e-12)
        found = []
        for g, c in enumerate(index.candidates(q)):  # query g stands for the entries of radius g
            a, b = self._runs[g]
            if self._rows is None:
                found.append(c[(c >= a) & (c < b)])
            else:
                found.append(c[self._bin[c] == g])
        return torch.cat(found)

    def _lsh_scores(self) -> torch.Tensor | None:
        c = self._lsh_candidates()
        if self._mask is not None:
            c = c[self._mask[c]]
        if c.numel() < self.top_k:
            return None
        # D accumulates per entry over the session: an entry scored after an earlier stroke
        # needs only the parts drawn since (``_have``: bit k set when part k is in ``_acc``)
        if self._acc is None:
            self._acc = torch.zeros(self.db.num_entries)
            self._have = torch.zeros(self.db.num_entries, dtype=torch.uint8)
        bins = self._bin[c]
        have = self._have[c]
        for d in self._drawn:
            bit = 1 << d.part
            need = (have & bit) == 0
            if not bool(need.any()):
                continue
            rows = c[need]
            block = self.db.descriptors[:, d.part].index_select(0, rows).float()  # (C', D)
            q = self._query(d).index_select(0, bins[need])
            self._acc.index_add_(0, rows, self.weights[d.part] * (block * q).sum(1))
            have[need] |= bit
        self._have[c] = have
        out = torch.full((self.db.num_entries,), -math.inf)
        out[c] = self._acc[c]
        self._num_scored = int(c.numel())
        return out

    def scores(self) -> torch.Tensor:
        """D after the strokes so far, ``(P,)`` (LSH mode: -inf for entries not scored)."""
        if not self._drawn:
            raise SketchfitError("no stroke drawn yet")
        if self._scores is None:
            s = self._lsh_scores() if self.index == "lsh" else None
            self._scores = s if s is not None else self._exact_scores()
        return self._scores

    @property
    def num_scored(self) -> int:
        """How many entries the last query scored."""
        self.scores()
        return self._num_scored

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
                _chamfer(strokes[None, :], resample(placed[:, [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]],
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
                    d.part, d.query, d.term = k, None, None
            self._acc = self._have = None
            self._refresh_frame()

    def _infer_part(self, pts: torch.Tensor) -> int:
        """The part a stroke traces, among those not drawn yet.

        With strokes drawn, the top matches are placed on the canvas (:meth:`entry_frame`)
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
                cost.append(_chamfer(stroke[None], resample(placed[:, j], PART_SAMPLES)).min())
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
        """Add every stroke of a :class:`~sketchfit.sketch.Sketch` (parts None: inferred)."""
        out: list[Candidate] = []
        for s in sketch.strokes:
            out = self.add_stroke(s.points, s.part)
        return out

    def undo(self) -> list[Candidate]:
        """Remove the last stroke; returns the new top entries (empty when no stroke is left)."""
        if not self._drawn:
            raise SketchfitError("nothing to undo")
        self._drawn.pop()
        self._acc = self._have = None  # (holds the part removed)
        self._refresh_frame()
        return self.top() if self._drawn else []

    def clear(self) -> None:
        self._drawn.clear()
        self._acc = self._have = None
        self._refresh_frame()

    # -------------------------------------------------------------- results

    def top(self, k: int | None = None) -> list[Candidate]:
        """The best ``k`` entries (default ``top_k``), best first, within the category."""
        k = k or self.top_k
        best = self.scores()
        if self._mask is not None:
            best = torch.where(self._mask, best, torch.full_like(best, -math.inf))
        n = min(k, int(torch.isfinite(best).sum()))
        vals, idx = torch.topk(best, n)
        out = []
        for v, e in zip(vals.tolist(), idx.tolist()):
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
