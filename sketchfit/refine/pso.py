"""The paper's particle swarm (Algorithm 1) as a refinement stage: :class:`PSO`.

Particles are poses; particle i keeps its own best l_i and looks at the best j_i of its
neighbourhood; ``v <- w v + c1 r1 (l - x) + c2 r2 (j - x)``, ``x <- x + v`` (r1, r2
uniform per coordinate; w = 1 and no clamp is the paper's update), then the joint limits
(clamp, or reflect off the bound). Seeds: the start pose first, then the other retrieved
poses, then jittered copies of them. Angles that are not free (joints of parts that
already match well) hold the start pose's values in every particle. Every iteration's
particles are scored in one batched call of the objective.

Glossary: B particles, S seeds, J = 16 joints.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..core.pose import clamp_pose, pose_limits
from ..errors import SketchfitError
from .registry import register_stage
from .stage import Objective, Seeds, StageResult, check_count, check_nonneg


def finite_scores(objective, x: torch.Tensor) -> tuple[torch.Tensor, int]:
    """``objective(x)`` with NaN and infinite scores as ``-inf``, and how many there were."""
    f = objective(x)
    bad = ~torch.isfinite(f)
    return torch.where(bad, torch.full_like(f, -math.inf), f), int(bad.sum())


@register_stage
@dataclass(frozen=True)
class PSO:
    """Particle swarm settings; calling it runs the swarm (see :mod:`sketchfit.refine.stage`).

    Attributes:
        particles, iterations: the swarm (the paper: 50 x 30).
        inertia: w of the velocity update (1.0: the paper's update); c1, c2: pulls
            towards the particle's own best and its neighbourhood's best.
        velocity_clamp: largest step per iteration as a share of each angle's range
            (None: no clamp).
        limits: ``"clamp"`` (stop at the bound, velocity zeroed) or ``"reflect"``.
        topology: whose best pulls a particle: ``"ring"`` (the paper's Algorithm 1: its
            neighbours by index, i - 1, i, i + 1) or ``"nearest"`` (itself and the
            ``neighbours - 1`` particles nearest to it in angle space, recomputed each
            iteration: pyswarms' LocalBestPSO; greedier, it measured better at small budgets).
        neighbours: neighbourhood size for ``"nearest"`` (itself included).
        init_spread_deg: standard deviation of the jitter of particles beyond the seeds.
    """

    particles: int = 20
    iterations: int = 30
    inertia: float = 0.729
    c1: float = 1.49445
    c2: float = 1.49445
    velocity_clamp: float | None = 0.2
    limits: str = "clamp"
    topology: str = "ring"
    neighbours: int = 3
    init_spread_deg: float = 8.0

    name = "pso"

    def __post_init__(self) -> None:
        check_count("pso", particles=self.particles, iterations=self.iterations)
        check_nonneg("pso", inertia=self.inertia, c1=self.c1, c2=self.c2, init_spread_deg=self.init_spread_deg)
        if self.velocity_clamp is not None and not (math.isfinite(self.velocity_clamp) and self.velocity_clamp > 0):
            raise ValueError(f"pso.velocity_clamp must be positive or null, got {self.velocity_clamp!r}")
        if self.limits not in ("clamp", "reflect"):
            raise ValueError(f"pso.limits must be 'clamp' or 'reflect', got {self.limits!r}")
        if self.topology not in ("ring", "nearest"):
            raise ValueError(f"pso.topology must be 'ring' or 'nearest', got {self.topology!r}")
        if isinstance(self.neighbours, bool) or not isinstance(self.neighbours, int) or self.neighbours < 1:
            raise ValueError(f"pso.neighbours must be a whole number >= 1, got {self.neighbours!r}")

    @torch.no_grad()
    def __call__(self, objective: Objective, seeds: Seeds, free: torch.Tensor | None, generator: torch.Generator,
                 budget_s: float | None = None) -> StageResult:
        """Run the swarm (no gradients); maximises ``objective``. Particle i starts at ``seeds.swarm[i]``
        (the start pose first), the particles beyond the seeds at jittered seeds; angles not
        ``free`` (default: all with a range are free) take the start pose's value in every
        particle, bit for bit. ``budget_s`` is checked once per iteration."""
        if self.particles < 1 or self.iterations < 1:
            raise ValueError(f"PSO needs particles >= 1 and iterations >= 1, got {self.particles} particles, "
                             f"{self.iterations} iterations")
        t0 = time.perf_counter()
        if seeds.placement is not None:  # the sketch's own scale and shift found by an earlier stage
            placement, base = seeds.placement, objective
            objective = lambda x: base(x, placement)  # noqa: E731
        start = seeds.swarm
        dt, dev = start.dtype, start.device
        lo, hi = pose_limits(dt, dev)
        if free is None:
            free = hi > lo
        free_f = free.to(dt)
        n = self.particles
        idx = torch.arange(n, device=dev) % start.shape[0]
        x = clamp_pose(start[idx].clone())
        x = torch.where(free, x, clamp_pose(start[:1].clone()))  # frozen angles: the start pose's, for everyone
        jitter = torch.randn(n, sk.NUM_JOINTS, 3, generator=generator, dtype=dt, device=dev) \
            * math.radians(self.init_spread_deg)
        jitter[: start.shape[0]] = 0
        x = clamp_pose(x + jitter * free_f)
        v = torch.zeros_like(x)
        f, nan = finite_scores(objective, x)
        evals = n
        best_own, f_own = x.clone(), f.clone()
        vmax = None if self.velocity_clamp is None else self.velocity_clamp * (hi - lo).clamp_max(2 * math.pi)
        history = [float(f_own.max())]
        for _ in range(self.iterations):
            if budget_s is not None and time.perf_counter() - t0 >= budget_s:
                break
            best_near = best_own[self._neighbour_best(x, f_own)]
            r1 = torch.rand(x.shape, generator=generator, dtype=dt, device=dev)
            r2 = torch.rand(x.shape, generator=generator, dtype=dt, device=dev)
            v = self.inertia * v + self.c1 * r1 * (best_own - x) + self.c2 * r2 * (best_near - x)
            if vmax is not None:
                v = torch.maximum(torch.minimum(v, vmax), -vmax)
            v = v * free_f
            x = x + v
            if self.limits == "reflect":
                over, under = x > hi, x < lo
                x = torch.where(over, 2 * hi - x, torch.where(under, 2 * lo - x, x))
                v = torch.where(over | under, -v, v)
            hit = (x > hi) | (x < lo)
            x = clamp_pose(x)
            v = torch.where(hit, torch.zeros_like(v), v)
            f, bad = finite_scores(objective, x)
            nan += bad
            evals += n
            better = f > f_own
            best_own = torch.where(better[:, None, None], x, best_own)
            f_own = torch.where(better, f, f_own)
            history.append(float(f_own.max()))
        i = int(f_own.argmax())
        if not math.isfinite(float(f_own[i])):
            raise SketchfitError("every pose the swarm tried scored NaN: the objective is broken")
        return StageResult(best_own[i].clone(), float(f_own[i]), tuple(history), evals, nan, seeds.placement)

    def _neighbour_best(self, x: torch.Tensor, f_own: torch.Tensor) -> torch.Tensor:
        """``(B,)``: for each particle, the particle whose own best pulls it."""
        n = x.shape[0]
        if self.topology == "ring":
            ring = torch.stack([f_own.roll(1), f_own, f_own.roll(-1)])  # (3, B): i-1, i, i+1
            pick = ring.argmax(0)
            return (torch.arange(n, device=x.device) + pick - 1) % n
        # the k particles nearest in angle space (itself first), the best own best among them
        flat = x.reshape(n, -1)
        near = torch.cdist(flat, flat).topk(min(self.neighbours, n), dim=1, largest=False).indices  # (B, k)
        return near.gather(1, f_own[near].argmax(1, keepdim=True)).squeeze(1)
