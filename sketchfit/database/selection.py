"""Choosing representative poses: the Kovar–Gleicher–Pighin point-cloud distance.

Motion Graphs (Kovar et al. 2002): two frames are compared through windows of w frames (DESIGN.md's F)
around them; the joints of each window form a point cloud, weighted per frame with a
taper towards the window's ends; the distance is the weighted sum of squared distances
after the rigid 2D alignment (a rotation about the vertical axis and a translation on
the floor) that minimises it, which has a closed form. A clip's frames are walked in
order and a frame is kept when its distance to the last kept frame exceeds lambda.

Also: left/right mirroring of canonical poses, and categories from clip names.

Glossary: T frames, w window frames, J joints (16).
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass

import numpy as np

from ..core import skeleton as sk


@dataclass(frozen=True)
class SelectionConfig:
    """Attributes:
        window: w, frames per window (odd; clipped at a clip's ends).
        threshold_m2: lambda, keep a frame when its distance to the last kept one exceeds
            this (weighted mean squared joint distance, m^2); 0 keeps every frame.
        fps: frame rate the window is measured in; clips at other rates are compared
            with windows of the same duration.
    """

    window: int = 5
    threshold_m2: float = 0.004
    fps: float = 30.0

    def __post_init__(self) -> None:
        if self.window < 1:
            raise ValueError(f"window must be at least 1 frame, got {self.window}")
        if not (self.threshold_m2 >= 0 and math.isfinite(self.threshold_m2)):
            raise ValueError(f"threshold_m2 must be a non-negative number, got {self.threshold_m2}")
        if not self.fps > 0:
            raise ValueError(f"fps must be positive, got {self.fps}")


def window_weights(window: int) -> np.ndarray:
    """Per-frame weights of a window, tapering linearly to its ends, ``(w,)`` summing to 1."""
    half = (window - 1) / 2.0
    w = 1.0 - np.abs(np.arange(window) - half) / (half + 1.0)
    return w / w.sum()


def kgp_distance(a: np.ndarray, b: np.ndarray, weights: np.ndarray) -> float:
    """The KGP distance between two point clouds, minimised over a floor-plane rigid motion of ``b``.

    Args:
        a, b: ``(n, 3)`` points (y up).
        weights: ``(n,)`` non-negative, any sum.

    Returns:
        ``sum_i w_i |a_i - T(b_i)|^2 / sum_i w_i`` for the best T = rotation about y by
        theta, then translation (x0, 0, z0) (closed form of Kovar et al. 2002).
    """
    w = weights / weights.sum()
    xa, za, xb, zb = a[:, 0], a[:, 2], b[:, 0], b[:, 2]
    mxa, mza, mxb, mzb = (w * xa).sum(), (w * za).sum(), (w * xb).sum(), (w * zb).sum()
    num = (w * (xa * zb - xb * za)).sum() - (mxa * mzb - mxb * mza)
    den = (w * (xa * xb + za * zb)).sum() - (mxa * mxb + mza * mzb)
    theta = math.atan2(num, den)
    c, s = math.cos(theta), math.sin(theta)
    x0 = mxa - (mxb * c + mzb * s)
    z0 = mza - (-mxb * s + mzb * c)
    bx = xb * c + zb * s + x0
    bz = -xb * s + zb * c + z0
    d = (xa - bx) ** 2 + (a[:, 1] - b[:, 1]) ** 2 + (za - bz) ** 2
    return float((w * d).sum())


def select_frames(joints: np.ndarray, cfg: SelectionConfig = SelectionConfig(), fps: float | None = None) -> list[int]:
    """Representative frames of one clip, in order (the first frame is always kept).

    Args:
        joints: ``(T, 16, 3)`` world joint positions of the clip.
        fps: the clip's frame rate (default ``cfg.fps``): windows span the same time at any rate.
    """
    t = joints.shape[0]
    if t == 0:
        return []
    if cfg.threshold_m2 == 0:
        return list(range(t))
    step = max(1, round((fps or cfg.fps) / cfg.fps))
    offsets = step * (np.arange(cfg.window) - cfg.window // 2)
    w = np.repeat(window_weights(cfg.window), joints.shape[1])

    def window(i: int) -> np.ndarray:
        return joints[np.clip(i + offsets, 0, t - 1)].reshape(-1, 3)

    kept, last = [0], window(0)
    for i in range(1, t):
        cur = window(i)
        if kgp_distance(last, cur, w) > cfg.threshold_m2:
            kept.append(i)
            last = cur
    return kept


def mirror_rotations(rot_aa: np.ndarray) -> np.ndarray:
    """Left/right mirror of canonical local rotations ``(..., 16, 3)`` (reflection x -> -x).

    A rotation vector is a pseudovector: reflecting through the x = 0 plane maps
    ``(a, b, c)`` to ``(a, -b, -c)``; the joints swap sides by :data:`skeleton.MIRROR`.
    """
    out = rot_aa[..., list(sk.MIRROR), :].copy()
    out[..., 1:] *= -1.0
    return out


def mirror_joints(joints: np.ndarray) -> np.ndarray:
    """Left/right mirror of joint positions ``(..., 16, 3)``."""
    out = joints[..., list(sk.MIRROR), :].copy()
    out[..., 0] *= -1.0
    return out


DEFAULT_CATEGORIES: dict[str, str] = {
    "*walk*": "walk", "*run*": "run", "*jump*": "jump", "*spinkick*": "kick", "*kick*": "kick",
    "*punch*": "punch", "*dance*": "dance", "*lambada*": "dance", "*pirouette*": "dance",
    "*cartwheel*": "acrobatics", "*backflip*": "acrobatics", "*roll*": "acrobatics", "*spin*": "dance",
    "*crawl*": "crawl", "*getup*": "getup",
}


def category_of(clip: str, patterns: dict[str, str] = DEFAULT_CATEGORIES) -> str | None:
    """The category of a clip name: the first glob pattern (case-insensitive) that matches, else None."""
    name = clip.lower()
    for pat, cat in patterns.items():
        if fnmatch.fnmatch(name, pat.lower()):
            return cat
    return None


def propagate_labels(joints: np.ndarray, labels: list[str | None], pose_clip: np.ndarray) -> list[str | None]:
    """Give unlabelled clips the category of their nearest labelled poses (majority vote).

    Args:
        joints: ``(P, 16, 3)`` poses, heading removed, pelvis at the origin.
        labels: category of each clip (None = unlabelled).
        pose_clip: ``(P,)`` clip index of each pose.

    Returns:
        labels with every unlabelled clip filled (unchanged when no clip is labelled).
    """
    labels = list(labels)
    known = np.array([labels[c] is not None for c in pose_clip])
    if not known.any() or known.all():
        return labels
    flat = joints.reshape(joints.shape[0], -1)
    ref, ref_clip = flat[known], pose_clip[known]
    for c, lab in enumerate(list(labels)):
        if lab is not None:
            continue
        mine = flat[pose_clip == c]
        if mine.shape[0] == 0:
            continue
        nearest = np.concatenate([((m[:, None, :] - ref[None]) ** 2).sum(-1).argmin(1)  # (n, P_known) at a time
                                  for m in np.array_split(mine, max(1, mine.shape[0] // 128))])
        votes = [labels[ref_clip[j]] for j in nearest]
        labels[c] = max(set(votes), key=votes.count)
    return labels
