"""p-stable LSH (Datar et al. 2004) for the retrieval session: the hash family, once, and the
row-range index the product uses.

Each hash function is ``h(p) = floor((g . p + u) / U)`` with g standard Gaussian ``(D,)``
and u uniform in ``[0, U)``; a table concatenates k functions and an index holds L
tables (:class:`HashFamily`). A bucket is the tuple of a table's k integer codes, hashed
into one int64 key by two independent linear hashes modulo the prime ``p = 2^31 - 1``
(``key = h1 * 2^31 + h2``): two different tuples share a key with probability
``1 / p^2 ~ 2e-19``, and a shared key only adds candidates (which are scored exactly),
never drops one.

Every hash function has its own generator seeded from ``(seed, table, function)``
(:func:`draw_functions`), so a family ``(k, L, seed)`` is the first k functions of the
first L tables of any larger one with the same seed; the tuner of
:mod:`sketchfit.lab.lsh` relies on this.

For unit vectors in hundreds of dimensions ``g . p ~ N(0, 1)``: the paper's U = 4 (tuned
for its unnormalised descriptors) puts nearly every entry into one of two buckets per
function; the database's default is U = 2 with k = 14, L = 16
(:class:`sketchfit.database.config.LSHConfig`).

Descriptors are normalised (:func:`sketchfit.descriptor.arp.normalize`: centred, unit
length), so the inner product is their correlation ``dist2``.

Glossary: P database entries, D descriptor length, B queries, L tables, k functions per table.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

CHUNK_ROWS = 65536  # database rows hashed at a time
PRIME = (1 << 31) - 1  # the hashes' modulus
MASK64 = (1 << 64) - 1
FORMAT_VERSION = 1


def check_vectors(x: torch.Tensor, name: str = "vectors", dim: int | None = None) -> torch.Tensor:
    """A finite ``(N, D)`` floating tensor (float32 unless float64), contiguous."""
    x = torch.as_tensor(x)
    if x.dim() != 2:
        raise ValueError(f"{name} must be (N, D), got shape {tuple(x.shape)}")
    if dim is not None and x.shape[1] != dim:
        raise ValueError(f"{name} have D = {x.shape[1]}, the index has D = {dim}")
    if x.shape[1] == 0:
        raise ValueError(f"{name} have D = 0")
    if x.dtype not in (torch.float32, torch.float64):
        x = x.to(torch.float32)
    if not torch.isfinite(x).all():
        raise ValueError(f"{name} hold NaN or infinite values")
    return x.contiguous()


def check_count(k: int, name: str = "k") -> int:
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {k!r}")
    return int(k)


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & MASK64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & MASK64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & MASK64
    return x ^ (x >> 31)


def draw_functions(dim: int, k: int, L: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The hash functions of L tables of k: each its own generator, seeded from (seed, table, function).

    Returns:
        projections g ``(L, k, D)`` float64 standard Gaussian, offsets in units of U
        ``(L, k)`` float64 uniform in ``[0, 1)``, and hash coefficients ``(L, k, 2)``
        int64 uniform in ``[0, 2^31 - 1)``. The draws of function ``(l, j)`` do not depend
        on k or L.
    """
    g = torch.empty(L, k, dim, dtype=torch.float64)
    r = torch.empty(L, k, dtype=torch.float64)
    a = torch.empty(L, k, 2, dtype=torch.long)
    gen = torch.Generator()
    base = _splitmix64(int(seed) & MASK64)
    for t in range(L):
        table_seed = _splitmix64(base ^ t)
        for j in range(k):
            gen.manual_seed(_splitmix64(table_seed ^ j))
            g[t, j] = torch.randn(dim, generator=gen, dtype=torch.float64)
            r[t, j] = torch.rand((), generator=gen, dtype=torch.float64)
            a[t, j] = torch.randint(0, PRIME, (2,), generator=gen)
    return g, r, a


