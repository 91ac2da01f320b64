"""Choosing LSH parameters (k, L, U, probes) for a target recall: :func:`tune_lsh`.

Glossary: P database entries, D descriptor length, B queries, L tables, k functions per table.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import torch

from ..database.lsh import (
    MASK64,
    PRIME,
    bucket_keys,
    check_count,
    check_params,
    check_vectors,
    draw_functions,
    project_codes,
)
from ..descriptor.arp import normalize
from .exact import ExactIndex, recall
from .lsh import LSHIndex, _pairs, _probe_keys, _ranges


@dataclass(frozen=True)
class LSHTuning:
    """Parameters chosen by :func:`tune_lsh` and what the built index measured.

    Attributes:
        k, L, U, probes, seed: the index parameters (:meth:`index_kwargs`).
        recall: measured recall@k_nn of ``LSHIndex(**index_kwargs())`` on the tuning queries.
        mean_candidates: measured mean candidates per query (C).
        candidate_fraction: ``mean_candidates / P``.
        met_target: whether recall reached the target (else the best recall found).
        estimated_recall, estimated_candidates: what the search over parameters saw (the
            recall on the same queries and hash functions, the candidates from a sample).
        configs_tried: (U, k, probes) combinations evaluated.
    """

    k: int
    L: int
    U: float
    probes: int
    seed: int
    recall: float
    mean_candidates: float
    candidate_fraction: float
    met_target: bool
    estimated_recall: float
    estimated_candidates: float
    configs_tried: int

    def index_kwargs(self) -> dict:
        return {"k": self.k, "L": self.L, "U": self.U, "seed": self.seed, "probes": self.probes}


def noisy_queries(vectors: torch.Tensor, n: int, noise: float = 0.5,
                  generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Noisy copies of random database entries, normalised.

    Each pick gets Gaussian noise of norm about ``noise`` (relative to a unit vector), so
    its correlation with the original is about ``1 / sqrt(1 + noise^2)``.

    Returns:
        queries ``(n, D)`` and the entries copied ``(n,)``.
    """
    vectors = check_vectors(vectors)
    p, d = vectors.shape
    src = torch.randint(0, p, (n,), generator=generator)
    eps = torch.randn(n, d, generator=generator, dtype=torch.float64).to(vectors)
    src = src.to(vectors.device)
    return normalize(vectors[src] + noise / math.sqrt(d) * eps), src


def tune_lsh(vectors: torch.Tensor, target_recall: float = 0.9, k_nn: int = 20,
             queries: torch.Tensor | None = None, *, n_queries: int = 200, noise: float = 0.5,
             ks: Iterable[int] = range(1, 13), max_tables: int = 32, Us: Iterable[float] | None = None,
             probes: Iterable[int] = (0, 2, 4), sample: int = 2048, seed: int = 0) -> LSHTuning:
    """Choose (k, L, U[, probes]) reaching a recall@k_nn with the fewest candidates.

    Recall is measured against :class:`ExactIndex` on the tuning queries (default:
    :func:`noisy_queries` of the database; pass real query descriptors when there are
    some). For every U, k and probes, L grows to the first value whose recall reaches
    the target (recall and candidates both grow with L, so that L is the cheapest); the
    candidates are estimated on a random ``sample`` of the database. The winner is built
    and measured exactly. The hash functions are those of ``LSHIndex(..., seed=seed)``,
    so the recall measured is the recall estimated.

    Args:
        vectors: ``(P, D)`` database.
        target_recall: in (0, 1].
        k_nn: neighbours the recall counts.
        queries: optional ``(B, D)`` tuning queries.
        ks: functions per table to try; max_tables: the largest L.
        Us: bucket widths to try (default 24 values from 0.05 to 4, geometric).
        probes: multi-probe counts to try.
        sample: database entries sampled for the candidate estimate.

    Returns:
        :class:`LSHTuning`.
    """
    vectors = check_vectors(vectors)
    p, d = vectors.shape
    ks, probes, Us, k_nn, max_tables, sample = _checked_grid(p, target_recall, k_nn, max_tables, sample, noise, ks,
                                                             probes, Us)
    gen = torch.Generator().manual_seed(int(seed) & MASK64)
    if queries is None:
        queries = noisy_queries(vectors, check_count(n_queries, "n_queries"), noise, gen)[0]
    q = check_vectors(queries, "queries", d).to(vectors)
    if q.shape[0] == 0:
        raise ValueError("no tuning queries")
    truth = ExactIndex(vectors).search(q, k_nn)[1]  # (B, k_nn)
    samp = torch.randperm(p, generator=gen)[:sample].to(vectors.device)
    best, tried = _grid_search(vectors, q, truth, samp, ks, probes, Us, max_tables, target_recall, seed)
    if best is None:
        raise ValueError(f"no probes count in {probes} fits k in {ks} (probes <= 2k)")
    k, n_t, U, b = best[1]
    index = LSHIndex(vectors, k, n_t, U, seed, b)
    found_idx = index.search(q, k_nn)[1]
    cands = [c.numel() for c in index.candidates(q)]
    rec = recall(found_idx, truth)
    mean_c = float(np.mean(cands))
    return LSHTuning(k=k, L=n_t, U=U, probes=b, seed=int(seed), recall=rec, mean_candidates=mean_c,
                     candidate_fraction=mean_c / p, met_target=rec >= target_recall,
                     estimated_recall=best[2], estimated_candidates=best[0][2], configs_tried=tried)


