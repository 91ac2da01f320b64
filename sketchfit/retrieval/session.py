"""Retrieval by partial matching (the paper's section 4, eq. 5), stroke by stroke.

After stroke i the distance to database entry j is
``D(i, j) = sum_{k <= i} w_k dist2(G_sketch(k), G_j(k))``: each drawn part against the
same part's image. :class:`RetrievalSession` takes strokes one at a time (with undo) and
returns the top entries after each. The pieces:

* the strokes' directions: each stroke may be drawn from either end; after every change
  the session decides, from how all the strokes join, which run backwards
  (:mod:`~sketchfit.retrieval.orient`), and uses them turned round;
* the sketch's frame: its centre is the end of the trunk stroke (the pelvis), its scale
  is read against each entry separately (:mod:`~sketchfit.retrieval.scale`: every entry
  is compared at its own implied scale, between two radii of a geometric grid); until a
  trunk is drawn the frame comes from the first stroke (:func:`~sketchfit.retrieval.parts.frame_for`);
* each stroke described at every grid radius, and scored against one part of the
  entries (:mod:`~sketchfit.retrieval.kernel`);
* the score table and lossless threshold pruning (:mod:`~sketchfit.retrieval.prune`):
  the first stroke costs a pass over one part, later strokes typically touch a few
  percent of the rows (``prune=False`` scores everything: the same results);
* free order: a stroke given without a part gets one (:mod:`~sketchfit.retrieval.parts`).

Backends. ``exact`` starts from a full scan of the first stroke, so every entry takes
part. ``lsh`` lets in only the entries that some stroke's part index
(:class:`sketchfit.database.lsh.RangeLSHIndex`, one per part) puts in a bucket with that
stroke; they compete by their exact D, with the same pruning. On a database with a first
stage (:class:`sketchfit.database.compact.FirstStage`, for millions of entries) they compete
by the compact rows' approximate D, and the best ``survivors`` are re-scored exactly from
the full descriptors (:class:`~sketchfit.retrieval.prune.Rescorer`): the top lists hold
exact scores, and the full descriptors are read only for those rows. ``scan`` (a database
with a first stage) has no candidate generator: every entry's coarse first stage is scanned
once per stroke, the best are scored on the whole first stage and the best of those exactly
(:mod:`~sketchfit.retrieval.cascade`): at a million entries, where the LSH buckets of crowded
parts let in a fifth of the database, it is twice as fast at about the same recall
(``report/scale.md``).

State. The session holds a few frozen values (:class:`Stroke` records, the frame, the
:class:`~sketchfit.retrieval.scale.ScaleGrid`, each stroke's
:class:`~sketchfit.retrieval.kernel.StrokeQuery`) and a score table, rebuilt by one rule
after every change of the stroke list: the frame is recomputed from the frame stroke;
if it changed, everything is rebuilt; otherwise the queries of the strokes kept are
kept, and the score table is kept when one stroke was appended (its part is simply not
scored yet) and started afresh otherwise (undo, relabelling). Rankings are cached until
the next change.

Glossary: P entries, G grid bins (G + 1 radii), D descriptor length, K parts (7).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import torch

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.records import Candidate
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from .cascade import PREFIX_DIMS, PrefixCascade, PrefixTable, cut_prefixes, cutoffs
from .checks import backend as _backend
from .checks import check_points as _check_points
from .checks import check_settings as _check_settings
from .checks import stroke_part as _stroke_part
from .kernel import StrokeQuery
from .orient import in_chain_order
from .parts import assign_parts, frame_for, infer_part, placed_joints
from .prune import Ranker, Rescorer, ScoreTable
from .scale import ScaleGrid
from .weights import UNIFORM_WEIGHTS


@dataclass(frozen=True, eq=False)
class Stroke:
    """One stroke drawn.

    Attributes:
        points: ``(N, 2)`` float64 canvas pixels.
        part: its part (index into :data:`~sketchfit.core.skeleton.PART_NAMES`).
        inferred: the session chose the part (free order): it may relabel it.
    """

    points: torch.Tensor
    part: int
    inferred: bool = False


@dataclass(frozen=True, eq=False)
class _State:
    """What a session has drawn and where: the strokes, the frame, the grid, the queries
    (one per stroke), and the score table for them (None without strokes)."""

    strokes: tuple[Stroke, ...] = ()
    oriented: tuple[torch.Tensor, ...] = ()  # each stroke's points in its chain's order (orient.py)
    frame: tuple[tuple[float, float], float] | None = None  # (centre, trunk length), canvas px
    grid: ScaleGrid | None = None
    queries: tuple[StrokeQuery, ...] = ()
    table: ScoreTable | None = None
    exact: ScoreTable | None = None  # the exact re-scores of a two-stage ranking
    prefix: PrefixTable | None = None  # every entry's prefix scores (index "scan")
    compact: tuple[StrokeQuery, ...] = ()  # two stages: each query in the first stage's space


#: LSH on a database with a first stage: the candidates re-scored exactly (tuned at 100k, issue 15)
LSH_SURVIVORS = 512


def _next_state(db: PoseDatabase, canvas_px: float, old: _State, strokes: tuple[Stroke, ...],
                two_stage: bool = False, prefix: bool = False) -> _State:
    """The state after the stroke list changed to ``strokes`` (the session's one rule);
    ``two_stage``: the state also keeps a table of exact re-scores; ``prefix``: and one of
    every entry's prefix scores (index ``"scan"``).

    Raises:
        ValueError: the frame stroke has no length, a stroke lies far outside the canvas.
    """
    if not strokes:
        return _State()
    # every stroke's direction, from all of them (a stroke turned the same way keeps its tensor)
    oriented = in_chain_order([s.part for s in strokes], [s.points for s in strokes],
                              tuple(zip([s.points for s in old.strokes], old.oriented)))
    f = next((i for i, s in enumerate(strokes) if s.part == 0), 0)  # the trunk if drawn, else the first stroke
    frame = frame_for(db, oriented[f], strokes[f].part)
    same = frame == old.frame and old.grid is not None  # (a released session has no grid)
    grid = old.grid if same else ScaleGrid.build(frame[1], db.entry_trunk_px, db.frame.radius_px)
    # strokes are described in chain order, so a sketch drawn backwards gives the same numbers
    # (not merely the same up to rounding: near-ties then rank alike); a stroke turned round
    # since the last change is described anew and the scores start afresh
    queries = tuple(
        old.queries[i] if same and i < len(old.strokes) and old.oriented[i] is o
        else StrokeQuery.describe(o, db.descriptor, frame[0], grid.radii, canvas_px)
        for i, o in enumerate(oriented))
    # each query projected on its part's first stage once (kept while the query and its part are)
    compact = tuple(
        old.compact[i] if i < len(old.compact) and old.queries[i] is q and old.strokes[i].part == s.part
        else StrokeQuery(db.first_stage.query(s.part, q.desc), q.qq)
        for i, (s, q) in enumerate(zip(strokes, queries))) if two_stage else ()
    appended = (same and len(strokes) == len(old.strokes) + 1
                and all(a is b for a, b in zip(old.oriented, oriented)))
    if appended:
        return _State(strokes, oriented, frame, grid, queries, old.table, old.exact, old.prefix, compact)
    return _State(strokes, oriented, frame, grid, queries, ScoreTable(db.num_entries),
                  ScoreTable(db.num_entries) if two_stage else None, PrefixTable(db.num_entries) if prefix else None,
                  compact)


def _ranker(session: RetrievalSession, st: _State) -> Ranker | Rescorer:
    """What ranks ``session``'s state ``st`` (strokes drawn), by its backend: the scan's tiers,
    LSH over the first stage, or one ranker over the full descriptors (exact, or LSH without a
    first stage). A two-stage ranking is re-scored exactly from the full descriptors, read with
    the file's row reader where the database has one (nothing mapped stays), else gathered from
    the mapping, whose pages are let go as they add up."""
    db, w = session.db, session.weights
    strokes = [(s.part, q) for s, q in zip(st.strokes, st.queries)]
    survivors = max(session.survivors, session.top_k)
    compact = [(s.part, q) for s, q in zip(st.strokes, st.compact)]
    if session.index == "scan":
        first = PrefixCascade(db.first_stage, st.grid, strokes, compact, w, session._mask, session.prefix_dims,
                              session.candidates, survivors, st.prefix, st.table)
    elif session.two_stage:
        first = Ranker(db.first_stage.rows, st.grid, compact, w, session._mask, db.candidate_indexes, session.prune,
                       survivors, st.table, [q.desc for _, q in strokes])
    else:
        return Ranker(db.descriptors, st.grid, strokes, w, session._mask,
                      db.candidate_indexes if session.index == "lsh" else None, session.prune, session.top_k, st.table)
    exact = Ranker(db.descriptors, st.grid, strokes, w, None, None, False, session.top_k, st.exact,
                   reader=db.row_reader)
    return Rescorer(first, exact, None if db.row_reader is not None else db.release_pages)


def _candidate(db: PoseDatabase, entry: int, score: float, scale: float, centre: tuple[float, float]) -> Candidate:
    """Database entry ``entry`` as a retrieved :class:`~sketchfit.formats.records.Candidate`."""
    p = int(db.entry_pose[entry])
    return Candidate(entry=entry, pose_id=p, clip=db.clip_names[int(db.pose_clip[p])], frame=int(db.pose_frame[p]),
                     mirrored=bool(db.pose_mirrored[p]), yaw_deg=float(db.entry_yaw[entry]),
                     pitch_deg=float(db.entry_pitch[entry]), score=score, scale=scale, centre=centre)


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
            part index puts in a bucket with it (needs a database built with LSH); ``"scan"``
            scans every entry's coarse first stage and re-scores the best (needs a first stage:
            :mod:`~sketchfit.retrieval.cascade`); ``"auto"``: the scan when the database has a
            first stage, else LSH when it has that.
        order: ``"fixed"`` (stroke k is part k) or ``"free"`` (any order, parts inferred).
        prune: skip the entries whose score bound cannot reach the best ``top_k`` (the
            same results). Default (None): on for LSH, off for exact, where the bounds of
            entries skipped loosen with every stroke until a full scan of an older part
            is due: about as slow as scanning the new part (measured at 100k entries).
        survivors: LSH on a database with a first stage
            (:class:`~sketchfit.database.compact.FirstStage`): the LSH candidates are ranked
            by the compact rows, and the best ``survivors`` re-scored exactly from the full
            descriptors (:class:`~sketchfit.retrieval.prune.Rescorer`; default
            :data:`LSH_SURVIVORS`); 0 ranks with the full descriptors alone, as without a first
            stage. Index ``"scan"``: the exact tier (default by the database's size:
            :func:`~sketchfit.retrieval.cascade.cutoffs`).
        candidates, prefix_dims: index ``"scan"`` (:mod:`~sketchfit.retrieval.cascade`): every
            entry's first ``prefix_dims`` first-stage coefficients are scanned, and the best
            ``candidates`` (default by size, as ``survivors``) scored on the whole first stage
            before the ``survivors`` are re-scored.
    """

    db: PoseDatabase
    weights: tuple[float, ...] = UNIFORM_WEIGHTS
    category: str | None = None
    top_k: int = 20
    canvas_px: float = float(DEFAULT_CANVAS_PX)
    index: str = "auto"
    order: str = "fixed"
    prune: bool | None = None
    survivors: int | None = None
    candidates: int | None = None
    prefix_dims: int = PREFIX_DIMS
    _state: _State = field(default_factory=_State, init=False, repr=False)
    _ranker: Ranker | Rescorer | None = field(default=None, init=False, repr=False)
    _mask: torch.Tensor | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        _check_settings(self.weights, self.top_k, self.order)
        for name, low in (("survivors", 0), ("candidates", 1), ("prefix_dims", 1)):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < low):
                raise ValueError(f"{name} must be a whole number >= {low}, got {v!r}")
        self._mask = self.db.category_mask(self.category)
        self.index, self.prune = _backend(self.db, self.index, self.prune)
        scaled = cutoffs(self.db.num_entries)
        if self.candidates is None:
            self.candidates = scaled[0]
        if self.survivors is None:
            self.survivors = scaled[1] if self.index == "scan" else LSH_SURVIVORS

    # -------------------------------------------------------------- read-only views

    @property
    def strokes(self) -> tuple[Stroke, ...]:
        """Every stroke drawn, in drawing order."""
        return self._state.strokes

    @property
    def queries(self) -> tuple[StrokeQuery, ...]:
        """Each stroke's descriptors at the grid radii (aligned with :attr:`strokes`)."""
        return self._live().queries

    @property
    def grid(self) -> ScaleGrid | None:
        """The scale grid of the current frame (None before the first stroke)."""
        return self._live().grid

    @property
    def centre(self) -> tuple[float, float] | None:
        """The sketch's centre (its pelvis) on the canvas (None before the first stroke)."""
        return self._state.frame[0] if self._state.frame else None

    @property
    def pool(self) -> torch.Tensor | None:
        """LSH: ``(P,)`` bool, the entries some stroke's buckets gave (None before a query)."""
        self._ranked()
        return self._state.table.pool

    @property
    def num_strokes(self) -> int:
        return len(self._state.strokes)

    @property
    def parts(self) -> list[str]:
        """The part of each stroke drawn (inferred ones included), in drawing order."""
        return [sk.PART_NAMES[s.part] for s in self._state.strokes]

    def drawn_strokes(self) -> list[tuple[str, torch.Tensor]]:
        """``(part, (N, 2) points)`` of every stroke drawn, in drawing order (inferred parts
        included), each stroke's points in its chain's order: a stroke drawn from its other end
        comes back turned round (:mod:`~sketchfit.retrieval.orient`)."""
        return [(sk.PART_NAMES[s.part], o) for s, o in zip(self._state.strokes, self._state.oriented)]

    def remaining_parts(self) -> list[str]:
        drawn = {s.part for s in self._state.strokes}
        return [n for k, n in enumerate(sk.PART_NAMES) if k not in drawn]

    def next_part(self) -> str | None:
        """The part the next stroke must be (fixed order); None when all are drawn or in free order."""
        if self.order == "free" or self.num_strokes >= sk.NUM_PARTS:
            return None
        return sk.PART_NAMES[self.num_strokes]

    def entry_scale(self, entry: int) -> float:
        """Sketch pixels per database pixel at which ``entry`` is compared."""
        if self._live().grid is None:
            raise SketchfitError("no stroke drawn yet")
        return float(self._state.grid.implied[entry])

    def canvas_frame(self, entry: int) -> CanvasFrame:
        """Where entry ``entry`` sits on the canvas if the sketch is it: the sketch's centre,
        the entry's scale (its ARP radius on the canvas is the frame's ``radius_px``)."""
        return CanvasFrame(self.canvas_px, self.canvas_px, self.centre, self.entry_scale(entry), image=self.db.frame)

    # -------------------------------------------------------------- changes

    def _set_strokes(self, strokes: tuple[Stroke, ...]) -> None:
        """Move to a new stroke list (nothing changes should it raise); rankings are dropped."""
        self._state = _next_state(self.db, self.canvas_px, self._state, strokes, self.two_stage, self.index == "scan")
        self._ranker = _ranker(self, self._state) if self._state.strokes else None

    @property
    def two_stage(self) -> bool:
        """The session ranks with the database's first stage and re-scores exactly (index
        ``"scan"``, or LSH on a database with a first stage and ``survivors`` > 0)."""
        return self.index == "scan" or (self.index == "lsh" and self.db.first_stage is not None and self.survivors > 0)

    def _relabel(self) -> None:
        """Re-assign the inferred strokes' parts jointly (:func:`~sketchfit.retrieval.parts.assign_parts`
        over the top 20): fixes early guesses (a first stroke is judged by shape alone) once
        later strokes show where the body is."""
        for _ in range(2):
            strokes = self._state.strokes
            free = [i for i, s in enumerate(strokes) if s.inferred]
            if len(free) < 2:
                return
            named = {s.part for s in strokes if not s.inferred}
            parts = [k for k in range(sk.NUM_PARTS) if k not in named]
            labels = assign_parts([strokes[i].points for i in free], parts, placed_joints(self.db, self.top(20)))
            if labels == [strokes[i].part for i in free]:
                return
            new = list(strokes)
            for i, k in zip(free, labels):
                if new[i].part != k:
                    new[i] = Stroke(new[i].points, k, inferred=True)
            self._set_strokes(tuple(new))

    def add_stroke(self, points, part: str | None = None) -> list[Candidate]:
        """Add the next stroke (canvas pixels, ``(N, 2)``) and return the top entries.

        In fixed order ``part`` may be left out (it is the next part); in free order it is
        any part not drawn yet, or None to infer it (see :attr:`parts`).

        Raises:
            SketchfitError: more than 7 strokes, a part out of the fixed order, a part
                drawn twice, an unknown part.
            ValueError: fewer than 2 points, NaN/inf, points far outside the canvas.
        """
        k = self.num_strokes
        part_id = _stroke_part(self.order, k, part, self.remaining_parts())
        pts = _check_points(points, k, self.canvas_px)
        inferred = part_id is None
        if inferred:
            remaining = [sk.PART_NAMES.index(n) for n in self.remaining_parts()]
            part_id = infer_part(self.db, pts, remaining, (lambda: self.top(20)) if k else None, k + 1)
        self._set_strokes(self._state.strokes + (Stroke(pts, part_id, inferred),))
        if inferred:
            self._relabel()
        return self.top()

    def add_sketch(self, sketch) -> list[Candidate]:
        """Add every stroke of a :class:`~sketchfit.formats.sketch.Sketch` (parts None: inferred)."""
        out: list[Candidate] = []
        for s in sketch.strokes:
            out = self.add_stroke(s.points, s.part)
        return out

    def undo(self) -> list[Candidate]:
        """Remove the last stroke; returns the new top entries (empty when no stroke is left)."""
        if not self._state.strokes:
            raise SketchfitError("nothing to undo")
        self._set_strokes(self._state.strokes[:-1])
        return self.top() if self._state.strokes else []

    def clear(self) -> None:
        self._set_strokes(())

    # -------------------------------------------------------------- results

    def release(self) -> None:
        """Let go of what the strokes' ranking holds (the scale grid, the descriptors at its
        radii, the score table: about 1.5 MiB for seven strokes on the default database),
        keeping the strokes, their parts and the frame; the next ranking (or grid, or
        queries) builds them again from the strokes, with the same result."""
        st = self._state
        self._state, self._ranker = _State(st.strokes, st.oriented, st.frame), None

    def _live(self) -> _State:
        """The state, rebuilt from its strokes after :meth:`release`."""
        if self._state.strokes and self._state.grid is None:
            self._set_strokes(self._state.strokes)
        return self._state

    def _ranked(self, k: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        self._live()
        if self._ranker is None:
            raise SketchfitError("no stroke drawn yet")
        return self._ranker.ranked(k)

    def top(self, k: int | None = None) -> list[Candidate]:
        """The best ``k`` entries (default ``top_k``), best first, within the category."""
        k = k or self.top_k
        rows, best = self._ranked(k)
        vals, idx = torch.topk(best, min(k, best.numel()))
        return [_candidate(self.db, e, float(v), self.entry_scale(e), self.centre)
                for v, e in zip(vals.tolist(), rows[idx].tolist())]

    def scores(self) -> torch.Tensor:
        """D after the strokes so far, ``(P,)``: every entry in exact mode; in LSH mode the
        entries any stroke's buckets gave (``-inf`` for the others)."""
        self._ranked()
        return self._ranker.scores()

    @property
    def num_scored(self) -> int:
        """How many entries the last query scored in full (the rest were pruned or not candidates)."""
        self._ranked()
        return self._ranker.num_scored

    @property
    def rows_scored(self) -> int:
        """How many (entry, part) dist2 values the last query computed."""
        self._ranked()
        return self._ranker.rows_scored


def warm_up(db: PoseDatabase, prefix_dims: int = PREFIX_DIMS) -> float:
    """Before serving strokes on ``db``: map a small file's rows in (its
    :attr:`~sketchfit.database.table.PoseDatabase.release_pages`' ``populate``), cut the scan's
    prefix rows (:func:`~sketchfit.retrieval.cascade.cut_prefixes`) and rank one made-up trunk
    stroke, so that the first user's strokes do not pay the one-time costs (at 1M entries the
    first stroke of a process took 155-209 ms, the next at most 78; at 100k a page first read
    in a stroke costs a fault). Returns the seconds taken."""
    t = time.perf_counter()
    populate = getattr(db.release_pages, "populate", None)
    if populate is not None:
        populate()
    cut_prefixes(db, prefix_dims)
    c = DEFAULT_CANVAS_PX / 2
    trunk = torch.tensor([[c, 0.3 * c], [c, 0.8 * c], [c, 1.2 * c]], dtype=torch.float64)
    RetrievalSession(db, prefix_dims=prefix_dims).add_stroke(trunk, sk.PART_NAMES[0])
    return time.perf_counter() - t
