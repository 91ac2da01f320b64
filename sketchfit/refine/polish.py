"""Gradient polish as a refinement stage: :class:`Polish`.

Adam on the angles of one pose through the differentiable objective (the refinement's
fitness: :class:`~sketchfit.refine.objective.Fitness`), projected onto the joint limits
after every step, and on the sketch's own scale and shift where the objective takes a
placement; with a prior pulling towards the nearest retrieved pose (the data) and an
optional 2D chamfer term. The best pose seen (by the objective) is returned, so it never
scores below its start.

Glossary: S seed poses, F free angles, J = 16 joints.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..core.pose import clamp_pose, pose_limits
from ..errors import SketchfitError
from .registry import register_stage
from .stage import Objective, Seeds, StageResult, check_count, check_nonneg, takes_placement


@functools.cache
def warm_up() -> None:
    """Pay torch's one-time costs of a gradient step before any time budget runs: the first
    ``torch.optim`` step of a process imports ``torch._dynamo`` (1.1 s on these machines),
    which a 0.5 s fit would otherwise spend inside its budget. Once per process;
    :class:`~sketchfit.fitting.fitter.Fitter` and the app call it when they start."""
    import torch._dynamo  # noqa: F401


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles to ``(-pi, pi]``."""
    return torch.atan2(torch.sin(a), torch.cos(a))


def masked_step(opt: torch.optim.Optimizer, x: torch.Tensor, loss: torch.Tensor, keep: torch.Tensor) -> None:
    """One optimiser step on ``x`` that moves only the angles where ``keep`` (broadcast to
    ``x``'s shape) is True."""
    opt.zero_grad()
    loss.backward()
    with torch.no_grad():
        x.grad.masked_fill_(~keep, 0)
    opt.step()