def _checked_grid(p: int, target_recall: float, k_nn, max_tables, sample, noise: float, ks, probes, Us):
    """:func:`tune_lsh`'s grid and counts checked: ``(ks, probes, Us, k_nn, max_tables, sample)``."""
    if p == 0:
        raise ValueError("cannot tune on an empty set of vectors (P = 0)")
    if not 0 < target_recall <= 1:
        raise ValueError(f"target_recall must lie in (0, 1], got {target_recall}")
    k_nn, max_tables = check_count(k_nn, "k_nn"), check_count(max_tables, "max_tables")
    sample = check_count(sample, "sample")
    if not (math.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be finite and >= 0, got {noise}")
    ks = sorted({check_count(k, "ks") for k in ks})
    probes = sorted({int(b) for b in probes})
    Us = [float(u) for u in (Us if Us is not None else np.geomspace(0.05, 4.0, 24))]
    if not ks or not probes or not Us:
        raise ValueError("ks, probes and Us must not be empty")
    for u in Us:
        check_params(1, 1, u, 0)
    if probes[0] < 0:
        raise ValueError(f"probes must be >= 0, got {probes}")
    return ks, probes, Us, k_nn, max_tables, sample


def _grid_search(vectors, q, truth, samp, ks, probes, Us, max_tables: int, target_recall: float, seed):
    """Every (U, k, probes) of the grid, L grown to the target (see :func:`tune_lsh`): the best
    ``((not met, -recall if not met, candidates, L k), (k, L, U, probes), estimated recall)``
    or None, and how many configurations were tried."""
    p, d = vectors.shape
    k_max, dev, dt = ks[-1], vectors.device, vectors.dtype
    check_params(k_max, max_tables, 1.0, 0)
    g, r, a = draw_functions(d, k_max, max_tables, seed)
    g, a = g.to(dev, dt), a.to(dev)
    shape = (max_tables, k_max)
    proj_mat = g.reshape(max_tables * k_max, d).T.contiguous()
    n_q, k_nn = truth.shape
    valid = truth >= 0
    proj = torch.cat([q, vectors[truth.clamp_min(0).reshape(-1)], vectors[samp]]) @ proj_mat
    n_n = n_q * k_nn
    best, tried = None, 0
    for U in Us:
        off = (U * r).to(dev, dt).reshape(-1)  # as LSHIndex
        codes, frac = project_codes(proj, off, U, shape)  # (N, Lmax, kmax)
        codes = torch.remainder(codes, PRIME)
        h = torch.zeros(proj.shape[0], max_tables, 2, dtype=torch.long, device=dev)
        for j in range(k_max):  # the hash of the first k functions, k = 1, 2, ...: as hash_pairs
            h = torch.remainder(h + codes[:, :, j, None] * a[:, j], PRIME)
            k = j + 1
            if k not in ks:
                continue
            keys = bucket_keys(h)
            kn = keys[n_q:n_q + n_n].reshape(n_q, k_nn, max_tables)
            samp_keys, samp_order = torch.sort(keys[n_q + n_n:].T.contiguous(), dim=1, stable=True)  # (Lmax, S)
            for b in probes:
                if b > 2 * k:
                    continue
                tried += 1
                kq = _probe_keys(h[:n_q], frac[:n_q, ..., :k], a[:, :k], b)  # (B, Lmax, E)
                found = _ranked(kn, kq, valid, samp_keys, samp_order, p, target_recall, k, best)
                if found is not None:
                    best = (found[0], (k, found[1], U, b), found[2])
    return best, tried


def _ranked(kn, kq, valid, samp_keys, samp_order, p: int, target_recall: float, k: int, best):
    """One (U, k, probes): the recall after each table count, the cheapest L reaching the
    target, and its estimated candidates: ``(rank, L, estimated recall)`` when it ranks above
    ``best``, else None (skipped early where a bound shows it cannot)."""
    n_q, max_tables = kq.shape[0], kq.shape[1]
    hit = (kn[..., None] == kq[:, None]).any(-1)  # (B, k_nn, Lmax)
    found = torch.cummax(hit.to(torch.uint8), dim=-1).values.bool() & valid[..., None]
    rec = (found.sum(1) / valid.sum(1, keepdim=True).clamp_min(1)).mean(0)  # (Lmax,)
    ok = (rec >= target_recall).nonzero()
    n_t = int(ok[0]) + 1 if ok.numel() else max_tables
    met = bool(ok.numel())
    best_met = best is not None and not best[0][0]
    if best_met and not met:
        return None
    lo, cnt = _ranges(samp_keys[:n_t], kq[:, :n_t])
    # a query's candidates are at least those of its largest table (probed buckets are disjoint)
    scale = p / samp_keys.shape[1]
    bound = float(cnt.sum(-1).max(0).values.float().mean()) * scale
    if best_met and bound > best[0][2]:
        return None
    est = _pairs(samp_order[:n_t], lo, cnt)[0].numel() / n_q * scale
    rank = (not met, 0.0 if met else -float(rec[-1]), est, n_t * k)
    if best is None or rank < best[0]:
        return rank, n_t, float(rec[n_t - 1])
    return None
