"""The records between the stages (issue 24, item 1): retrieval hands refinement a
:class:`~sketchfit.retrieval.record.Retrieval`, the objective is built from it, and the
:class:`~sketchfit.formats.records.FitResult` keeps the frame and every pose's placement, so
that nothing after the fit derives them again."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from conftest import densify, figure

from sketchfit.core import skeleton as sk
from sketchfit.database.poses import entry_poses
from sketchfit.errors import FormatError
from sketchfit.fitting.fitter import FitSettings, Fitter, objective_for, objective_in_frame, stroke_parts
from sketchfit.formats.records import FitResult, PoseRecord
from sketchfit.formats.sketch import Sketch, Stroke
from sketchfit.refine import PSO, Polish, RefineConfig
from sketchfit.refine.objective import SketchObjective
from sketchfit.retrieval.record import seed_candidates

SMALL = RefineConfig(pso=PSO(particles=8, iterations=4), polish=Polish(steps=6))


@pytest.fixture(scope="module")
def sketch(small_db):
    # drawn off the entry's own place (moved and larger), so that the fit's placement is not zero
    parts = [p + np.random.default_rng(7).normal(0.0, 2.5, p.shape) for p in figure(small_db, 30, 1.23, (12.4, -9.3))]
    return Sketch(720, 720, tuple(Stroke(n, densify(p)) for n, p in zip(sk.PART_NAMES, parts)))


@pytest.fixture(scope="module")
def fitter(small_db):
    return Fitter(small_db, FitSettings(refine=SMALL, alternatives=2))


def test_the_retrieval_record_holds_what_the_session_gave(small_db, fitter, sketch):
    r = fitter.retrieve(sketch)
    session, lists = fitter.session(sketch)
    assert len(r.lists) == len(r.parts) == 7 and r.parts == tuple(sk.PART_NAMES)
    assert [[c.entry for c in t] for t in r.lists] == [[c.entry for c in t] for t in lists]
    assert len(r.final) == fitter.settings.top_k and r.top is r.final[0]
    plain = Fitter(small_db, dataclasses.replace(fitter.settings, rerank=None)).retrieve(sketch)
    assert [c.entry for c in plain.final] == [c.entry for c in lists[-1]]  # without re-ranking: the last list
    assert [c.entry for c in r.seeds] == [c.entry for c in seed_candidates(lists[:-1] + [list(r.final)])]
    strokes = stroke_parts(dict(session.drawn_strokes()))[0]
    assert all(torch.equal(strokes[k], r.strokes[k]) for k in range(7))
    with pytest.raises(ValueError, match="final candidate"):
        dataclasses.replace(r, final=())
    with pytest.raises(ValueError, match="one top list per stroke"):
        dataclasses.replace(r, parts=r.parts[:3])


def test_the_objective_from_the_record_is_the_objective_of_its_top_candidate(small_db, fitter, sketch):
    r = fitter.retrieve(sketch)
    a = SketchObjective.from_retrieval(r, small_db.frame, small_db.arp)
    b = objective_for(small_db, dict(r.strokes), r.top, canvas=r.canvas_px)
    assert a.frame == b.frame and torch.equal(a.queries, b.queries)
    x = entry_poses(small_db, [c.entry for c in r.final[:4]])
    assert torch.equal(a(x), b(x))  # the same numbers, bit for bit


def test_a_fit_keeps_its_frame_and_each_pose_its_placement(small_db, fitter, sketch):
    res = fitter.fit(sketch, "probe.json")
    r = fitter.retrieve(sketch)
    f = res.frame
    assert f.canvas_px == (720, 720) and f.centre_px == tuple(r.top.centre) and f.scale == r.top.scale
    assert res.pose.placement is not None and any(abs(v) > 1e-3 for v in res.pose.placement)
    # the frame and the placement put the pose back on its own canvas joints: nothing to fit again
    obj = objective_in_frame(small_db, dict(r.strokes), f)
    assert obj.frame.px_per_m == f.px_per_m
    poses = [res.pose] + [a.pose for a in res.alternatives]
    assert len(poses) >= 2
    for p in poses:
        x = torch.from_numpy(np.asarray(p.euler_xzy_rad))[None]
        at = obj.pixels(x, torch.tensor(p.placement, dtype=torch.float64))[0].numpy()
        assert np.abs(at - p.joints_canvas).max() < 1e-9
    # and the result file keeps both
    back = FitResult.from_json(res.to_json())
    assert back.frame == res.frame and back.pose.placement == res.pose.placement
    assert [a.pose.placement for a in back.alternatives] == [a.pose.placement for a in res.alternatives]


def test_bad_frames_and_placements_are_refused(fitter, small_db, sketch):
    doc = fitter.fit(sketch, "probe.json").to_json()
    for key, value, said in (("canvas_px", [720], "width, height"), ("scale", 0, "> 0"),
                             ("centre_px", [1.0, "x"], "centre_px")):
        bad = {**doc, "frame": {**doc["frame"], key: value}}
        with pytest.raises(FormatError, match=said):
            FitResult.from_json(bad, "r.json")
    bad = {**doc, "pose": {**doc["pose"], "placement": {"log_scale": 0.1, "shift_px": [1.0]}}}
    with pytest.raises(FormatError, match="placement.shift_px"):
        FitResult.from_json(bad, "r.json")
    with pytest.raises(ValueError, match="three finite"):
        PoseRecord(np.zeros((16, 3)), np.zeros((16, 2)), np.zeros((16, 3)), None, (0.0, float("nan"), 0.0))
    # files written before frames were kept still read, without them
    old = {k: v for k, v in doc.items() if k != "frame"}
    old["pose"] = {k: v for k, v in doc["pose"].items() if k != "placement"}
    back = FitResult.from_json(old)
    assert back.frame is None and back.pose.placement is None
