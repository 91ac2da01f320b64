"""What a refinement stage is: one call signature, and the records stages hand each other.

A method is a sequence of stages (:mod:`sketchfit.refine.pipeline`); a stage is a small
frozen dataclass of its settings with one call::

    stage(objective, seeds, free, generator, budget_s) -> StageResult

* ``objective``: an :class:`Objective`: ``objective(x)`` or, where it
  :func:`takes_placement`, ``objective(x, placement)`` scores poses ``(B, 16, 3)`` as ``(B,)``
  (higher is better; e.g. :class:`~sketchfit.refine.objective.Fitness`); a plain callable
  ``(B, 16, 3) -> (B,)`` is an objective that takes no placement;
* ``seeds``: :class:`Seeds`: the pose to start from and the retrieved poses (the data);
* ``free``: ``(16, 3)`` bool, the angles the stage may change (the others stay bit identical);
* ``generator``: a ``torch.Generator`` on the seeds' device, the stage's only randomness;
* ``budget_s``: wall-clock seconds, or None (the stage's own counts decide).

A researcher adds an optimiser by writing one such dataclass (see :class:`~sketchfit.refine.pso.PSO`
and :class:`~sketchfit.refine.polish.Polish`).

Glossary: S seed poses, J = 16 joints.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import torch

from ..core import skeleton as sk


@dataclass(frozen=True, eq=False)
class Seeds:
    """Where a stage starts.

    Attributes:
        start: ``(16, 3)`` the best pose so far (before any stage: ``poses[0]``).
        poses: ``(S, 16, 3)`` the retrieved poses, best first (the data, fixed through a method).
        placement: ``(3,)`` the sketch's own ``(log scale, dx, dy)`` found so far, maybe with
            the drawing's bone lengths (``(3 + 16,)``:
            :meth:`~sketchfit.refine.objective.SketchObjective.pixels`), or None (none yet).
    """

    start: torch.Tensor
    poses: torch.Tensor
    placement: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.poses.dim() != 3 or self.poses.shape[1:] != (sk.NUM_JOINTS, 3) or self.poses.shape[0] < 1:
            raise ValueError(f"seeds must be (S >= 1, 16, 3), got {tuple(self.poses.shape)}")
        if self.start.shape != (sk.NUM_JOINTS, 3):
            raise ValueError(f"the start pose must be (16, 3), got {tuple(self.start.shape)}")

    @classmethod
    def of(cls, poses: torch.Tensor) -> Seeds:
        """Seeds that start from the first of ``poses`` ``(S, 16, 3)``."""
        if poses.dim() != 3 or poses.shape[0] < 1:
            raise ValueError(f"seeds must be (S >= 1, 16, 3), got {tuple(poses.shape)}")
        return cls(poses[0], poses)

    def starting_at(self, pose: torch.Tensor, placement: torch.Tensor | None = None) -> Seeds:
        """The same data, starting from ``pose`` (and ``placement``)."""
        return Seeds(pose, self.poses, placement)

    @property
    def swarm(self) -> torch.Tensor:
        """``(S, 16, 3)``: the start pose, then the other retrieved poses (a swarm's seeds)."""
        return torch.cat([self.start[None], self.poses[1:]])


@dataclass(frozen=True, eq=False)
class StageResult:
    """The best pose a stage found.

    Attributes:
        pose: ``(16, 3)``; score: its objective value.
        history: the best score after each iteration / step.
        evaluations: poses scored; nan_evaluations: of which scored NaN.
        placement: ``(3,)`` the placement the pose scores with (see :class:`Seeds`), or None.
        runners_up: the other poses the stage refined side by side (hypotheses), next best
            first: ``(pose, score, placement)``; they are the candidates of the depth
            alternatives.
    """

    pose: torch.Tensor
    score: float
    history: tuple[float, ...]
    evaluations: int
    nan_evaluations: int
    placement: torch.Tensor | None = None
    runners_up: tuple[tuple[torch.Tensor, float, torch.Tensor | None], ...] = ()


@runtime_checkable
class Objective(Protocol):
    """What a stage may call on the objective it is given: the call convention.

    ``objective(x)`` scores poses ``x`` ``(B, 16, 3)`` (intrinsic XZY Euler angles, radians,
    row 0 the root: :mod:`sketchfit.refine.objective`) as ``(B,)``, higher is better; it may
    be called with or without gradients, in any dtype the seeds have, and a score may be NaN
    (stages count those and never return them).

    Where ``takes_placement`` is True, ``objective(x, placement)`` scores the poses with the
    sketch's own placement ``placement``: ``(3,)`` or ``(B, 3)`` ``(log scale, dx, dy)`` of the
    figure about the frame's centre, or ``(3 + 16,)`` / ``(B, 3 + 16)`` with the drawing's own
    bone lengths as well (:meth:`~sketchfit.refine.objective.SketchObjective.pixels`);
    ``placement=None`` is no placement. A stage fits a placement only for such an objective
    (:func:`takes_placement`), and when :class:`Seeds` bring a placement, scores with it.

    An object that lacks ``takes_placement`` (a plain function, a lambda) takes no placement.
    :class:`~sketchfit.refine.objective.SketchObjective` and
    :class:`~sketchfit.refine.objective.Fitness` declare this protocol; an objective that
    also measures the 2D distance to the strokes is a :class:`ChamferObjective`.
    """

    #: whether ``__call__`` takes a placement (see the class docstring)
    takes_placement: bool = False

    def __call__(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """Scores ``(B,)`` of poses ``x`` ``(B, 16, 3)`` (at ``placement``, where it takes one)."""
        ...


@runtime_checkable
class ChamferObjective(Objective, Protocol):
    """An :class:`Objective` with the 2D chamfer distance between the strokes and the poses'
    projected parts, what :class:`~sketchfit.refine.polish.Polish`'s ``chamfer_weight`` adds
    to its loss."""

    def chamfer(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """``(B,)`` the mean chamfer distance of poses ``(B, 16, 3)``, in units of the ARP radius."""
        ...


def takes_placement(objective) -> bool:
    """Whether ``objective`` scores poses at a placement, ``objective(x, placement)``: its declared
    :attr:`Objective.takes_placement` (False for a callable that declares nothing)."""
    return getattr(objective, "takes_placement", False) is True


class Stage(Protocol):
    """A refinement stage (see the module docstring)."""

    name: str

    def __call__(self, objective: Objective, seeds: Seeds, free: torch.Tensor | None,
                 generator: torch.Generator, budget_s: float | None) -> StageResult: ...


def check_count(owner: str, **values) -> None:
    """Whole numbers >= 0 (not bools), named ``owner.name`` in the error."""
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise ValueError(f"{owner}.{name} must be a whole number >= 0, got {v!r}")


def check_nonneg(owner: str, **values) -> None:
    """Finite numbers >= 0, named ``owner.name`` in the error."""
    import math

    for name, v in values.items():
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
            raise ValueError(f"{owner}.{name} must be a finite number >= 0, got {v!r}")
