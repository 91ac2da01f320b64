"""Pose selection, database build/save/load, and partial-matching retrieval."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch
from conftest import draw_entry

from sketchfit.cli import main
from sketchfit.config import load_config
from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.database.build import build_database
from sketchfit.database.config import DatabaseConfig, LSHConfig, SourceConfig, ViewConfig, load_database_config
from sketchfit.database.selection import (
    SelectionConfig,
    category_of,
    kgp_distance,
    mirror_joints,
    mirror_rotations,
    select_frames,
    window_weights,
)
from sketchfit.database.store import load_database, save_database
from sketchfit.database.table import DatabaseError
from sketchfit.errors import ConfigError, SketchfitError
from sketchfit.retrieval import RetrievalSession, fit_part_weights


# ----------------------------------------------------------------------------- selection


def test_kgp_distance_ignores_floor_motion_but_not_tilt():
    g = np.random.default_rng(0)
    a = g.normal(size=(50, 3))
    th = 1.1
    b = a.copy()
    b[:, 0] = a[:, 0] * math.cos(th) + a[:, 2] * math.sin(th) + 0.4
    b[:, 2] = -a[:, 0] * math.sin(th) + a[:, 2] * math.cos(th) - 2.0
    w = np.ones(50)
    assert kgp_distance(a, b, w) < 1e-20
    tilted = a.copy()
    tilted[:, 1] += 0.1 * a[:, 0]  # a rotation about another axis is not free
    assert kgp_distance(a, tilted, w) > 1e-4
    lifted = a + [0, 0.2, 0]  # nor is a vertical translation
    assert math.isclose(kgp_distance(a, lifted, w), 0.04, rel_tol=1e-9)
    assert np.isclose(window_weights(5).sum(), 1.0) and window_weights(5)[2] == window_weights(5).max()


def test_selection_keeps_fewer_frames_for_a_larger_threshold():
    from sketchfit.mocap.deepmimic import default_clip_paths
    from sketchfit.mocap.load import load_motion
    from sketchfit.mocap.retarget import retarget

    cm = retarget(load_motion(default_clip_paths()[8]))
    world = cm.joint_positions()
    counts = [len(select_frames(world, SelectionConfig(threshold_m2=t), cm.fps)) for t in (0.0, 0.001, 0.01)]
    assert counts[0] == cm.num_frames and counts[0] > counts[1] > counts[2] >= 1
    kept = select_frames(world, SelectionConfig(threshold_m2=0.01), cm.fps)
    assert kept[0] == 0 and kept == sorted(kept)
    # a frozen clip keeps only its first frame
    still = np.repeat(world[:1], 30, axis=0)
    assert select_frames(still, SelectionConfig(threshold_m2=1e-6)) == [0]


def test_mirror_rotations_match_mirrored_joints():
    g = torch.Generator().manual_seed(0)
    rot = torch.randn(10, 16, 3, dtype=torch.float64, generator=g) * 0.7
    joints = forward_kinematics(rot).numpy()
    mirrored = forward_kinematics(torch.from_numpy(mirror_rotations(rot.numpy()))).numpy()
    assert np.allclose(mirrored, mirror_joints(joints), atol=1e-12)
    assert np.allclose(mirror_rotations(mirror_rotations(rot.numpy())), rot.numpy())


def test_categories_from_clip_names():
    assert category_of("humanoid3d_walk") == "walk" and category_of("spinkick") == "kick"
    assert category_of("lambada") == "dance" and category_of("131_01") is None
    assert category_of("MyRun_02", {"*run*": "run"}) == "run"


# ----------------------------------------------------------------------------- build / save / load


def test_database_contents(db):
    assert db.num_entries == db.num_poses * 6
    assert db.descriptors.shape == (db.num_entries, 8, 540) and db.descriptors.dtype == torch.float16
    # mirrored poses come in pairs; every entry's descriptors are normalised
    assert int(db.pose_mirrored.sum()) * 2 == db.num_poses
    d = db.descriptors[:50].float()
    assert torch.allclose(d.norm(dim=-1), torch.ones(50, 8), atol=2e-3)
    assert torch.allclose(d.mean(-1), torch.zeros(50, 8), atol=1e-4)
    assert set(db.categories) >= {"walk", "run", "kick", "acrobatics"}
    assert (db.entry_trunk_px > 0).all()
    # the stored joints are the FK of the stored rotations, heading removed, pelvis at the origin
    p = 7
    fk = forward_kinematics(db.rotations_aa[p:p + 1].double())
    from sketchfit.core.pose import remove_heading

    assert torch.allclose(remove_heading(fk)[0].float(), db.joints[p], atol=1e-5)


def test_save_load_round_trip_and_integrity_errors(db, tmp_path):
    path = save_database(db, tmp_path / "db.npz")
    again = load_database(path)
    assert torch.equal(again.descriptors, db.descriptors) and again.clip_names == db.clip_names
    assert again.config == db.config
    assert [p.name for p in tmp_path.iterdir()] == ["db.npz"]  # no temporary files left
    raw = path.read_bytes()
    (tmp_path / "cut.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DatabaseError, match="cut.npz.*truncated or corrupt"):
        load_database(tmp_path / "cut.npz")
    flipped = bytearray(raw)
    flipped[len(raw) // 2] ^= 0xFF  # a byte inside the descriptors
    (tmp_path / "flip.npz").write_bytes(bytes(flipped))
    with pytest.raises(DatabaseError, match="flip.npz"):
        load_database(tmp_path / "flip.npz")
    with pytest.raises(DatabaseError, match="no such database"):
        load_database(tmp_path / "nope.npz")


def test_other_version_is_refused(db, tmp_path):
    path = save_database(db, tmp_path / "db.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(arrays["meta"].tobytes())
    meta["version"] = 999
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(tmp_path / "v999.npz", **arrays)
    with pytest.raises(DatabaseError, match="version 999.*rebuild"):
        load_database(tmp_path / "v999.npz")


def test_database_config_is_strict(tmp_path):
    good = tmp_path / "db.yaml"
    good.write_text("sources:\n  - {path: clips}\nviews: {yaws: 4, pitches: [0.0]}\n")
    cfg = load_database_config(good)
    assert cfg.views.yaws == 4 and cfg.sources[0].path == str(tmp_path / "clips")
    bad = tmp_path / "bad.yaml"
    bad.write_text("views: {yaws: 4, colour: red}\n")
    with pytest.raises(ConfigError, match=r"bad.yaml: views.colour: unknown key"):
        load_database_config(bad)
    bad.write_text("views: {yaws: many}\n")
    with pytest.raises(ConfigError, match=r"views.yaws: expected a whole number"):
        load_database_config(bad)
    bad.write_text("selection: {threshold_m2: -1}\n")
    with pytest.raises(ConfigError, match="threshold_m2"):
        load_database_config(bad)
    with pytest.raises(ConfigError, match="no such config file"):
        load_database_config(tmp_path / "missing.yaml")
    assert load_config(good, DatabaseConfig).views.pitches == (0.0,)


def test_build_db_cli(tmp_path, capsys):
    cfg = tmp_path / "small.yaml"
    cfg.write_text("selection: {threshold_m2: 0.02}\nmirror: false\nviews: {yaws: 2, pitches: [0.0]}\n"
                   "lsh: {enabled: false}\n")
    out = tmp_path / "small.npz"
    assert main(["build-db", "--config", str(cfg), "--out", str(out), "--quiet"]) == 0
    assert "entries:" in capsys.readouterr().out
    db = load_database(out)
    assert not db.pose_mirrored.any() and db.num_entries == 2 * db.num_poses
    cfg.write_text("selection: {threshold: 1}\n")
    assert main(["build-db", "--config", str(cfg), "--out", str(out), "--quiet"]) == 2
    assert "selection.threshold: unknown key" in capsys.readouterr().err


def test_build_from_shared_mocap_folders(shared_data, tmp_path):
    cfg = DatabaseConfig(
        sources=(SourceConfig(path=str(shared_data / "cmu_asf_amc")), SourceConfig(path=str(shared_data / "cmu_bvh"))),
        selection=SelectionConfig(threshold_m2=0.05), mirror=False, views=ViewConfig(yaws=2, pitches=(0.0,)),
        lsh=LSHConfig(enabled=False))
    db = build_database(cfg)
    assert set(db.clip_names) == {"lambada", "pirouette", "131_01", "131_02"}
    # the unlabelled CMU 131 clips get a category from their nearest labelled poses
    assert db.categories == ("dance",) and (db.pose_category == 0).all()


# ----------------------------------------------------------------------------- retrieval


def test_copies_retrieve_themselves_anywhere_on_the_canvas(db):
    g = torch.Generator().manual_seed(3)
    ranks = []
    for _ in range(20):
        e = int(torch.randint(0, db.num_entries, (1,), generator=g))
        scale = 0.7 + 0.7 * float(torch.rand(1, generator=g))
        off = tuple((torch.rand(2, generator=g) * 160 - 80).tolist())
        s = RetrievalSession(db)
        for part, stroke in zip(sk.PART_NAMES, draw_entry(db, e, scale, off)):
            top = s.add_stroke(stroke, part)
        scores = s.scores()
        ranks.append(int((scores > scores[e]).sum()))
        assert len(top) == 20 and top[0].score >= top[-1].score
    # exact copies at any scale find themselves first (each entry is compared at its own
    # scale, interpolated between grid radii; 20 of 20 measured, one left for a float tie)
    assert sum(r == 0 for r in ranks) >= 19
    assert max(ranks) < 3


def test_scores_grow_with_strokes_and_undo_restores(db):
    strokes = draw_entry(db, 123, 1.1, (20.0, -30.0))
    s = RetrievalSession(db)
    firsts = [s.add_stroke(st)[0].score for st in strokes[:3]]
    assert firsts[0] < firsts[1] < firsts[2] <= 3.0 / 7 + 1e-3
    before = s.scores().clone()
    s.add_stroke(strokes[3])
    s.undo()
    assert torch.allclose(s.scores(), before) and s.num_strokes == 3 and s.next_part() == "arm_l"
    s.undo(), s.undo(), s.undo()
    with pytest.raises(SketchfitError, match="nothing to undo"):
        s.undo()


def test_category_filter_and_bad_strokes(db):
    strokes = draw_entry(db, 5, 1.0, (0.0, 0.0))
    s = RetrievalSession(db, category="walk")
    top = s.add_stroke(strokes[0])
    assert all(db.categories[int(db.pose_category[c.pose_id])] == "walk" for c in top)
    with pytest.raises(SketchfitError, match="unknown category 'ballet'"):
        RetrievalSession(db, category="ballet")
    with pytest.raises(ValueError, match="part weights"):
        RetrievalSession(db, weights=(0.5, -0.1, 0.1, 0.1, 0.1, 0.2, 0.1))
    with pytest.raises(SketchfitError, match="must be 'shoulder_l'"):
        s.add_stroke(strokes[3], part="arm_l")
    with pytest.raises(ValueError, match="N >= 2"):
        s.add_stroke(torch.tensor([[1.0, 2.0]]))
    with pytest.raises(ValueError, match="NaN"):
        s.add_stroke(torch.tensor([[1.0, 2.0], [float("nan"), 3.0]]))
    with pytest.raises(ValueError, match="far outside"):
        s.add_stroke(torch.tensor([[1.0, 2.0], [2000.0, 3.0]]))
    full = RetrievalSession(db)
    for st in strokes:
        full.add_stroke(st)
    with pytest.raises(SketchfitError, match="all 7 strokes"):
        full.add_stroke(strokes[0])


def test_fitted_weights_make_faithful_copies_score_one():
    g = torch.Generator().manual_seed(0)
    a = 0.8 + 0.2 * torch.rand(40, 7, generator=g)
    w = torch.tensor(fit_part_weights(a))
    assert (w >= 0).all()
    assert torch.allclose(a.double() @ w.double(), torch.ones(40, dtype=torch.float64), atol=0.1)
    with pytest.raises(ValueError):
        fit_part_weights(torch.ones(3, 7))


def test_source_folder_skips_text_files_that_are_not_clips(tmp_path):
    from sketchfit.database.build import _source_files
    from sketchfit.mocap.deepmimic import default_clip_paths

    (tmp_path / "notes.txt").write_text("not a clip")
    (tmp_path / "walk.txt").write_bytes(default_clip_paths()[0].read_bytes())
    assert [p.name for p in _source_files(SourceConfig(path=str(tmp_path)))] == ["walk.txt"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="holds no"):
        _source_files(SourceConfig(path=str(tmp_path / "empty")))
    with pytest.raises(ConfigError, match="does not exist"):
        _source_files(SourceConfig(path=str(tmp_path / "missing")))


def test_lsh_session_finds_what_the_exact_session_finds(lsh_db, tmp_path):
    db = load_database(save_database(lsh_db, tmp_path / "lsh.npz"))  # the index survives a round trip
    assert db.lsh is not None and len(db.lsh) == 7 and all(len(x) == db.num_entries for x in db.lsh)
    g = torch.Generator().manual_seed(5)
    hits, scored = 0, []
    for _ in range(15):
        e = int(torch.randint(0, db.num_entries, (1,), generator=g))
        strokes = draw_entry(db, e, 1.2, (10.0, -20.0))
        exact, lsh = RetrievalSession(db, index="exact"), RetrievalSession(db)
        assert lsh.index == "lsh"
        for st in strokes:
            top_exact, top_lsh = exact.add_stroke(st), lsh.add_stroke(st)
        truth = {c.entry for c in top_exact}
        hits += len(truth & {c.entry for c in top_lsh})
        scored.append(lsh.num_scored)
        # scores of the entries LSH did score are the exact ones
        c = top_lsh[0].entry
        assert math.isclose(lsh.scores()[c].item(), exact.scores()[c].item(), rel_tol=1e-5)
    assert hits / (15 * 20) >= 0.9  # recall@20 against the exact session
    assert np.mean(scored) < 0.8 * db.num_entries
