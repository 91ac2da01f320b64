"""The depth readings' thumbnails (:mod:`sketchfit.render.thumbnails`): the oblique view by hand,
captions in words that fit, and the differing limbs the only ones in colour."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sketchfit.core import skeleton as sk
from sketchfit.render.mannequin import joint_positions
from sketchfit.render.palette import PART_RGB
from sketchfit.render.thumbnails import flip_caption, oblique, reading_thumbnails
from sketchfit.ui.handlers import THUMBNAIL_PX

LIMBS = ("arm_l", "arm_r", "leg_l", "leg_r")


def test_the_oblique_view_by_hand():
    # turned a quarter turn, level: what came towards the viewer goes to the image's left
    assert np.allclose(oblique([[0.0, 0.0, 1.0]], 90.0, 0.0), [[-1.0, 0.0, 0.0]])
    assert np.allclose(oblique([[1.0, 0.0, 0.0]], 90.0, 0.0), [[0.0, 0.0, 1.0]])
    # seen from 30 degrees above, no turn: a point towards the viewer drops by sin 30
    assert np.allclose(oblique([[0.0, 0.0, 1.0]], 0.0, 30.0), [[0.0, -0.5, np.sqrt(3) / 2]])
    pts = np.random.default_rng(0).normal(size=(50, 3))
    assert np.allclose(np.linalg.norm(oblique(pts), axis=1), np.linalg.norm(pts, axis=1))  # a rotation


def test_captions_name_the_limbs_in_words():
    assert flip_caption(("arm_l", "leg_r")) == "left arm, right leg flipped"
    assert flip_caption(("arm_l", "leg_l", "leg_r")) == "left arm, both legs flipped"
    assert flip_caption(("arm_r",)) == "right arm flipped"
    assert flip_caption(LIMBS) == "all limbs flipped"
    assert flip_caption(()) == "another pose"


def _count(img, rgb, tol=12) -> int:
    a = np.asarray(img).astype(int)
    return int((np.abs(a - np.asarray(rgb)).max(-1) <= tol).sum())


def _readings(flips):
    rest = joint_positions(np.zeros((sk.NUM_JOINTS, 3)))
    return np.stack([rest] * len(flips))


def test_only_the_limbs_that_differ_are_drawn_in_colour():
    flips = [(), ("arm_l",), ("arm_r", "leg_l")]
    imgs = reading_thumbnails(_readings(flips), [0.9, 0.8, 0.7], flips, shown=0)
    assert [im.size for im in imgs] == [(240, 240)] * 3 and all(im.mode == "RGB" for im in imgs)
    colour = {name: PART_RGB[sk.PART_NAMES.index(name)] for name in LIMBS}
    assert all(_count(imgs[0], colour[n]) > 60 for n in LIMBS)  # the pose shown: whole, in its colours
    assert _count(imgs[1], colour["arm_l"]) > 200  # thick
    assert _count(imgs[1], colour["arm_l"]) > 2 * _count(imgs[0], colour["arm_l"])
    for n in ("arm_r", "leg_l", "leg_r"):
        assert _count(imgs[1], colour[n]) == 0, n  # faint grey
    assert _count(imgs[2], colour["arm_l"]) == 0 and _count(imgs[2], colour["leg_l"]) > 200
    # the pose shown is the reading named, wherever it sits
    again = reading_thumbnails(_readings(flips), [0.9, 0.8, 0.7], flips, shown=1)
    assert all(_count(again[1], colour[n]) > 60 for n in LIMBS) and _count(again[0], colour["arm_r"]) == 0


def test_every_caption_fits_the_gallery_thumbnail():
    """Each of the 15 sets of limbs: the caption's ink stays inside the thumbnail's width (a
    caption running off the edge, cut as the gallery's label cut the old ones, fails)."""
    flips = [()] + [c for r in range(1, 5) for c in itertools.combinations(LIMBS, r)]
    imgs = reading_thumbnails(_readings(flips), [0.5] * len(flips), flips, shown=0, size=THUMBNAIL_PX)
    for f, im in zip(flips, imgs):
        strip = np.asarray(im.convert("L"))[-40:]  # the caption's two lines
        ink = np.nonzero((strip < 120).any(0))[0]
        assert ink.size > 0 and ink.min() >= 4 and ink.max() <= THUMBNAIL_PX - 5, (f, ink.min(), ink.max())
        assert (np.asarray(im.convert("L"))[:-45] < 215).sum() > 300  # a figure above the caption


def test_bad_readings_are_refused():
    with pytest.raises(ValueError, match=r"\(R, 16, 3\)"):
        reading_thumbnails(np.zeros((2, 15, 3)), [1, 1], [(), ()], 0)
    with pytest.raises(ValueError, match="shown in range"):
        reading_thumbnails(np.zeros((2, 16, 3)), [1, 1], [(), ()], 2)
