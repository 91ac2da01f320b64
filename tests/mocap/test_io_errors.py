"""Bad input gets a clear error naming the file (and line), never a traceback from deep inside.

Every broken file is derived from a small, valid hand-made text written here into ``tmp_path``;
:func:`test_base_texts_load` checks those bases are valid, so each failure below is caused by
the one defect the test puts in.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sketchfit.core.skeleton import JOINT_NAMES
from sketchfit.errors import JointMapError, MotionFormatError
from sketchfit.mocap.deepmimic import FRAME_LAYOUT, FRAME_SIZE
from sketchfit.mocap.jointmap import load_joint_map
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget

# --------------------------------------------------------------------------- base texts

SMALL_BVH = """\
HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Yrotation Xrotation
    JOINT Head
    {
      OFFSET 0 5 0
      CHANNELS 3 Zrotation Yrotation Xrotation
      End Site
      {
        OFFSET 0 3 0
      }
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3 4 5 6
0 91 0 1 0 0 2 3 4 5 6 7
0 92 0 2 0 0 3 4 5 6 7 8
"""

SMALL_ASF = """\
:version 1.10
:name tiny
:units
  mass 1.0
  length 0.45
  angle deg
:documentation
  hand-made test skeleton
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
    id 1
    name lfemur
    direction 0 -1 0
    length 7
    axis 0 0 20 XYZ
    dof rx ry rz
    limits (-160.0 20.0)
           (-70.0 70.0)
           (-60.0 70.0)
  end
  begin
    id 2
    name ltibia
    direction 0 -1 0
    length 7
    axis 0 0 20 XYZ
    dof rx
    limits (-10.0 170.0)
  end
:hierarchy
  begin
    root lfemur
    lfemur ltibia
  end
"""

AMC_HEADER = """\
#!OML:ASF tiny.asf
:FULLY-SPECIFIED
:DEGREES
"""
SMALL_AMC = AMC_HEADER + """\
1
root 0 16 0 0 0 0
lfemur 10 0 0
ltibia 20
2
root 0 16 1 0 5 0
lfemur 12 0 0
ltibia 25
"""


def _deepmimic_frame(dur: float = 0.0333, n: int = FRAME_SIZE) -> list[float]:
    fr = [dur, 0.0, 0.9, 0.0]
    for _, kind, _ in FRAME_LAYOUT:
        fr += [1.0, 0.0, 0.0, 0.0] if kind == "quat" else [0.1]
    assert len(fr) == FRAME_SIZE
    return fr[:n]


def _deepmimic_text(frames: list[list[float]]) -> str:
    return json.dumps({"Loop": "wrap", "Frames": frames}, indent=1)


# --------------------------------------------------------------------------- helpers

def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _line_of(text: str, needle: str, nth: int = 0) -> int:
    """1-based number of the ``nth`` line containing ``needle``."""
    hits = [i + 1 for i, ln in enumerate(text.splitlines()) if needle in ln]
    assert len(hits) > nth, f"{needle!r} not in the test text"
    return hits[nth]


def _load_error(path: Path, *, line: int | None, reason: str, **kw) -> MotionFormatError:
    """``load_motion(path)`` must raise a MotionFormatError naming ``path`` (and ``line``)."""
    with pytest.raises(MotionFormatError) as info:
        load_motion(path, **kw)
    err = info.value
    msg = str(err)
    assert path.name in msg, msg
    assert err.path == str(path), (err.path, str(path))
    assert err.line == line, msg
    if line is not None:
        assert f"{path.name}:{line}:" in msg, msg
    assert reason in err.reason, msg
    assert "\n" not in msg  # one line, printable by the command line as is
    return err


def _replace_once(text: str, old: str, new: str) -> str:
    assert text.count(old) == 1, old
    return text.replace(old, new)


# --------------------------------------------------------------------------- bases are valid

def test_base_texts_load(tmp_path: Path) -> None:
    bvh = load_motion(_write(tmp_path, "ok.bvh", SMALL_BVH))
    assert bvh.num_frames == 3 and bvh.skeleton.joint_names == ("Hips", "Spine", "Head", "Head_end")

    amc_dir = tmp_path / "amc"
    amc_dir.mkdir()
    _write(amc_dir, "tiny.asf", SMALL_ASF)
    amc = load_motion(_write(amc_dir, "tiny.amc", SMALL_AMC))
    assert amc.num_frames == 2 and "ltibia_end" in amc.skeleton.joint_names

    dm = load_motion(_write(tmp_path, "ok.txt", _deepmimic_text([_deepmimic_frame()] * 2)))
    assert dm.num_frames == 2 and dm.source_format == "deepmimic"


# --------------------------------------------------------------------------- missing / unknown

def test_missing_file(tmp_path: Path) -> None:
    _load_error(tmp_path / "nowhere.bvh", line=None, reason="no such file")


@pytest.mark.parametrize("name, text", [
    ("clip.xyz", SMALL_BVH),                      # a BVH under a foreign extension
    ("clip.txt", "just some notes, no Frames\n"),  # a .txt that is not a DeepMimic clip
    ("clip.json", json.dumps({"frames": []})),     # JSON without DeepMimic's 'Frames' key
])
def test_unknown_extension_or_format(tmp_path: Path, name: str, text: str) -> None:
    err = _load_error(_write(tmp_path, name, text), line=None, reason="unknown motion format")
    assert ".bvh" in str(err) and ".amc" in str(err)  # says what is expected


def test_lone_asf_is_refused(tmp_path: Path) -> None:
    _load_error(_write(tmp_path, "tiny.asf", SMALL_ASF), line=None, reason="give its .amc")


# --------------------------------------------------------------------------- BVH

def test_bvh_truncated_hierarchy(tmp_path: Path) -> None:
    cut = "\n".join(SMALL_BVH.splitlines()[:_line_of(SMALL_BVH, "JOINT Head") + 2]) + "\n"
    assert "MOTION" not in cut
    p = _write(tmp_path, "cut.bvh", cut)
    _load_error(p, line=len(cut.splitlines()), reason="file ends before MOTION")


def test_bvh_fewer_frame_lines_than_frames_says(tmp_path: Path) -> None:
    text = SMALL_BVH.rsplit("0 92", 1)[0]  # drop the last frame line
    assert text.count("\n0 9") == 2
    p = _write(tmp_path, "short.bvh", text)
    err = _load_error(p, line=len(text.splitlines()), reason="truncated")
    assert "Frames says 3" in err.reason and "holds 2" in err.reason


def test_bvh_more_frame_lines_than_frames_says(tmp_path: Path) -> None:
    text = SMALL_BVH + "0 93 0 3 0 0 4 5 6 7 8 9\n"
    p = _write(tmp_path, "long.bvh", text)
    _load_error(p, line=len(text.splitlines()), reason="more frame lines than Frames says (3)")


def test_bvh_channels_count_mismatch(tmp_path: Path) -> None:
    old = "    CHANNELS 3 Zrotation Yrotation Xrotation\n    JOINT Head"
    text = _replace_once(SMALL_BVH, old, "    CHANNELS 3 Zrotation Yrotation\n    JOINT Head")
    p = _write(tmp_path, "channels.bvh", text)
    _load_error(p, line=_line_of(text, "CHANNELS 3 Zrotation Yrotation", 0),
                reason="CHANNELS says 3 but lists 2 channels")


def test_bvh_frame_with_wrong_number_of_values(tmp_path: Path) -> None:
    text = _replace_once(SMALL_BVH, "0 91 0 1 0 0 2 3 4 5 6 7", "0 91 0 1 0 0 2 3 4 5 6")
    p = _write(tmp_path, "values.bvh", text)
    err = _load_error(p, line=_line_of(text, "0 91 0"), reason="frame 2 has 11 values")
    assert "12 channels" in err.reason


def test_bvh_non_numeric_offset(tmp_path: Path) -> None:
    text = _replace_once(SMALL_BVH, "OFFSET 0 5 0", "OFFSET 0 five 0")
    p = _write(tmp_path, "offset.bvh", text)
    err = _load_error(p, line=_line_of(text, "OFFSET 0 five 0"), reason="'five' is not a number")
    assert "OFFSET" in err.reason


def test_bvh_non_numeric_frame_value(tmp_path: Path) -> None:
    text = _replace_once(SMALL_BVH, "0 92 0 2 0 0 3 4", "0 92 0 2 0 0 3 x4")
    p = _write(tmp_path, "frame.bvh", text)
    err = _load_error(p, line=_line_of(text, "0 92 0"), reason="'x4' is not a number")
    assert "frame 3" in err.reason


@pytest.mark.parametrize("bad", ["nan", "NaN", "inf", "-inf", "1e999"])
def test_bvh_nan_or_inf_in_frame(tmp_path: Path, bad: str) -> None:
    text = _replace_once(SMALL_BVH, "0 91 0 1 0 0 2 3 4", f"0 91 0 1 0 0 2 {bad} 4")
    p = _write(tmp_path, "nonfinite.bvh", text)
    err = _load_error(p, line=_line_of(text, "0 91 0"), reason="is not a finite number")
    assert repr(bad) in err.reason and "frame 2" in err.reason


def test_bvh_nan_in_offset(tmp_path: Path) -> None:
    text = _replace_once(SMALL_BVH, "OFFSET 0 10 0", "OFFSET 0 nan 0")
    p = _write(tmp_path, "nanoffset.bvh", text)
    _load_error(p, line=_line_of(text, "OFFSET 0 nan 0"), reason="'nan' is not a finite number")


def test_bvh_zero_frames(tmp_path: Path) -> None:
    text = SMALL_BVH.split("Frames: 3")[0] + "Frames: 0\nFrame Time: 0.0333333\n"
    p = _write(tmp_path, "empty.bvh", text)
    _load_error(p, line=_line_of(text, "Frames: 0"), reason="no frames")


# --------------------------------------------------------------------------- ASF/AMC

def test_amc_without_asf(tmp_path: Path) -> None:
    p = _write(tmp_path, "clip.amc", SMALL_AMC)
    err = _load_error(p, line=None, reason="no skeleton for this AMC")
    assert "--asf" in str(err) and "clip.asf" in str(err)


def test_amc_with_two_asf_in_its_folder(tmp_path: Path) -> None:
    _write(tmp_path, "first.asf", SMALL_ASF)
    _write(tmp_path, "second.asf", SMALL_ASF)
    p = _write(tmp_path, "clip.amc", SMALL_AMC)
    err = _load_error(p, line=None, reason="several .asf files")
    assert "first.asf" in str(err) and "second.asf" in str(err) and "--asf" in str(err)
    # naming one resolves it
    assert load_motion(p, asf=tmp_path / "second.asf").num_frames == 2


def test_amc_given_asf_missing(tmp_path: Path) -> None:
    p = _write(tmp_path, "clip.amc", SMALL_AMC)
    missing = tmp_path / "other.asf"
    with pytest.raises(MotionFormatError) as info:
        load_motion(p, asf=missing)
    assert info.value.path == str(missing) and "--asf" in str(info.value)


def test_amc_without_frames(tmp_path: Path) -> None:
    _write(tmp_path, "tiny.asf", SMALL_ASF)
    p = _write(tmp_path, "tiny.amc", AMC_HEADER)
    _load_error(p, line=None, reason="no frames")


def test_amc_bone_not_in_asf(tmp_path: Path) -> None:
    _write(tmp_path, "tiny.asf", SMALL_ASF)
    text = SMALL_AMC + "3\nroot 0 16 2 0 9 0\nrfemur 1 2 3\n"
    p = _write(tmp_path, "tiny.amc", text)
    err = _load_error(p, line=_line_of(text, "rfemur"), reason="'rfemur'")
    assert "tiny.asf" in err.reason


# --------------------------------------------------------------------------- DeepMimic

def test_deepmimic_empty_frames(tmp_path: Path) -> None:
    p = _write(tmp_path, "empty.txt", _deepmimic_text([]))
    _load_error(p, line=None, reason="no frames")


def test_deepmimic_frame_with_43_values(tmp_path: Path) -> None:
    p = _write(tmp_path, "short.txt", _deepmimic_text([_deepmimic_frame(), _deepmimic_frame(n=43)]))
    err = _load_error(p, line=None, reason="frame 1 has 43 values")
    assert str(FRAME_SIZE) in err.reason


# --------------------------------------------------------------------------- joint maps

# a humanoid BVH skeleton: (name, parent, offset); End Sites are (None, parent, offset)
_HUMANOID = (
    ("Hips", None, (0, 0, 0)),
    ("LeftHip", "Hips", (1.5, -1, 0)), ("LeftKnee", "LeftHip", (0, -7, 0.3)),
    ("LeftAnkle", "LeftKnee", (0, -7, -0.3)), (None, "LeftAnkle", (0, -1, 2)),
    ("RightHip", "Hips", (-1.5, -1, 0)), ("RightKnee", "RightHip", (0, -7, 0.3)),
    ("RightAnkle", "RightKnee", (0, -7, -0.3)), (None, "RightAnkle", (0, -1, 2)),
    ("Chest", "Hips", (0, 4, 0)), ("lowerneck", "Chest", (0, 6, 0)),
    ("Head", "lowerneck", (0, 1.5, 0)), (None, "Head", (0, 3, 0)),
    ("LeftShoulder", "Chest", (3, 5, -0.3)), ("LeftElbow", "LeftShoulder", (0, -4.5, 0)),
    ("LeftWrist", "LeftElbow", (0, -4, 0)), (None, "LeftWrist", (0, -1, 0)),
    ("RightShoulder", "Chest", (-3, 5, -0.3)), ("RightElbow", "RightShoulder", (0, -4.5, 0)),
    ("RightWrist", "RightElbow", (0, -4, 0)), (None, "RightWrist", (0, -1, 0)),
)
# a rig of the same shape under other names: fits no built-in map
_RENAMED = {
    "Hips": "root_bone", "LeftHip": "thigh.L", "LeftKnee": "shin.L", "LeftAnkle": "foot.L",
    "RightHip": "thigh.R", "RightKnee": "shin.R", "RightAnkle": "foot.R", "Chest": "torso",
    "lowerneck": "neck_base", "Head": "skull", "LeftShoulder": "upperarm.L", "LeftElbow": "forearm.L",
    "LeftWrist": "hand.L", "RightShoulder": "upperarm.R", "RightElbow": "forearm.R", "RightWrist": "hand.R",
}
USER_MAP = """\
name: my_rig
description: the renamed test humanoid
up: y
joints:
  pelvis: {mean: [thigh.L, thigh.R]}
  chest: torso
  neck: neck_base
  head: [skull_top, skull_end]     # the first alternative is absent
  shoulder_l: upperarm.L
  elbow_l: forearm.L
  wrist_l: hand.L
  shoulder_r: upperarm.R
  elbow_r: forearm.R
  wrist_r: hand.R
  hip_l: thigh.L
  knee_l: shin.L
  ankle_l: foot.L
  hip_r: thigh.R
  knee_r: shin.R
  ankle_r: foot.R
"""


def _humanoid_bvh(rename: dict[str, str] | None = None, n_frames: int = 5) -> str:
    rename = rename or {}
    kids: dict[str | None, list[tuple]] = {}
    for node in _HUMANOID:
        kids.setdefault(node[1], []).append(node)
    out = ["HIERARCHY"]
    n_ch = 0

    def emit(node: tuple, depth: int) -> None:
        nonlocal n_ch
        name, parent, off = node
        pad = "  " * depth
        if name is None:
            out.append(f"{pad}End Site")
        else:
            out.append(f"{pad}{'ROOT' if parent is None else 'JOINT'} {rename.get(name, name)}")
        out.append(pad + "{")
        out.append(f"{pad}  OFFSET {off[0]} {off[1]} {off[2]}")
        if name is not None:
            if parent is None:
                out.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
                n_ch += 6
            else:
                out.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
                n_ch += 3
            for k in kids.get(name, []):
                emit(k, depth + 1)
        out.append(pad + "}")

    emit(kids[None][0], 0)
    rng = np.random.default_rng(7)
    data = rng.uniform(-30.0, 30.0, size=(n_frames, n_ch))
    data[:, :3] = [[0.5 * f, 17.0 + 0.1 * f, -0.3 * f] for f in range(n_frames)]
    out += ["MOTION", f"Frames: {n_frames}", "Frame Time: 0.0333333"]
    out += [" ".join(f"{v:.6f}" for v in row) for row in data]
    return "\n".join(out) + "\n"


def test_unmapped_required_joints(tmp_path: Path) -> None:
    p = _write(tmp_path, "renamed.bvh", _humanoid_bvh(_RENAMED))
    motion = load_motion(p)
    with pytest.raises(JointMapError) as info:
        retarget(motion)
    msg = str(info.value)
    for canonical in ("pelvis", "ankle_r", "head", "wrist_l"):
        assert canonical in msg, msg
    assert "--map" in msg  # says how to fix it


def test_map_with_unknown_key(tmp_path: Path) -> None:
    p = _write(tmp_path, "bad_key.yaml", USER_MAP + "colour: red\n")
    with pytest.raises(JointMapError) as info:
        load_joint_map(p)
    msg = str(info.value)
    assert p.name in msg and "colour" in msg and "unknown key" in msg


def test_map_missing_a_canonical_joint(tmp_path: Path) -> None:
    text = _replace_once(USER_MAP, "  ankle_r: foot.R\n", "")
    p = _write(tmp_path, "short_map.yaml", text)
    with pytest.raises(JointMapError) as info:
        load_joint_map(p)
    msg = str(info.value)
    assert p.name in msg and "ankle_r" in msg
    assert "ankle_l" not in msg  # names only what is missing


def test_map_naming_joints_the_skeleton_lacks(tmp_path: Path) -> None:
    jm = load_joint_map(_write(tmp_path, "map.yaml", _replace_once(USER_MAP, "shin.R", "calf.R")))
    motion = load_motion(_write(tmp_path, "renamed.bvh", _humanoid_bvh(_RENAMED)))
    with pytest.raises(JointMapError) as info:
        retarget(motion, jm)
    msg = str(info.value)
    assert "my_rig" in msg and "knee_r" in msg and "calf.R" in msg
    assert "knee_l" not in msg


def test_user_map_retargets_a_renamed_skeleton(tmp_path: Path) -> None:
    original = load_motion(_write(tmp_path, "orig.bvh", _humanoid_bvh()))
    renamed_path = _write(tmp_path, "renamed.bvh", _humanoid_bvh(_RENAMED))
    renamed = load_motion(renamed_path)
    jm = load_joint_map(_write(tmp_path, "my_rig.yaml", USER_MAP))
    assert jm.name == "my_rig" and jm.up == "y" and len(jm.joints) == len(JOINT_NAMES)

    ref = retarget(original)  # through the built-in CMU BVH map
    assert ref.map_name == "cmu_bvh"
    cm = retarget(renamed, jm)
    assert cm.map_name == "my_rig"
    assert cm.source_path == str(renamed_path)
    assert cm.num_frames == 5
    assert np.isfinite(cm.local_rotations_aa).all()
    # same skeleton and motion under other names: the same canonical motion
    np.testing.assert_allclose(cm.source_joints_m, ref.source_joints_m, atol=1e-12)
    np.testing.assert_allclose(cm.root_translation_m, ref.root_translation_m, atol=1e-12)
    np.testing.assert_allclose(cm.local_rotations_aa, ref.local_rotations_aa, atol=1e-9)
    # and the map put the joints where the source has them
    names = renamed.skeleton.joint_names
    src = renamed.joint_positions()
    np.testing.assert_allclose(cm.source_joints_m[:, JOINT_NAMES.index("ankle_r")],
                               src[:, names.index("foot.R")], atol=1e-12)
    np.testing.assert_allclose(cm.source_joints_m[:, JOINT_NAMES.index("head")],
                               src[:, names.index("skull_end")], atol=1e-12)
    np.testing.assert_allclose(cm.source_joints_m[:, 0],
                               0.5 * (src[:, names.index("thigh.L")] + src[:, names.index("thigh.R")]),
                               atol=1e-12)
    # the motion is not trivial: the pelvis moves and the joints turn
    assert np.ptp(cm.root_translation_m[:, 0]) > 0.01
    assert np.abs(cm.local_rotations_aa[:, 1:]).max() > 0.1


# --------------------------------------------------------------------------- regressions

def test_bvh_absurd_frame_count_is_truncation_not_memory_error(tmp_path: Path) -> None:
    p = _write(tmp_path, "huge.bvh", _replace_once(SMALL_BVH, "Frames: 3", "Frames: 100000000000"))
    err = _load_error(p, line=len(SMALL_BVH.splitlines()), reason="truncated")
    assert "100000000000" in err.reason


def test_byte_order_mark_is_accepted(tmp_path: Path) -> None:
    plain = load_motion(_write(tmp_path, "plain.bvh", SMALL_BVH))
    p = tmp_path / "bom.bvh"
    p.write_text("\ufeff" + SMALL_BVH, encoding="utf-8")
    bom = load_motion(p)
    assert bom.skeleton == plain.skeleton and bom.num_frames == plain.num_frames
    dm = tmp_path / "bom_dm.txt"
    dm.write_text("\ufeff" + _deepmimic_text([_deepmimic_frame()] * 2), encoding="utf-8")
    assert load_motion(dm).num_frames == 2


def test_form_feed_does_not_shift_line_numbers(tmp_path: Path) -> None:
    text = _replace_once(SMALL_BVH, "JOINT Spine", "\x0cJOINT Spine")
    needle = "OFFSET 0 10 0"
    text = text.replace(needle, "OFFSET 0 ten 0", 1)
    line = [i + 1 for i, ln in enumerate(text.split("\n")) if "OFFSET 0 ten 0" in ln][0]
    _load_error(_write(tmp_path, "ff.bvh", text), line=line, reason="not a number")


def test_empty_bvh_has_no_line_zero(tmp_path: Path) -> None:
    _load_error(_write(tmp_path, "empty.bvh", ""), line=None, reason="empty")


def test_negative_frame_count_is_reported_as_given(tmp_path: Path) -> None:
    p = _write(tmp_path, "neg.bvh", _replace_once(SMALL_BVH, "Frames: 3", "Frames: -2"))
    err = _load_error(p, line=_line_of(SMALL_BVH, "Frames:"), reason="no frames")
    assert "-2" in err.reason


def test_asf_infinite_length_unit(tmp_path: Path) -> None:
    asf = _write(tmp_path, "m.asf", _replace_once(SMALL_ASF, "length 0.45", "length inf"))
    amc = _write(tmp_path, "m.amc", SMALL_AMC)
    with pytest.raises(MotionFormatError, match="length unit") as info:
        load_motion(amc)
    assert info.value.path == str(asf)


@pytest.mark.parametrize("kw", [{"fps": 0.0}, {"unit_m": -1.0}, {"unit_m": float("nan")}])
def test_amc_bad_options_are_value_errors(tmp_path: Path, kw) -> None:
    _write(tmp_path, "m.asf", SMALL_ASF)
    amc = _write(tmp_path, "m.amc", SMALL_AMC)
    with pytest.raises(ValueError, match="must be a positive number"):
        load_motion(amc, **kw)
