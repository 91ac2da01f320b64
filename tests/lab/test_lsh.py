"""Nearest-neighbour search: exact vs naive, LSH buckets vs naive hashing, recall, seeds, storage, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from sketchfit.database.lsh import draw_functions
from sketchfit.descriptor.arp import normalize
from sketchfit.lab.exact import ExactIndex, recall
from sketchfit.lab.lsh import LSHIndex
from sketchfit.lab.tune import noisy_queries, tune_lsh


def unit_vectors(p: int, d: int, seed: int = 0) -> torch.Tensor:
    return normalize(torch.randn(p, d, generator=torch.Generator().manual_seed(seed)))


def clustered(p: int, d: int, clusters: int, spread: float, seed: int = 0) -> torch.Tensor:
    """Unit vectors around random centres: correlation with the centre ~ 1 / sqrt(1 + spread^2)."""
    gen = torch.Generator().manual_seed(seed)
    centres = torch.randn(clusters, d, generator=gen)
    member = torch.randint(0, clusters, (p,), generator=gen)
    return normalize(centres[member] + spread * torch.randn(p, d, generator=gen))


def naive_search(vectors: torch.Tensor, queries: torch.Tensor, k: int, mask=None):
    """Full score matrix, stable sort (ties by index), -1 / -inf padding."""
    s = queries.double() @ vectors.double().T
    if mask is not None:
        s[:, ~mask] = -math.inf
    vals, idx = torch.sort(s, dim=1, descending=True, stable=True)
    vals, idx = vals[:, :k], idx[:, :k]
    idx = idx.masked_fill(vals == -math.inf, -1)
    if vals.shape[1] < k:
        pad = k - vals.shape[1]
        vals = torch.cat([vals, torch.full((vals.shape[0], pad), -math.inf, dtype=vals.dtype)], 1)
        idx = torch.cat([idx, torch.full((idx.shape[0], pad), -1)], 1)
    return vals, idx


@pytest.fixture(scope="module")
def clustered_db():
    """20,000 vectors in 540-D from 500 clusters; LSH tuned on noisy members; held-out queries."""
    v = clustered(20_000, 540, 500, spread=0.5, seed=1)
    tuning = tune_lsh(v, target_recall=0.92, k_nn=20, noise=0.3, seed=0)
    queries, _ = noisy_queries(v, 300, noise=0.3, generator=torch.Generator().manual_seed(123))
    return v, tuning, queries


# ----------------------------------------------------------------------------- exact


@pytest.mark.parametrize("k", [1, 7, 64])
@pytest.mark.parametrize("masked", [False, True])
def test_exact_matches_naive(k, masked):
    v, q = unit_vectors(1000, 54, 0), unit_vectors(25, 54, 1)
    mask = torch.rand(1000, generator=torch.Generator().manual_seed(2)) < 0.3 if masked else None
    s, i = ExactIndex(v, chunk=128).search(q, k, mask)  # 8 chunks
    ns, ni = naive_search(v, q, k, mask)
    assert s.shape == i.shape == (25, k) and i.dtype == torch.long
    assert torch.equal(i, ni)
    torch.testing.assert_close(s.double(), ns, atol=1e-5, rtol=0)
    if masked:
        assert mask[i].all()


def test_exact_ties_by_index():
    # small integers: every inner product is exact, so equal scores are truly equal
    gen = torch.Generator().manual_seed(3)
    base = torch.randint(-2, 3, (12, 6), generator=gen).float()
    v = base[torch.randint(0, 12, (300,), generator=gen)]  # many duplicates
    q = torch.randint(-2, 3, (9, 6), generator=gen).float()
    for chunk in (7, 64, 1000):
        s, i = ExactIndex(v, chunk=chunk).search(q, 40)
        ns, ni = naive_search(v, q, 40)
        assert torch.equal(i, ni)
        assert torch.equal(s.double(), ns)
        assert ((s[:, 1:] < s[:, :-1]) | ((s[:, 1:] == s[:, :-1]) & (i[:, 1:] > i[:, :-1]))).all()


def test_exact_pads_when_few_allowed():
    v, q = unit_vectors(50, 16), unit_vectors(3, 16, 1)
    mask = torch.zeros(50, dtype=torch.bool)
    mask[[4, 9, 31]] = True
    s, i = ExactIndex(v).search(q, 5, mask)
    assert torch.equal(i[:, 3:], torch.full((3, 2), -1)) and torch.isinf(s[:, 3:]).all()
    assert torch.equal(i[:, :3].sort(1).values, torch.tensor([[4, 9, 31]] * 3))
    s, i = ExactIndex(v).search(q, 80)  # k > P
    assert (i[:, :50] >= 0).all() and (i[:, 50:] == -1).all()
    assert torch.equal(i[:, :50].sort(1).values, torch.arange(50).expand(3, 50))


def test_scores_for_and_dist2():
    v, q = unit_vectors(200, 30), unit_vectors(4, 30, 1)
    idx = torch.tensor([[0, 5, -1], [199, 3, 3], [-1, -1, -1], [7, 8, 9]])
    sc = ExactIndex(v).scores_for(q, idx)
    assert torch.isinf(sc[idx < 0]).all() and (sc[idx < 0] < 0).all()
    ok = idx >= 0
    torch.testing.assert_close(sc[ok], (q[:, None, :] * v[idx.clamp_min(0)]).sum(-1)[ok])
    # the inner product of normalised descriptors is their correlation (descriptor.dist2)
    raw = torch.rand(10, 30, generator=torch.Generator().manual_seed(5))
    e = ExactIndex(normalize(raw))
    s, i = e.search(normalize(raw[:2]), 1)
    assert torch.equal(i[:, 0], torch.tensor([0, 1]))
    torch.testing.assert_close(s[:, 0], torch.ones(2))


# ----------------------------------------------------------------------------- LSH


def test_lsh_buckets_match_naive_hashing():
    """Candidates = entries whose k codes equal the query's in some table (plus probes)."""
    v, q = unit_vectors(3000, 40), unit_vectors(20, 40, 1)
    k, n_t, u = 3, 4, 0.6
    index = LSHIndex(v, k=k, L=n_t, U=u, seed=7)
    g, r, _ = draw_functions(40, k, n_t, seed=7)
    code_v = torch.floor((torch.einsum("pd,lkd->plk", v.double(), g) + u * r) / u)  # (P, L, k)
    code_q = torch.floor((torch.einsum("qd,lkd->qlk", q.double(), g) + u * r) / u)
    same = (code_v[None] == code_q[:, None]).all(-1).any(-1)  # (Q, P)
    for cand, want in zip(index.candidates(q), same):
        assert torch.equal(cand, want.nonzero().squeeze(1))
    # multi-probe only adds buckets; the probed ones step one code of a table by one
    for cand, more in zip(index.candidates(q), index.candidates(q, probes=2)):
        assert set(cand.tolist()) <= set(more.tolist())
    frac = (torch.einsum("qd,lkd->qlk", q.double(), g) + u * r) / u - code_q
    for qi, more in enumerate(index.candidates(q, probes=1)):
        j = torch.cat([frac[qi], 1 - frac[qi]], -1).argmin(-1)  # (L,) nearest edge per table
        sign = torch.where(j < k, -1.0, 1.0)
        hit = torch.zeros(3000, dtype=torch.bool)
        for t in range(n_t):
            target = code_q[qi, t].clone()
            target[j[t] % k] += sign[t]
            hit |= (code_v[:, t] == target).all(-1)
        assert torch.equal(more, (same[qi] | hit).nonzero().squeeze(1))


