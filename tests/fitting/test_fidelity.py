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


@pytest.mark.parametrize("noise_seed", [None, 1, 4])
def test_an_akimbo_sketch_is_fitted_with_each_elbow_at_its_drawn_corner(small_db, noise_seed):
    """Each fitted elbow lies within 5 % of the body's height of the corner drawn (exactly, and
    drawn by hand with the synthesiser's default noise: the corner is where the noisy stroke bends)."""
    px = akimbo_joints()
    height = float(np.ptp(px[:, 1]))
    if noise_seed is None:
        strokes, drawn = through(px), px
    else:
        strokes, drawn = draw_sketch(px, np.random.default_rng(noise_seed), NoiseConfig())
    sketch = Sketch(720, 720, [Stroke(name, s) for (name, _), s in zip(sk.PARTS, strokes)])
    r = Fitter(small_db, FitSettings(method="pso+grad")).fit(sketch)
    for side in "lr":
        j = J[f"elbow_{side}"]
        err = float(np.linalg.norm(r.pose.joints_canvas[j] - drawn[j])) / height
        assert err < 0.05, f"elbow_{side} is {100 * err:.1f} % of the height from its drawn corner"
    # the elbows are bent, not hanging: the forearm turns back towards the hip
    for side in "lr":
        upper = r.pose.joints_camera[J[f"elbow_{side}"]] - r.pose.joints_camera[J[f"shoulder_{side}"]]
        fore = r.pose.joints_camera[J[f"wrist_{side}"]] - r.pose.joints_camera[J[f"elbow_{side}"]]
        cos = float(upper @ fore / (np.linalg.norm(upper) * np.linalg.norm(fore)))
        assert cos < 0.5, f"elbow_{side} bends by {math.degrees(math.acos(cos)):.0f} degrees only"
