"""Part weights: the paper's eq. 6, fitted to faithful copies.

Glossary: C copies, K parts (7).
"""

from __future__ import annotations

import torch

from ..core import skeleton as sk

#: equal part weights summing to 1 (the session's default)
UNIFORM_WEIGHTS = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)


def fit_part_weights(dist2_per_part: torch.Tensor) -> tuple[float, ...]:
    """Least-squares part weights (the paper's eq. 6): faithful copies should score 1.

    Args:
        dist2_per_part: ``(C, K)`` dist2 of each part of C faithful copies against their
            source entries.

    Returns:
        K non-negative weights minimising ``|A w - 1|^2``.
    """
    from scipy.optimize import nnls

    a = dist2_per_part.double().numpy()
    if a.ndim != 2 or a.shape[1] != sk.NUM_PARTS or a.shape[0] < sk.NUM_PARTS:
        raise ValueError(f"need (C >= 7, 7) dist2 values, got {tuple(a.shape)}")
    w, _ = nnls(a, [1.0] * a.shape[0])
    return tuple(float(x) for x in w)
