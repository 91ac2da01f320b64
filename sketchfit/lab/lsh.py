"""Benchmark-only nearest-neighbour search: brute force, general p-stable LSH and its tuner.

Outside the product path (the retrieval session uses :class:`sketchfit.database.lsh.RangeLSHIndex`);
``scripts/bench_lsh.py`` compares these with faiss, and the tests keep them honest.

Descriptors are normalised (centred, unit length), so the inner product ``a @ b`` is their
correlation ``dist2(a, b)`` and ``|a - b|^2 = 2 - 2 a @ b``: the best match has the
largest inner product.

* :class:`LSHIndex`: p-stable LSH as in the paper, on the hash family of
  :class:`sketchfit.database.lsh.HashFamily`: the candidates of a query are the entries
  sharing a bucket with it in any table (optionally also the neighbouring buckets,
  multi-probe), re-ranked by the exact inner product. Each table's keys are sorted once;
  a lookup is a ``torch.searchsorted`` range. Both indices have the same ``search`` /
  ``scores_for`` interface.
* :func:`sketchfit.lab.tune.tune_lsh`: picks (k, L, U) for a target recall against
  :class:`~sketchfit.lab.exact.ExactIndex` (:mod:`sketchfit.lab.exact`: brute force).

Cost: re-ranking reads every candidate's row, so one query costs about C / P of a
brute-force pass (plus ~1 ms of hashing and bookkeeping on a CPU). A batch of queries is
scored by one matmul over the union of its candidates, which for a few hundred queries
is often most of the database: LSH speeds up single queries (the interactive case)
much more than large batches, where brute force is a well-tuned matmul.

Glossary: P database entries, D descriptor length, B queries, L tables, k functions per
table, R buckets probed per table, C candidates.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping

import numpy as np
import torch

from ..database.lsh import (
    CHUNK_ROWS,
    PRIME,
    HashFamily,
    array_reader,
    bucket_keys,
    check_count,
    check_params,
    check_vectors,
    expand_ranges,
    hash_pairs,
)
from .exact import _check_indices, _check_mask, _gather_scores, _pair_scores, _topk_by_index

_MAX_PAIRS = 1 << 22  # (query, entry) candidate pairs handled at once (one query may exceed it)


_DENSE_PAIRS = 1 << 27  # largest (query, entry) bitmap for deduplicating candidates


def _probe_keys(h: torch.Tensor, frac: torch.Tensor, coeffs: torch.Tensor, probes: int) -> torch.Tensor:
    """Keys of the query's own bucket and of ``probes`` neighbours per table.

    A neighbour steps one function's code by -1 or +1; the steps taken are those to the
    bucket edges nearest the query (``frac`` for -1, ``1 - frac`` for +1).

    Args:
        h: ``(N, L, 2)`` hash pairs; frac: ``(N, L, k)``; coeffs: ``(L, k, 2)``.

    Returns:
        ``(N, L, 1 + probes)``.
    """
    own = bucket_keys(h)[..., None]
    if probes == 0:
        return own
    k = frac.shape[-1]
    dist = torch.cat([frac, 1.0 - frac], dim=-1)  # (N, L, 2k)
    sel = dist.argsort(dim=-1, stable=True)[..., :probes]
    j = sel % k
    step = torch.where(sel < k, -1, 1)
    a = coeffs[torch.arange(coeffs.shape[0], device=coeffs.device)[None, :, None], j]  # (N, L, probes, 2)
    hp = torch.remainder(h[:, :, None, :] + step[..., None] * a, PRIME)
    return torch.cat([own, bucket_keys(hp)], dim=-1)


def _ranges(sorted_keys: torch.Tensor, keys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Where keys ``(B, L, R)`` lie in each table's ``sorted_keys`` ``(L, N)``: start and
    count, ``(L, B, R)`` each."""
    n_q, n_t, b = keys.shape
    looked = keys.permute(1, 0, 2).reshape(n_t, n_q * b).contiguous()
    lo = torch.searchsorted(sorted_keys, looked, side="left")
    cnt = torch.searchsorted(sorted_keys, looked, side="right") - lo
    return lo.reshape(n_t, n_q, b), cnt.reshape(n_t, n_q, b)


