"""The one sketch -> result path: :class:`Fitter`. ``sketchfit fit``, the UI and the evaluation
scripts all run it.

:meth:`Fitter.fit` feeds the sketch's strokes, in their order, to an exact
:class:`~sketchfit.retrieval.RetrievalSession` (a whole free-hand sketch is first labelled by
how its strokes join, :meth:`Fitter.free_hand`; other free-order sketches get their unknown
parts inferred stroke by stroke), re-ranks the descriptor's best entries by how well their placed bones follow the
strokes (:mod:`sketchfit.retrieval.rerank`: the final candidates), then refines
(:func:`refine_candidates`) seeded with the final candidates followed by the top lists
after the earlier strokes (the paper's candidates kept after each stroke), and returns a
:class:`~sketchfit.formats.records.FitResult`.

:func:`refine_candidates` is the step from retrieved candidates to a refined pose: the
objective in the frame of the top candidate (:func:`objective_for`), the candidates as
poses (:func:`~sketchfit.database.poses.entry_poses`), then
:func:`~sketchfit.refine.pipeline.refine`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..config import to_dict
from ..core import skeleton as sk
from ..core.pose import local_rotvecs
from ..database.poses import entry_poses
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.records import Candidate, DepthAlternative, FitFrame, FitResult, PoseRecord
from ..formats.sketch import Sketch, Stroke
from ..plugins import load_plugins
from ..refine.objective import EQUAL_WEIGHTS, Fitness, SketchObjective, figure_placement
from ..refine.pipeline import Hold, RefineConfig, RefineResult, refine
from ..refine.depth import LIMBS, mirror_twin
from ..refine.polish import warm_up
from ..refine.prior import pose_prior
from ..refine.registry import method_name, method_stages
from ..refine.watch import FitWatch
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from ..retrieval import RerankConfig, RetrievalSession, rerank, seed_candidates
from ..retrieval.labels import label_strokes, mirror_choices
from ..retrieval.orient import orient
from ..retrieval.record import Retrieval


def stroke_parts(strokes) -> tuple[dict[int, torch.Tensor], tuple[int, int] | None]:
    """A sketch's strokes by part: ``({part index: (N, 2) float64 points}, canvas (w, h) or None)``,
    each stroke's points in its chain's order whichever end it was drawn from
    (:func:`~sketchfit.retrieval.orient.orient`).

    Args:
        strokes: a :class:`~sketchfit.formats.sketch.Sketch` (every part known), or
            ``{part name or index: (N, 2) points}``.
    """
    canvas = None
    if isinstance(strokes, Sketch):
        if any(s.part is None for s in strokes.strokes):
            raise SketchfitError("the sketch has strokes without a part; infer them first (free-order session)")
        canvas = (strokes.canvas_width, strokes.canvas_height)
        strokes = {s.part: s.points for s in strokes.strokes}
    parts = {}
    for name, pts in strokes.items():
        k = sk.PART_NAMES.index(name) if isinstance(name, str) else int(name)
        parts[k] = (pts.detach().double().clone() if torch.is_tensor(pts)
                    else torch.from_numpy(np.array(pts, dtype=np.float64)))
    return orient(parts), canvas


def objective_for(db: PoseDatabase, strokes, candidate: Candidate, weights=None,
                  canvas: tuple[int, int] | None = None) -> SketchObjective:
    """The objective of a sketch in the frame of a retrieved candidate: the sketch's pelvis at
    the candidate's centre, the database's image frame at the candidate's scale.

    Args:
        strokes: see :func:`stroke_parts`.
        canvas: the canvas ``(width, height)`` (default: the sketch's, else the default canvas).
    """
    parts, sketch_canvas = stroke_parts(strokes)
    w, h = canvas or sketch_canvas or (DEFAULT_CANVAS_PX, DEFAULT_CANVAS_PX)
    return _objective_at(db, parts, (w, h), tuple(candidate.centre), candidate.scale, weights)


def _objective_at(db: PoseDatabase, parts, canvas_px, centre_px, scale: float, weights) -> SketchObjective:
    """The objective of strokes by part with the pelvis at ``centre_px`` and the database's
    image frame at ``scale`` on a ``canvas_px`` canvas."""
    frame = CanvasFrame(*canvas_px, centre_px, scale, image=db.frame)
    return SketchObjective(parts, frame, tuple(weights) if weights is not None else EQUAL_WEIGHTS, db.descriptor)


def objective_in_frame(db: PoseDatabase, strokes, frame: FitFrame, weights=None) -> SketchObjective:
    """The objective of a sketch in the frame a fit kept (:attr:`FitResult.frame`): the same
    numbers as the objective the fit was refined against, so that its poses and their
    placements carry over (dragging a joint of the fit, refitting with joints held).

    Args:
        strokes: see :func:`stroke_parts`.
    """
    if frame is None:
        raise SketchfitError("the fit has no frame (a result file written before frames were kept)")
    return _objective_at(db, stroke_parts(strokes)[0], frame.canvas_px, frame.centre_px, frame.scale, weights)


def refine_candidates(db: PoseDatabase, strokes, candidates: list[Candidate], method="pso+grad",
                      cfg: RefineConfig = RefineConfig(), *, time_budget_s: float | None = None, weights=None,
                      alternatives: int = 0, canvas: tuple[int, int] | None = None,
                      watch: FitWatch | None = None,
                      hold: Hold | None = None) -> tuple[RefineResult, SketchObjective]:
    """Refine the top retrieved pose to fit a sketch (see the module docstring).

    Args:
        strokes: the sketch (see :func:`stroke_parts`).
        candidates: retrieved entries, best first (each entry once is used).
        method: a method's name (:func:`~sketchfit.refine.registry.method_stages`) or a sequence of stages.
        time_budget_s: wall-clock budget, the setup here included.
        watch, hold: see :func:`~sketchfit.refine.pipeline.refine`.

    Returns:
        the result and the objective it was refined against (its frame places the poses).
    """
    t0 = time.perf_counter()
    if isinstance(method, str):
        method_stages(method)  # an unknown name is an error before any work
    if not candidates:
        raise SketchfitError("no retrieved candidates to start from")
    obj = objective_for(db, strokes, candidates[0], weights, canvas)
    budget = None if time_budget_s is None else time_budget_s - (time.perf_counter() - t0)
    return _refine(db, obj, candidates, method, cfg, budget, alternatives, watch, hold), obj


def _refine(db: PoseDatabase, obj: SketchObjective, candidates, method, cfg: RefineConfig, budget_s: float | None,
            alternatives: int, watch: FitWatch | None, hold: Hold | None) -> RefineResult:
    """Refine ``candidates`` (as seeds, each entry once) against ``obj``; ``budget_s`` counts
    from this call (its own setup included)."""
    t0 = time.perf_counter()
    seeds = entry_poses(db, [c.entry for c in seed_candidates([candidates])])
    prior = pose_prior(db) if cfg.prior_weight > 0 else None
    budget = None if budget_s is None else budget_s - (time.perf_counter() - t0)
    return refine(obj, seeds, method, cfg, time_budget_s=budget, alternatives=alternatives, watch=watch,
                  hold=hold, prior=prior)


def pose_record(objective: SketchObjective, pose: torch.Tensor, placement: torch.Tensor | None = None) -> PoseRecord:
    """A pose ``(16, 3)`` as a record: its joints in the camera frame and on the objective's canvas
    (at the sketch's own ``placement``, when refinement found one)."""
    with torch.no_grad():
        joints = objective.joints(pose[None])[0]
        canvas = objective.pixels(pose[None], figure_placement(placement))[0]
    at = (0.0, 0.0, 0.0) if placement is None else tuple(float(v) for v in placement.reshape(-1)[:3])
    return PoseRecord(joints.numpy(), canvas.numpy(), local_rotvecs(pose), pose.detach().numpy(), at)


@dataclass(frozen=True)
class FitSettings:
    """How sketches are fitted (the non-file part of a fitting config).

    Attributes:
        method: ``none``, ``pso``, ``grad``, ``pso+grad``, another registered method, stage
            names joined by ``+`` or a list of them (:mod:`sketchfit.refine.registry`); kept as
            one string (a list becomes its names joined by ``+``).
        seed: random seed of the refinement (same seed, same poses; overrides ``refine.seed``).
        top_k: candidates kept per stroke (and written to the result).
        time_budget_s: wall-clock budget of the whole fit of a sketch, retrieval and depth
            alternatives included (None: the iteration counts of ``refine`` decide).
        alternatives: depth alternatives written to the result (0: none).
        refine: the refinement settings.
        rerank: the geometric re-ranking of the descriptor's best ``rerank.pool`` entries
            (:mod:`sketchfit.retrieval.rerank`) that orders the final candidates and the
            seeds; None keeps the descriptor's order (the paper's).
        plugins: modules imported first (in every worker too): they register stages
            (:func:`~sketchfit.refine.registry.register_stage`) the method may name.
    """

    method: str | tuple[str, ...] = "pso+grad"
    seed: int = 0
    top_k: int = 20
    time_budget_s: float | None = None
    alternatives: int = 0
    refine: RefineConfig = field(default_factory=RefineConfig)
    rerank: RerankConfig | None = field(default_factory=RerankConfig)
    plugins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.plugins, tuple) or not all(isinstance(m, str) for m in self.plugins):
            raise ValueError(f"plugins must be a list of module names, got {self.plugins!r}")
        load_plugins(self.plugins)  # they register stages before the method is read
        object.__setattr__(self, "method", method_name(self.method))  # one string: a name or stages joined by +
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a whole number >= 0, got {self.seed!r}")
        if self.top_k < 1:
            raise ValueError(f"top_k must be >= 1, got {self.top_k}")
        if self.time_budget_s is not None and not (math.isfinite(self.time_budget_s) and self.time_budget_s > 0):
            raise ValueError(f"time_budget_s must be positive, got {self.time_budget_s}")
        if self.alternatives < 0:
            raise ValueError(f"alternatives must be >= 0, got {self.alternatives}")

    def to_json(self) -> dict:
        """Every setting, nested as in a fitting config (a result file's ``settings``)."""
        return to_dict(self)


#: a free-hand fit's mirror twin flips every limb (and the trunk) front <-> back
EVERY_LIMB = tuple(name for name, *_ in LIMBS)


class Fitter:
    """Fits sketches against one database with one set of :class:`FitSettings`."""

    def __init__(self, db: PoseDatabase, settings: FitSettings = FitSettings()):
        load_plugins(settings.plugins)  # a worker process unpickles settings without importing them
        self.db, self.settings = db, settings
        if settings.method != "none":
            warm_up()  # torch's one-time costs, outside every fit's budget
        self.refine_config = dataclasses.replace(settings.refine, seed=settings.seed)
        if self.refine_config.prior_weight > 0 and settings.method != "none":
            pose_prior(db)  # fitted once per database, outside every fit's budget

    def session(self, sketch: Sketch) -> tuple[RetrievalSession, list[list[Candidate]]]:
        """The exact session fed the sketch's strokes, and its top list after each stroke (on a
        database with a first stage the scan, whose top lists hold exact scores too: an exact
        pass over a million entries takes 0.4 s a stroke; :mod:`~sketchfit.retrieval.cascade`).

        The whole sketch is known, so where its parts are, every stroke is turned into its
        chain's order from all of them first (:func:`~sketchfit.retrieval.orient.orient`): the
        top lists after the early strokes (seeds of the refinement) then do not depend on
        which end the pen started from either (a session alone reads a trunk head first
        until a shoulder or a leg is drawn)."""
        session = RetrievalSession(self.db, category=sketch.category, top_k=self.settings.top_k,
                                   canvas_px=float(max(sketch.canvas_width, sketch.canvas_height)),
                                   order="free" if sketch.free_order else "fixed",
                                   index="scan" if self.db.first_stage is not None else "exact")
        points = [torch.from_numpy(np.array(s.points, dtype=np.float64)) for s in sketch.strokes]
        if not sketch.free_order and all(s.part is not None for s in sketch.strokes):
            ids = [sk.PART_NAMES.index(s.part) for s in sketch.strokes]
            turned = orient(dict(zip(ids, points)))
            points = [turned[k] for k in ids]
        return session, [session.add_stroke(p, s.part) for s, p in zip(sketch.strokes, points)]

    def retrieve(self, sketch: Sketch) -> Retrieval:
        """The sketch's :class:`~sketchfit.retrieval.record.Retrieval`: its strokes fed to an
        exact session (:meth:`session`), the top list after each, and the final candidates:
        the session's best re-ranked by the strokes' geometry (or its last top list, without
        re-ranking)."""
        session, lists = self.session(sketch)
        strokes = stroke_parts(dict(session.drawn_strokes()))[0]
        s = self.settings
        final = lists[-1] if s.rerank is None else rerank(
            self.db, strokes, session.top(max(s.rerank.pool, s.top_k)), s.rerank)[:s.top_k]
        return Retrieval(strokes, (sketch.canvas_width, sketch.canvas_height), tuple(tuple(t) for t in lists),
                         tuple(final), tuple(session.parts))

    def objective(self, retrieval: Retrieval) -> SketchObjective:
        """The objective of a retrieved sketch, in its best final candidate's frame."""
        return SketchObjective.from_retrieval(retrieval, self.db.frame, self.db.descriptor)

    def free_hand(self, sketch: Sketch) -> list[Retrieval] | None:
        """A whole free-hand sketch (seven strokes in any order) labelled by how its strokes join
        (:func:`~sketchfit.retrieval.labels.label_strokes`), then retrieved as the fixed-order
        sketch of those parts: the retrieval of each labelling tried, the chosen first (its
        ``parts`` in the sketch's drawing order).

        Of the labelling and its mirror twin (every side swapped: the joins cannot tell a
        figure seen from the front from one seen from behind), the one whose best final
        candidate has the highest fitness (the refinement's: the ARP score less the weighted
        2D evidence, :class:`~sketchfit.refine.objective.Fitness`) is kept, the other's fit
        becomes the first depth alternative (:meth:`fit`); the half twins (only the legs' or
        only the arms' sides swapped) are not tried (:mod:`~sketchfit.retrieval.labels`);
        parts the sketch gives are kept as given (twins that contradict them are not tried).
        None when the sketch is not free order, not whole, or the joins contradict its given
        parts: the session infers the parts stroke by stroke then (:mod:`~sketchfit.retrieval.parts`)."""
        if not sketch.free_order or len(sketch.strokes) != sk.NUM_PARTS:
            return None
        points = [np.array(st.points, dtype=np.float64) for st in sketch.strokes]
        given = [None if st.part is None else sk.PART_NAMES.index(st.part) for st in sketch.strokes]
        labelling = label_strokes([torch.from_numpy(p) for p in points])
        choices = [c for c in mirror_choices(labelling.parts) if all(g is None or g == k for g, k in zip(given, c))]
        cfg = self.refine_config
        tried = []
        for parts in choices:
            order = sorted(range(sk.NUM_PARTS), key=lambda i: parts[i])
            fixed = Sketch(sketch.canvas_width, sketch.canvas_height,
                           tuple(Stroke(sk.PART_NAMES[parts[i]], points[i]) for i in order), sketch.category)
            r = dataclasses.replace(self.retrieve(fixed), parts=tuple(sk.PART_NAMES[k] for k in parts))
            fitness = Fitness(self.objective(r), cfg.evidence_weight, cfg.direction_share)
            with torch.no_grad():
                top = float(fitness(entry_poses(self.db, [r.top.entry]))[0])
            tried.append((top, r))
        tried.sort(key=lambda t: -t[0])  # stable: of equals, the joins' own labelling first
        return [t[1] for t in tried] or None

    def refine(self, objective: SketchObjective, retrieval: Retrieval, budget_s: float | None = None,
               alternatives: int = 0, watch: FitWatch | None = None, hold: Hold | None = None) -> RefineResult:
        """Refine the retrieval's seeds against ``objective`` with the settings' method."""
        return _refine(self.db, objective, list(retrieval.seeds), self.settings.method, self.refine_config,
                       budget_s, alternatives, watch, hold)

    def _alternatives(self, obj: SketchObjective, r: RefineResult, labelled: list[Retrieval] | None,
                      ) -> tuple[DepthAlternative, ...]:
        """The result's depth alternatives. A free-hand fit's first is the whole figure mirrored
        in depth, which the strokes' joins cannot tell apart (the same lines seen from behind,
        left and right swapped; flipped: every limb): without a time budget, the fit of the
        strokes labelled that way (its own retrieval and refinement); with one, the fitted
        pose mirrored (:func:`~sketchfit.refine.depth.mirror_twin`, its score the fit's by symmetry)."""
        s = self.settings
        out = [DepthAlternative(a.flipped, a.score, pose_record(obj, a.pose, a.placement if a.placement is not None
                                                                else r.placement))
               for a in r.alternatives[1:]]
        if labelled is None or s.alternatives == 0 or r.stopped:
            return tuple(out)
        other = labelled[1] if len(labelled) > 1 else None  # the chosen labelling's mirror twin
        if other is None or s.time_budget_s is not None:
            twin = DepthAlternative(EVERY_LIMB, r.score, pose_record(obj, mirror_twin(r.pose), r.placement))
        else:
            tobj = self.objective(other)
            tr = self.refine(tobj, other)
            twin = DepthAlternative(EVERY_LIMB, tr.score, pose_record(tobj, tr.pose, tr.placement))
        return tuple([twin] + out[:s.alternatives - 1])

    def fit(self, sketch: Sketch, source: str = "", watch: FitWatch | None = None,
            hold: Hold | None = None) -> FitResult:
        """Retrieve, build the objective, refine (see the module docstring).

        Args:
            watch: sees the best pose while the refinement runs and may stop it (a stopped
                fit returns the best pose so far, marked ``stopped``).
            hold: angles held fixed (see :func:`~sketchfit.refine.pipeline.refine`).
        """
        s = self.settings
        t0 = time.perf_counter()
        labelled = self.free_hand(sketch)
        retrieval = labelled[0] if labelled is not None else self.retrieve(sketch)
        t1 = time.perf_counter()
        objective = self.objective(retrieval)
        budget = None if s.time_budget_s is None else max(0.0, s.time_budget_s - (time.perf_counter() - t0))
        r = self.refine(objective, retrieval, budget, s.alternatives, watch, hold)
        t2 = time.perf_counter()
        return self.result(sketch, source, retrieval, objective, r, labelled, (t1 - t0, t2 - t1))

    def result(self, sketch: Sketch, source: str, retrieval: Retrieval, objective: SketchObjective,
               r: RefineResult, labelled: list[Retrieval] | None, times_s: tuple[float, float]) -> FitResult:
        """The result record of a refined retrieval (its pose placed on the sketch's canvas)."""
        s, f = self.settings, objective.frame
        return FitResult(
            sketch=source, candidates=retrieval.final, pose=pose_record(objective, r.pose, r.placement),
            score=r.score, method=s.method, retrieval_ms=1e3 * times_s[0], refinement_ms=1e3 * times_s[1],
            start_score=r.start_score,
            part_scores={sk.PART_NAMES[k]: v for k, v in enumerate(r.part_scores) if v == v},
            parts=retrieval.parts, seed=s.seed, evaluations=r.evaluations, frozen_joints=r.frozen,
            history=r.history, alternatives=self._alternatives(objective, r, labelled),
            database=str(self.db.info.get("path", "default")),
            retrieved=retrieval.lists[-1] if s.rerank is not None else (), stopped=r.stopped,
            settings=s.to_json(),
            frame=FitFrame((int(f.width_px), int(f.height_px)), f.centre_px, f.scale, f.px_per_m))
