"""Geometric re-ranking (sketchfit.retrieval.rerank): candidates by how well their placed bones follow the strokes."""

from __future__ import annotations

import torch
from conftest import draw_entry

from sketchfit.retrieval import RerankConfig, RetrievalSession, geometric_costs, rerank
from sketchfit.retrieval.rerank import split_at


def test_split_at_cuts_a_polyline_at_arc_length_fractions():
    line = torch.tensor([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], dtype=torch.float64)
    cuts = split_at(line, torch.tensor([[0.0, 0.25, 0.5, 1.0]], dtype=torch.float64))
    assert torch.allclose(cuts[0], torch.tensor([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 10.0]],
                                                dtype=torch.float64))


def test_the_entry_drawn_costs_nothing_and_comes_first(small_db):
    """Strokes drawn exactly through entry e (at the session's own placement): e's cost is ~0,
    every other pose's more; re-ranking puts e first even where the descriptor did not."""
    db = small_db
    for e in (300, 1200, 2500):
        strokes = dict(enumerate(draw_entry(db, e, 1.1, (15.0, -10.0))))
        s = RetrievalSession(db, index="exact")
        for k in sorted(strokes):
            s.add_stroke(strokes[k])
        pool = s.top(60)
        assert any(c.entry == e for c in pool)
        costs = geometric_costs(db, strokes, pool)
        mine = [i for i, c in enumerate(pool) if c.entry == e][0]
        other = [i for i, c in enumerate(pool) if int(db.entry_pose[c.entry]) != int(db.entry_pose[e])]
        assert float(costs[mine]) < 0.02 and float(costs[mine]) < float(costs[other].min())
        assert int(db.entry_pose[rerank(db, strokes, pool)[0].entry]) == int(db.entry_pose[e])


def test_rerank_settings_are_checked():
    import pytest

    with pytest.raises(ValueError, match="pool"):
        RerankConfig(pool=0)
    with pytest.raises(ValueError, match="length"):
        RerankConfig(length=-1.0)
    assert RerankConfig().direction > RerankConfig().position > 0 and RerankConfig().length > 0
