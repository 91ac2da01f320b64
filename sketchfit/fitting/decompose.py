"""Where a fit's error comes from: the error decomposition that ``sketchfit score`` reports.

For one sketch with ground truth, the 3D error (mean angle of the 15 bones of
:func:`sketchfit.core.skeleton.bones` in the sketch's camera frame, degrees) and the 2D error
(mean joint distance on the canvas, % of the body's height) of each step of the pipeline:

* ``floor``: the database entry (pose x view) nearest to the truth in 3D: what the data
  covers, the best any retrieval could pick (its 2D error with the best placement, scale and
  shift, on the canvas);
* ``best``: the best of the result's candidates (the retrieved list) in 3D, placed where
  retrieval put it;
* ``top1``: the first of the descriptor ranking;
* ``seed``: the pose refinement started from;
* ``refined``: the fitted pose;
* ``drawn`` (2D only): the joints the strokes were drawn through (the sketch's own error;
  synthetic sketches record them).

The gaps between the rows say where error comes from: the data (floor), the descriptor
ranking (best vs top1), the seed choice, and refinement.

Glossary: P database entries, C candidates, J = 16 joints.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.kinematics import bone_directions
from ..database.table import PoseDatabase
from ..formats.records import Candidate, FitResult, Truth
from ..mocap.retarget import bone_direction_errors_deg
from ..render.frames import CanvasFrame
from ..render.views import camera_rotation

#: the rows of a decomposition, in pipeline order
STAGES = ("floor", "best", "top1", "seed", "refined", "drawn")

_CAMERA: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def entry_camera_joints(db: PoseDatabase, entries=None) -> torch.Tensor:
    """Entries' joints in their view's camera frame, ``(E, 16, 3)`` float32 metres, pelvis at 0
    (every entry when ``entries`` is None: computed once per database)."""
    if entries is None:
        if db not in _CAMERA:
            _CAMERA[db] = entry_camera_joints(db, torch.arange(db.num_entries))
        return _CAMERA[db]
    e = torch.as_tensor(entries, dtype=torch.long).reshape(-1)
    views = torch.stack([db.entry_yaw[e], db.entry_pitch[e]], dim=1)
    uniq, inverse = torch.unique(views, dim=0, return_inverse=True)
    rot = camera_rotation(uniq[:, 0].double(), uniq[:, 1].double()).float()  # (V, 3, 3)
    joints = db.joints[db.entry_pose[e].long()]
    joints = joints - joints[:, :1]
    return torch.einsum("eij,ekj->eki", rot[inverse], joints)


def err3d_deg(joints_camera: np.ndarray, truth: Truth) -> float:
    """Mean bone-direction error of ``(16, 3)`` camera-frame joints against the truth, degrees."""
    return float(bone_direction_errors_deg(np.asarray(joints_camera, np.float64)[None], truth.joints_camera[None])
                 [0].mean())


def err2d_pct(joints_canvas: np.ndarray, truth: Truth) -> float:
    """Mean joint distance of ``(16, 2)`` canvas joints to the truth's, % of the body height."""
    d = np.linalg.norm(np.asarray(joints_canvas, np.float64) - truth.joints_canvas, axis=-1).mean()
    return float(100.0 * d / truth.body_height_px)


def pa_mpjpe_mm(joints: np.ndarray, truth_joints: np.ndarray, height_m: float = 1.7) -> float:
    """Procrustes-aligned mean joint error, mm, of ``(16, 3)`` joints against the truth's, both
    scaled to a figure ``height_m`` tall (the canonical body is :func:`~sketchfit.core.skeleton.body_height_m`):
    the prediction is rotated, scaled and shifted onto the truth by least squares (Umeyama)
    first, as in the monocular 3D pose literature (Human3.6M protocol 2)."""
    from scipy.spatial.transform import Rotation

    f = 1000.0 * height_m / sk.body_height_m()
    a, b = np.asarray(joints, np.float64) * f, np.asarray(truth_joints, np.float64) * f
    a0, b0 = a - a.mean(0), b - b.mean(0)
    rot, _ = Rotation.align_vectors(b0, a0)  # the rotation taking a's shape onto b's
    ar = rot.apply(a0)
    s = float((ar * b0).sum() / max((ar * ar).sum(), 1e-12))
    return float(np.linalg.norm(s * ar - b0, axis=-1).mean())


