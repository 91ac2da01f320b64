"""The scan backend (``index="scan"``, :mod:`sketchfit.retrieval.cascade`): every entry's coarse
first stage scanned, the best re-scored on the whole first stage, the best of those exactly
(issue 26)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from sketchfit.database.compact import build_first_stage
from sketchfit.database.config import FirstStageConfig
from sketchfit.errors import SketchfitError
from sketchfit.retrieval import RetrievalSession
from tests.conftest import draw_entry

ENTRIES = (7, 1234, 3001)


@pytest.fixture(scope="module")
def fs_db(small_db):
    """The small database with a first stage of 24 directions per part."""
    return dataclasses.replace(small_db, first_stage=build_first_stage(small_db.descriptors,
                                                                       FirstStageConfig(enabled=True, dims=24)))


def test_with_room_for_every_entry_the_scan_is_the_exact_session(fs_db):
    """candidates and survivors >= P: every entry reaches the exact tier, so the top lists and
    their scores are the exact session's, float for float, stroke by stroke."""
    p = fs_db.num_entries
    for e in ENTRIES:
        exact = RetrievalSession(fs_db, index="exact")
        scan = RetrievalSession(fs_db, index="scan", candidates=p, survivors=p)
        for stroke in draw_entry(fs_db, e, scale=1.1):
            a, b = exact.add_stroke(stroke), scan.add_stroke(stroke)
            assert [c.entry for c in a] == [c.entry for c in b]
            assert [c.score for c in a] == [c.score for c in b]
        assert scan.top(1)[0].entry == e or exact.top(1)[0].entry != e


def test_the_scan_returns_exact_scores_and_finds_the_drawn_entry(fs_db):
    """With the default cut-offs (4096 candidates, 512 survivors of ~5k entries) and a coarse
    prefix: every score returned is the entry's exact D, and the drawn entry comes first."""
    for e in ENTRIES:
        exact = RetrievalSession(fs_db, index="exact")
        scan = RetrievalSession(fs_db, index="scan", candidates=600, survivors=64, prefix_dims=6)
        for stroke in draw_entry(fs_db, e):
            exact.add_stroke(stroke)
            top = scan.add_stroke(stroke)
        d = exact.scores()
        assert all(abs(c.score - float(d[c.entry])) <= 1e-6 for c in top)
        assert top[0].entry == e
        assert scan.num_scored == 64 and scan.rows_scored > 0


def test_undo_and_redraw_give_a_fresh_sessions_results(fs_db):
    strokes = draw_entry(fs_db, ENTRIES[1])
    s = RetrievalSession(fs_db, index="scan", candidates=300, survivors=40, prefix_dims=8)
    for stroke in strokes[:5]:
        s.add_stroke(stroke)
    s.undo()
    s.undo()
    for stroke in strokes[3:]:
        got = s.add_stroke(stroke)
    fresh = RetrievalSession(fs_db, index="scan", candidates=300, survivors=40, prefix_dims=8)
    for stroke in strokes:
        want = fresh.add_stroke(stroke)
    assert [c.entry for c in got] == [c.entry for c in want]
    # the same sums, added in another order after the undo: float32 rounding of 7 terms <= 1
    assert max(abs(a.score - b.score) for a, b in zip(got, want)) <= 7 * 2 ** -23


def test_a_category_keeps_the_scan_within_it(fs_db):
    cat = fs_db.categories[0]
    mask = fs_db.category_mask(cat)
    s = RetrievalSession(fs_db, index="scan", category=cat, candidates=200, survivors=30)
    for stroke in draw_entry(fs_db, int(mask.nonzero()[5])):
        top = s.add_stroke(stroke)
    assert top and all(bool(mask[c.entry]) for c in top)