@register_stage
@dataclass(frozen=True)
class Polish:
    """Gradient polish settings; calling it runs Adam (see :mod:`sketchfit.refine.stage`).

    Attributes:
        steps: Adam steps; lr: its learning rate.
        prior_weight: weight of the squared angle distance (radians^2, mean over the
            free angles, the root's excluded) to the nearest retrieved pose.
        chamfer_weight: weight of the 2D chamfer distance between strokes and projected
            parts (in units of the ARP radius; needs a
            :class:`~sketchfit.refine.stage.ChamferObjective`); 0 turns it off.
        placement: also fit the sketch's own scale and shift of the figure (people draw
            bone lengths 10-15 % off, and the trunk that sets the retrieved scale is no
            exception), where the objective takes a placement (its declared
            :attr:`~sketchfit.refine.stage.Objective.takes_placement`); False keeps the retrieved one.
        scale_prior: weight of ``(log scale / 0.1)^2``: how far the scale may stray.
        hypotheses: poses polished together in one batch: the start pose and the next
            retrieved poses (the seeds) that differ from it; the best by the objective less
            ``plausibility`` times its squared angle distance to the nearest data pose wins,
            among those whose objective is within ``plausibility_margin`` of the best (None:
            all). A margin of 0.02 or 0.05 keeps the data from choosing a clearly worse 2D fit,
            but measured worse in 3D on development sketches (16.3 -> 17.1 deg, 2D 2.00 ->
            2.02 %), so there is none by default.
            4 and 5 measured best on held-out sketches (``scripts/eval_fidelity.py``: 3D error
            19.9 -> 19.2 deg on the development set; 1 is one pose, the paper's polish). The
            others are returned as :attr:`~sketchfit.refine.stage.StageResult.runners_up`
            (the candidates of the depth alternatives).
        bone_lengths: weight of the prior ``mean((log s / bone_sigma)^2)`` on the drawing's own
            bone lengths, fitted beside the placement: each bone's drawn length as ``s`` times
            the skeleton's, so that a bone drawn 15 % short need not be read as a bone tilted out
            of the canvas. The lengths only place the drawing; the pose and its projection keep
            the skeleton's (:func:`~sketchfit.refine.objective.figure_placement`). 0 (off) by
            default: on development sketches (``scripts/eval_grid.py --split dev``) 0.01 gave 3D
            24.7 -> 23.6 deg at the default hand but 16.4 -> 17.1 on exact drawings, and the
            pose's own projection strays from the strokes (2D 0.99 -> 1.70 % exact, 2.66 -> 2.79 %
            at the default hand): with lengths free, a bone's tilt out of the canvas is not
            observed at all (tilt and length trade off), so it drifts (hand-on-hips arms
            drawn by hand: mean tilt 18 -> 26 deg). It needs a prior on tilt to pay off.
        bone_sigma: how far a drawn bone's length may stray (log scale; 0.1: about 10 %).
    """

    steps: int = 60
    lr: float = 0.03
    prior_weight: float = 0.02
    chamfer_weight: float = 0.0
    placement: bool = True
    scale_prior: float = 0.01
    hypotheses: int = 4
    plausibility: float = 5.0
    plausibility_margin: float | None = None
    bone_lengths: float = 0.0
    bone_sigma: float = 0.1

    name = "grad"

    def __post_init__(self) -> None:
        check_count("polish", steps=self.steps, hypotheses=self.hypotheses)
        if self.hypotheses < 1:
            raise ValueError(f"polish.hypotheses must be at least 1, got {self.hypotheses}")
        check_nonneg("polish", lr=self.lr, prior_weight=self.prior_weight, chamfer_weight=self.chamfer_weight,
                     scale_prior=self.scale_prior, plausibility=self.plausibility, bone_lengths=self.bone_lengths)
        if not (isinstance(self.bone_sigma, (int, float)) and math.isfinite(self.bone_sigma) and self.bone_sigma > 0):
            raise ValueError(f"polish.bone_sigma must be a positive number, got {self.bone_sigma!r}")
        if self.plausibility_margin is not None:
            check_nonneg("polish", plausibility_margin=self.plausibility_margin)
        if not isinstance(self.placement, bool):
            raise ValueError(f"polish.placement must be true or false, got {self.placement!r}")

    def __call__(self, objective: Objective, seeds: Seeds, free: torch.Tensor | None,
                 generator: torch.Generator | None = None, budget_s: float | None = None) -> StageResult:
        """Adam from ``seeds.start``, the prior towards ``seeds.poses``; the best pose seen
        (no randomness: ``generator`` is unused)."""
        if self.steps < 1:
            raise ValueError(f"gradient polish needs polish.steps >= 1, got {self.steps}")
        if self.chamfer_weight > 0 and not callable(getattr(objective, "chamfer", None)):
            raise ValueError("polish.chamfer_weight needs an objective with a chamfer distance "
                             "(a ChamferObjective: sketchfit.refine.stage)")
        t0 = time.perf_counter()
        start, prior_poses = seeds.start, seeds.poses
        lo, hi = pose_limits(start.dtype, start.device)
        if free is None:
            free = hi > lo
        starts = [start] + [p for p in prior_poses if not torch.equal(p, start)][: self.hypotheses - 1]
        fixed = clamp_pose(torch.stack(starts).detach().clone())  # (M, 16, 3): the hypotheses
        m = fixed.shape[0]
        x = fixed.clone().requires_grad_(True)
        placed = self.placement and takes_placement(objective)
        pl0 = (seeds.placement.detach().clone().to(start) if seeds.placement is not None
               else torch.zeros(3, dtype=start.dtype, device=start.device))
        if placed and self.bone_lengths > 0 and pl0.shape[-1] == 3:  # and the drawing's bone lengths
            pl0 = torch.cat([pl0, pl0.new_zeros(sk.NUM_JOINTS)])
        pl = pl0.expand(m, pl0.shape[-1]).clone()
        if placed:
            pl.requires_grad_(True)
        opt = torch.optim.Adam([x, pl] if placed else [x], lr=self.lr)
        best, f_best, pl_best = x.detach().clone(), torch.full((m,), -math.inf, dtype=start.dtype), \
            pl.detach().clone()
        history, evals, nan = [], 0, 0
        joints_free = free.clone()
        joints_free[0] = False  # the prior leaves the root orientation (the view) alone
        score = (lambda v: objective(v, pl)) if placed or seeds.placement is not None else objective
        for step in range(self.steps + 1):
            f = score(x)  # (M,)
            evals += m
            fv = f.detach().cpu()
            finite = torch.isfinite(fv)
            better = finite & (fv > f_best)
            if bool(better.any()):
                best[better], f_best[better] = x.detach()[better], fv[better]
                pl_best[better] = pl.detach()[better]
            nan += int((~finite).sum())
            history.append(float(f_best.max()))
            if step == self.steps or (budget_s is not None and time.perf_counter() - t0 >= budget_s):
                break
            if not bool(finite.all()):
                break
            loss = -f.sum()
            if self.prior_weight > 0 and joints_free.any():
                d = wrap_angle(x[:, None] - prior_poses.to(x)[None])[:, :, joints_free]  # (M, S, F)
                # each hypothesis' nearest data pose (a full min: tied data poses share the pull)
                loss = loss + self.prior_weight * (d ** 2).mean(-1).amin(-1).sum()
            if self.chamfer_weight > 0:
                loss = loss + self.chamfer_weight * (objective.chamfer(x, pl) if placed else objective.chamfer(x)).sum()
            if placed:
                loss = loss + self.scale_prior * ((pl[:, 0] / 0.1) ** 2).sum()
                if pl.shape[-1] > 3:  # the root's offset is zero: its column has no length
                    loss = loss + self.bone_lengths * ((pl[:, 4:] / self.bone_sigma) ** 2).mean(-1).sum()
            masked_step(opt, x, loss, free)
            with torch.no_grad():
                x.copy_(torch.where(free, clamp_pose(x), fixed))
        fit = f_best  # finite, or -inf where a hypothesis never scored
        choice, near = fit.clone(), torch.ones(m, dtype=torch.bool)
        if m > 1 and self.plausibility > 0 and joints_free.any():  # prefer hypotheses near the data
            with torch.no_grad():
                d = wrap_angle(best[:, None] - prior_poses.to(best)[None])[:, :, joints_free]
                if self.plausibility_margin is not None:  # only those that fit nearly as well
                    near = fit >= fit.max() - self.plausibility_margin
                choice = fit - self.plausibility * (d ** 2).mean(-1).min(-1).values.cpu()
        # the eligible by the choice, then the others by their fit
        order = sorted(range(m), key=lambda o: (bool(near[o]), float(choice[o] if near[o] else fit[o])), reverse=True)
        i = order[0]
        if not math.isfinite(float(f_best[i])):
            raise SketchfitError("the start pose of the gradient polish scores NaN")
        placement = pl_best[i] if placed else seeds.placement
        others = tuple((best[o].clone(), float(f_best[o]), pl_best[o].clone() if placed else seeds.placement)
                       for o in order[1:] if math.isfinite(float(fit[o])))
        return StageResult(best[i], float(f_best[i]), tuple(history), evals, nan, placement, others)