def test_lsh_huge_bucket_equals_exact():
    v, q = unit_vectors(2000, 64), unit_vectors(15, 64, 1)
    index = LSHIndex(v, k=2, L=3, U=1e9, seed=0)
    assert all(c.numel() == 2000 for c in index.candidates(q))
    mask = torch.arange(2000) % 3 == 0
    for m in (None, mask):
        s, i = index.search(q, 20, m)
        es, ei = ExactIndex(v).search(q, 20, m)
        assert torch.equal(i, ei)
        torch.testing.assert_close(s, es)


def test_lsh_blocks_and_dedup_paths_agree(monkeypatch):
    """Small query blocks and sort-based deduplication give the same results as the defaults."""
    import sketchfit.lab.lsh as lsh

    v, q = unit_vectors(3000, 32), unit_vectors(70, 32, 1)
    index = LSHIndex(v, k=2, L=5, U=0.5, probes=1)
    want_c, want_s = index.candidates(q), index.search(q, 12)
    monkeypatch.setattr(lsh, "_MAX_PAIRS", 2000)  # a few queries per block
    monkeypatch.setattr(lsh, "_DENSE_PAIRS", 0)  # torch.unique instead of the bitmap
    got_c, got_s = index.candidates(q), index.search(q, 12)
    assert all(torch.equal(a, b) for a, b in zip(want_c, got_c))
    assert torch.equal(want_s[1], got_s[1])
    torch.testing.assert_close(want_s[0], got_s[0])  # other matmul shapes: rounding may differ


