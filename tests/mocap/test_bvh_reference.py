"""BVH forward kinematics against an independent reader (``bvhio``) and hand-made golden numbers.

The CMU clips live outside the repo in ``../shared/data`` (never copied in); tests that need
them skip when that folder is absent.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bvh_check import bvhio_positions as _bvhio_positions

from sketchfit.mocap.bvh import read_bvh

CMU_CLIPS = ("131_01.bvh", "131_02.bvh")
N_FRAMES_CHECKED = 24  # spread over each clip
REL_TOL = 1e-4  # of the body height


def shared_data_dir() -> Path:
    """The read-only mocap folder beside the repo, or skip."""
    d = Path(__file__).resolve().parents[2].parent / "shared" / "data"
    if not d.is_dir():
        pytest.skip(f"shared mocap data not found at {d} (it lives outside the repo)")
    return d


def cmu_bvh(name: str) -> Path:
    p = shared_data_dir() / "cmu_bvh" / name
    if not p.is_file():
        pytest.skip(f"shared CMU clip {p} is missing")
    return p


@pytest.mark.parametrize("clip", CMU_CLIPS)
def test_bvh_fk_matches_bvhio(clip: str) -> None:
    pytest.importorskip("bvhio")
    path = cmu_bvh(clip)
    motion = read_bvh(path, unit_m=1.0)
    assert motion.unit_m == 1.0
    frames = np.unique(np.linspace(0, motion.num_frames - 1, N_FRAMES_CHECKED).round().astype(int))
    ours = motion.joint_positions(frames)  # (F, J, 3), file units
    ref, rest_height = _bvhio_positions(path, frames)

    names = motion.skeleton.joint_names
    # every joint (end sites included) is matched by name, both ways
    assert set(ref) == set(names), (sorted(set(ref) ^ set(names)))
    assert sum(n.endswith("_end") for n in names) > 0

    # body height: vertical extent of the rest pose (bvhio's) and of every checked frame (ours)
    assert rest_height > 1.0
    frame_heights = np.ptp(ours[..., 1], axis=1)
    height = min(rest_height, float(frame_heights.min()))
    assert height > 1.0

    err = np.stack([np.linalg.norm(ours[:, names.index(n)] - ref[n], axis=-1) for n in names], axis=1)
    worst = np.unravel_index(int(np.argmax(err)), err.shape)
    assert err.max() < REL_TOL * height, (
        f"{clip}: joint {names[worst[1]]!r} frame {frames[worst[0]]} is off by {err.max():.3g} "
        f"(body height {height:.3g})")
    # the clip really moves: the comparison is not between two rest poses
    assert np.ptp(ours[:, 0], axis=0).max() > 0.05 * height


@pytest.mark.parametrize("clip", CMU_CLIPS)
@pytest.mark.parametrize("convert", ["crlf_to_lf", "lf_to_crlf"])
def test_bvh_line_endings_do_not_matter(clip: str, convert: str, tmp_path: Path) -> None:
    path = cmu_bvh(clip)
    raw = path.read_bytes()
    lf = raw.replace(b"\r\n", b"\n")
    if convert == "crlf_to_lf":
        assert b"\r\n" in raw, "the shared clip was expected to hold CRLF line endings"
        new = lf
    else:
        new = lf.replace(b"\n", b"\r\n")
    assert new != raw
    copy = tmp_path / path.name
    copy.write_bytes(new)

    a = read_bvh(path, unit_m=1.0)
    b = read_bvh(copy, unit_m=1.0)
    assert a.skeleton.joint_names == b.skeleton.joint_names
    assert a.num_frames == b.num_frames
    assert a.fps == b.fps
    np.testing.assert_array_equal(a.joint_positions(), b.joint_positions())
    # the unit inference sees the same skeleton too
    assert read_bvh(path).unit_m == read_bvh(copy).unit_m


def test_written_end_sites_have_a_length_along_the_limb_and_both_readers_agree(tmp_path: Path) -> None:
    """Our own files (:func:`~sketchfit.mocap.bvh.write_bvh`): the head, wrists and ankles end in
    End Sites of a length (before: zero, which Blender takes for a zero-length bone), every
    joint and End Site where bvhio puts it, and the built-in ``sketchfit`` map still maps it."""
    pytest.importorskip("bvhio")
    from sketchfit.core import skeleton as sk
    from sketchfit.database.build import default_clip_paths
    from sketchfit.mocap.bvh import END_SITES_M, write_bvh
    from sketchfit.mocap.jointmap import builtin_map_for
    from sketchfit.mocap.load import load_motion
    from sketchfit.mocap.retarget import retarget

    # by hand: the head's and the hands' go on along their bone, the feet's forward (+z)
    rest = np.asarray(sk.REST_OFFSETS_M)
    for leaf, bone, length in (("head", "head", 0.10), ("wrist_l", "wrist_l", 0.08), ("wrist_r", "wrist_r", 0.08)):
        along = rest[sk.JOINT_INDEX[bone]] / np.linalg.norm(rest[sk.JOINT_INDEX[bone]])
        assert np.allclose(END_SITES_M[leaf], length * along)
    assert END_SITES_M["ankle_l"] == END_SITES_M["ankle_r"] == (0.0, 0.0, 0.12)
    m = retarget(load_motion(default_clip_paths()[0]))
    path = write_bvh(tmp_path / "walk.bvh", m.local_rotations_aa[::10], m.root_translation_m[::10], m.fps)
    motion = read_bvh(path)
    assert motion.unit_m == 0.01 and builtin_map_for(motion.skeleton).name == "sketchfit"
    names = motion.skeleton.joint_names
    for leaf, end in END_SITES_M.items():  # an End Site is a joint <leaf>_end at its offset
        assert np.allclose(motion.skeleton.offsets_m[names.index(leaf + "_end")], end)
    ours = motion.joint_positions() / motion.unit_m  # (F, J, 3), file units
    frames = np.arange(motion.num_frames)
    ref, _ = _bvhio_positions(path, frames)
    assert set(ref) == set(names) and len(names) == sk.NUM_JOINTS + len(END_SITES_M)
    for n in names:
        assert np.abs(ours[:, names.index(n)] - ref[n]).max() < 1e-4, n
    for leaf, end in END_SITES_M.items():  # posed, each still its length from its joint
        gap = np.linalg.norm(ours[:, names.index(leaf + "_end")] - ours[:, names.index(leaf)], axis=-1)
        assert np.allclose(gap, 100.0 * np.linalg.norm(end), atol=1e-6)


# --------------------------------------------------------------------------- golden

TINY_BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
    JOINT Head
    {
      OFFSET 0 5 0
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 3 0
      }
    }
  }
  JOINT Leg
  {
    OFFSET 2 -1 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 -8 1
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.04
{frames}
"""
# per frame: Hips pos(3) rot ZYX(3) | Spine pos(3) rot XYZ(3) | Head rot XYZ(3) | Leg rot XYZ(3)
TINY_FRAMES = np.array([
    [1, 2, 3, 0, 0, 0, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0],
    [0, 0, 0, 90, 0, 0, 1, 10, 0, 0, 0, 90, 0, 0, 0, 90, 0, 0],
    [0.5, 9, -2, 30, -20, 15, 0.3, 9.5, -0.2, 25, -40, 60, -10, 35, 80, 45, 10, -70],
], dtype=np.float64)
TINY_NAMES = ("Hips", "Spine", "Head", "Head_end", "Leg", "Leg_end")