def test_the_prefix_rows_are_the_first_stage_cut_short(fs_db):
    fs = fs_db.first_stage
    pre = fs.prefix(2, 5)
    assert pre.shape == (fs_db.num_entries, 6) and pre.is_contiguous() and pre is fs.prefix(2, 5)
    assert torch.equal(pre[:, :5], fs.rows[:, 2, :5]) and bool((pre[:, 5] == 1).all())
    q = torch.randn(3, fs_db.descriptors.shape[-1])
    full = fs.query(2, q)
    assert torch.equal(fs.prefix_query(2, q, 5), torch.cat([full[:, :5], full[:, -1:]], dim=1))
    assert fs.prefix(2, 10 ** 6).shape[1] == fs.dims + 1  # at most every direction


def test_the_scan_needs_a_first_stage_and_sane_settings(small_db, fs_db):
    with pytest.raises(SketchfitError, match="index='scan' needs a database with a first stage"):
        RetrievalSession(small_db, index="scan")
    with pytest.raises(ValueError, match="candidates must be a whole number >= 1"):
        RetrievalSession(fs_db, index="scan", candidates=0)
    with pytest.raises(ValueError, match="prefix_dims must be a whole number >= 1"):
        RetrievalSession(fs_db, index="scan", prefix_dims=2.5)
    with pytest.raises(ValueError, match="'scan'"):
        RetrievalSession(fs_db, index="graph")


def test_the_cut_offs_follow_the_database_size_unless_given(fs_db):
    """The defaults at a million entries; at a tenth of that about half the candidates and as
    many survivors (their cap), fewer below; never fewer than the floors. A session takes them
    by its database's size unless told, and LSH keeps its 512."""
    from sketchfit.retrieval.cascade import CANDIDATES, SURVIVORS, cutoffs
    from sketchfit.retrieval.session import LSH_SURVIVORS

    assert cutoffs(1_000_000) == (CANDIDATES, SURVIVORS)
    c, s = cutoffs(100_000)
    assert 0.45 * CANDIDATES < c < 0.55 * CANDIDATES and s == SURVIVORS
    assert cutoffs(30_000)[1] < SURVIVORS
    sizes = (1, 10, 1000, 30_000, 100_000, 1_000_000, 10_000_000)
    got = [cutoffs(n) for n in sizes]
    assert got == sorted(got) and got[0][0] >= 64 and got[0][1] == 32
    assert got[-1][0] > CANDIDATES and max(s for _, s in got) == SURVIVORS
    s = RetrievalSession(fs_db, index="scan")
    assert (s.candidates, s.survivors) == cutoffs(fs_db.num_entries)
    s = RetrievalSession(fs_db, index="scan", candidates=100, survivors=40)
    assert (s.candidates, s.survivors) == (100, 40)
    assert RetrievalSession(fs_db, index="exact").survivors == LSH_SURVIVORS


def test_top_rows_are_topks_rows():
    from sketchfit.retrieval.cascade import top_rows

    g = torch.Generator().manual_seed(3)
    for p, n in ((100_000, 4096), (100_000, 16_384), (5_000, 600), (300, 20)):
        s = torch.randn(p, generator=g)
        assert torch.equal(top_rows(s, n), torch.topk(s, n).indices.sort().values)
    masked = torch.full((50_000,), -float("inf"))
    masked[::1000] = torch.arange(50.0)  # 50 entries allowed: every one of them comes back first
    got = top_rows(masked, 4096)
    assert got.numel() == 4096 and set(range(0, 50_000, 1000)) <= set(got.tolist())


def test_the_warm_up_cuts_every_prefix_and_ranks_a_stroke(fs_db, small_db):
    from sketchfit.retrieval.session import warm_up

    assert warm_up(fs_db) >= 0
    dims = fs_db.first_stage.dims  # 24 < 32: every prefix is the whole stage
    assert {(k, dims) for k in range(7)} <= set(fs_db.first_stage._prefixes)
    assert warm_up(small_db) >= 0  # no first stage: one exact stroke, nothing to cut
