"""A graph index as the candidate generator of a crowded part (faiss HNSW over its first stage).

Random projections are the wrong candidate generator for a part whose descriptors crowd
together: at a million entries the trunk's LSH buckets let in a fifth of the database (up to
45 %), and expanding and scoring them is most of a stroke's time. For such a part the
database keeps a :class:`GraphIndex` instead: an HNSW graph (``faiss.IndexHNSWFlat``, inner
product) over the part's first-stage coefficients ``c`` (:mod:`sketchfit.database.compact`),
whose inner product with ``B^T q`` ranks entries as the first stage does (``x . q ~ c . B^T q
+ m . q``, the last term the same for every entry).

The session asks, as it asks an LSH index, for the candidates of each grid radius among the
rows whose nearer radius it is (a run of rows: entries are sorted by scale). The graph is
searched with a range filter (``SearchParametersHNSW`` with ``IDSelectorRange``); a run of
few rows is scanned exactly instead, which is faster there and exact. Each radius gives its
``k`` best rows.

:func:`crowded_parts` decides at build time which parts get one: those whose LSH buckets
admit more than ``max_share`` of the rows on average, measured on a sample of the entries'
own descriptors.

The index is stored in the database file (``graph{k}.index``, faiss's own serialisation: no
pickle) and read into memory on its first search, so opening a file stays fast.

Glossary: P entries, D descriptor length, d first-stage components, B queries.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import torch

from .compact import FirstStage
from .lsh import RangeLSHIndex

#: HNSW graph degree and construction breadth (faiss's defaults are 32 and 40)
HNSW_M = 32
EF_CONSTRUCTION = 80
#: runs of at most this many rows are scanned exactly
EXACT_BELOW = 16384


def _faiss():
    try:
        import faiss
    except ImportError as e:  # pragma: no cover - a dependency of the scale extra
        raise ImportError("a graph index needs faiss: pip install 'sketchfit[scale]' (faiss-cpu)") from e
    return faiss


@dataclass(eq=False)
class GraphIndex:
    """HNSW over one part's first-stage coefficients (see the module docstring).

    Attributes:
        part: the part index (0..6).
        coeffs: ``(P, d)`` float16, the part's first-stage coefficients (a view of the stage's rows).
        basis: ``(D, d)`` float32, the part's first-stage directions.
        blob: faiss's serialisation of the graph (uint8), read into an index on first use.
        k: candidates per grid radius.
        ef: the search breadth (at least ``k``).
    """

    part: int
    coeffs: torch.Tensor
    basis: torch.Tensor
    blob: np.ndarray
    k: int = 512
    ef: int = 768
    _index: object = field(default=None, init=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False)

    def __len__(self) -> int:
        return int(self.coeffs.shape[0])

    @staticmethod
    def build_blob(coeffs: torch.Tensor, threads: int | None = None) -> np.ndarray:
        """The serialised HNSW graph of ``(P, d)`` coefficients (built on ``threads`` threads)."""
        faiss = _faiss()
        if threads is not None:
            faiss.omp_set_num_threads(threads)
        x = np.ascontiguousarray(coeffs.float().numpy())
        index = faiss.IndexHNSWFlat(x.shape[1], HNSW_M, faiss.METRIC_INNER_PRODUCT)
        index.hnsw.efConstruction = EF_CONSTRUCTION
        index.add(x)
        return faiss.serialize_index(index)

    @classmethod
    def of_stage(cls, stage: FirstStage, part: int, blob: np.ndarray, k: int = 512) -> GraphIndex:
        return cls(part, stage.rows[:, part, :-1], stage.basis[part], blob, k, max(k, (3 * k) // 2))

    def index(self):
        """The faiss index, deserialised on first use."""
        with self._lock:
            if self._index is None:
                faiss = _faiss()
                self._index = faiss.deserialize_index(np.ascontiguousarray(self.blob))
                if self._index.ntotal != len(self):
                    raise ValueError(f"graph index of part {self.part} holds {self._index.ntotal} rows, "
                                     f"the database {len(self)}")
            return self._index

    def candidates(self, queries: torch.Tensor, lo, hi) -> torch.Tensor:
        """The ``k`` best rows of each query among rows ``[lo[b], hi[b])``: their union, ascending.

        Args:
            queries: ``(B, D)`` full descriptors (the session's LSH queries).
            lo, hi: ``(B,)`` row bounds.
        """
        faiss = _faiss()
        q = (queries.float() @ self.basis).contiguous()  # (B, d)
        lo = torch.as_tensor(lo, dtype=torch.long).reshape(-1).tolist()
        hi = torch.as_tensor(hi, dtype=torch.long).reshape(-1).tolist()
        found = []
        for b, (a, z) in enumerate(zip(lo, hi)):
            a, z = max(0, a), min(len(self), z)
            if z <= a:
                continue
            if z - a <= max(EXACT_BELOW, self.k):
                s = self.coeffs[a:z].float() @ q[b]
                found.append(a + torch.topk(s, min(self.k, z - a)).indices)
                continue
            params = faiss.SearchParametersHNSW(sel=faiss.IDSelectorRange(a, z), efSearch=max(self.ef, self.k))
            _, ids = self.index().search(q[b:b + 1].numpy(), self.k, params=params)
            ids = torch.from_numpy(ids[0])
            found.append(ids[ids >= 0])
        if not found:
            return torch.empty(0, dtype=torch.long)
        return torch.unique(torch.cat(found))


def admitted_share(index: RangeLSHIndex, descriptors: torch.Tensor, sample: int = 256) -> float:
    """The mean share of all rows that one query's buckets admit, over an evenly spaced sample
    of the rows' own descriptors ``(P, D)`` (each query against every row)."""
    p = int(descriptors.shape[0])
    rows = torch.linspace(0, p - 1, min(sample, p)).round().long().unique()
    shares = []
    for r in rows.tolist():
        c = index.candidates(descriptors[r:r + 1].float(), [0], [p])
        shares.append(c.numel() / p)
    return float(np.mean(shares)) if shares else 0.0


def crowded_parts(lsh: tuple[RangeLSHIndex, ...], descriptors: torch.Tensor, max_share: float,
                  sample: int = 256) -> dict[int, float]:
    """``{part: admitted share}`` of the parts whose LSH buckets admit more than ``max_share``
    of the rows (:func:`admitted_share`; ``descriptors`` ``(P, K + 1, D)``)."""
    out = {}
    for k, index in enumerate(lsh):
        share = admitted_share(index, descriptors[:, k], sample)
        if share > max_share:
            out[k] = share
    return out
