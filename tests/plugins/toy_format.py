"""A mocap format written outside the package, as a researcher would: ``.toyposes``, a text
file of poses on the canonical skeleton. Registering its reader is all it takes for
``load_motion``, folder scans, ``sketchfit build-db`` / ``inspect`` / ``synth-sketches`` and
database configs to read it (tests/mocap/test_formats.py).

The format: a header line ``toyposes <fps>``, then one JSON object per frame::

    toyposes 30
    {"root_m": [0.0, 0.9, 0.0], "rotvecs": {"shoulder_l": [0.0, 0.0, -1.2]}}

``root_m`` the pelvis position (metres), ``rotvecs`` local rotations (axis-angle, radians)
of the canonical joints they name; joints not named stay at rest. The skeleton is the
canonical one under the DeepMimic humanoid's joint names, so the built-in ``deepmimic``
joint map retargets it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from sketchfit.core import skeleton as sk
from sketchfit.errors import MotionFormatError
from sketchfit.core.skeleton import Skeleton
from sketchfit.mocap import Motion, register_reader

#: the DeepMimic humanoid's name of every canonical joint, in canonical order
DEEPMIMIC_NAMES = ("root", "chest", "neck", "head_top", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
                   "right_elbow", "right_wrist", "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee",
                   "right_ankle")


def read_toyposes(path: Path, **_options) -> Motion:
    """A ``.toyposes`` file as a motion of ``T`` frames on the canonical skeleton."""
    lines = Path(path).read_text(encoding="utf-8").splitlines()
    head = lines[0].split() if lines else []
    if len(head) != 2 or head[0] != "toyposes":
        raise MotionFormatError("expected a 'toyposes <fps>' header", path, 1)
    skel = Skeleton(DEEPMIMIC_NAMES, sk.PARENTS, sk.REST_OFFSETS_M)
    rotations, roots = [], []
    for n, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        try:
            frame = json.loads(line)
            rv = np.zeros((skel.num_joints, 3))
            for name, v in frame.get("rotvecs", {}).items():
                rv[sk.JOINT_INDEX[name]] = v
            roots.append(np.asarray(frame["root_m"], dtype=np.float64).reshape(3))
        except (ValueError, KeyError, TypeError) as e:
            raise MotionFormatError(f"not a pose: {e}", path, n) from None
        rotations.append(Rotation.from_rotvec(rv).as_matrix())
    if not rotations:
        raise MotionFormatError("no poses", path)
    trans = np.broadcast_to(np.asarray(skel.offsets_m), (len(roots), skel.num_joints, 3)).copy()
    trans[:, 0] = roots
    return Motion(name=Path(path).stem, fps=float(head[1]), skeleton=skel, local_rotations=np.stack(rotations),
                  local_translations_m=trans, source_format="toyposes", path=str(path))


register_reader("toyposes", [".toyposes"], read_toyposes)
