"""What is checked when (``sketchfit.database.store``): every open checks the small arrays'
CRCs and the large arrays' edges; ``verify_database`` / ``sketchfit inspect-db --verify``
checks every byte and names the damaged array."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sketchfit.cli import main
from sketchfit.database import integrity, store
from sketchfit.database.store import load_database, save_database, verify_database
from sketchfit.database.table import DatabaseError


def _member_offset(path: Path, name: str) -> tuple[int, int]:
    """Where array member ``name``'s data starts in the file, and its length."""
    arrays = store._read_arrays(path)
    a = arrays[name]
    assert isinstance(a, np.memmap)
    return a.offset, a.nbytes


def _flip(path: Path, at: int) -> None:
    with open(path, "r+b") as fh:
        fh.seek(at)
        b = fh.read(1)
        fh.seek(at)
        fh.write(bytes([b[0] ^ 0x40]))


@pytest.fixture
def lazy_small(monkeypatch):
    """Arrays of 1 MiB and more count as large (the test databases have no 64 MiB array)."""
    monkeypatch.setattr(integrity, "LAZY_BYTES", 1 << 20)
    monkeypatch.setattr(integrity, "EDGE_BYTES", 1 << 12)


def test_a_flipped_byte_in_a_large_array_opens_and_verify_names_it(db, tmp_path, lazy_small, capsys):
    path = save_database(db, tmp_path / "db.npz")
    assert verify_database(path) == []
    offset, size = _member_offset(path, "descriptors")
    assert size > 3 * (1 << 12)
    _flip(path, offset + size // 2)  # the middle: not an edge
    loaded = load_database(path)  # the open checks edges only: it opens
    assert loaded.num_entries == db.num_entries
    problems = verify_database(path)
    assert len(problems) == 1 and "'descriptors'" in problems[0] and "damaged" in problems[0]
    assert main(["inspect-db", str(path), "--verify"]) == 1
    captured = capsys.readouterr()
    assert "descriptors" in captured.err and "1 problem" in captured.out
    _flip(path, offset + 10)  # an edge: the open finds it and names it
    with pytest.raises(DatabaseError, match="checksum mismatch in descriptors"):
        load_database(path)


def test_a_flipped_byte_in_a_small_array_is_found_on_every_open(db, tmp_path):
    path = save_database(db, tmp_path / "db.npz")
    assert main(["inspect-db", str(path), "--verify"]) == 0
    arrays = store._read_arrays(path)
    small = next(k for k, a in arrays.items() if isinstance(a, np.memmap) and a.nbytes < integrity.LAZY_BYTES)
    offset, size = _member_offset(path, small)
    _flip(path, offset + size // 2)
    with pytest.raises(DatabaseError, match=f"checksum mismatch in .*{small}"):
        load_database(path)
    assert any(repr(small) in p for p in verify_database(path))
