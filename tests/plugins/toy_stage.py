"""A refinement stage written outside the package, as a researcher would: a seeded random hill
climb on the free angles. Registering it is all it takes to run it through ``FitSettings``,
``sketchfit fit --method`` and fitting configs (tests/refine/test_registry.py)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sketchfit.core.pose import clamp_pose
from sketchfit.refine import StageResult, register_stage


@register_stage
@dataclass(frozen=True)
class HillClimb:
    """``steps`` rounds of ``batch`` random moves of the free angles (``spread`` radians); the
    best move is taken when it scores higher."""

    steps: int = 5
    batch: int = 8
    spread: float = 0.05

    name = "hillclimb"

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch < 1 or not self.spread > 0:
            raise ValueError(f"hillclimb needs steps >= 1, batch >= 1 and spread > 0, got {self}")

    def __call__(self, objective, seeds, free, generator, budget_s=None) -> StageResult:
        pl = seeds.placement
        free = torch.ones_like(seeds.start, dtype=torch.bool) if free is None else free

        def score(x):
            return objective(x) if pl is None else objective(x, pl)

        with torch.no_grad():
            best = seeds.start.clone()
            f_best = float(score(best[None])[0])
            history, evals = [f_best], 1
            for _ in range(self.steps):
                step = torch.randn((self.batch, *best.shape), generator=generator, dtype=best.dtype)
                moves = clamp_pose(best[None] + self.spread * step * free)
                f = score(moves)
                evals += self.batch
                i = int(torch.argmax(f))
                if float(f[i]) > f_best:
                    best, f_best = moves[i].clone(), float(f[i])
                history.append(f_best)
        return StageResult(best, f_best, tuple(history), evals, 0, pl)
