"""The hand-drawing noise model: deterministic per seed, noise-free when switched off, bounded."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.descriptor.describe import stick_pixels
from sketchfit.fitting.noise import NO_NOISE, NoiseConfig, draw_strokes
from sketchfit.render.frames import ImageFrame
from sketchfit.render.views import ViewSet


def joints_px() -> np.ndarray:
    rot = torch.zeros(1, 16, 3, dtype=torch.float64)
    rot[0, sk.JOINT_INDEX["shoulder_l"], 2] = 1.0
    px = stick_pixels(forward_kinematics(rot), ViewSet((20.0,), (0.0,)), ImageFrame(720, 360.0))[0, 0]
    return px.numpy()


def test_no_noise_draws_the_figure_exactly():
    j = joints_px()
    strokes = draw_strokes(j, np.random.default_rng(0), NO_NOISE)
    assert len(strokes) == 7
    for (_, chain), s in zip(sk.PARTS, strokes):
        ends = j[[sk.JOINT_INDEX[n] for n in chain]]
        assert np.allclose(s[0], ends[0]) and np.allclose(s[-1], ends[-1])
        # every drawn point lies on the polyline (a point of some segment)
        def dist(a, b):
            u, v = b - a, s - a
            return np.abs(u[0] * v[:, 1] - u[1] * v[:, 0]) / np.linalg.norm(u)

        d = np.min([dist(a, b) for a, b in zip(ends[:-1], ends[1:])], 0)
        assert d.max() < 1e-9
        assert np.diff(s, axis=0).__abs__().max() <= 6.0 + 1e-9  # mouse steps of at most spacing_px


def test_same_seed_same_strokes_and_noise_is_bounded():
    j = joints_px()
    a = draw_strokes(j, np.random.default_rng(5))
    b = draw_strokes(j, np.random.default_rng(5))
    c = draw_strokes(j, np.random.default_rng(6))
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not all(x.shape == y.shape and np.allclose(x, y) for x, y in zip(a, c))
    height = np.ptp(j[:, 1])
    # the trunk's end (the pelvis) stays within a few percent of the body height
    assert np.linalg.norm(a[0][-1] - j[sk.JOINT_INDEX["pelvis"]]) < 0.1 * height


def test_bad_noise_settings():
    with pytest.raises(ValueError, match="noise.wobble"):
        NoiseConfig(wobble=-1.0)
    with pytest.raises(ValueError, match="spacing_px"):
        NoiseConfig(spacing_px=0.0)
