"""Rotation helpers that kornia and scipy do not provide in the form we need.

Torch side (differentiable): Euler angles of any intrinsic order to matrices.
Numpy side (loaders, retargeting): batched minimal "swing" rotations and batched
Kabsch fits. Axis-angle, quaternion and matrix conversions come from
``kornia.geometry.conversions`` (torch) and ``scipy.spatial.transform`` (numpy).
"""

from __future__ import annotations

import numpy as np
import torch

_AXES = {"X": 0, "Y": 1, "Z": 2}


def _check_order(order: str) -> str:
    order = order.upper()
    if len(order) != 3 or set(order) - set("XYZ") or len(set(order)) != 3:
        raise ValueError(f"Euler order must be a permutation of 'XYZ', got {order!r}")
    return order


def elementary_rotation(axis: str, angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices about one coordinate axis.

    Args:
        axis: ``"X"``, ``"Y"`` or ``"Z"``.
        angle: ``(*)`` radians.

    Returns:
        ``(*, 3, 3)`` right-handed rotations acting on column vectors.
    """
    c, s = torch.cos(angle), torch.sin(angle)
    one, zero = torch.ones_like(angle), torch.zeros_like(angle)
    if axis == "X":
        rows = (one, zero, zero, zero, c, -s, zero, s, c)
    elif axis == "Y":
        rows = (c, zero, s, zero, one, zero, -s, zero, c)
    elif axis == "Z":
        rows = (c, -s, zero, s, c, zero, zero, zero, one)
    else:
        raise ValueError(f"axis must be X, Y or Z, got {axis!r}")
    return torch.stack(rows, dim=-1).reshape(*angle.shape, 3, 3)


def euler_to_matrix(angles: torch.Tensor, order: str = "XZY") -> torch.Tensor:
    """Intrinsic Euler angles to rotation matrices.

    Args:
        angles: ``(*, 3)`` radians, indexed by axis (``[..., 0]`` is the x angle
            whatever the order).
        order: intrinsic order, e.g. ``"XZY"`` means ``R = Rx @ Rz @ Ry``.

    Returns:
        ``(*, 3, 3)``.
    """
    order = _check_order(order)
    if angles.shape[-1] != 3:
        raise ValueError(f"angles must have shape (*, 3), got {tuple(angles.shape)}")
    mats = [elementary_rotation(a, angles[..., _AXES[a]]) for a in order]
    return mats[0] @ mats[1] @ mats[2]


# ----------------------------------------------------------------------------- numpy


def normalize(v: np.ndarray, eps: float = 1e-12) -> np.ndarray:
    """Unit vectors along the last axis; zero vectors stay zero."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


def any_perpendicular(v: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to each ``(*, 3)`` vector."""
    v = normalize(v)
    helper = np.where(np.abs(v[..., :1]) < 0.9, np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]))
    return normalize(np.cross(v, helper))


def rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(*, 3, 3)`` about unit ``axis (*, 3)`` by ``angle (*)`` radians."""
    k = axis
    kx, ky, kz = k[..., 0], k[..., 1], k[..., 2]
    zero = np.zeros_like(kx)
    kmat = np.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], axis=-1).reshape(*k.shape[:-1], 3, 3)
    s = np.sin(angle)[..., None, None]
    c = np.cos(angle)[..., None, None]
    eye = np.broadcast_to(np.eye(3), kmat.shape)
    return eye + s * kmat + (1.0 - c) * (kmat @ kmat)


def swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking direction ``a`` to direction ``b``.

    Args:
        a, b: ``(*, 3)``, any length (normalised here).

    Returns:
        ``(*, 3, 3)`` with ``R @ a_hat == b_hat``. Opposite directions turn by pi about
        an arbitrary perpendicular axis.
    """
    a, b = normalize(a), normalize(b)
    cross = np.cross(a, b)
    sin = np.linalg.norm(cross, axis=-1)
    cos = np.sum(a * b, axis=-1)
    axis = np.where((sin > 1e-9)[..., None], cross / np.maximum(sin, 1e-300)[..., None], any_perpendicular(a))
    return rodrigues(axis, np.arctan2(sin, cos))


def kabsch(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Batched best rotation ``R`` minimising ``sum_i w_i |R @ src_i - dst_i|^2``.

    Args:
        src: ``(*, N, 3)`` vectors in the body frame.
        dst: ``(*, N, 3)`` or ``(N, 3)`` target vectors.
        weights: ``(N,)`` non-negative weights, default all ones.

    Returns:
        ``(*, 3, 3)`` proper rotations (det +1).
    """
    if weights is None:
        weights = np.ones(src.shape[-2])
    h = np.einsum("n,...ni,...nj->...ij", weights, dst, src)  # sum_n w dst src^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(u @ vt))
    d = np.where(d == 0, 1.0, d)
    fix = np.ones(h.shape[:-2] + (3,))
    fix[..., 2] = d
    return (u * fix[..., None, :]) @ vt


def rotvec_to_euler(rotvec: np.ndarray, order: str = "XZY") -> np.ndarray:
    """Axis-angle ``(*, 3)`` to intrinsic Euler angles in radians, indexed by axis (x, y, z).

    The inverse of :func:`euler_to_matrix` (numpy, through scipy). Near gimbal lock the
    split between the first and last angle is arbitrary but the rotation is exact.
    """
    import warnings

    from scipy.spatial.transform import Rotation

    order = _check_order(order)
    flat = np.asarray(rotvec, dtype=np.float64).reshape(-1, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # scipy's "Gimbal lock detected"
        seq = Rotation.from_rotvec(flat).as_euler(order)
    by_axis = seq[:, [order.index(a) for a in "XYZ"]]
    return by_axis.reshape(np.shape(rotvec))
