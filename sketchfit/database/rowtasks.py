"""The build's array stages as tasks: LSH hashing and the first stage's projection, a block of rows at a time.

After the entries are described, two stages read every descriptor again: each part's LSH
keys (a ``(rows, D) @ (D, L k)`` product per block) and each part's first-stage
coefficients (``(rows - m) @ B``). Both run here as tasks of a
:data:`~sketchfit.database.build.TaskMap`, one per part and block of :data:`BLOCK_ROWS`
rows, each on one torch thread, so their bytes do not depend on where they ran (threads
here, or a Dask cluster's workers). The client keeps what only it can do: the hash
functions are drawn from their seeds and the principal directions fitted on a sample (both
small), and each part's keys are sorted into its bucket tables.

How a task gets its rows (:func:`block_sources`):

* tasks on threads in this process (:func:`~sketchfit.database.build.local_map`) read a view
  of the rows: nothing is copied;
* tasks elsewhere (a Dask worker) open the descriptors' file themselves when they lie in
  one (:class:`RowFile`: the build's scratch file, or a database file's stored array), a
  read-only memory map of just their block, so only a few numbers travel with the task;
  every worker must then see that file at the same path (as the sources', a shared
  folder). Descriptors held in memory travel with the task, a block at a time.

Glossary: P entries, D descriptor length, L tables, k functions per table, d components.
"""

from __future__ import annotations

import mmap
import os
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import torch

from ..core import skeleton as sk
from .lsh import CHUNK_ROWS, HashFamily, RangeLSHIndex

#: rows per task (the LSH index's own chunk: the same products as hashing in one go)
BLOCK_ROWS = CHUNK_ROWS


@dataclass(frozen=True)
class RowFile:
    """Part-major descriptors ``(8, P, D)`` float16 (C order) stored at ``offset`` in file ``path``."""

    path: str
    offset: int
    shape: tuple[int, int, int]

    @classmethod
    def of(cls, a) -> RowFile | None:
        """Where the memory-mapped part-major array ``a`` lies in its file (None when ``a`` is
        not one whole memory-mapped array)."""
        if (isinstance(a, np.memmap) and a.filename and a.flags.c_contiguous and a.ndim == 3
                and a.dtype == np.float16 and isinstance(a.base, mmap.mmap)):
            return cls(str(a.filename), int(a.offset), tuple(int(n) for n in a.shape))
        return None

    def at(self, part: int, row: int | np.ndarray) -> int | np.ndarray:
        """The file offset of row ``row`` of part ``part`` (rows as an int64 array: their offsets)."""
        _, p, d = self.shape
        return self.offset + (part * p + row) * d * 2

    def block(self, part: int, start: int, stop: int) -> np.ndarray:
        """Rows ``[start, stop)`` of part ``part``, ``(n, D)``, a read-only memory map."""
        return np.memmap(self.path, dtype=np.float16, mode="r", shape=(stop - start, self.shape[2]),
                         offset=self.at(part, start))


class RowReader:
    """Scattered rows of a :class:`RowFile`, read with ``pread`` from a descriptor opened once
    (the file as it was opened, even if it is replaced on disk): a session's re-scoring reads a
    few thousand rows a stroke, and reading them leaves no mapped pages behind (page faults
    and their release cost more than the copies, measured at a million entries)."""

    def __init__(self, file: RowFile):
        self.file = file
        self.fd = os.open(file.path, os.O_RDONLY)
        weakref.finalize(self, os.close, self.fd)

    def rows(self, part: int, rows: torch.Tensor, out: torch.Tensor) -> torch.Tensor:
        """Rows ``rows`` (ascending) of part ``part`` into ``out[:n]`` ``(n, D)`` float16 (returned)."""
        row_bytes = self.file.shape[2] * 2
        n = int(rows.numel())
        if n == 0:
            return out[:0]
        dest = memoryview(out[:n].numpy().view(np.uint8).reshape(-1))
        r = rows.numpy()
        # runs of consecutive rows are one read each; offsets and lengths worked out at once
        starts = np.flatnonzero(np.r_[True, np.diff(r) != 1])
        lengths = np.diff(starts, append=n) * row_bytes
        offsets = self.file.at(part, r[starts].astype(np.int64))
        pread, fd, at = os.preadv, self.fd, 0
        for off, length in zip(offsets.tolist(), lengths.tolist()):
            if pread(fd, [dest[at:at + length]], off) != length:
                raise OSError(f"{self.file.path}: rows cut short")
            at += length
        return out[:n]