def test_lsh_pads_with_few_candidates():
    v, q = unit_vectors(500, 32), unit_vectors(6, 32, 1)
    index = LSHIndex(v, k=12, L=1, U=0.05)  # tiny buckets: mostly empty
    s, i = index.search(q, 10)
    n = torch.tensor([c.numel() for c in index.candidates(q)])
    assert (n < 10).all()
    assert torch.equal((i >= 0).sum(1), n)
    assert torch.isinf(s[i < 0]).all()
    # a database vector always finds itself
    s, i = index.search(v[:5], 1)
    assert torch.equal(i[:, 0], torch.arange(5))


@pytest.mark.slow
def test_lsh_recall_on_clustered_data(clustered_db):
    v, tuning, queries = clustered_db
    assert tuning.met_target and tuning.recall >= 0.92
    assert tuning.candidate_fraction < 0.1
    index = LSHIndex(v, **tuning.index_kwargs())
    found = index.search(queries, 20)[1]
    truth = ExactIndex(v).search(queries, 20)[1]
    assert recall(found, truth) >= 0.9  # held-out queries
    mean_cand = np.mean([c.numel() for c in index.candidates(queries)])
    assert mean_cand < 0.25 * len(v)
    # the paper's U = 4 on unit vectors: nearly every entry shares a bucket with the query
    paper = LSHIndex(v, k=2, L=6, U=4.0)
    assert np.mean([c.numel() for c in paper.candidates(queries[:20])]) > 0.5 * len(v)


@pytest.mark.slow
def test_tuned_recall_is_what_the_index_measures(clustered_db):
    # the tuner's hash functions are the named index's: the recall it saw is the one measured
    _, tuning, _ = clustered_db
    assert tuning.recall == pytest.approx(tuning.estimated_recall, abs=0.003)
    assert tuning.estimated_candidates == pytest.approx(tuning.mean_candidates, rel=0.2)


def test_same_seed_same_index():
    v, q = unit_vectors(4000, 100), unit_vectors(30, 100, 1)
    a, b = LSHIndex(v, k=4, L=5, U=0.8, seed=11), LSHIndex(v, k=4, L=5, U=0.8, seed=11)
    assert torch.equal(a.sorted_keys, b.sorted_keys) and torch.equal(a.order, b.order)
    ra, rb = a.search(q, 10), b.search(q, 10)
    assert torch.equal(ra[0], rb[0]) and torch.equal(ra[1], rb[1])
    c = LSHIndex(v, k=4, L=5, U=0.8, seed=12)
    assert not torch.equal(a.sorted_keys, c.sorted_keys)
    # a smaller index uses the larger one's first functions
    big = LSHIndex(v, k=6, L=8, U=0.8, seed=11)
    assert torch.equal(big.projections[:5, :4], a.projections)
    assert torch.equal(big.hash_coeffs[:5, :4], a.hash_coeffs)


def test_round_trip(tmp_path):
    v, q = unit_vectors(3000, 60), unit_vectors(25, 60, 1)
    index = LSHIndex(v, k=3, L=4, U=0.7, seed=5, probes=2)
    want = index.search(q, 15)
    np.savez(tmp_path / "lsh.npz", **index.to_arrays())
    with np.load(tmp_path / "lsh.npz", allow_pickle=False) as f:
        back = LSHIndex.from_arrays(dict(f))
    got = back.search(q, 15)
    assert torch.equal(want[0], got[0]) and torch.equal(want[1], got[1])
    assert (back.k, back.L, back.U, back.seed, back.probes) == (3, 4, 0.7, 5, 2)
    # without the vectors (the database stores them), through safetensors
    st = pytest.importorskip("safetensors.numpy")
    st.save_file(index.to_arrays(include_vectors=False), str(tmp_path / "lsh.safetensors"))
    back = LSHIndex.from_arrays(st.load_file(str(tmp_path / "lsh.safetensors")), vectors=v)
    got = back.search(q, 15)
    assert torch.equal(want[0], got[0]) and torch.equal(want[1], got[1])
    assert all(torch.equal(x, y) for x, y in zip(index.candidates(q), back.candidates(q)))
    with pytest.raises(ValueError, match="lack 'vectors'"):
        LSHIndex.from_arrays(index.to_arrays(include_vectors=False))
    with pytest.raises(ValueError, match="shape"):
        LSHIndex.from_arrays(index.to_arrays(include_vectors=False), vectors=v[:100])


