"""The first stage of a large database: each part's descriptors on their principal components.

A million entries make 8.6 GB of float16 part descriptors: more than a stroke can read in
milliseconds, and more than a process should hold. The first stage keeps, per part k, the
mean ``m_k (D,)`` and the top ``d`` principal directions ``B_k (D, d)`` of its normalised
descriptors, and each entry's coefficients ``c = (x - m_k) B_k``, float16, with a constant 1
appended: ``(P, d + 1)`` per part, about 4x smaller than the descriptors at the default d = 128. The dot
product the retrieval kernel needs is then approximated by one of the same length:

    x . q  ~  c . (B_k^T q) + 1 * (m_k . q)

so the kernel (:mod:`sketchfit.retrieval.kernel`) scores first-stage rows unchanged, with
the query of :meth:`FirstStage.query`. The session ranks with these and re-scores its best
entries exactly from the full descriptors (:class:`sketchfit.retrieval.prune.Rescorer`).

The directions are fitted on an evenly spaced sample of the part's rows (float64
covariance, eigenvectors with a fixed sign): the same database gives the same stage.

Glossary: P entries, K parts (7), D descriptor length, d components.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np
import torch

from ..core import skeleton as sk
from .config import FirstStageConfig

FORMAT_VERSION = 1


@dataclass(frozen=True, eq=False)
class FirstStage:
    """Compact part descriptors (see the module docstring).

    Attributes:
        mean: ``(K, D)`` float32, each part's mean descriptor.
        basis: ``(K, D, d)`` float32, each part's principal directions (orthonormal columns).
        rows: ``(P, K, d + 1)`` float16, a view of part-major storage ``(K, P, d + 1)``:
            each entry's coefficients and a constant 1.
        explained: ``(K,)`` the share of each part's variance the directions keep (sample).
    """

    mean: torch.Tensor
    basis: torch.Tensor
    rows: torch.Tensor
    explained: torch.Tensor
    _prefixes: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, init=False, repr=False, compare=False)

    @property
    def dims(self) -> int:
        return int(self.basis.shape[-1])

    def __len__(self) -> int:
        return int(self.rows.shape[0])

    def query(self, part: int, desc: torch.Tensor) -> torch.Tensor:
        """A stroke's descriptors ``(n, D)`` as first-stage queries of part ``part``, ``(n, d + 1)`` float32."""
        d = desc.float()
        return torch.cat([d @ self.basis[part], (d @ self.mean[part])[:, None]], dim=1)

    def prefix(self, part: int, m: int) -> torch.Tensor:
        """Part ``part``'s rows cut to their first ``m`` coefficients (the top ``m`` principal
        directions: a coarser first stage) and the constant 1, ``(P, m + 1)`` float16,
        contiguous: made on first use (a pass over the part's rows) and kept."""
        m = min(m, self.dims)
        with self._lock:
            if (part, m) not in self._prefixes:
                rows = self.rows[:, part]
                out = torch.empty(len(self), m + 1, dtype=torch.float16)
                out[:, :m] = rows[:, :m]
                out[:, m] = rows[:, -1]
                self._prefixes[part, m] = out
            return self._prefixes[part, m]

    def prefix_query(self, part: int, desc: torch.Tensor, m: int) -> torch.Tensor:
        """A stroke's descriptors ``(n, D)`` as queries of :meth:`prefix` rows, ``(n, m + 1)`` float32."""
        q = self.query(part, desc)
        return torch.cat([q[:, :min(m, self.dims)], q[:, -1:]], dim=1)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """``format_version``, ``mean (K, D)``, ``basis (K, D, d)``, ``rows (K, P, d + 1)``, ``explained (K,)``."""
        rows = self.rows.permute(1, 0, 2)
        return {"format_version": np.array([FORMAT_VERSION], dtype=np.int64), "mean": self.mean.numpy(),
                "basis": self.basis.numpy(), "explained": self.explained.numpy(),
                "rows": (rows if rows.is_contiguous() else rows.contiguous()).numpy()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], size: int, dim: int, deep: bool = True) -> FirstStage:
        """The stage stored by :meth:`to_arrays`, checked against a database of ``size``
        entries and descriptor length ``dim`` (without ``deep``, the rows' values are not
        read: a file's open leaves them to its CRCs and :func:`~sketchfit.database.store.verify_database`).

        Raises:
            ValueError: another format version, missing arrays, wrong shapes or dtypes, no
                directions, values that are not finite, a basis whose columns are not
                orthonormal, shares outside 0..1.
        """
        for name in ("format_version", "mean", "basis", "rows", "explained"):
            if name not in arrays:
                raise ValueError(f"the first stage lacks {name!r}")
        version = int(np.asarray(arrays["format_version"]).reshape(-1)[0])
        if version != FORMAT_VERSION:
            raise ValueError(f"first-stage format version {version}, this code reads {FORMAT_VERSION}")
        t = {k: torch.from_numpy(np.asarray(arrays[k])) for k in ("mean", "basis", "rows", "explained")}
        k = sk.NUM_PARTS
        d = int(t["basis"].shape[-1]) if t["basis"].dim() == 3 else -1
        if d == 0:
            raise ValueError("the first stage has no directions (a basis of zero columns)")
        for name, shape, dtype in (("mean", (k, dim), torch.float32), ("basis", (k, dim, d), torch.float32),
                                   ("rows", (k, size, d + 1), torch.float16), ("explained", (k,), torch.float32)):
            if tuple(t[name].shape) != shape or t[name].dtype != dtype:
                raise ValueError(f"first-stage array {name!r} is {t[name].dtype} {tuple(t[name].shape)}, "
                                 f"expected {dtype} {shape}")
        for name in ("mean", "basis", "explained", "rows")[:4 if deep else 3]:  # a CRC vouches for bytes, not values
            if not bool(torch.isfinite(t[name]).all()):
                raise ValueError(f"first-stage array {name!r} holds NaN or infinite values")
        gram = t["basis"].double().transpose(1, 2) @ t["basis"].double()
        if float((gram - torch.eye(d, dtype=torch.float64)).abs().max()) > 1e-3:
            raise ValueError("the first stage's basis is not orthonormal")
        if bool(((t["explained"] < 0) | (t["explained"] > 1 + 1e-6)).any()):
            raise ValueError("the first stage's explained shares lie outside 0..1")
        return cls(t["mean"], t["basis"], t["rows"].permute(1, 0, 2), t["explained"])