# worked out on paper for the first two frames
TINY_GOLDEN_F0 = np.array([[1, 2, 3], [1, 12, 3], [1, 17, 3], [1, 20, 3], [3, 1, 3], [3, -7, 4]], dtype=np.float64)
# frame 1: Hips Rz(90) (x->y, y->-x); Spine translated (1, 10, 0) and Rz(90) again (so 180 in
# the world); Leg Rx(90) (y->z, z->-y) under the hips' Rz(90): end (0,-8,1) -> (0,-1,-8) -> (1,0,-8)
TINY_GOLDEN_F1 = np.array([[0, 0, 0], [-10, 1, 0], [-10, -4, 0], [-10, -7, 0], [1, 2, 0], [2, 2, -8]],
                          dtype=np.float64)


def _rot(axes: str, degs, reverse: bool = False) -> np.ndarray:
    """Rotations about each listed axis, composed in the order listed: R1 @ R2 @ R3
    (``reverse``: R3 @ R2 @ R1, the classic mistake)."""
    mats = [Rotation.from_euler(a.lower(), d, degrees=True).as_matrix() for a, d in zip(axes, degs)]
    if reverse:
        mats = mats[::-1]
    return mats[0] @ mats[1] @ mats[2]


def _tiny_expected(row: np.ndarray, reverse: bool = False) -> np.ndarray:
    hips_p, hips_r = row[0:3], _rot("ZYX", row[3:6], reverse)
    spine_t, spine_r = row[6:9], _rot("XYZ", row[9:12], reverse)
    head_r = _rot("XYZ", row[12:15], reverse)
    leg_r = _rot("XYZ", row[15:18], reverse)
    spine_w = hips_r @ spine_r
    head_p = hips_p + hips_r @ spine_t + spine_w @ np.array([0.0, 5, 0])
    leg_p = hips_p + hips_r @ np.array([2.0, -1, 0])
    return np.stack([
        hips_p,
        hips_p + hips_r @ spine_t,
        head_p,
        head_p + spine_w @ head_r @ np.array([0.0, 3, 0]),
        leg_p,
        leg_p + hips_r @ leg_r @ np.array([0.0, -8, 1]),
    ])


def test_tiny_bvh_matches_hand_computed_fk(tmp_path: Path) -> None:
    frames_txt = "\n".join(" ".join(f"{v:g}" for v in row) for row in TINY_FRAMES)
    path = tmp_path / "tiny.bvh"
    path.write_text(TINY_BVH.replace("{frames}", frames_txt))
    motion = read_bvh(path, unit_m=1.0)

    assert motion.skeleton.joint_names == TINY_NAMES
    assert motion.skeleton.parents == (-1, 0, 1, 2, 0, 4)
    assert motion.fps == pytest.approx(25.0)
    assert motion.info["rotation_orders"] == {"Hips": "ZYX", "Spine": "XYZ", "Head": "XYZ", "Leg": "XYZ"}
    pos = motion.joint_positions()
    assert pos.shape == (3, 6, 3)

    np.testing.assert_allclose(pos[0], TINY_GOLDEN_F0, atol=1e-9)
    np.testing.assert_allclose(pos[1], TINY_GOLDEN_F1, atol=1e-9)
    for f, row in enumerate(TINY_FRAMES):
        np.testing.assert_allclose(pos[f], _tiny_expected(row), atol=1e-9, err_msg=f"frame {f}")
    # the paper values agree with the scipy composition (guards the helper itself)
    np.testing.assert_allclose(_tiny_expected(TINY_FRAMES[1]), TINY_GOLDEN_F1, atol=1e-9)
    # a reversed composition (R3 @ R2 @ R1) would give other positions for the general frame
    wrong = _tiny_expected(TINY_FRAMES[2], reverse=True)
    assert np.abs(wrong - pos[2]).max() > 0.1

    # unit_m scales every position
    np.testing.assert_allclose(read_bvh(path, unit_m=0.01).joint_positions(), pos * 0.01, atol=1e-12)
