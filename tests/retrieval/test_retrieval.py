"""Retrieval sessions: the exact scan against a brute-force reference, free order, the database layout."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from conftest import draw_entry, score_tol

from sketchfit.core import skeleton as sk
from sketchfit.database.store import load_database, save_database, sign_arrays
from sketchfit.database.table import DatabaseError
from sketchfit.descriptor.arp import normalize
from sketchfit.descriptor.softbin import arp_from_polylines
from sketchfit.errors import SketchfitError
from sketchfit.render.polylines import resample
from sketchfit.retrieval import RetrievalSession


def test_rows_are_sorted_by_trunk_length_and_stored_part_major(db, tmp_path):
    t = db.entry_trunk_px
    assert bool((t[1:] >= t[:-1]).all())
    for k in range(8):
        assert db.descriptors[:, k].is_contiguous()
    again = load_database(save_database(db, tmp_path / "db.npz"))
    assert torch.equal(again.descriptors, db.descriptors) and torch.equal(again.entry_pose, db.entry_pose)
    assert again.descriptors[:, 3].is_contiguous()
    # every entry still describes its own pose and view: its stored trunk is its projected trunk
    for e in (0, db.num_entries // 2, db.num_entries - 1):
        px = db.entry_pixels(e)[0]
        chain = [sk.JOINT_INDEX[j] for j in sk.PARTS[0][1]]
        assert float((px[chain[1:]] - px[chain[:-1]]).norm(dim=-1).sum()) == pytest.approx(float(t[e]), rel=1e-4)


def test_a_file_with_unsorted_rows_is_refused(db, tmp_path):
    path = save_database(db, tmp_path / "db.npz")
    with np.load(path, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["entry_trunk_px"] = arrays["entry_trunk_px"][::-1].copy()
    arrays = sign_arrays(arrays)
    bad = tmp_path / "unsorted.npz"
    np.savez(bad, **arrays)
    with pytest.raises(DatabaseError, match="not sorted"):
        load_database(bad)


def test_exact_session_scores_are_the_brute_force_sum(db):
    """D(j) = sum_k w_k dist2(stroke k described at entry j's radius, entry j's part k), the
    descriptor at that radius interpolated between the grid radii around it."""
    strokes = draw_entry(db, 7, 1.1, (25.0, -10.0))
    w = torch.tensor([0.3, 0.05, 0.05, 0.15, 0.15, 0.15, 0.15])
    s = RetrievalSession(db, weights=tuple(w.tolist()), index="exact")
    for st in strokes[:5]:
        s.add_stroke(st)
    scores = s.scores()
    g = torch.Generator().manual_seed(0)
    for e in torch.randint(0, db.num_entries, (12,), generator=g).tolist() + [7]:
        f = s.canvas_frame(e)
        (cx, cy), r = f.centre_px, f.radius_px
        c, a = int(s.grid.bin[e]), float(s.grid.alpha[e])
        assert float(s.grid.radii[c]) <= r * (1 + 1e-9) and r <= float(s.grid.radii[c + 1]) * (1 + 1e-9)
        want = at_own_radius = 0.0
        for k, st in enumerate(strokes[:5]):
            q0, q1 = normalize(arp_from_polylines([st], db.arp, (cx, cy), s.grid.radii[c:c + 2], canvas_px=720.0))
            qi = (1 - a) * q0 + a * q1  # the descriptor interpolated between the grid radii around r
            want += float(w[k]) * float((qi / qi.norm().clamp_min(1e-12)).float() @ db.descriptors[e, k].float())
            q = normalize(arp_from_polylines([st], db.arp, (cx, cy), r, canvas_px=720.0)).float()
            at_own_radius += float(w[k]) * float(q @ db.descriptors[e, k].float())
        assert float(scores[e]) == pytest.approx(want, abs=1e-4)
        assert float(scores[e]) == pytest.approx(at_own_radius, abs=5e-3)  # the interpolation is close


def _brute_top(db, strokes, parts, **kw):
    s = RetrievalSession(db, prune=False, **kw)
    for st, part in zip(strokes, parts):
        s.add_stroke(st, part)
    return s


def _same_top(a, b, scores, tol=1e-5):
    """Two top lists agree: the same scores, and any entry in one only ties the last of the other
    (equal up to float rounding: scores summed in another order)."""
    assert [c.score for c in a] == pytest.approx([c.score for c in b], abs=tol)
    for c in a:
        assert float(scores[c.entry]) == pytest.approx(c.score, abs=tol)
    for c in {x.entry for x in b} ^ {x.entry for x in a}:
        assert abs(float(scores[c]) - b[-1].score) < tol


@pytest.mark.parametrize("order", ["fixed", "free"])
def test_pruning_returns_what_scoring_every_entry_returns(db, order):
    """Threshold pruning is lossless: after every stroke (and an undo, a category filter)
    the top 20 are those of the session that scores every entry, with the same scores."""
    g = torch.Generator().manual_seed(11)
    perm = list(range(7)) if order == "fixed" else [3, 0, 6, 1, 5, 2, 4]
    for trial in range(6):
        e = int(torch.randint(0, db.num_entries, (1,), generator=g))
        strokes = draw_entry(db, e, 0.8 + 0.6 * float(torch.rand(1, generator=g)), (30.0, -15.0))
        kw = {"order": order, "category": "walk" if trial == 0 else None,
              "weights": (0.3, 0.05, 0.05, 0.15, 0.15, 0.15, 0.15) if trial == 1 else tuple([1 / 7] * 7)}
        fast, full = RetrievalSession(db, prune=True, **kw), RetrievalSession(db, prune=False, **kw)
        pruned = []
        for n, k in enumerate(perm):
            part = sk.PART_NAMES[k]
            a, b = fast.add_stroke(strokes[k], part), full.add_stroke(strokes[k], part)
            _same_top(a, b, full.scores())
            pruned.append(fast.num_scored)
            if n == 3:  # undo and redraw
                _same_top(fast.undo(), full.undo(), full.scores())
                fast.add_stroke(strokes[k], part), full.add_stroke(strokes[k], part)
        if kw["category"] is None:
            assert full.num_scored == db.num_entries
            assert np.mean(pruned[1:]) < 0.5 * db.num_entries  # the later strokes score a fraction
        assert torch.allclose(fast.scores(), full.scores(), rtol=0, atol=score_tol(db))  # scores() is complete


def test_entries_pixels_is_entry_pixels_batched(db):
    picks = torch.tensor([0, 5, db.num_entries // 3, db.num_entries - 1, 5])
    batched = db.entry_pixels(picks)
    for i, e in enumerate(picks.tolist()):
        assert torch.allclose(batched[i], db.entry_pixels(e)[0], atol=1e-9)


def test_resample_keeps_the_polyline():
    line = torch.tensor([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], dtype=torch.float64)
    r = resample(line, 5)
    assert torch.allclose(r, torch.tensor([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 5.0], [10.0, 10.0]],
                                          dtype=torch.float64))
    assert torch.allclose(resample(line[None].repeat(3, 1, 1), 5), r[None].repeat(3, 1, 1))


# ----------------------------------------------------------------------------- free order


def test_free_order_with_named_parts_scores_as_fixed_order(db):
    strokes = draw_entry(db, 11, 0.9, (-30.0, 15.0))
    fixed = RetrievalSession(db, index="exact")
    for st in strokes:
        fixed.add_stroke(st)
    perm = [4, 0, 6, 2, 1, 5, 3]
    free = RetrievalSession(db, index="exact", order="free")
    for k in perm:
        free.add_stroke(strokes[k], sk.PART_NAMES[k])
    assert free.parts == [sk.PART_NAMES[k] for k in perm]
    assert torch.allclose(free.scores(), fixed.scores(), rtol=0, atol=score_tol(db))
    assert [c.entry for c in free.top()] == [c.entry for c in fixed.top()]


def test_free_order_errors(db):
    strokes = draw_entry(db, 3, 1.0, (0.0, 0.0))
    s = RetrievalSession(db, order="free")
    s.add_stroke(strokes[3], "arm_l")
    with pytest.raises(SketchfitError, match="drawn already"):
        s.add_stroke(strokes[3], "arm_l")
    with pytest.raises(SketchfitError, match="unknown part"):
        s.add_stroke(strokes[3], "tail")
    with pytest.raises(ValueError, match="order"):
        RetrievalSession(db, order="random")
    assert s.next_part() is None and "arm_l" not in s.remaining_parts()


def test_undoing_the_trunk_reanchors_the_frame(db):
    strokes = draw_entry(db, 20, 1.0, (10.0, 10.0))
    s = RetrievalSession(db, index="exact", order="free")
    for k in (3, 5, 0):
        s.add_stroke(strokes[k], sk.PART_NAMES[k])
    s.undo()  # the trunk goes: the frame comes from the first stroke again
    fresh = RetrievalSession(db, index="exact", order="free")
    for k in (3, 5):
        fresh.add_stroke(strokes[k], sk.PART_NAMES[k])
    assert torch.allclose(s.scores(), fresh.scores(), rtol=0, atol=score_tol(db))


def _mirror_name(name: str) -> str:
    return sk.PART_NAMES[sk.PART_MIRROR[sk.PART_NAMES.index(name)]]


def test_free_order_infers_the_parts_of_clean_drawings(db):
    """Clean drawings of database entries, in random orders, parts left to the session:
    a first stroke is judged by its shape alone, and a straight trunk looks like a hanging
    arm, so most (not all) trunks drawn first are recognised; every later stroke gets its
    own part or its mirror twin (the same image is a mirrored pose seen from behind)."""
    rng = np.random.default_rng(0)
    first_ok = trunk_first = right = total = 0
    for _ in range(12):
        e = int(rng.integers(db.num_entries))
        strokes = draw_entry(db, e, float(rng.uniform(0.8, 1.3)), (float(rng.uniform(-40, 40)), 0.0))
        perm = [0] + list(rng.permutation(np.arange(1, 7)))
        s = RetrievalSession(db, index="exact", order="free")
        for k in perm:
            s.add_stroke(strokes[k])
        got = s.parts
        first_ok += got[0] == "trunk"
        trunk_first += 1
        for k, name in zip(perm[1:], got[1:]):
            right += name in (sk.PART_NAMES[k], _mirror_name(sk.PART_NAMES[k]))
            total += 1
        assert sorted(got) == sorted(sk.PART_NAMES)  # each part once
    assert first_ok / trunk_first >= 0.75
    assert right / total >= 0.9


def test_lsh_session_uses_the_buckets_and_scores_exactly(lsh_db):
    ldb = lsh_db
    strokes = draw_entry(ldb, 5, 1.0, (0.0, 0.0))
    s = RetrievalSession(ldb, index="lsh", order="free")
    exact = RetrievalSession(ldb, index="exact", order="free")
    for k in (0, 3, 1):
        top = s.add_stroke(strokes[k], sk.PART_NAMES[k])
        exact.add_stroke(strokes[k], sk.PART_NAMES[k])
        assert 0 < s.num_scored < ldb.num_entries and len(top) == 20
    pool = s.pool
    # the pool is the union of each stroke's buckets, at each entry's own radius
    want = torch.zeros_like(pool)
    grid = s.grid
    for d, q in zip(s.strokes, s.queries):
        for a, b, g in grid.near_runs:  # each entry asked for with the stroke at its nearest grid radius
            assert bool((grid.bin[a:b] + (grid.alpha[a:b] >= 0.5) == g).all())
            want[ldb.lsh[d.part].candidates(q.desc[g:g + 1], [a], [b])] = True
    assert torch.equal(pool, want)
    sc, ex = s.scores(), exact.scores()
    assert torch.isinf(sc[~pool]).all()
    assert torch.allclose(sc[pool], ex[pool], rtol=0, atol=score_tol(ldb))
    # the top 20 are the best of the pool by exact score
    assert [c.entry for c in top] == torch.topk(ex.masked_fill(~pool, -float("inf")), 20).indices.tolist()


def test_the_session_state_is_rebuilt_by_one_rule(db):
    """Same frame: the grid and the strokes' queries are kept; a new frame rebuilds them;
    a stroke that fails leaves the session as it was."""
    strokes = draw_entry(db, 9, 1.0, (0.0, 0.0))
    s = RetrievalSession(db, index="exact", order="free")
    assert s.grid is None and s.strokes == () and s.queries == () and s.centre is None
    with pytest.raises(SketchfitError, match="no stroke"):
        s.top()
    s.add_stroke(strokes[3], "arm_l")
    grid, q0 = s.grid, s.queries[0]
    assert q0.desc.shape == (grid.num_bins + 1, db.descriptors.shape[-1]) and q0.qq.shape == (grid.num_bins, 3)
    s.add_stroke(strokes[5], "leg_l")  # the frame still comes from the first stroke
    assert s.grid is grid and s.queries[0] is q0 and len(s.queries) == 2
    s.add_stroke(strokes[0], "trunk")  # the trunk re-anchors the frame: everything is rebuilt
    assert s.grid is not grid and s.queries[0] is not q0 and s.centre == tuple(strokes[0][-1].tolist())
    grid, qs = s.grid, s.queries
    far = strokes[1] + 5000.0
    with pytest.raises(ValueError, match="outside"):
        s.add_stroke(far, "arm_r")
    assert s.grid is grid and s.queries == qs and s.parts == ["arm_l", "leg_l", "trunk"]
    s.undo()  # the frame comes from the first stroke again
    assert s.grid is not grid and [st.part for st in s.strokes] == [3, 5]
    s.clear()
    assert s.grid is None and s.num_strokes == 0
