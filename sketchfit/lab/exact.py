"""Brute-force nearest neighbours by inner product (the reference the LSH indices are measured
against), and the ranking helpers both kinds of index share.

Glossary: P database entries, D descriptor length, B queries, C candidates.
"""

from __future__ import annotations

import math

import torch

from ..database.lsh import CHUNK_ROWS, check_count, check_vectors

_BLOCK_ELEMS = 1 << 24  # scores held at once (queries x rows)


def _check_mask(mask: torch.Tensor | None, size: int, device: torch.device) -> torch.Tensor | None:
    if mask is None:
        return None
    mask = torch.as_tensor(mask, device=device)
    if mask.dtype != torch.bool or mask.shape != (size,):
        raise ValueError(f"mask must be a bool tensor of shape ({size},), got {mask.dtype} {tuple(mask.shape)}")
    return mask


def _topk_by_index(scores: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The k largest of each row, best first, equal scores by lower column.

    Args:
        scores: ``(B, n)``, ``-inf`` for excluded entries.

    Returns:
        values and columns, ``(B, min(k, n))``.
    """
    k = min(k, scores.shape[1])
    vals, pos = scores.topk(k, dim=1)
    kth = vals[:, -1:]
    # topk picks an arbitrary subset of the scores equal to the k-th: redo those rows
    tied = ((scores >= kth).sum(1) > k) & (kth[:, 0] > -math.inf)
    if tied.any():
        rows = tied.nonzero().squeeze(1)
        v, p = torch.sort(scores[rows], dim=1, descending=True, stable=True)
        vals[rows], pos[rows] = v[:, :k], p[:, :k]
    o = pos.argsort(dim=1)
    vals, pos = vals.gather(1, o), pos.gather(1, o)
    o = torch.sort(vals, dim=1, descending=True, stable=True).indices
    return vals.gather(1, o), pos.gather(1, o)


def _pair_scores(vectors: torch.Tensor, queries: torch.Tensor, qid: torch.Tensor,
                 entry: torch.Tensor) -> torch.Tensor:
    """Inner products of pairs ``queries[qid] . vectors[entry]``, ``(n,)``; qid ascending.

    The entries the pairs share are gathered once and scored by a matmul per block of
    queries (much faster than one gather per pair when queries share candidates); when
    they are most of the database, the database itself is used.
    """
    out = torch.empty(entry.shape[0], dtype=vectors.dtype, device=vectors.device)
    if entry.numel() == 0:
        return out
    if queries.shape[0] == 1:  # one query's entries are unique already
        uniq, inv = entry, torch.arange(entry.numel(), device=entry.device)
    else:  # the union by a bitmap over the database (no sort)
        mark = torch.zeros(vectors.shape[0], dtype=torch.bool, device=entry.device)
        mark[entry] = True
        uniq = mark.nonzero().squeeze(1)
        inv = (torch.cumsum(mark, 0) - 1)[entry]
    if 2 * uniq.numel() > vectors.shape[0]:
        sub, col = vectors, entry
    else:
        sub, col = vectors.index_select(0, uniq), inv
    step = max(1, _BLOCK_ELEMS // sub.shape[0])
    n_q = queries.shape[0]
    bounds = torch.searchsorted(qid, torch.arange(0, n_q + step, step, device=qid.device)).tolist()
    for b, s in enumerate(range(0, n_q, step)):
        lo, hi = bounds[b], bounds[b + 1]
        if hi > lo:
            scores = queries[s:s + step] @ sub.T  # (b, |sub|)
            out[lo:hi] = scores[qid[lo:hi] - s, col[lo:hi]]
    return out


def _gather_scores(vectors: torch.Tensor, queries: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
    """``(B, C)`` inner products of queries ``(B, D)`` with ``vectors[indices]``, -inf at -1."""
    out = torch.full(indices.shape, -math.inf, dtype=vectors.dtype, device=vectors.device)
    qid, col = (indices >= 0).nonzero(as_tuple=True)  # row-major: qid ascending
    out[qid, col] = _pair_scores(vectors, queries, qid, indices[qid, col])
    return out


def _check_indices(indices: torch.Tensor, q: int, size: int, device: torch.device) -> torch.Tensor:
    indices = torch.as_tensor(indices, device=device)
    if indices.dim() != 2 or indices.shape[0] != q:
        raise ValueError(f"indices must be ({q}, C), got shape {tuple(indices.shape)}")
    if indices.dtype.is_floating_point or indices.dtype == torch.bool:
        raise ValueError(f"indices must be integers, got {indices.dtype}")
    indices = indices.long()
    if indices.numel() and (indices.min() < -1 or indices.max() >= size):
        raise ValueError(f"indices must lie in [-1, {size}), got [{indices.min()}, {indices.max()}]")
    return indices


def recall(found: torch.Tensor, truth: torch.Tensor) -> float:
    """Mean share of each row of ``truth`` that ``found`` holds (both ``(B, k)``, -1 ignored)."""
    if found.shape[0] != truth.shape[0]:
        raise ValueError(f"found has {found.shape[0]} rows, truth {truth.shape[0]}")
    hit = ((found[:, :, None] == truth[:, None, :]) & (truth[:, None, :] >= 0)).any(1)
    valid = truth >= 0
    n = valid.sum(1).clamp_min(1)
    return float(((hit & valid).sum(1) / n).mean()) if truth.shape[0] else 1.0


class ExactIndex:
    """Brute-force nearest neighbours by inner product.

    Args:
        vectors: ``(P, D)`` database, normalised descriptors (float32 unless float64);
            kept on its device.
        chunk: database rows per matmul block (memory stays bounded).
    """

    def __init__(self, vectors: torch.Tensor, *, chunk: int = CHUNK_ROWS):
        self.vectors = check_vectors(vectors)
        if self.vectors.shape[0] == 0:
            raise ValueError("cannot index an empty set of vectors (P = 0)")
        self.chunk = check_count(chunk, "chunk")

    def __len__(self) -> int:
        return self.vectors.shape[0]

    @property
    def dim(self) -> int:
        return self.vectors.shape[1]

    def _queries(self, queries: torch.Tensor) -> torch.Tensor:
        return check_vectors(queries, "queries", self.dim).to(self.vectors)

    def search(self, queries: torch.Tensor, k: int,
               mask: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """The k entries with the largest inner product with each query.

        Args:
            queries: ``(B, D)``.
            k: neighbours per query.
            mask: optional bool ``(P,)``, True for the entries allowed.

        Returns:
            scores ``(B, k)`` and indices ``(B, k)`` (long), best first, equal scores by
            lower index; padded with -inf / -1 where fewer than k entries are allowed.
        """
        q = self._queries(queries)
        k = check_count(k)
        mask = _check_mask(mask, len(self), self.vectors.device)
        n_q, p = q.shape[0], len(self)
        scores = torch.full((n_q, k), -math.inf, dtype=q.dtype, device=q.device)
        index = torch.full((n_q, k), -1, dtype=torch.long, device=q.device)
        rows = min(self.chunk, p)
        q_step = max(1, _BLOCK_ELEMS // rows)
        for qs in range(0, n_q, q_step):
            qq = q[qs:qs + q_step]
            vals, idx = [], []
            for ps in range(0, p, rows):
                s = qq @ self.vectors[ps:ps + rows].T  # (b, rows)
                if mask is not None:
                    s = s.masked_fill(~mask[ps:ps + rows], -math.inf)
                v, i = _topk_by_index(s, k)
                vals.append(v)
                idx.append(i + ps)
            v, i = torch.cat(vals, 1), torch.cat(idx, 1)
            if len(vals) > 1:  # blocks in index order, each sorted: a stable sort keeps ties by index
                o = torch.sort(v, dim=1, descending=True, stable=True).indices[:, :k]
                v, i = v.gather(1, o), i.gather(1, o)
            kk = v.shape[1]
            scores[qs:qs + q_step, :kk] = v
            index[qs:qs + q_step, :kk] = i.masked_fill(v == -math.inf, -1)
        return scores, index

    def scores_for(self, queries: torch.Tensor, indices: torch.Tensor) -> torch.Tensor:
        """Exact inner products of queries ``(B, D)`` with entries ``indices`` ``(B, C)``.

        Returns:
            ``(B, C)``; -inf where an index is -1.
        """
        q = self._queries(queries)
        idx = _check_indices(indices, q.shape[0], len(self), self.vectors.device)
        return _gather_scores(self.vectors, q, idx)