def _pairs(order: torch.Tensor, lo: torch.Tensor, cnt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The (query, entry) pairs of :func:`_ranges`' ranges, unique, sorted by query then entry.

    Args:
        order: ``(L, N)`` the entries of the sorted keys; lo, cnt: ``(L, B, R)``.

    Returns:
        query indices and entry indices, ``(n,)`` each.
    """
    n_t, n_q, b = lo.shape
    n, dev = order.shape[1], order.device
    lo, cnt = lo.reshape(-1), cnt.reshape(-1)
    total = int(cnt.sum())
    if total == 0:
        empty = torch.empty(0, dtype=torch.long, device=dev)
        return empty, empty
    seg, pos = expand_ranges(lo, cnt, total)  # seg: (table, query, probe)
    table, qid = seg // (n_q * b), (seg // b) % n_q
    flat = qid * n + order.reshape(-1)[table * n + pos]
    if 16 * total > n_q * n and n_q * n <= _DENSE_PAIRS:  # dense enough: a bitmap beats sorting
        hit = torch.zeros(n_q * n, dtype=torch.bool, device=dev)
        hit[flat] = True
        pair = hit.nonzero().squeeze(1)
    else:
        pair = torch.unique(flat)  # sorted
    return pair // n, pair % n


class LSHIndex:
    """p-stable LSH over inner-product (Euclidean on unit vectors) neighbours.

    Args:
        vectors: ``(P, D)`` database, normalised descriptors (float32 unless float64).
        k: hash functions concatenated per table.
        L: tables.
        U: bucket width (the paper's 4 is far too wide for unit vectors: see the module
            docstring and :func:`tune_lsh`).
        seed: seeds the hash functions (:func:`draw_functions`).
        probes: default neighbouring buckets probed per table (0 to 2k).
        chunk: database rows per matmul block while hashing.

    Attributes:
        sorted_keys: ``(L, P)`` int64, each table's bucket keys in ascending order.
        order: ``(L, P)`` long, the entry of each sorted key (ascending within a bucket).
    """

    def __init__(self, vectors: torch.Tensor, k: int = 2, L: int = 6, U: float = 4.0, seed: int = 0,
                 probes: int = 0, *, chunk: int = CHUNK_ROWS):
        vectors = check_vectors(vectors)
        if vectors.shape[0] == 0:
            raise ValueError("cannot index an empty set of vectors (P = 0)")
        k, L, U, probes = check_params(k, L, U, probes)
        chunk = check_count(chunk, "chunk")
        family = HashFamily.draw(vectors.shape[1], k, L, U, seed, vectors.dtype, vectors.device)
        self._set(vectors, family, None, None, probes)
        keys = torch.cat([self.family.keys(vectors[s:s + chunk]) for s in range(0, len(self), chunk)])
        self.sorted_keys, self.order = torch.sort(keys.T.contiguous(), dim=1, stable=True)

    def _set(self, vectors, family: HashFamily, sorted_keys, order, probes) -> None:
        self.vectors, self.family = vectors, family
        self.sorted_keys, self.order = sorted_keys, order
        self.k, self.L, self.U, self.seed, self.probes = family.k, family.L, family.U, family.seed, probes

    @property
    def projections(self) -> torch.Tensor:
        """``(L, k, D)`` the hash functions' directions (:class:`~sketchfit.database.lsh.HashFamily`)."""
        return self.family.projections

    @property
    def hash_coeffs(self) -> torch.Tensor:
        """``(L, k, 2)`` the tables' code hashes."""
        return self.family.coeffs

    def __len__(self) -> int:
        return self.order.shape[1] if self.vectors is None else self.vectors.shape[0]

    @property
    def dim(self) -> int:
        return self.projections.shape[-1]

    def _queries(self, queries: torch.Tensor) -> torch.Tensor:
        return check_vectors(queries, "queries", self.dim).to(self.projections)

    def _need_vectors(self) -> None:
        if self.vectors is None:
            raise ValueError("this LSH index holds keys only (from_arrays(keys_only=True)): it gives candidates, "
                             "not scores")


    def _probes(self, probes: int | None) -> int:
        if probes is None:
            return self.probes
        return check_params(self.k, self.L, self.U, probes)[3]


    def candidates(self, queries: torch.Tensor, probes: int | None = None) -> list[torch.Tensor]:
        """Entries sharing a bucket with each query in any table (plus probed neighbours).

        Args:
            queries: ``(B, D)``.
            probes: neighbouring buckets per table (default: the index's ``probes``).

        Returns:
            Q long tensors of entry indices, ascending.
        """
        q = self._queries(queries)
        probes = self._probes(probes)
        out: list[torch.Tensor] = []
        for s, e, qid, entry in _candidate_blocks(self, q, probes):
            out.extend(torch.split(entry, torch.bincount(qid, minlength=e - s).tolist()))
        return out

    def search(self, queries: torch.Tensor, k: int, mask: torch.Tensor | None = None,
               probes: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Candidates re-ranked by exact inner product; as :meth:`ExactIndex.search`.

        Args:
            queries: ``(B, D)``.
            k: neighbours per query.
            mask: optional bool ``(P,)``, True for the entries allowed.
            probes: neighbouring buckets per table (default: the index's ``probes``).

        Returns:
            scores ``(B, k)`` and indices ``(B, k)`` (long), best first, equal scores by
            lower index; padded with -inf / -1 where fewer than k candidates are allowed.
        """
        self._need_vectors()
        q = self._queries(queries)
        k = check_count(k)
        mask = _check_mask(mask, len(self), self.vectors.device)
        probes = self._probes(probes)
        n_q = q.shape[0]
        scores = torch.full((n_q, k), -math.inf, dtype=q.dtype, device=q.device)
        index = torch.full((n_q, k), -1, dtype=torch.long, device=q.device)
        for s, e, qid, entry in _candidate_blocks(self, q, probes):
            qq = q[s:e]
            if mask is not None:
                keep = mask[entry]
                qid, entry = qid[keep], entry[keep]
            if entry.numel() == 0:
                continue
            counts = torch.bincount(qid, minlength=qq.shape[0])
            start = torch.cumsum(counts, 0) - counts
            pos = torch.arange(entry.numel(), device=q.device) - start[qid]
            width = int(counts.max())
            cand = torch.full((qq.shape[0], width), -1, dtype=torch.long, device=q.device)
            cand[qid, pos] = entry  # ascending per row, -1 padding after
            sc = torch.full((qq.shape[0], width), -math.inf, dtype=q.dtype, device=q.device)
            sc[qid, pos] = _pair_scores(self.vectors, qq, qid, entry)
            v, col = _topk_by_index(sc, k)
            kk = v.shape[1]
            scores[s:e, :kk] = v
            index[s:e, :kk] = cand.gather(1, col).masked_fill(v == -math.inf, -1)
        return scores, index

    def scores_for(self, queries: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        """Exact inner products of queries ``(B, D)`` with entries ``indices`` ``(B, C)``; -inf at -1."""
        self._need_vectors()
        q = self._queries(queries)
        idx = _check_indices(indices, q.shape[0], len(self), self.vectors.device)
        return _gather_scores(self.vectors, q, idx)

    # ------------------------------------------------------------------------- storage

    def to_arrays(self, include_vectors: bool = True) -> dict[str, np.ndarray]:
        """Plain numpy arrays (for ``np.savez`` or ``safetensors.numpy``; no pickle).

        Keys: ``format_version, k, L, U, seed, probes`` (one-element arrays),
        ``projections (L, k, D)``, ``offsets (L, k)``, ``hash_coeffs (L, k, 2)``,
        ``sorted_keys (L, P)``, ``order (L, P)`` and, unless left out (the database
        stores the descriptors already), ``vectors (P, D)``.
        """
        out = {**self.family.to_arrays(), "probes": np.array([self.probes], dtype=np.int64),
               "sorted_keys": np.ascontiguousarray(self.sorted_keys.cpu().numpy()),
               "order": np.ascontiguousarray(self.order.cpu().numpy())}
        if include_vectors:
            self._need_vectors()
            out["vectors"] = np.ascontiguousarray(self.vectors.detach().cpu().numpy())
        return out

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray | torch.Tensor], vectors: torch.Tensor | None = None,
                    *, device: torch.device | str | None = None, keys_only: bool = False) -> LSHIndex:
        """Restore an index written by :meth:`to_arrays`; it gives identical results.

        Args:
            arrays: the mapping (an ``np.load`` result or a ``safetensors`` dict works).
            vectors: the ``(P, D)`` database, if the arrays leave it out.
            device: where to put the index (default: the vectors' device, else CPU).
            keys_only: without vectors at all: the index then gives :meth:`candidates`
                only (for callers that score candidates themselves, e.g. from float16
                rows they keep), at the memory of its keys.
        """
        get = array_reader(arrays)
        family = HashFamily.from_arrays(arrays)
        probes = int(get("probes").reshape(-1)[0])
        k, n_t, _, probes = check_params(family.k, family.L, family.U, probes)
        keys, order = get("sorted_keys"), get("order")
        if keys_only:
            p = int(order.shape[-1])
            dev = torch.device(device) if device is not None else torch.device("cpu")
        else:
            if vectors is None:
                vectors = get("vectors")
            vectors = check_vectors(vectors)
            dev = torch.device(device) if device is not None else vectors.device
            p = vectors.shape[0]
            if vectors.shape[1] != family.dim:
                raise ValueError(f"LSH array 'projections' has D = {family.dim}, the vectors D = {vectors.shape[1]}")
        for name, t, shape in (("sorted_keys", keys, (n_t, p)), ("order", order, (n_t, p))):
            if tuple(t.shape) != shape:
                raise ValueError(f"LSH array {name!r} has shape {tuple(t.shape)}, expected {shape}")
        if p > 1 and (keys[:, 1:] < keys[:, :-1]).any():
            raise ValueError("LSH array 'sorted_keys' is not sorted")
        if order.min() < 0 or order.max() >= p:
            raise ValueError(f"LSH array 'order' holds entries outside [0, {p})")
        family = HashFamily(family.projections.to(dev), family.offsets.to(dev), family.coeffs.to(dev),
                            family.U, family.seed)
        self = cls.__new__(cls)
        self._set(None if keys_only else vectors.to(dev, family.projections.dtype), family,
                  keys.long().to(dev).contiguous(), order.long().to(dev).contiguous(), probes)
        return self


def _candidate_blocks(index: LSHIndex, q: torch.Tensor,
                      probes: int) -> Iterator[tuple[int, int, torch.Tensor, torch.Tensor]]:
    """Yield ``(start, stop, qid, entry)`` over blocks of queries: every (query, entry)
    sharing a probed bucket, unique, sorted by query (``qid`` counts from ``start``)
    then entry. A block holds at most 256 queries and about ``_MAX_PAIRS`` pairs."""
    for outer in range(0, q.shape[0], 4096):
        qq = q[outer:outer + 4096]
        codes, frac = index.family.codes(qq)
        keys = _probe_keys(hash_pairs(codes, index.hash_coeffs), frac, index.hash_coeffs, probes)
        lo, cnt = _ranges(index.sorted_keys, keys)  # (L, B, R)
        per_query = cnt.sum((0, 2)).tolist()
        start, n_q = 0, qq.shape[0]
        while start < n_q:
            stop, widest = start + 1, per_query[start]
            while (stop < n_q and stop - start < 256
                   and (stop + 1 - start) * max(widest, per_query[stop]) <= _MAX_PAIRS):
                widest = max(widest, per_query[stop])
                stop += 1
            yield (outer + start, outer + stop, *_pairs(index.order, lo[:, start:stop], cnt[:, start:stop]))
            start = stop
