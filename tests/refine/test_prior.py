"""The learned pose prior (issue 22, item 3): a Gaussian mixture over the database's joint rotations."""

from __future__ import annotations

import pytest
import torch

from sketchfit.core.pose import clamp_pose, pose_limits
from sketchfit.database.poses import canonical_poses
from sketchfit.refine import RefineConfig
from sketchfit.refine.objective import Fitness
from sketchfit.refine.prior import PosePrior, pose_features, pose_prior


def test_the_prior_prefers_the_databases_poses_to_random_and_bent_ones(small_db):
    prior = pose_prior(small_db)
    poses = canonical_poses(small_db)
    lo, hi = pose_limits()
    g = torch.Generator().manual_seed(0)
    random = lo + (hi - lo) * torch.rand(400, 16, 3, generator=g, dtype=torch.float64)
    bent = clamp_pose(poses[:400] + 0.4 * torch.randn(400, 16, 3, generator=g, dtype=torch.float64))
    own, far, rand = prior.nll(poses).mean(), prior.nll(bent).mean(), prior.nll(random).mean()
    assert own < far < rand
    assert pose_prior(small_db) is prior  # fitted once per database


def test_the_prior_is_deterministic_and_differentiable(small_db):
    poses = canonical_poses(small_db)[::3]
    a, b = PosePrior.fit(poses, components=4, iterations=10), PosePrior.fit(poses, components=4, iterations=10)
    assert torch.equal(a.means, b.means) and torch.equal(a.chol, b.chol)
    x = poses[:5].clone().requires_grad_(True)
    a.nll(x).sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0
    assert pose_features(poses[:2]).shape == (2, 40)


def test_the_fitness_loses_the_weighted_prior(small_db):
    from sketchfit.refine.objective import SketchObjective
    from sketchfit.render.frames import CanvasFrame

    strokes = {0: torch.tensor([[360.0, 200.0], [360.0, 400.0]], dtype=torch.float64)}
    obj = SketchObjective(strokes, CanvasFrame(image=small_db.frame))
    prior = pose_prior(small_db)
    x = canonical_poses(small_db)[:3]
    plain, with_prior = Fitness(obj), Fitness(obj, prior=prior, prior_weight=0.5)
    assert torch.allclose(with_prior(x), plain(x) - 0.5 * prior.nll(x))
    with pytest.raises(ValueError, match="prior_weight"):
        RefineConfig(prior_weight=-1.0)