def project_codes(proj: torch.Tensor, offsets: torch.Tensor, width: float,
             shape: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """Codes ``floor((g . x + u) / U)`` (long) and their fractional parts, ``(N, L, k)``.

    Args:
        proj: ``(N, L k)``, the projections ``x @ g``; offsets: ``(L k,)``, u.
    """
    t = ((proj + offsets) / width).reshape(proj.shape[0], *shape)
    f = torch.floor(t)
    return f.long(), t - f


def hash_pairs(codes: torch.Tensor, coeffs: torch.Tensor) -> torch.Tensor:
    """Two linear hashes mod p of each table's code tuple: ``(N, L, k)``, ``(L, k, 2)`` -> ``(N, L, 2)``."""
    c = torch.remainder(codes, PRIME)[..., None]  # < 2^31, so c * a < 2^62
    return torch.remainder(torch.remainder(c * coeffs, PRIME).sum(-2), PRIME)


def bucket_keys(h: torch.Tensor) -> torch.Tensor:
    """``(..., 2)`` hash pair -> int64 key ``h1 * 2^31 + h2``."""
    return h[..., 0] * (1 << 31) + h[..., 1]


def expand_ranges(lo: torch.Tensor, cnt: torch.Tensor, total: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Flat ranges ``[lo_i, lo_i + cnt_i)`` -> (range index, position) of each of their ``total`` items."""
    seg = torch.repeat_interleave(torch.arange(cnt.numel(), device=cnt.device), cnt)
    start = torch.cumsum(cnt, 0) - cnt
    return seg, lo[seg] + torch.arange(total, device=cnt.device) - start[seg]


def array_reader(arrays: Mapping[str, np.ndarray | torch.Tensor]):
    """``get(name) -> tensor`` over stored LSH arrays, after checking their format version."""
    def get(name: str) -> torch.Tensor:
        if name not in arrays:
            raise ValueError(f"LSH arrays lack {name!r}")
        a = arrays[name]
        return a if torch.is_tensor(a) else torch.as_tensor(np.asarray(a))

    version = int(get("format_version").reshape(-1)[0])
    if version != FORMAT_VERSION:
        raise ValueError(f"LSH arrays have format version {version}, this code reads {FORMAT_VERSION}")
    return get


def check_params(k: int, L: int, U: float, probes: int) -> tuple[int, int, float, int]:
    k, L = check_count(k), check_count(L, "L")
    if k > 64:
        raise ValueError(f"k must be at most 64 functions per table, got {k}")
    U = float(U)
    if not (math.isfinite(U) and U > 0):
        raise ValueError(f"bucket width U must be positive and finite, got {U}")
    if isinstance(probes, bool) or not isinstance(probes, (int, np.integer)) or not 0 <= probes <= 2 * k:
        raise ValueError(f"probes must be an integer in [0, 2k] = [0, {2 * k}], got {probes!r}")
    return k, L, U, int(probes)



# ----------------------------------------------------------------------------- the hash family


@dataclass(frozen=True, eq=False)
class HashFamily:
    """L tables of k p-stable hash functions (see the module docstring).

    Attributes:
        projections: ``(L, k, D)`` the Gaussian directions g.
        offsets: ``(L, k)`` the offsets u, in ``[0, U)``.
        coeffs: ``(L, k, 2)`` int64, the two linear hashes of a table's code tuple.
        U: the bucket width.
        seed: the seed the functions were drawn from (64 bits).
    """

    projections: torch.Tensor
    offsets: torch.Tensor
    coeffs: torch.Tensor
    U: float
    seed: int

    def __post_init__(self) -> None:
        n_t, k, _ = self.projections.shape
        object.__setattr__(self, "_proj_mat", self.projections.reshape(n_t * k, -1).T.contiguous())  # (D, L k)
        object.__setattr__(self, "_off_flat", self.offsets.reshape(n_t * k))

    @classmethod
    def draw(cls, dim: int, k: int, L: int, U: float, seed: int = 0, dtype: torch.dtype = torch.float32,
             device: torch.device | str | None = None) -> HashFamily:
        """The family of :func:`draw_functions`, in ``dtype`` on ``device``."""
        k, L, U, _ = check_params(k, L, U, 0)
        g, r, a = draw_functions(dim, k, L, seed)
        return cls(g.to(device, dtype), (U * r).to(device, dtype), a.to(device), U, int(seed) & MASK64)

    @property
    def k(self) -> int:
        return int(self.projections.shape[1])

    @property
    def L(self) -> int:
        return int(self.projections.shape[0])

    @property
    def dim(self) -> int:
        return int(self.projections.shape[-1])

    def codes(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Codes and their fractional parts of vectors ``(B, D)``: ``(B, L, k)`` each."""
        return project_codes(x @ self._proj_mat, self._off_flat, self.U, (self.L, self.k))

    def keys(self, x: torch.Tensor) -> torch.Tensor:
        """Bucket keys of vectors ``(B, D)``, ``(B, L)`` int64."""
        return bucket_keys(hash_pairs(self.codes(x)[0], self.coeffs))

    def to_arrays(self) -> dict[str, np.ndarray]:
        """``format_version, k, L, U, seed`` (one element each), ``projections (L, k, D)``,
        ``offsets (L, k)``, ``hash_coeffs (L, k, 2)``."""
        def arr(t: torch.Tensor) -> np.ndarray:
            return np.ascontiguousarray(t.detach().cpu().numpy())

        return {
            "format_version": np.array([FORMAT_VERSION], dtype=np.int64),
            "k": np.array([self.k], dtype=np.int64), "L": np.array([self.L], dtype=np.int64),
            "U": np.array([self.U], dtype=np.float64), "seed": np.array([self.seed], dtype=np.uint64),
            "projections": arr(self.projections), "offsets": arr(self.offsets), "hash_coeffs": arr(self.coeffs),
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray | torch.Tensor],
                    device: torch.device | str | None = None) -> HashFamily:
        """The family stored by :meth:`to_arrays` (checked: version, parameters, shapes, dtypes)."""
        get = array_reader(arrays)
        k, n_t, U = int(get("k").reshape(-1)[0]), int(get("L").reshape(-1)[0]), float(get("U").reshape(-1)[0])
        seed = int(np.asarray(get("seed")).reshape(-1)[0])
        k, n_t, U, _ = check_params(k, n_t, U, 0)
        proj, off, coeffs = get("projections"), get("offsets"), get("hash_coeffs")
        d = int(proj.shape[-1]) if proj.dim() else 0
        for name, t, shape in (("projections", proj, (n_t, k, d)), ("offsets", off, (n_t, k)),
                               ("hash_coeffs", coeffs, (n_t, k, 2))):
            if tuple(t.shape) != shape:
                raise ValueError(f"LSH array {name!r} has shape {tuple(t.shape)}, expected {shape}")
        if not proj.is_floating_point() or off.dtype != proj.dtype:
            raise ValueError(f"LSH projections and offsets must share a float dtype, got {proj.dtype} and {off.dtype}")
        return cls(proj.to(device), off.to(device), coeffs.long().to(device), U, seed)


# ----------------------------------------------------------------------------- row-range buckets

_ROW_BITS = 24  # rows per RangeLSHIndex: < 2^24
_KEY_BITS = 63 - _ROW_BITS


class RangeLSHIndex:
    """p-stable LSH whose buckets can be asked for the entries of one row range.

    The retrieval session compares each database entry at its own implied scale, so one
    stroke is described at several radii and query g stands for the entries of one
    contiguous run of rows only (the database keeps its rows sorted by projected trunk
    length). Each table therefore sorts its entries by ``(bucket key, row)``, packed into
    one int64 (the key's low 39 bits above the row's 24): the entries of a bucket that
    lie in rows ``[a, b)`` are one ``searchsorted`` range. Truncating the key to 39 bits
    merges buckets with probability ~2e-12 per pair: extra candidates, never lost ones.

    The index holds keys only (the caller scores candidates from rows it keeps).

    Args:
        vectors: ``(P, D)`` normalised descriptors, ``P < 2^24``.
        k, L, U, seed: the :class:`HashFamily`.

    Attributes:
        family: the hash functions.
        packed: ``(L, P)`` int64, each table's ``key << 24 | row``, ascending.
    """

    def __init__(self, vectors: torch.Tensor, k: int = 12, L: int = 16, U: float = 2.0, seed: int = 0,
                 *, chunk: int = CHUNK_ROWS):
        vectors = check_vectors(vectors)
        family = HashFamily.draw(vectors.shape[1], k, L, U, seed, vectors.dtype)
        keys = [self.truncate(family.keys(vectors[s:s + chunk])) for s in range(0, vectors.shape[0], chunk)]
        self._fill(family, torch.cat(keys) if keys else torch.empty(0, family.L, dtype=torch.long))

    @classmethod
    def of_keys(cls, family: HashFamily, keys: torch.Tensor) -> RangeLSHIndex:
        """The index of rows whose keys ``(P, L)`` int64 (:meth:`truncate`-d) were computed
        elsewhere (the build's tasks: :mod:`sketchfit.database.rowtasks`)."""
        self = cls.__new__(cls)
        self._fill(family, keys)
        return self

    def _fill(self, family: HashFamily, keys: torch.Tensor) -> None:
        p = int(keys.shape[0])
        if not 0 < p < (1 << _ROW_BITS):
            raise ValueError(f"a RangeLSHIndex holds 1 to {(1 << _ROW_BITS) - 1} rows, got {p}")
        if tuple(keys.shape) != (p, family.L) or keys.dtype != torch.long:
            raise ValueError(f"keys must be int64 ({p}, {family.L}), got {keys.dtype} {tuple(keys.shape)}")
        self.family, self.size = family, p
        rows = torch.arange(p, dtype=torch.long)
        self.packed = torch.sort(((keys << _ROW_BITS) | rows[:, None]).T.contiguous(), dim=1).values

    @staticmethod
    def truncate(keys: torch.Tensor) -> torch.Tensor:
        """Bucket keys cut to the low bits this index packs above the row."""
        return keys & ((1 << _KEY_BITS) - 1)

    def __len__(self) -> int:
        return self.size

    @property
    def dim(self) -> int:
        return self.family.dim

    def packed_keys(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, D)`` -> ``(B, L)`` bucket keys truncated to the low 39 bits this index packs."""
        return self.truncate(self.family.keys(x))

    def bucket_rows(self, keys: torch.Tensor, lo, hi) -> torch.Tensor:
        """The rows of ``(L, B)`` packed keys' buckets that lie in rows ``[lo[b], hi[b])``:
        their union, ascending, unique."""
        n_q = keys.shape[1]
        lo = torch.as_tensor(lo, dtype=torch.long).reshape(-1).clamp(0, self.size)
        hi = torch.as_tensor(hi, dtype=torch.long).reshape(-1).clamp(0, self.size)
        base = (keys << _ROW_BITS).contiguous()  # (L, B)
        start = torch.searchsorted(self.packed, (base + lo).contiguous(), side="left")
        stop = torch.searchsorted(self.packed, (base + hi).contiguous(), side="left")
        cnt = (stop - start).clamp_min(0).reshape(-1)
        total = int(cnt.sum())
        if total == 0:
            return torch.empty(0, dtype=torch.long)
        seg, pos = expand_ranges(start.reshape(-1), cnt, total)
        flat = (seg // n_q) * self.size + pos  # table row of each hit
        rows = self.packed.reshape(-1)[flat] & ((1 << _ROW_BITS) - 1)
        hit = torch.zeros(self.size, dtype=torch.bool)
        hit[rows] = True
        return hit.nonzero().squeeze(1)

    def candidates(self, queries: torch.Tensor, lo, hi) -> torch.Tensor:
        """The rows sharing a bucket with query b in any table, among rows ``[lo[b], hi[b])``.

        Args:
            queries: ``(B, D)``; lo, hi: ``(B,)`` row bounds (ints or tensors).

        Returns:
            the union over queries, ascending, unique.
        """
        q = check_vectors(queries, "queries", self.dim).to(self.family.projections)
        lo = torch.as_tensor(lo, dtype=torch.long).reshape(-1)
        hi = torch.as_tensor(hi, dtype=torch.long).reshape(-1)
        if lo.shape != (q.shape[0],) or hi.shape != lo.shape:
            raise ValueError(f"lo and hi must be ({q.shape[0]},), got {tuple(lo.shape)} and {tuple(hi.shape)}")
        return self.bucket_rows(self.packed_keys(q).T, lo, hi)

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Plain numpy arrays: the family's (:meth:`HashFamily.to_arrays`), ``size`` (one
        element) and ``packed (L, P)``."""
        return {**self.family.to_arrays(), "size": np.array([self.size], dtype=np.int64),
                "packed": self.packed.numpy()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], deep: bool = True) -> RangeLSHIndex:
        """Restore an index written by :meth:`to_arrays` (checked: shapes and dtypes; with
        ``deep``, also the tables' order and row range: :meth:`check_tables`)."""
        get = array_reader(arrays)
        family = HashFamily.from_arrays(arrays)
        size, packed = int(get("size").reshape(-1)[0]), get("packed")
        if tuple(packed.shape) != (family.L, size):
            raise ValueError(f"LSH array 'packed' has shape {tuple(packed.shape)}, expected {(family.L, size)}")
        if packed.dtype != torch.int64:
            raise ValueError(f"LSH array 'packed' must be int64, got {packed.dtype}")
        self = cls.__new__(cls)
        self.family, self.size, self.packed = family, size, packed
        if deep:
            self.check_tables()
        return self

    def check_tables(self) -> None:
        """The value checks of the bucket tables (a pass over all of them: a file's are checked
        by its CRCs on open and by these on demand, :func:`sketchfit.database.store.verify_database`).

        Raises:
            ValueError: a table not strictly ascending, or a row outside the index.
        """
        packed, size = self.packed, self.size
        if size > 1 and bool((packed[:, 1:] <= packed[:, :-1]).any()):
            raise ValueError("LSH array 'packed' is not strictly ascending")
        rows = packed & ((1 << _ROW_BITS) - 1)
        if size and (int(rows.max()) >= size):
            raise ValueError(f"LSH array 'packed' holds rows outside [0, {size})")
