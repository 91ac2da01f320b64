"""Fit fidelity: the fitted pose follows what was drawn (issue 13's akimbo case)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.fitting.fitter import FitSettings, Fitter
from sketchfit.fitting.noise import NoiseConfig, draw_sketch
from sketchfit.formats import Sketch, Stroke
from sketchfit.render.frames import CanvasFrame

J = sk.JOINT_INDEX


def akimbo_joints(px_per_m: float = 260.0, centre=(360.0, 420.0)) -> np.ndarray:
    """The rest pose seen from the front with both hands on the hips, elbows out: the upper
    arms 50 degrees out from hanging, the forearms 40 degrees back in (a right-angle bend in
    the image plane, the canonical bone lengths); its ``(16, 2)`` canvas joints."""
    cam = forward_kinematics(torch.zeros(1, 16, 3, dtype=torch.float64))[0].numpy()
    for side, out in (("l", 1.0), ("r", -1.0)):
        upper, fore = (math.dist(cam[J[a]], cam[J[b]]) for a, b in
                       ((f"shoulder_{side}", f"elbow_{side}"), (f"elbow_{side}", f"wrist_{side}")))
        a, b = math.radians(50), math.radians(40)
        elbow = cam[J[f"shoulder_{side}"]] + upper * np.array([out * math.sin(a), -math.cos(a), 0.0])
        cam[J[f"elbow_{side}"]] = elbow
        cam[J[f"wrist_{side}"]] = elbow + fore * np.array([-out * math.sin(b), -math.cos(b), 0.0])
    return CanvasFrame.at_px_per_m(720, 720, centre, px_per_m).project(torch.from_numpy(cam)).numpy()


def through(px: np.ndarray, n: int = 12) -> list[np.ndarray]:
    """The seven strokes exactly through the joints, ``n`` samples per bone."""
    out = []
    for _, chain in sk.PARTS:
        pts = px[[J[c] for c in chain]]
        t = np.linspace(0, 1, n, endpoint=False)[:, None]
        out.append(np.concatenate([a + (b - a) * t for a, b in zip(pts[:-1], pts[1:])] + [pts[-1:]]))
    return out


def fit_akimbo(db, noise_seed):
    """The akimbo sketch (exact, or drawn by hand with the synthesiser's default noise) and its
    fit: ``(elbow errors in % of the height from the drawn corners, elbow bends in degrees)``,
    left then right."""
    px = akimbo_joints()
    height = float(np.ptp(px[:, 1]))
    if noise_seed is None:
        strokes, drawn = through(px), px
    else:
        strokes, drawn = draw_sketch(px, np.random.default_rng(noise_seed), NoiseConfig())
    sketch = Sketch(720, 720, [Stroke(name, s) for (name, _), s in zip(sk.PARTS, strokes)])
    r = Fitter(db, FitSettings(method="pso+grad")).fit(sketch)
    errs, bends = [], []
    for side in "lr":
        j = J[f"elbow_{side}"]
        errs.append(100 * float(np.linalg.norm(r.pose.joints_canvas[j] - drawn[j])) / height)
        upper = r.pose.joints_camera[j] - r.pose.joints_camera[J[f"shoulder_{side}"]]
        fore = r.pose.joints_camera[J[f"wrist_{side}"]] - r.pose.joints_camera[j]
        bends.append(math.degrees(math.acos(float(upper @ fore / (np.linalg.norm(upper) * np.linalg.norm(fore))))))
    return errs, bends


def test_an_akimbo_sketch_is_fitted_with_each_elbow_at_its_drawn_corner(small_db):
    """Drawn exactly through the pose: each fitted elbow lies within 5 % of the body's height of
    the corner drawn, and bends (the forearm turns back towards the hip, not hanging)."""
    errs, bends = fit_akimbo(small_db, None)
    assert max(errs) < 5.0, f"elbows {errs} % of the height from their drawn corners"
    assert min(bends) > 60.0, f"elbows bend by {bends} degrees only"


@pytest.mark.slow
def test_akimbo_sketches_drawn_by_hand_are_fitted_with_the_elbows_at_their_corners(small_db):
    """12 hand-drawn akimbo sketches (the synthesiser's default noise: bone lengths drawn ~8 %
    off, jitter, wobble): at least 22 of the 24 elbows within 5 % of the height of the corner
    drawn, the median within 2 %, and at least 22 bent by more than 60 degrees. (The misses
    are upper arms drawn 15-30 % short: the fit keeps the bone in the drawn direction rather
    than tilting it that far out of the image plane.)"""
    errs, bends = [], []
    for seed in range(12):
        e, b = fit_akimbo(small_db, seed)
        errs += e
        bends += b
    within = sum(e < 5.0 for e in errs)
    assert within >= 22, f"{within} of 24 elbows within 5 %: {[round(e, 1) for e in errs]}"
    assert float(np.median(errs)) < 2.0
    assert sum(b > 60.0 for b in bends) >= 22, f"bends {[round(b) for b in bends]}"