def test_float64_follows_input():
    v = unit_vectors(500, 20).double()
    index = LSHIndex(v, k=2, L=2, U=1.0)
    s, _ = index.search(v[:3], 4)
    assert s.dtype == torch.float64 and index.projections.dtype == torch.float64
    assert ExactIndex(v).search(v[:3], 4)[0].dtype == torch.float64


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize("cls", [ExactIndex, LSHIndex])
def test_bad_input(cls):
    v = unit_vectors(100, 12)
    with pytest.raises(ValueError, match="empty"):
        cls(torch.empty(0, 12))
    with pytest.raises(ValueError, match=r"\(N, D\)"):
        cls(torch.randn(100))
    bad = v.clone()
    bad[3, 4] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        cls(bad)
    index = cls(v)
    with pytest.raises(ValueError, match="D = 11"):
        index.search(torch.randn(2, 11), 3)
    with pytest.raises(ValueError, match=r"\(N, D\)"):
        index.search(v[0], 3)
    with pytest.raises(ValueError, match="NaN"):
        index.search(bad[:5], 3)
    for k in (0, -1, 2.5):
        with pytest.raises(ValueError, match="k must be"):
            index.search(v[:2], k)
    with pytest.raises(ValueError, match="mask"):
        index.search(v[:2], 3, torch.ones(99, dtype=torch.bool))
    with pytest.raises(ValueError, match="mask"):
        index.search(v[:2], 3, torch.ones(100))
    with pytest.raises(ValueError, match=r"\[-1, 100\)"):
        index.scores_for(v[:2], torch.tensor([[0, 100], [1, 2]]))
    with pytest.raises(ValueError, match="indices"):
        index.scores_for(v[:2], torch.tensor([[0, 1]]))


def test_bad_lsh_params():
    v = unit_vectors(100, 12)
    for kw, msg in [({"k": 0}, "k must"), ({"L": 0}, "L must"), ({"U": 0.0}, "U must"),
                    ({"U": float("inf")}, "U must"), ({"probes": 5, "k": 2}, "probes"),
                    ({"probes": -1}, "probes")]:
        with pytest.raises(ValueError, match=msg):
            LSHIndex(v, **kw)
    with pytest.raises(ValueError, match="probes"):
        LSHIndex(v, k=2).candidates(v[:2], probes=9)
    with pytest.raises(ValueError, match="target_recall"):
        tune_lsh(v, target_recall=1.5)
    with pytest.raises(ValueError, match="empty"):
        tune_lsh(torch.empty(0, 12))
    with pytest.raises(ValueError, match="k_nn"):
        tune_lsh(v, k_nn=0)


def test_keys_only_index_gives_the_same_candidates():
    g = torch.Generator().manual_seed(11)
    x = torch.nn.functional.normalize(torch.randn(3000, 64, generator=g), dim=1)
    full = LSHIndex(x, k=4, L=5, U=0.6, seed=3, probes=2)
    lean = LSHIndex.from_arrays(full.to_arrays(include_vectors=False), keys_only=True)
    q = x[:20] + 0.05 * torch.randn(20, 64, generator=g)
    assert all(torch.equal(a, b) for a, b in zip(full.candidates(q), lean.candidates(q)))
    assert len(lean) == 3000 and lean.dim == 64
    with pytest.raises(ValueError, match="keys only"):
        lean.search(q, 5)


def test_range_index_gives_the_bucket_mates_inside_each_row_range():
    """RangeLSHIndex: the candidates of query q in rows [lo, hi) are exactly those of LSHIndex
    (the same hash functions) that lie in that range; the arrays round-trip and are checked."""
    from sketchfit.database.lsh import RangeLSHIndex

    g = torch.Generator().manual_seed(0)
    v = normalize(torch.randn(5000, 64, generator=g))
    q = normalize(v[:30] + 0.3 * torch.randn(30, 64, generator=g))
    rng_index, ref = RangeLSHIndex(v, k=6, L=8, U=1.5, seed=3), LSHIndex(v, k=6, L=8, U=1.5, seed=3)
    lo = torch.randint(0, 2500, (30,), generator=g)
    hi = lo + torch.randint(0, 2500, (30,), generator=g)
    got = rng_index.candidates(q, lo, hi)
    want = set()
    for i, c in enumerate(ref.candidates(q)):
        want |= {x for x in c.tolist() if lo[i] <= x < hi[i]}
    assert len(want) > 100 and set(got.tolist()) == want and bool((got[1:] > got[:-1]).all())
    again = RangeLSHIndex.from_arrays(rng_index.to_arrays())
    assert torch.equal(again.candidates(q, lo, hi), got)
    assert rng_index.candidates(q[:1], [10], [10]).numel() == 0  # an empty range
    arrays = rng_index.to_arrays()
    arrays["packed"] = arrays["packed"][:, ::-1].copy()
    with pytest.raises(ValueError, match="not strictly ascending"):
        RangeLSHIndex.from_arrays(arrays)
    with pytest.raises(ValueError, match="lack 'packed'"):
        RangeLSHIndex.from_arrays({k: a for k, a in rng_index.to_arrays().items() if k != "packed"})
