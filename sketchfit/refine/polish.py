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

import math
import time
from dataclasses import dataclass

import torch

from ..core.pose import clamp_pose, pose_limits
from ..errors import SketchfitError
from .stage import Seeds, StageResult, check_count, check_nonneg


def wrap_angle(a: torch.Tensor) -> torch.Tensor:
    """Angles to ``(-pi, pi]``."""
    return torch.atan2(torch.sin(a), torch.cos(a))


def masked_step(opt: torch.optim.Optimizer, x: torch.Tensor, loss: torch.Tensor, keep: torch.Tensor) -> None:
    """One optimiser step on ``x`` that moves only the angles where ``keep`` is True."""
    opt.zero_grad()
    loss.backward()
    with torch.no_grad():
        x.grad[~keep] = 0
    opt.step()


def _takes_placement(objective) -> bool:
    """Whether ``objective`` scores poses at a placement (``objective(x, placement)``)."""
    import inspect

    try:
        return "placement" in inspect.signature(objective).parameters
    except (TypeError, ValueError):
        return False


@dataclass(frozen=True)
class Polish:
    """Gradient polish settings; calling it runs Adam (see :mod:`sketchfit.refine.stage`).

    Attributes:
        steps: Adam steps; lr: its learning rate.
        prior_weight: weight of the squared angle distance (radians^2, mean over the
            free angles, the root's excluded) to the nearest retrieved pose.
        chamfer_weight: weight of the 2D chamfer distance between strokes and projected
            parts (in units of the ARP radius; needs an objective with ``chamfer``); 0 turns it off.
        placement: also fit the sketch's own scale and shift of the figure (people draw
            bone lengths 10-15 % off, and the trunk that sets the retrieved scale is no
            exception), where the objective takes a placement; False keeps the retrieved one.
        scale_prior: weight of ``(log scale / 0.1)^2``: how far the scale may stray. 8 measured best of 0, 2 and 8 on held-out
            sketches (``scripts/eval_fidelity.py``).
    """

    steps: int = 60
    lr: float = 0.03
    prior_weight: float = 0.02
    chamfer_weight: float = 0.0
    placement: bool = True
    scale_prior: float = 0.01

    name = "grad"

    def __post_init__(self) -> None:
        check_count("polish", steps=self.steps)
        check_nonneg("polish", lr=self.lr, prior_weight=self.prior_weight, chamfer_weight=self.chamfer_weight,
                     scale_prior=self.scale_prior)
        if not isinstance(self.placement, bool):
            raise ValueError(f"polish.placement must be true or false, got {self.placement!r}")

    def __call__(self, objective, seeds: Seeds, free: torch.Tensor | None, generator: torch.Generator | None = None,
                 budget_s: float | None = None) -> StageResult:
        """Adam from ``seeds.start``, the prior towards ``seeds.poses``; the best pose seen
        (no randomness: ``generator`` is unused)."""
        if self.steps < 1:
            raise ValueError(f"gradient polish needs polish.steps >= 1, got {self.steps}")
        t0 = time.perf_counter()
        start, prior_poses = seeds.start, seeds.poses
        lo, hi = pose_limits(start.dtype, start.device)
        if free is None:
            free = hi > lo
        fixed = clamp_pose(start.detach().clone())
        x = fixed.clone().requires_grad_(True)
        placed = self.placement and _takes_placement(objective)
        pl = (seeds.placement.detach().clone().to(start) if seeds.placement is not None
              else torch.zeros(3, dtype=start.dtype, device=start.device))
        if placed:
            pl.requires_grad_(True)
        opt = torch.optim.Adam([x, pl] if placed else [x], lr=self.lr)
        best, f_best, pl_best = x.detach().clone(), -math.inf, seeds.placement
        history, evals, nan = [], 0, 0
        joints_free = free.clone()
        joints_free[0] = False  # the prior leaves the root orientation (the view) alone
        score = (lambda v: objective(v, pl)) if placed or seeds.placement is not None else objective
        for step in range(self.steps + 1):
            f = score(x[None])[0]
            evals += 1
            fv = float(f.detach())
            if math.isfinite(fv) and fv > f_best:
                best, f_best = x.detach().clone(), fv
                pl_best = pl.detach().clone() if placed else seeds.placement
            elif not math.isfinite(fv):
                nan += 1
            history.append(f_best)
            if step == self.steps or (budget_s is not None and time.perf_counter() - t0 >= budget_s):
                break
            if not math.isfinite(fv):
                break
            loss = -f
            if self.prior_weight > 0 and joints_free.any():
                d = wrap_angle(x[None] - prior_poses.to(x))[:, joints_free]  # (S, F)
                loss = loss + self.prior_weight * (d ** 2).mean(-1).min()
            if self.chamfer_weight > 0:
                loss = loss + self.chamfer_weight * (objective.chamfer(x[None], pl) if placed else objective.chamfer(x[None]))[0]
            if placed:
                loss = loss + self.scale_prior * (pl[0] / 0.1) ** 2
            opt.zero_grad()
            loss.backward()
            with torch.no_grad():
                x.grad[~free] = 0
            opt.step()
            with torch.no_grad():
                x.copy_(torch.where(free, clamp_pose(x), fixed))
        if not math.isfinite(f_best):
            raise SketchfitError("the start pose of the gradient polish scores NaN")
        return StageResult(best, f_best, tuple(history), evals, nan, pl_best)
