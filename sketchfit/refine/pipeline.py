"""Refinement methods as sequences of stages, and :func:`refine`, which runs one.

A method is a tuple of stages (:mod:`sketchfit.refine.stage`): ``"pso"`` is
``(PSO(...),)``, ``"grad"`` is ``(Polish(...),)``, ``"pso+grad"`` is ``(PSO(...), Polish(...))``
and ``"none"`` is ``()`` (the top retrieved pose as it is). :class:`RefineConfig` holds
each stage's settings (its ``pso`` and ``polish`` sections, and ``stage_settings`` for the
other registered stages) and builds the methods by name (:mod:`sketchfit.refine.registry`:
a researcher's stage registered there runs through configs, the CLI and batch fits); a
tuple of stage objects may be passed instead of a name.

:func:`refine` scores the start pose (the top retrieved one), decides which angles are
free (the joints of parts that already match well are frozen), then runs the stages in
order: each maximises the same fitness (:class:`~sketchfit.refine.objective.Fitness`: the
ARP score less the weighted 2D evidence), starts from the best pose so far (and the
sketch's own scale and shift found so far), sees the same retrieved poses, gets an equal
share of the wall-clock budget left, and draws its randomness from one generator seeded by
``RefineConfig.seed`` on the seeds' device. A stage's pose replaces the best only when its
fitness is higher; the result reports the ARP score (dist2) of the chosen pose.

Glossary: S seed poses, J = 16 joints.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import torch

from ..core import skeleton as sk
from ..core.pose import pose_limits
from ..errors import SketchfitError
from .depth import Alternative, depth_alternatives
from .objective import Fitness, SketchObjective, figure_placement, free_mask
from ..config import from_dict
from .polish import Polish
from .pso import PSO
from .registry import STAGES, method_name, method_stages
from .stage import Seeds, Stage
from .watch import FitWatch, Stopped, Watched

#: the share of a time budget kept for the depth alternatives when they are asked for
ALTERNATIVES_SHARE = 0.2



@dataclass(frozen=True)
class RefineConfig:
    """Settings of refinement (a config file's ``refine:`` section).

    Attributes:
        pso: the particle swarm stage's settings (:class:`~sketchfit.refine.pso.PSO`).
        polish: the gradient stage's settings (:class:`~sketchfit.refine.polish.Polish`).
        freeze_threshold: a drawn part whose start pose matches at least this well
            (dist2) has its joints held fixed (None: nothing frozen).
        evidence_weight: the weight of the 2D evidence term in what every stage maximises
            and the stages' poses are chosen by (:class:`~sketchfit.refine.objective.Fitness`;
            0: the ARP score alone, the paper's objective). 30 measured best (with
            ``direction_share`` 0.5) of 0, 3, 8, 20, 30, 40 and 50 on held-out sketches
            (``scripts/eval_fidelity.py``, a development seed).
        direction_share: the share of that term that compares the projected bones'
            directions with the drawn bones' rather than the joints' places
            (:meth:`~sketchfit.refine.objective.SketchObjective.evidence`); 0.5 measured best of
            0, 0.3, 0.5 and 0.8 (2D 2.09 -> 2.01 %, 3D 17.6 -> 16.8 deg on 25 development sketches).
        prior_weight: the weight of the learned pose prior's negative log-likelihood (per
            feature) in the fitness (:class:`~sketchfit.refine.prior.PosePrior`, fitted to the
            database's poses; 0: no prior).
        seed: random seed; the same seed gives the same pose.
        stage_settings: the settings of other registered stages (:mod:`sketchfit.refine.registry`),
            by stage name: each a mapping of the stage class's fields (absent: its defaults).
    """

    pso: PSO = field(default_factory=PSO)
    polish: Polish = field(default_factory=Polish)
    freeze_threshold: float | None = 0.9
    evidence_weight: float = 30.0
    direction_share: float = 0.5
    prior_weight: float = 0.0
    seed: int = 0
    stage_settings: dict[str, dict] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.freeze_threshold is not None and not math.isfinite(self.freeze_threshold):
            raise ValueError(f"refine.freeze_threshold must be a finite number or null, got {self.freeze_threshold!r}")
        for name in ("evidence_weight", "prior_weight"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"refine.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.direction_share, (int, float)) and 0 <= self.direction_share <= 1):
            raise ValueError(f"refine.direction_share must be a number from 0 to 1, got {self.direction_share!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"refine.seed must be a whole number >= 0, got {self.seed!r}")
        if not isinstance(self.stage_settings, dict):
            raise ValueError(f"refine.stage_settings must be a mapping of stage names, got {self.stage_settings!r}")
        for name, values in self.stage_settings.items():
            if name not in STAGES or name in ("pso", "grad"):
                raise ValueError(f"refine.stage_settings.{name}: not a registered stage other than pso and grad "
                                 f"(their settings are refine.pso and refine.polish; stages: {', '.join(sorted(STAGES))})")
            self.stage(name)  # its settings are checked now, not at the first fit

    def stage(self, name: str) -> Stage:
        """The registered stage ``name`` with these settings."""
        if name == "pso":
            return self.pso
        if name == "grad":
            return self.polish
        values = self.stage_settings.get(name, {})
        if not isinstance(values, dict):
            raise ValueError(f"refine.stage_settings.{name} must be a mapping, got {values!r}")
        return from_dict(STAGES[name], values, f"refine.stage_settings.{name}")

    def stages(self, method: str | Sequence[str]) -> tuple[Stage, ...]:
        """The stages of a method: a name of :data:`~sketchfit.refine.registry.METHODS`, stage
        names joined by ``+``, or a list of stage names (:func:`~sketchfit.refine.registry.method_stages`)."""
        return tuple(self.stage(name) for name in method_stages(method))


class Hold(NamedTuple):
    """What a refinement keeps as it is (the UI's locked joints).

    Attributes:
        pose: ``(16, 3)`` the pose whose angles are kept; mask: ``(16, 3)`` bool, which angles.
        placement: ``(3,)`` the sketch's own scale and shift to keep (no stage fits it), or
            None (the stages fit it as usual).
    """

    pose: torch.Tensor
    mask: torch.Tensor
    placement: torch.Tensor | None = None

    def applied(self, seeds: torch.Tensor, stages: tuple[Stage, ...]) -> tuple[torch.Tensor, tuple[Stage, ...]]:
        """The seeds with the held angles set, and the stages, none fitting the placement when
        it is held (the figure stays where it is)."""
        seeds = torch.where(self.mask.to(torch.bool), self.pose.to(seeds), seeds)
        if self.placement is not None:
            stages = tuple(dataclasses.replace(st, placement=False) if fits_placement(st) else st for st in stages)
        return seeds, stages


@dataclass(frozen=True, eq=False)
class RefineResult:
    """A refined pose and how it was found.

    Attributes:
        method: the method's name (its stages' names joined by ``+``, ``"none"`` for none).
        pose: ``(16, 3)`` Euler angles (root in the camera frame).
        joints_camera: ``(16, 3)`` metres, pelvis at 0; joints_canvas: ``(16, 2)`` pixels (the
            pose at the skeleton's bone lengths, placed by the figure's own scale and shift).
        score: the objective at the placement (weighted mean dist2 of the drawn parts, 1 = perfect);
            start_score: the top retrieval's; part_scores: per part, NaN if not drawn.
        history: the best fitness so far (the score less the weighted 2D evidence, see
            ``RefineConfig.evidence_weight``): the start, then after each iteration / step.
        evaluations, nan_evaluations: poses scored, of which NaN.
        seconds: wall-clock time of :func:`refine`.
        frozen: the movable joints held fixed.
        alternatives: depth alternatives (:func:`~sketchfit.refine.depth.depth_alternatives`,
            the fitted pose first) when asked for.
        placement: ``(3,)`` the sketch's own ``(log scale, dx, dy)`` the pose is scored and
            placed at, or ``(3 + 16,)`` with the drawing's bone lengths the gradient polish
            fitted (:meth:`~sketchfit.refine.objective.SketchObjective.pixels`;
            :func:`~sketchfit.refine.objective.figure_placement` places the pose itself), or None.
        stopped: the refinement was stopped (:meth:`~sketchfit.refine.watch.FitWatch.stop`)
            and this is the best pose it had seen (no depth alternatives then).
    """

    method: str
    pose: torch.Tensor
    joints_camera: torch.Tensor
    joints_canvas: torch.Tensor
    score: float
    start_score: float
    part_scores: tuple[float, ...]
    history: tuple[float, ...]
    evaluations: int
    nan_evaluations: int
    seconds: float
    frozen: tuple[str, ...]
    alternatives: tuple[Alternative, ...] = ()
    placement: torch.Tensor | None = None
    stopped: bool = False


def refine(objective: SketchObjective, seeds: torch.Tensor, method: str | Sequence[Stage] = "pso+grad",
           cfg: RefineConfig = RefineConfig(), *, time_budget_s: float | None = None,
           alternatives: int = 0, watch: FitWatch | None = None, hold: Hold | None = None,
           prior=None) -> RefineResult:
    """Refine the top retrieved pose to fit a sketch (see the module docstring).

    Args:
        objective: the sketch's objective.
        seeds: ``(S, 16, 3)`` retrieved poses, best first (the paper's p'_0 and the
            candidates kept after each stroke).
        method: a method's name (:func:`~sketchfit.refine.registry.method_stages`), or a
            sequence of stages.
        cfg: the stages' settings, the freezing threshold and the seed.
        time_budget_s: wall-clock budget of everything here, the depth alternatives
            included (they get :data:`ALTERNATIVES_SHARE` of it; the stages share the rest
            equally); each stage's own counts still cap its work.
        alternatives: also return up to this many depth alternatives.
        watch: sees the best pose as the stages run and may stop them
            (:mod:`sketchfit.refine.watch`); a stopped refinement returns the best pose seen.
        hold: angles held at a pose's values in every seed and stage (the UI's locked
            joints), whatever the freezing threshold says, and maybe the placement (:class:`Hold`).
        prior: the learned pose prior (:class:`~sketchfit.refine.prior.PosePrior`) the fitness
            uses with ``cfg.prior_weight`` (None: none).
    """
    t0 = time.perf_counter()
    stages = cfg.stages(method) if isinstance(method, str) else tuple(method)
    name = method_name(method) if isinstance(method, str) else "+".join(s.name for s in stages) or "none"
    if seeds.dim() == 3 and seeds.shape[0] == 0:
        raise SketchfitError("no retrieved candidates to start from")
    if hold is not None:
        seeds, stages = hold.applied(seeds, stages)
    start = Seeds.of(seeds)
    fitness = Fitness(objective, cfg.evidence_weight, cfg.direction_share, prior, cfg.prior_weight)
    with torch.no_grad():
        start_score = float(objective(seeds[:1])[0])
        best = float(fitness(seeds[:1])[0])  # the score itself when the fitness adds no term
    if watch is not None:  # the start pose is the first best; a stop asked for already ends the first stage
        watch.start()
        watch.describe = lambda p, pl: (objective.pixels(p[None], figure_placement(pl))[0].numpy(),
                                        float(objective(p[None], pl)[0]))
        watch.seen(seeds[:1], None, torch.tensor([best], dtype=seeds.dtype))
        fitness = Watched(fitness, watch)
    free = free_mask(objective, seeds[0], cfg.freeze_threshold)
    if hold is not None:
        free = free & ~hold.mask.to(torch.bool)
    generator = torch.Generator(device=seeds.device).manual_seed(int(cfg.seed))
    pose, history, evals, nan = seeds[0], [best], 1, 0
    placement = None if hold is None or hold.placement is None else hold.placement.to(seeds)
    hypotheses, stopped = [], False
    # the budget bounds everything: the stages share what the depth alternatives leave them
    stage_budget = None if time_budget_s is None else time_budget_s * (1.0 - ALTERNATIVES_SHARE * (alternatives > 0))
    for i, stage in enumerate(stages):
        budget = None
        if stage_budget is not None:  # an equal share of what is left
            budget = max(0.0, (stage_budget - (time.perf_counter() - t0)) / (len(stages) - i))
        try:
            r = stage(fitness, start.starting_at(pose, placement), free, generator, budget)
        except Stopped:  # keep the best pose any stage has scored
            b = watch.best
            if b is not None and b.fitness > best:
                pose, best, placement = b.pose, b.fitness, b.placement
            stopped = True
            break
        hypotheses += [(p, pl) for p, _, pl in r.runners_up]
        if r.score > best:
            pose, best, placement = r.pose, r.score, r.placement
        history += list(r.history)
        evals += r.evaluations
        nan += r.nan_evaluations
    score, per_part, joints, canvas = _described(objective, pose, placement)
    frozen = _frozen(free)
    alts_budget = None if time_budget_s is None else max(0.0, time_budget_s - (time.perf_counter() - t0))
    alts = tuple(depth_alternatives(objective, pose, alternatives, placement=placement, budget_s=alts_budget,
                                    others=hypotheses)) if alternatives > 0 and not stopped else ()
    if watch is not None:
        evals = max(evals, watch.evaluations)
    return RefineResult(name, pose.detach(), joints, canvas, score, start_score, per_part, tuple(history),
                        evals, nan, time.perf_counter() - t0, frozen, alts, placement, stopped)


def fits_placement(stage) -> bool:
    """Whether a stage fits the sketch's own placement: by convention, a stage dataclass with a
    boolean ``placement`` field set (as :class:`~sketchfit.refine.polish.Polish`); a hold of the
    placement turns it off."""
    return (dataclasses.is_dataclass(stage) and any(f.name == "placement" for f in dataclasses.fields(stage))
            and getattr(stage, "placement") is True)


def _frozen(free: torch.Tensor) -> tuple[str, ...]:
    """The joints that could move (a range on some axis) but were held fixed: no angle free."""
    lo, hi = pose_limits(torch.float64, free.device)
    movable = (hi > lo).any(-1)
    return tuple(sk.JOINT_NAMES[j] for j in range(sk.NUM_JOINTS) if movable[j] and not free[j].any())


@torch.no_grad()
def _described(objective: SketchObjective, pose: torch.Tensor, placement: torch.Tensor | None
               ) -> tuple[float, tuple[float, ...], torch.Tensor, torch.Tensor]:
    """A refined pose's score, per-part scores (NaN where not drawn), camera-frame joints and
    canvas joints (at the skeleton's bone lengths, placed by the figure's own scale and shift)."""
    parts = objective.part_scores(pose[None], placement)[0]
    per_part = [math.nan] * sk.NUM_PARTS
    for k, v in zip(objective.parts, parts.tolist()):
        per_part[k] = v
    canvas = objective.pixels(pose[None], figure_placement(placement))[0]
    return float(parts @ objective.w), tuple(per_part), objective.joints(pose[None])[0], canvas
