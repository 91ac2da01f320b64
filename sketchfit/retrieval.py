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
the canvas at any reasonable size.

Glossary: P entries, S scales, D descriptor length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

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

    def to_dict(self) -> dict:
        return {"pose_id": self.pose_id, "entry": self.entry, "clip": self.clip, "frame": self.frame,
                "mirrored": self.mirrored, "view": {"yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg},
                "score": self.score, "scale": self.scale}


def entry_pixels(db: PoseDatabase, entry: int) -> torch.Tensor:
    """Entry ``entry``'s 2D joints in the database's 480 px frame, ``(16, 2)`` float64."""
    p = int(db.entry_pose[entry])
    v = ViewSet((float(db.entry_yaw[entry]),), (float(db.entry_pitch[entry]),))
    return stick_pixels(db.joints[p:p + 1].double(), v, db.frame, heading=False)[0, 0]


def stroke_length(points: torch.Tensor) -> float:
    return float((points[1:] - points[:-1]).norm(dim=-1).sum())


@dataclass
class RetrievalSession:
    """Incremental partial-matching retrieval over a database.

    Args:
        db: the database.
        weights: the 7 part weights w (default equal, summing to 1).
        category: restrict results to one category (None / "any": all).
        top_k: results per query.
        canvas_px: canvas size (strokes far outside it are errors).
        index: ``"exact"`` scores every entry; ``"lsh"`` only the entries that share an
            LSH bucket with some drawn stroke (per part, at the entries' radii), which
            needs a database built with LSH; ``"auto"``: LSH when the database has it.
    """

    db: PoseDatabase
    weights: tuple[float, ...] = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    category: str | None = None
    top_k: int = 20
    canvas_px: float = 720.0
    index: str = "auto"
    _strokes: list[torch.Tensor] = field(default_factory=list, init=False)
    _terms: list[torch.Tensor] = field(default_factory=list, init=False)  # per stroke (P,)
    _centre: tuple[float, float] | None = field(default=None, init=False)
    _bin: torch.Tensor | None = field(default=None, init=False)  # (P,) scale bin of each entry
    _radii: torch.Tensor | None = field(default=None, init=False)  # (G,) ARP radius of each bin, canvas px
    _mask: torch.Tensor | None = field(default=None, init=False)
    _order: torch.Tensor | None = field(default=None, init=False)
    _bounds: list[int] | None = field(default=None, init=False)
    _queries: list[torch.Tensor] = field(default_factory=list, init=False)  # per stroke (G, D)
    _cand: torch.Tensor | None = field(default=None, init=False)  # LSH mode: entries scored

    def __post_init__(self) -> None:
        if len(self.weights) != sk.NUM_PARTS:
            raise ValueError(f"need {sk.NUM_PARTS} part weights, got {len(self.weights)}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be at least 1, got {self.top_k}")
        self._mask = self.db.category_mask(self.category)
        if self.index == "auto":
            self.index = "lsh" if self.db.lsh is not None else "exact"
        if self.index not in ("exact", "lsh"):
            raise ValueError(f"index must be 'exact', 'lsh' or 'auto', got {self.index!r}")
        if self.index == "lsh" and self.db.lsh is None:
            raise SketchfitError("this database has no LSH index; rebuild it with lsh enabled or use index='exact'")

    # -------------------------------------------------------------- strokes

    @property
    def num_strokes(self) -> int:
        return len(self._strokes)

    def next_part(self) -> str | None:
        return sk.PART_NAMES[len(self._strokes)] if len(self._strokes) < sk.NUM_PARTS else None

    def entry_scale(self, entry: int) -> float:
        """Sketch pixels per database pixel at which ``entry`` is compared."""
        if self._bin is None:
            raise SketchfitError("no stroke drawn yet")
        return float(self._radii[self._bin[entry]]) / self.db.frame.radius_px

    def entry_frame(self, entry: int) -> tuple[tuple[float, float], float]:
        """``((cx, cy), R)``: where entry ``entry`` sits on the canvas if the sketch is it."""
        return self._centre, self.entry_scale(entry) * self.db.frame.radius_px

    def _set_frame(self, trunk: torch.Tensor) -> None:
        length = stroke_length(trunk)
        if length <= 1e-6:
            raise ValueError("the trunk stroke has no length")
        self._centre = (float(trunk[-1, 0]), float(trunk[-1, 1]))  # the trunk ends at the pelvis
        lo, hi = SCALE_RANGE
        implied = (length / self.db.entry_trunk_px.clamp_min(1e-3)).clamp(lo, hi)  # (P,)
        step = math.log(SCALE_GRID_STEP)
        bins = torch.round(torch.log(implied / lo) / step).long()
        used, inverse, counts = torch.unique(bins, return_inverse=True, return_counts=True)
        self._bin = inverse
        self._radii = lo * torch.exp(used.double() * step) * self.db.frame.radius_px
        # entries grouped by bin, so that each is scored against its own radius only
        self._order = torch.argsort(inverse, stable=True)
        self._bounds = torch.cat([torch.zeros(1, dtype=torch.long), counts.cumsum(0)]).tolist()

    def add_stroke(self, points, part: str | None = None) -> list[Candidate]:
        """Add the next stroke (canvas pixels, ``(N, 2)``) and return the top entries.

        Raises:
            SketchfitError: more than 7 strokes, or a part out of the fixed order.
            ValueError: fewer than 2 points, NaN/inf, points far outside the canvas.
        """
        k = len(self._strokes)
        if k >= sk.NUM_PARTS:
            raise SketchfitError(f"all {sk.NUM_PARTS} strokes are drawn already")
        if part is not None and part != sk.PART_NAMES[k]:
            raise SketchfitError(f"stroke {k + 1} must be {sk.PART_NAMES[k]!r} (the fixed order is "
                                 f"{', '.join(sk.PART_NAMES)}), got {part!r}")
        pts = torch.as_tensor(points, dtype=torch.float64)
        if pts.dim() != 2 or pts.shape[-1] != 2 or pts.shape[0] < 2:
            raise ValueError(f"stroke {k + 1}: points must be (N >= 2, 2), got {tuple(pts.shape)}")
        if not torch.isfinite(pts).all():
            raise ValueError(f"stroke {k + 1}: points hold NaN or infinite coordinates")
        if k == 0:
            self._set_frame(pts)
        q = normalize(arp_from_polylines([pts], self.db.arp, self._centre, self._radii,
                                         canvas_px=self.canvas_px)).float()  # (G, D)
        self._strokes.append(pts)
        self._queries.append(q)
        if self.index == "lsh":
            # query g stands for the entries compared at radius g: keep those only
            found = torch.cat([c[self._bin[c] == g] for g, c in enumerate(self.db.lsh[k].candidates(q))])
            prev = self._cand if self._cand is not None else found[:0]
            self._cand = torch.unique(torch.cat([prev, found]))
            return self.top()
        part_db = self.db.descriptors[:, k]  # (P, D) float16
        term = torch.empty(self.db.num_entries)
        for g in range(q.shape[0]):
            rows = self._order[self._bounds[g]:self._bounds[g + 1]]
            term[rows] = part_db.index_select(0, rows).float() @ q[g]
        self._terms.append(term * self.weights[k])
        return self.top()

    def undo(self) -> list[Candidate]:
        """Remove the last stroke; returns the new top entries (empty when no stroke is left)."""
        if not self._strokes:
            raise SketchfitError("nothing to undo")
        self._strokes.pop()
        self._queries.pop()
        if self._terms:
            self._terms.pop()
        if not self._strokes:
            self.clear()
            return []
        return self.top()

    def clear(self) -> None:
        self._strokes.clear()
        self._terms.clear()
        self._queries.clear()
        self._centre = self._bin = self._radii = self._cand = None

    # -------------------------------------------------------------- results

    def scores(self) -> torch.Tensor:
        """D after the strokes so far, ``(P,)`` (LSH mode: -inf for entries not scored)."""
        if not self._strokes:
            raise SketchfitError("no stroke drawn yet")
        if self.index == "exact":
            return torch.stack(self._terms).sum(0)
        c = self._cand
        bins = self._bin[c]
        total = torch.zeros(c.shape[0])
        for k, q in enumerate(self._queries):
            rows = self.db.descriptors[c, k].float()  # (C, D)
            total += self.weights[k] * (rows * q.index_select(0, bins)).sum(1)
        out = torch.full((self.db.num_entries,), -math.inf)
        out[c] = total
        return out

    @property
    def num_scored(self) -> int:
        """How many entries the last query scored."""
        return self.db.num_entries if self.index == "exact" else int(self._cand.numel())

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
                score=float(v), scale=self.entry_scale(e)))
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