def bone_angle_2d_deg(joints_canvas: np.ndarray, truth: Truth) -> float:
    """Mean angle between the 15 projected bones of ``(16, 2)`` canvas joints and the truth's,
    degrees (bones shorter than 2 px in the truth, seen end-on, are left out)."""
    par = [p for p, _ in sk.bones()]
    chi = [c for _, c in sk.bones()]
    a = np.asarray(joints_canvas, np.float64)
    u, v = a[chi] - a[par], truth.joints_canvas[chi] - truth.joints_canvas[par]
    keep = np.linalg.norm(v, axis=-1) >= 2.0
    ang = np.arctan2(np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]), (u * v).sum(-1))
    return float(np.degrees(ang[keep]).mean()) if keep.any() else math.nan


def best_placement(px: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``px`` ``(16, 2)`` scaled and shifted onto ``target`` by least squares."""
    a, b = px - px.mean(0), target - target.mean(0)
    s = float((a * b).sum() / max((a * a).sum(), 1e-12))
    return target.mean(0) + s * a


@dataclass(frozen=True)
class Decomposition:
    """The 3D (degrees) and 2D (% body height) errors of each stage of :data:`STAGES`
    (NaN where it does not apply), and the floor's entry."""

    err3d: dict[str, float]
    err2d: dict[str, float]
    floor_entry: int


def candidate_errors(db: PoseDatabase, c: Candidate, truth: Truth, canvas: tuple[int, int]) -> tuple[float, float]:
    """A retrieved candidate's 3D bone-direction error (deg) and 2D joint error (% of the body
    height, the entry placed where retrieval put it) against the truth."""
    cam = entry_camera_joints(db, [c.entry])[0].double().numpy()
    frame = CanvasFrame(canvas[0], canvas[1], c.centre, c.scale, image=db.frame)
    return err3d_deg(cam, truth), err2d_pct(frame.place(db.entry_pixels(c.entry)[0]).numpy(), truth)


def decompose(db: PoseDatabase, result: FitResult, truth: Truth,
              canvas: tuple[int, int] = (720, 720)) -> Decomposition:
    """The error decomposition of one result (see the module docstring)."""
    nan = math.nan
    e3 = dict.fromkeys(STAGES, nan)
    e2 = dict.fromkeys(STAGES, nan)
    # the floor: every entry's bone directions against the truth's
    dirs = bone_directions(entry_camera_joints(db))  # (P, 15, 3)
    want = bone_directions(torch.tensor(truth.joints_camera, dtype=torch.float32))  # (15, 3)
    cos = (dirs * want).sum(-1)
    sin = torch.linalg.cross(dirs, want.expand_as(dirs), dim=-1).norm(dim=-1)
    floor = int(torch.atan2(sin, cos).mean(-1).argmin())
    e3["floor"] = err3d_deg(entry_camera_joints(db, [floor])[0].double().numpy(), truth)
    e2["floor"] = err2d_pct(best_placement(db.entry_pixels(floor)[0].numpy(), truth.joints_canvas), truth)
    if result.candidates:
        errs = [candidate_errors(db, c, truth, canvas) for c in result.candidates]
        best = min(range(len(errs)), key=lambda i: errs[i][0])
        e3["best"], e2["best"] = errs[best]
        e3["seed"], e2["seed"] = errs[0]  # the fitter seeds from the first of the final list
        e3["top1"], e2["top1"] = (candidate_errors(db, result.retrieved[0], truth, canvas) if result.retrieved
                                  else errs[0])
    e3["refined"] = err3d_deg(result.pose.joints_camera, truth)
    e2["refined"] = err2d_pct(result.pose.joints_canvas, truth)
    if truth.joints_drawn is not None:
        e2["drawn"] = err2d_pct(truth.joints_drawn, truth)
    return Decomposition(e3, e2, floor)