def _sample_rows(size: int, sample: int) -> torch.Tensor:
    """At most ``sample`` evenly spaced rows of ``size`` (all of them when fewer)."""
    if size <= sample:
        return torch.arange(size)
    return torch.linspace(0, size - 1, sample, dtype=torch.float64).round().long().unique()


def principal_directions(x: torch.Tensor, dims: int) -> tuple[torch.Tensor, torch.Tensor, float]:
    """Mean ``(D,)``, the top ``dims`` principal directions ``(D, dims)`` of rows ``x`` ``(n, D)``
    (float64; each direction's largest component positive), and the share of variance they keep."""
    x = x.double()
    mean = x.mean(0)
    xc = x - mean
    cov = xc.T @ xc / max(1, x.shape[0] - 1)
    vals, vecs = torch.linalg.eigh(cov)  # ascending
    vals, vecs = vals.flip(0), vecs.flip(1)
    top = vecs[:, :dims]
    sign = torch.sign(top.gather(0, top.abs().argmax(0, keepdim=True)))
    top = top * torch.where(sign == 0, torch.ones_like(sign), sign)
    total = float(vals.clamp_min(0).sum())
    return mean, top, float(vals[:dims].clamp_min(0).sum()) / total if total > 0 else 1.0


def build_first_stage(descriptors: torch.Tensor, cfg: FirstStageConfig,
                      progress: Callable[[str, int, int], None] | None = None, map_tasks=None,
                      row_file=None) -> FirstStage:
    """The first stage of descriptors ``(P, 8, D)`` float16 (parts 0..6; rows as stored): the
    directions fitted here on a sample, the rows projected by tasks of ``map_tasks`` (default
    threads here; ``row_file``: where the descriptors lie in a file, for tasks elsewhere:
    :mod:`sketchfit.database.rowtasks`)."""
    from .tasks import local_map
    from .rowtasks import project_parts

    p, _, dim = descriptors.shape
    dims = min(cfg.dims, dim)
    means, bases, explained = [], [], []
    sample = _sample_rows(p, cfg.sample)
    for part in range(sk.NUM_PARTS):
        if progress:
            progress("fitting the first stage", part, sk.NUM_PARTS)
        mean, basis, share = principal_directions(descriptors[sample, part], dims)
        means.append(mean.float())
        bases.append(basis.float())
        explained.append(share)
    rows = project_parts(descriptors, means, bases, map_tasks or local_map(), row_file, progress)
    return FirstStage(torch.stack(means), torch.stack(bases), rows.permute(1, 0, 2),
                      torch.tensor(explained, dtype=torch.float32))
