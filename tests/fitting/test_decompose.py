"""The error decomposition (sketchfit.fitting.decompose): floor, candidates, seed, refined, drawn."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.fitting.decompose import decompose, entry_camera_joints, err3d_deg
from sketchfit.fitting.evaluate import score_pair
from sketchfit.formats.records import Candidate, FitResult, PoseRecord, Truth
from sketchfit.mocap.retarget import bone_direction_errors_deg
from sketchfit.render.frames import CanvasFrame


def candidate(db, e: int, scale: float, centre) -> Candidate:
    p = int(db.entry_pose[e])
    return Candidate(e, p, db.clip_names[int(db.pose_clip[p])], int(db.pose_frame[p]), bool(db.pose_mirrored[p]),
                     float(db.entry_yaw[e]), float(db.entry_pitch[e]), 0.5, scale, centre)


def truth_of(db, e: int, scale: float, centre) -> Truth:
    cam = entry_camera_joints(db, [e])[0].double().numpy()
    canvas = CanvasFrame(centre_px=centre, scale=scale, image=db.frame).place(db.entry_pixels(e)[0]).numpy()
    height = float(np.ptp(canvas[:, 1]))
    return Truth("c", 0, float(db.entry_yaw[e]), float(db.entry_pitch[e]), height, cam, canvas, "",
                 canvas + np.array([0.0, 0.02 * height]))


def result_of(cands, pose: PoseRecord) -> FitResult:
    return FitResult("x", tuple(cands), pose, 0.9, "pso", 1.0, 2.0)


def test_camera_joints_project_to_the_entry_pixels(db):
    """An entry's camera-frame joints, projected by the image frame, are its stick figure."""
    e = torch.tensor([5, 900, db.num_entries - 1])
    cam = entry_camera_joints(db, e)
    image = db.frame
    px = torch.stack([image.centre_px[0] + cam[..., 0] * image.px_per_m, image.centre_px[1] - cam[..., 1] * image.px_per_m],
                     -1)
    assert torch.allclose(px.double(), db.entry_pixels(e), atol=1e-3)
    assert torch.allclose(entry_camera_joints(db)[e], cam)


def test_the_truth_entry_is_the_floor_and_its_candidate_scores_zero(db):
    e, scale, centre = 1234, 1.1, (350.0, 380.0)
    truth = truth_of(db, e, scale, centre)
    others = [candidate(db, x, scale, centre) for x in (10, 2000, 4000)]
    exact = candidate(db, e, scale, centre)
    wrong = PoseRecord(entry_camera_joints(db, [10])[0].double().numpy(), truth.joints_canvas + 5.0,
                       np.zeros((16, 3)))
    d = decompose(db, result_of(others + [exact], wrong), truth)
    assert d.err3d["floor"] < 1e-3 and d.err2d["floor"] < 1e-6
    assert d.err3d["best"] < 1e-3 and d.err2d["best"] < 1e-6  # the exact entry is among the candidates
    assert d.err3d["top1"] == d.err3d["seed"] > 1.0  # the first candidate is another pose
    assert d.err3d["refined"] == pytest.approx(err3d_deg(wrong.joints_camera, truth))
    assert d.err2d["refined"] == pytest.approx(100 * 5 * math.sqrt(2) / truth.body_height_px)
    assert d.err2d["drawn"] == pytest.approx(2.0)  # the drawn joints sit 2 % of the height below
    assert d.err3d["floor"] <= d.err3d["best"] <= d.err3d["top1"]


def test_the_floor_is_the_minimum_over_every_entry(db):
    rng = np.random.default_rng(0)
    truth = truth_of(db, 321, 1.0, (360.0, 360.0))
    cam = truth.joints_camera + rng.normal(0, 0.05, size=(16, 3))  # a pose no entry has
    truth = Truth("c", 0, 0.0, 0.0, truth.body_height_px, cam, truth.joints_canvas)
    d = decompose(db, result_of([], PoseRecord(cam, truth.joints_canvas, np.zeros((16, 3)))), truth)
    every = entry_camera_joints(db).double().numpy()  # brute force with retarget's bone errors
    brute = bone_direction_errors_deg(every, np.broadcast_to(cam, every.shape)).mean(-1).min()
    assert d.err3d["floor"] == pytest.approx(brute, abs=1e-4) and d.err3d["floor"] > 0.5
    assert math.isnan(d.err3d["best"]) and d.err3d["refined"] == pytest.approx(0.0, abs=1e-9)


def test_score_pair_fills_the_decomposition_columns_with_a_database(db):
    truth = truth_of(db, 77, 1.0, (360.0, 360.0))
    res = result_of([candidate(db, 77, 1.0, (360.0, 360.0))],
                    PoseRecord(truth.joints_camera, truth.joints_canvas, np.zeros((16, 3))))
    with_db, without = score_pair(res, truth, db=db), score_pair(res, truth)
    assert with_db.floor_3d_deg < 1e-3 and with_db.seed_2d_pct < 1e-6 and with_db.drawn_2d_pct == pytest.approx(2.0)
    assert math.isnan(without.floor_3d_deg) and without.drawn_2d_pct == pytest.approx(2.0)
    assert with_db.err3d_deg == without.err3d_deg and len(sk.bones()) == 15