@dataclass(frozen=True)
class RowBlock:
    """A task's rows in a :class:`RowFile`: part ``part``, rows ``[start, stop)``."""

    file: RowFile
    part: int
    start: int
    stop: int

    def read(self) -> np.ndarray:
        return self.file.block(self.part, self.start, self.stop)


def _float_rows(src) -> torch.Tensor:
    """A task's rows (an array, or a :class:`RowBlock`) as float32 ``(n, D)``."""
    a = src.read() if isinstance(src, RowBlock) else src
    return torch.from_numpy(np.ascontiguousarray(a)).float()


def block_sources(descriptors: torch.Tensor, part: int, map_tasks, row_file: RowFile | None,
                  block: int | None = None) -> list[tuple[int, int, object]]:
    """``(start, stop, source)`` of each block of part ``part``'s rows (see the module docstring).

    Args:
        descriptors: ``(P, 8, D)`` float16; map_tasks: the TaskMap (its ``in_process``
            attribute: its tasks share this process's memory); row_file: where the
            descriptors lie in a file, or None; block: rows per task (default :data:`BLOCK_ROWS`).
    """
    p = int(descriptors.shape[0])
    block = block or BLOCK_ROWS
    local = getattr(map_tasks, "in_process", False)
    out = []
    for s in range(0, p, block):
        e = min(s + block, p)
        if local or row_file is None:
            src = descriptors[s:e, part].numpy()
        else:
            src = RowBlock(row_file, part, s, e)
        out.append((s, e, src))
    return out


@lru_cache(maxsize=16)
def _family(dim: int, k: int, L: int, U: float, seed: int) -> HashFamily:
    return HashFamily.draw(dim, k, L, U, seed, torch.float32)


def hash_task(src, k: int, L: int, U: float, seed: int) -> np.ndarray:
    """One block's LSH keys (a build task): ``(n, L)`` int64, as :meth:`RangeLSHIndex.packed_keys`."""
    x = _float_rows(src)
    family = _family(int(x.shape[1]), k, L, U, seed)
    return RangeLSHIndex.truncate(family.keys(x)).numpy()


def project_task(src, mean: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """One block's first-stage coefficients (a build task): ``(rows - mean) @ basis``, ``(n, d)`` float16."""
    x = _float_rows(src)
    return ((x - torch.from_numpy(mean)) @ torch.from_numpy(basis)).half().numpy()


def hash_parts(descriptors: torch.Tensor, part_params: list[tuple[int, int, float, int]], map_tasks,
               row_file: RowFile | None = None, progress: Callable | None = None) -> tuple[RangeLSHIndex, ...]:
    """One :class:`~sketchfit.database.lsh.RangeLSHIndex` per part of ``descriptors`` ``(P, 8, D)``,
    its keys computed by tasks.

    Args:
        part_params: ``(k, L, U, seed)`` of each of the 7 parts.
    """
    p, _, dim = descriptors.shape
    out = []
    for part, (k, L, U, seed) in enumerate(part_params):
        blocks = block_sources(descriptors, part, map_tasks, row_file)
        keys = torch.empty(p, L, dtype=torch.long)
        stage = f"hashing {sk.PART_NAMES[part]}"
        for i, got in map_tasks(hash_task, [(src, k, L, U, seed) for _, _, src in blocks], stage, progress):
            keys[blocks[i][0]:blocks[i][1]] = torch.from_numpy(got)
        out.append(RangeLSHIndex.of_keys(_family(int(dim), k, L, U, seed), keys))
    return tuple(out)


def project_parts(descriptors: torch.Tensor, means: list[torch.Tensor], bases: list[torch.Tensor], map_tasks,
                  row_file: RowFile | None = None, progress: Callable | None = None) -> torch.Tensor:
    """The first stage's rows ``(K, P, d + 1)`` float16 (coefficients and a constant 1) of
    ``descriptors`` ``(P, 8, D)`` on each part's ``means[k] (D,)`` and ``bases[k] (D, d)``,
    computed by tasks."""
    p = int(descriptors.shape[0])
    d = int(bases[0].shape[1])
    rows = torch.empty(len(bases), p, d + 1, dtype=torch.float16)
    rows[:, :, d] = 1.0
    for part, (m, b) in enumerate(zip(means, bases)):
        blocks = block_sources(descriptors, part, map_tasks, row_file)
        m32, b32 = m.float().numpy(), b.float().contiguous().numpy()
        stage = f"compacting {sk.PART_NAMES[part]}"
        for i, got in map_tasks(project_task, [(src, m32, b32) for _, _, src in blocks], stage, progress):
            rows[part, blocks[i][0]:blocks[i][1], :d] = torch.from_numpy(got)
    return rows
