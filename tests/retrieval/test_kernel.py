"""The scoring kernel and the scale grid: the streaming scan and the gathered-rows scorer
against the float64 reference, at several scales (rows clamped at both ends of the range)."""

from __future__ import annotations

import pytest
import torch
from conftest import draw_entry, score_tol

from sketchfit.core import skeleton as sk
from sketchfit.retrieval import SCALE_RANGE, RetrievalSession, ScaleGrid
from sketchfit.retrieval.kernel import StrokeQuery, reference_scores, scan, score_rows


def test_the_grid_runs_are_the_rows_of_each_bin(db):
    for scale in (0.5, 1.0, 2.0):
        grid = ScaleGrid.build(scale * float(db.entry_trunk_px.median()), db.entry_trunk_px, db.frame.radius_px)
        assert grid.radii.shape == (grid.num_bins + 1,)
        assert grid.runs[-1][0] == 0 and grid.runs[0][1] == db.num_entries  # bins descend along the rows
        for g, (a, b) in enumerate(grid.runs):
            assert bool((grid.bin[a:b] == g).all())
        assert [r[1] for r in grid.near_runs][-1] == db.num_entries
        near = grid.bin + (grid.alpha >= 0.5).long()  # the nearer radius, entry by entry
        starts = [a for a, _, _ in grid.near_runs]
        assert starts == [0] + [b for _, b, _ in grid.near_runs][:-1]  # the runs cover the rows in order
        assert all(x[2] != y[2] for x, y in zip(grid.near_runs, grid.near_runs[1:]))  # neighbours differ
        for a, b, g in grid.near_runs:
            assert bool((near[a:b] == g).all())
        assert torch.equal(grid.near, near)
        assert bool(((grid.alpha >= 0) & (grid.alpha < 1)).all())


@pytest.mark.parametrize("scale", [0.12, 0.8, 1.0, 1.7, 6.5])
def test_scan_and_gathered_rows_agree_with_the_float64_reference(db, scale):
    e = {0.12: 0, 0.8: 17, 1.0: 301, 1.7: db.num_entries // 2, 6.5: db.num_entries - 1}[scale]
    strokes = draw_entry(db, e, scale, (10.0, -40.0 if scale > 5 else 0.0))
    s = RetrievalSession(db, index="exact")
    s.add_stroke(strokes[0])
    grid, lo, hi = s.grid, *SCALE_RANGE
    if scale < 0.15:
        assert bool((grid.implied == lo).any())  # rows clamped at the small end
    if scale > 6.0:
        assert bool((grid.implied == hi).any())  # ... at the large end
    g = torch.Generator().manual_seed(int(scale * 100))
    rows = torch.cat([torch.tensor([0, 1, db.num_entries - 2, db.num_entries - 1]),
                      torch.randint(0, db.num_entries, (300,), generator=g)]).unique()
    for k in range(sk.NUM_PARTS):
        q = StrokeQuery.describe(strokes[k], db.arp, s.centre, grid.radii, s.canvas_px)
        part_db = db.descriptors[:, k]
        ref = reference_scores(part_db, q, grid, db.frame.radius_px)
        full = scan(part_db, q, grid)
        assert full.dtype == torch.float32 and full.shape == (db.num_entries,)
        # float32 dot products of unit descriptors over D terms, summed in any order (each CPU's
        # kernels have their own): within D * 2^-24 of the exact value (3.2e-5 for D = 540)
        tol = part_db.shape[-1] * 2.0 ** -24
        assert torch.allclose(full.double(), ref, atol=tol, rtol=0)
        some = score_rows(part_db, q, grid, rows)
        assert torch.allclose(some.double(), ref[rows], atol=tol, rtol=0)
        assert torch.allclose(some, full[rows], atol=2 * tol, rtol=0)
        assert torch.allclose(reference_scores(part_db, q, grid, db.frame.radius_px, rows), ref[rows])


def test_the_session_scores_are_the_reference_sum(db):
    strokes = draw_entry(db, 42, 1.3, (-20.0, 5.0))
    w = (0.3, 0.05, 0.05, 0.15, 0.15, 0.15, 0.15)
    for prune in (False, True):
        s = RetrievalSession(db, weights=w, index="exact", prune=prune)
        for st in strokes:
            s.add_stroke(st)
        want = sum(w[k] * reference_scores(db.descriptors[:, k], q, s.grid, db.frame.radius_px)
                   for k, q in enumerate(s.queries))
        assert torch.allclose(s.scores().double(), want, atol=score_tol(db), rtol=0)
        assert [c.score for c in s.top()] == pytest.approx(torch.topk(want, s.top_k).values.tolist(), abs=score_tol(db))
