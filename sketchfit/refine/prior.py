"""A pose prior learned from the database's own poses: a Gaussian mixture over joint rotations.

Plausibility elsewhere is "near some retrieved candidate", which does not reach poses the
database lacks. :class:`PosePrior` follows SMPLify (Bogo et al., ECCV 2016): a mixture of
Gaussians fitted to the joint rotations of mocap poses, scored by its best component's
negative log-likelihood. Each body joint's local rotation (chest, neck, shoulders, hips)
enters as the first two columns of its matrix (Zhou et al.'s continuous 6D representation:
no wrap at +-180 degrees, where the shoulders' Euler ranges end), each hinge (elbows,
knees) as its angle: X = 40 features. The root (the view) is left out.

:func:`pose_prior` fits it once per database (EM from a seeded k-means++ start: the same
database gives the same prior), on the database's poses (mirror images included where the build mirrors); it takes
1-2 s for the default database and is rebuilt with the database because it
is derived from it, so a database file needs no second artefact to stay in step with.

Glossary: B poses, G components, X features, Q database poses.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.rotations import euler_to_matrix
from ..database.poses import canonical_poses

#: the ball joints whose rotation the prior models (6D each), and the hinges (their angle)
BALL_JOINTS = ("chest", "neck", "shoulder_l", "shoulder_r", "hip_l", "hip_r")
HINGES = ("elbow_l", "elbow_r", "knee_l", "knee_r")

_PRIORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def pose_features(x: torch.Tensor) -> torch.Tensor:
    """Poses ``(B, 16, 3)`` (intrinsic XZY Euler, by axis) -> features ``(B, X)`` (differentiable)."""
    balls = [sk.JOINT_INDEX[n] for n in BALL_JOINTS]
    m = euler_to_matrix(x[:, balls], sk.EULER_ORDER)  # (B, 6, 3, 3)
    six = m[..., :2].transpose(-1, -2).reshape(x.shape[0], -1)  # (B, 36)
    hinge = x[:, [sk.JOINT_INDEX[n] for n in HINGES], 0]  # (B, 4): the x angle
    return torch.cat([six, hinge], -1)


@dataclass(frozen=True, eq=False)
class PosePrior:
    """A Gaussian mixture over :func:`pose_features`.

    Attributes:
        means: ``(G, X)``; chol: ``(G, X, X)`` lower Cholesky factors of the precisions;
        log_norm: ``(G,)`` each component's log normaliser plus its log weight.
    """

    means: torch.Tensor
    chol: torch.Tensor
    log_norm: torch.Tensor

    def log_likelihoods(self, f: torch.Tensor) -> torch.Tensor:
        """Per component ``log w_g N(f; mu_g, S_g)``, ``(B, G)`` for features ``(B, X)``."""
        d = f[:, None, :] - self.means.to(f)[None]  # (B, G, X)
        z = torch.einsum("bgf,gfh->bgh", d, self.chol.to(f))  # L^T d per component
        return self.log_norm.to(f)[None] - 0.5 * (z * z).sum(-1)

    def nll(self, x: torch.Tensor) -> torch.Tensor:
        """``(B,)`` the negative log-likelihood of poses ``(B, 16, 3)`` under the best component,
        per feature (SMPLify's max-component approximation; differentiable; 0 is not a floor)."""
        f = pose_features(x)
        return -self.log_likelihoods(f).amax(-1) / f.shape[-1]

    @classmethod
    def fit(cls, poses: torch.Tensor, components: int = 12, iterations: int = 30, seed: int = 0,
            reg: float = 1e-3) -> PosePrior:
        """EM on poses ``(Q, 16, 3)`` (k-means++ start from ``seed``; ``reg`` added to every
        covariance's diagonal keeps them invertible: the 6D features are redundant)."""
        f = pose_features(poses.double()).detach()
        q, dim = f.shape
        g = max(1, min(components, q // (2 * dim) or 1))
        rng = np.random.default_rng(seed)
        centres = [f[int(rng.integers(q))]]
        for _ in range(1, g):  # k-means++
            d2 = torch.cdist(f, torch.stack(centres)).amin(-1) ** 2
            p = (d2 / d2.sum()).numpy()
            centres.append(f[int(rng.choice(q, p=p))])
        means = torch.stack(centres)
        resp = torch.zeros(q, g, dtype=f.dtype)
        resp[torch.arange(q), torch.cdist(f, means).argmin(-1)] = 1.0
        eye = torch.eye(dim, dtype=f.dtype)
        for _ in range(iterations):
            nk = resp.sum(0) + 1e-9  # M step
            means = (resp.T @ f) / nk[:, None]
            d = f[:, None] - means[None]  # (Q, G, X)
            cov = torch.einsum("qg,qgf,qgh->gfh", resp, d, d) / nk[:, None, None] + reg * eye
            weights = nk / q
            prior = cls._from(means, cov, weights)
            ll = prior.log_likelihoods(f)  # E step
            resp = torch.softmax(ll, -1)
        return prior

    @classmethod
    def _from(cls, means: torch.Tensor, cov: torch.Tensor, weights: torch.Tensor) -> PosePrior:
        prec = torch.linalg.inv(cov)
        prec = 0.5 * (prec + prec.transpose(-1, -2))
        chol = torch.linalg.cholesky(prec)
        dim = means.shape[-1]
        log_det_prec = 2 * torch.log(torch.diagonal(chol, dim1=-2, dim2=-1)).sum(-1)
        log_norm = torch.log(weights) + 0.5 * log_det_prec - 0.5 * dim * math.log(2 * math.pi)
        return cls(means, chol, log_norm)


def pose_prior(db) -> PosePrior:
    """The :class:`PosePrior` of a database's poses (their mirror images among them when the
    build mirrors, as the default does), fitted once per database, deterministic."""
    if db not in _PRIORS:
        _PRIORS[db] = PosePrior.fit(canonical_poses(db))
    return _PRIORS[db]
