"""The graph index of crowded parts (:mod:`sketchfit.database.graph`): its candidates against
brute force within row ranges, which parts it is built for, and a database with graphs saved,
opened and searched (the LSH session's top lists against the exact session's)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

pytest.importorskip("faiss", reason="the graph index runs on faiss (faiss-cpu)")

from sketchfit.database import graph as G  # noqa: E402
from sketchfit.database.compact import build_first_stage  # noqa: E402
from sketchfit.database.config import FirstStageConfig, GraphConfig  # noqa: E402
from sketchfit.database.graph import GraphIndex  # noqa: E402
from sketchfit.database.store import load_database, save_database, verify_database  # noqa: E402
from sketchfit.retrieval import RetrievalSession  # noqa: E402


def _index(p: int = 6000, d: int = 24, dim: int = 40, k: int = 32, seed: int = 0) -> tuple[GraphIndex, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    coeffs = torch.randn(p, d, generator=g).half()
    basis = torch.linalg.qr(torch.randn(dim, d, generator=g))[0].float()
    return GraphIndex(0, coeffs, basis, GraphIndex.build_blob(coeffs, threads=1), k, 4 * k), basis


def _brute(index: GraphIndex, q: torch.Tensor, lo: int, hi: int) -> set[int]:
    s = index.coeffs[lo:hi].float() @ (q.float() @ index.basis)
    return set((lo + torch.topk(s, min(index.k, hi - lo)).indices).tolist())


def test_a_short_run_is_scanned_exactly_and_a_long_one_searched_within_its_rows(monkeypatch):
    index, _ = _index()
    q = torch.randn(3, 40, generator=torch.Generator().manual_seed(1))
    # runs at most EXACT_BELOW rows long: exactly brute force's
    got = index.candidates(q, [0, 100, 5000], [90, 700, 6000])
    assert set(got.tolist()) == _brute(index, q[0], 0, 90) | _brute(index, q[1], 100, 700) | _brute(index, q[2], 5000, 6000)
    # the graph's search (every run long enough): only rows of the run, nearly brute force's
    monkeypatch.setattr(G, "EXACT_BELOW", 0)
    for lo, hi in ((0, 6000), (1000, 3500), (4000, 4600)):
        found = set(index.candidates(q[:1], [lo], [hi]).tolist())
        assert found and all(lo <= r < hi for r in found)
        assert len(found & _brute(index, q[0], lo, hi)) >= 0.9 * index.k
    assert index.candidates(q[:1], [10], [10]).numel() == 0  # an empty run


def test_the_graph_is_the_same_bytes_however_often_it_is_built():
    a, _ = _index(seed=3)
    b, _ = _index(seed=3)
    assert np.array_equal(np.asarray(a.blob), np.asarray(b.blob))


def test_a_database_with_graphs_for_its_crowded_parts_saves_opens_and_retrieves(lsh_db, tmp_path):
    from conftest import figure

    from sketchfit.database.build import build_graphs

    db = dataclasses.replace(lsh_db, first_stage=build_first_stage(lsh_db.descriptors, FirstStageConfig(
        enabled=True, dims=48)), config=dataclasses.replace(lsh_db.config, first_stage=FirstStageConfig(
            enabled=True, dims=48), graph=GraphConfig(enabled=True, max_share=0.0, k=64)))
    shares = {k: G.admitted_share(db.lsh[k], db.descriptors[:, k], 64) for k in range(7)}
    cut = sorted(shares.values())[3]  # the three most crowded parts get a graph
    db = dataclasses.replace(db, config=dataclasses.replace(db.config, graph=GraphConfig(
        enabled=True, max_share=cut, sample=64, k=64)))
    db = build_graphs(db)
    crowded = [k for k, g in enumerate(db.graph) if g is not None]
    assert crowded == sorted(k for k, v in shares.items() if v > cut) and len(crowded) == 3
    path = save_database(db, tmp_path / "graph.npz")
    back = load_database(path)
    assert [g is not None for g in back.graph] == [g is not None for g in db.graph]
    assert verify_database(path) == []
    assert back.info["graph_parts"].keys() == {("trunk", "shoulder_l", "shoulder_r", "arm_l", "arm_r", "leg_l",
                                                 "leg_r")[k] for k in crowded}
    recalls = []
    for pose in (5, 40, 90):
        lsh, exact = RetrievalSession(back, index="lsh"), RetrievalSession(back, index="exact")
        for pts in figure(back, pose):
            a = {c.entry for c in lsh.add_stroke(pts)}
            b = {c.entry for c in exact.add_stroke(pts)}
            recalls.append(len(a & b) / len(b))
    assert np.mean(recalls) >= 0.9, recalls


def test_a_graph_needs_lsh_and_a_first_stage_and_sane_settings():
    from sketchfit.database.config import DatabaseConfig, LSHConfig

    with pytest.raises(ValueError, match="needs lsh.enabled and first_stage.enabled"):
        DatabaseConfig(graph=GraphConfig(enabled=True), lsh=LSHConfig(enabled=True))
    for bad in ({"max_share": 1.5}, {"k": 0}, {"sample": True}):
        with pytest.raises(ValueError, match="graph."):
            GraphConfig(**bad)
