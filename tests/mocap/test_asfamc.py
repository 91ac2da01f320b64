"""ASF/AMC conventions: golden positions computed by hand, degrees vs radians, units, dummy bones."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation
from test_io_errors import SMALL_AMC, SMALL_ASF

from sketchfit.mocap.asfamc import read_amc, read_asf
from sketchfit.mocap.load import load_motion


def _rx(deg: float) -> np.ndarray:
    return Rotation.from_euler("x", deg, degrees=True).as_matrix()


def _rz(deg: float) -> np.ndarray:
    return Rotation.from_euler("z", deg, degrees=True).as_matrix()


def test_golden_knee_and_ankle(tmp_path):
    (tmp_path / "tiny.asf").write_text(SMALL_ASF)
    (tmp_path / "tiny.amc").write_text(SMALL_AMC)
    m = load_motion(tmp_path / "tiny.amc", unit_m=1.0)
    assert m.skeleton.joint_names == ("root", "lfemur", "ltibia", "ltibia_end")
    pos = m.joint_positions()
    # frame 1: root at (0, 16, 0); lfemur rx=10 about an axis frame turned 20 deg about z
    c = _rz(20)
    femur = c @ _rx(10) @ c.T
    knee = np.array([0, 16, 0]) + femur @ [0, -7, 0]
    ankle = knee + femur @ (c @ _rx(20) @ c.T) @ [0, -7, 0]
    assert np.allclose(pos[0, 1], [0, 16, 0])  # the hip joint is the femur's start
    assert np.allclose(pos[0, 2], knee) and np.allclose(pos[0, 3], ankle)
    # frame 2: the root's RY = 5 turns everything about y, TZ = 1 moves it
    root = Rotation.from_euler("y", 5, degrees=True).as_matrix()
    femur2 = root @ c @ _rx(12) @ c.T
    knee2 = np.array([0, 16, 1]) + femur2 @ [0, -7, 0]
    assert np.allclose(pos[1, 2], knee2)


def test_radians_equal_degrees(tmp_path):
    (tmp_path / "deg.asf").write_text(SMALL_ASF)
    deg = read_amc(_write(tmp_path, "deg.amc", SMALL_AMC), tmp_path / "deg.asf", unit_m=1.0)
    asf_rad = SMALL_ASF.replace("angle deg", "angle rad").replace(
        "axis 0 0 20 XYZ", f"axis 0 0 {math.radians(20)!r} XYZ")
    amc_lines = []
    for line in SMALL_AMC.splitlines():
        toks = line.split()
        if line.startswith(":DEGREES"):
            line = ":RADIANS"
        elif toks and toks[0] in ("lfemur", "ltibia"):
            line = " ".join([toks[0]] + [repr(math.radians(float(v))) for v in toks[1:]])
        elif toks and toks[0] == "root":
            line = " ".join(toks[:4] + [repr(math.radians(float(v))) for v in toks[4:]])
        amc_lines.append(line)
    (tmp_path / "rad.asf").write_text(asf_rad)
    rad = read_amc(_write(tmp_path, "rad.amc", "\n".join(amc_lines) + "\n"), tmp_path / "rad.asf", unit_m=1.0)
    assert np.allclose(rad.joint_positions(), deg.joint_positions(), atol=1e-12)


def test_units_and_dummy_bones_of_the_endorphin_export(shared_data):
    asf = read_asf(shared_data / "asf_amc_endorphin" / "skeleton.asf")
    assert asf.length_unit == 0.01 and asf.angle_deg
    dummies = [b for b in asf.bones.values() if b.name.endswith("_dum")]
    assert dummies and all(not b.dof for b in dummies)
    m = load_motion(shared_data / "asf_amc_endorphin" / "walking.amc")
    assert m.unit_name == "m"
    # a dummy bone never rotates
    k = m.skeleton.index("LowerSpineJoint_dum")
    assert np.allclose(m.local_rotations[:, k], np.eye(3))
    height = np.ptp(m.joint_positions()[:, :, 1], axis=1).max()
    assert 1.5 < height < 2.0


def test_cmu_units_are_inches_over_0_45(shared_data):
    m = load_motion(shared_data / "cmu_asf_amc" / "lambada.amc")
    assert math.isclose(m.unit_m, 0.0254 / 0.45)
    femur = m.skeleton.offsets_m[m.skeleton.index("ltibia")]  # lfemur's length and direction
    assert 0.35 < np.linalg.norm(femur) < 0.45  # a thigh, in metres


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p
