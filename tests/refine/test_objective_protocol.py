"""The objective's call convention (:class:`sketchfit.refine.stage.Objective`): the package's
objectives declare it, stages decide by the declared ``takes_placement`` (never by the
signature), and a plain callable still works as an objective that takes no placement."""

from __future__ import annotations

import pytest
import torch

from sketchfit.core.pose import pose_limits
from sketchfit.refine import PSO, ChamferObjective, Fitness, Objective, Polish, Seeds, SketchObjective, takes_placement
from sketchfit.refine.watch import FitWatch, Watched
from sketchfit.render.frames import CanvasFrame

LO, HI = pose_limits(torch.float64)
TARGET = LO + (HI - LO) * 0.4
PL_TARGET = torch.tensor([0.05, 4.0, -3.0], dtype=torch.float64)


def bowl(x: torch.Tensor) -> torch.Tensor:
    return -((x - TARGET) ** 2).sum((1, 2))


class Recorded:
    """A plain callable with a ``placement`` parameter that declares nothing; keeps the placements it saw."""

    def __init__(self):
        self.placements = []

    def __call__(self, x, placement=None):
        self.placements.append(placement)
        return bowl(x)


class Placed(Objective):
    """A toy objective that declares a placement: best at ``PL_TARGET``."""

    takes_placement = True

    def __call__(self, x, placement=None):
        f = bowl(x)
        if placement is not None:
            f = f - ((placement.reshape(-1, 3) - PL_TARGET) ** 2).sum(-1)
        return f


def seeds() -> Seeds:
    g = torch.Generator().manual_seed(0)
    return Seeds.of(LO + (HI - LO) * torch.rand(3, 16, 3, generator=g, dtype=torch.float64))


def test_the_package_objectives_declare_the_protocol():
    obj = SketchObjective({0: torch.tensor([[360.0, 300.0], [360.0, 420.0]])}, CanvasFrame())
    fit = Fitness(obj, 30.0)
    for o in (obj, fit, Watched(fit, FitWatch())):
        assert isinstance(o, Objective) and isinstance(o, ChamferObjective) and takes_placement(o)
    assert not takes_placement(bowl) and not takes_placement(lambda x: bowl(x)) and not takes_placement(Recorded())
    assert takes_placement(Placed()) and not isinstance(Placed(), ChamferObjective)


def test_polish_decides_the_placement_by_the_declaration_not_the_signature():
    rec = Recorded()
    r = Polish(steps=5, hypotheses=2)(rec, seeds(), None)
    assert r.placement is None and all(p is None for p in rec.placements)  # its signature would have said yes
    r = Polish(steps=40, hypotheses=1, lr=0.2, scale_prior=0.0)(Placed(), seeds(), None)
    assert r.placement is not None and r.placement.shape == (3,)
    assert float((r.placement - PL_TARGET).norm()) < float(PL_TARGET.norm())  # it moved towards the target


@pytest.mark.parametrize("objective", [bowl, lambda x: -((x - TARGET) ** 2).sum((1, 2))])
def test_plain_callables_still_work_with_the_stages(objective):
    s = seeds()
    start = float(objective(s.start[None])[0])
    r = Polish(steps=8, hypotheses=2)(objective, s, None)
    assert r.score >= start and r.placement is None
    r = PSO(particles=6, iterations=3)(objective, s, None, torch.Generator().manual_seed(1))
    assert r.score >= start and r.placement is None


def test_a_chamfer_term_needs_a_chamfer_objective():
    with pytest.raises(ValueError, match="chamfer"):
        Polish(steps=2, chamfer_weight=0.1)(bowl, seeds(), None)
