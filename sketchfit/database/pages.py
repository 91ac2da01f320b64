"""A database file's memory-mapped pages: let go as a session's reads add up, or mapped in at once.

The store maps a file's large arrays (:func:`~sketchfit.database.store.load_database`); a
session gathers scattered rows from them. Those pages count in the process's resident memory
until they are let go (a large file) and cost a page fault on first touch (a small one, whose
pages stay: the store's ``RESIDENT_BYTES``). :class:`MappedPages` does both.
"""

from __future__ import annotations

import mmap
import sys

import numpy as np

#: a session's reads of mapped pages are let go once they add up to this much (each stroke's
#: madvise over a 9 GB mapping costs milliseconds; the pages stay in the page cache)
RELEASE_BYTES = 32 << 20


#: ``madvise`` advice that maps a range's pages in at once (Linux 5.14; Python 3.11 lacks the name)
MADV_POPULATE_READ = getattr(mmap, "MADV_POPULATE_READ", 22 if sys.platform.startswith("linux") else None)
#: ``madvise`` advice that drops a mapping's resident pages (None where the platform has none)
MADV_DONTNEED = getattr(mmap, "MADV_DONTNEED", None)


def _maps(arrays: list[np.ndarray]) -> list[mmap.mmap]:
    """The mappings under the memory-mapped ones of ``arrays``."""
    return [m._mmap for m in arrays if isinstance(m, np.memmap) and getattr(m, "_mmap", None) is not None]


def _advise(m: mmap.mmap, advice: int | None) -> bool:
    """``madvise`` over all of ``m``; False where there is no such advice or the platform refuses it."""
    if advice is None or m.closed:
        return False
    try:
        m.madvise(advice)
    except OSError:
        return False
    return True


class MappedPages:
    """A database file's memory-mapped pages, as a session sees them.

    Calling it drops this process's resident pages of the mapped ``arrays``
    (``madvise(MADV_DONTNEED)`` on their read-only copy-on-write mappings: the page cache keeps
    the file's data, a later read maps it again); arrays read into memory are left alone.
    Without ``read_bytes`` at once; with it (what a ranking just read), once the reads since
    the last release add up to :data:`RELEASE_BYTES`, or never when ``resident`` (a small
    file's pages stay: the store's ``RESIDENT_BYTES``).

    :meth:`populate` maps a resident file's ``rows`` in (its descriptors and first-stage rows,
    which sessions gather from) before its first session. A page first touched in a ranking
    costs a page fault, about 5 us here: a 100k stroke's exact re-scoring (259 scattered rows)
    took 1.1-1.5 ms cold against 0.2-0.4 ms mapped in, and one ``MADV_POPULATE_READ`` maps the
    100k file's 0.9 GB in 0.23 s.
    """

    def __init__(self, arrays: list[np.ndarray], resident: bool = False, rows: list[np.ndarray] = ()):
        self.maps, self.rows, self.resident = _maps(arrays), _maps(rows), resident
        self.unreleased = 0  # bytes read since the last release (threads may race on it: a release early or late)

    def __call__(self, read_bytes: int | None = None) -> None:
        if read_bytes is not None:
            if self.resident:
                return
            self.unreleased += read_bytes
            if self.unreleased < RELEASE_BYTES:
                return
        self.unreleased = 0
        for m in self.maps:  # where the platform refuses, the pages simply stay
            _advise(m, MADV_DONTNEED)

    def populate(self) -> int:
        """Map every page of a resident file's ``rows`` in now (a large file's: nothing); the
        bytes mapped. Where the kernel refuses the advice, one byte of each page is read."""
        if not self.resident:
            return 0
        total = 0
        for m in self.rows:
            if m.closed:
                continue
            if not _advise(m, MADV_POPULATE_READ):
                bytes(memoryview(m)[::mmap.PAGESIZE])  # touch each page
            total += len(m)
        return total
