"""The first stage of large databases (issue 15, item 3): compact part descriptors ranked
first, the survivors re-scored exactly from the memory-mapped full descriptors."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
import torch

from sketchfit.core import skeleton as sk
from sketchfit.database.build import build_database
from sketchfit.database.compact import build_first_stage, principal_directions
from sketchfit.database.config import DatabaseConfig, FirstStageConfig, LSHConfig
from sketchfit.database.store import load_database, save_database
from sketchfit.database.table import DatabaseError
from sketchfit.retrieval import RetrievalSession
from tests.conftest import SMALL, draw_entry


@pytest.fixture(scope="module")
def db():
    """Its own database, not the session's: the session's has neither the LSH index nor the
    compact first stage these tests are about."""
    cfg = dataclasses.replace(SMALL, lsh=LSHConfig(enabled=True, k=8), first_stage=FirstStageConfig(enabled=True, dims=48))
    return build_database(cfg)


@pytest.fixture(scope="module")
def db_file(db, tmp_path_factory):
    return save_database(db, tmp_path_factory.mktemp("fs") / "db.npz")


def test_principal_directions_are_orthonormal_and_ordered():
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2000, 30, generator=g, dtype=torch.float64) * torch.linspace(3, 0.1, 30, dtype=torch.float64)
    mean, basis, share = principal_directions(x, 5)
    assert torch.allclose(basis.T @ basis, torch.eye(5, dtype=torch.float64), atol=1e-10)
    var = ((x - mean) @ basis).var(0)
    assert bool((var[:-1] >= var[1:]).all())
    assert share == pytest.approx(float(var.sum() / x.var(0).sum()), rel=1e-9)
    _, _, full = principal_directions(x, 30)
    assert full == pytest.approx(1.0)


def test_the_compact_dot_products_approximate_the_full_ones(db):
    """x . q ~ [c, 1] . [B^T q, m . q]: exact with every direction kept, close with 48 of 540."""
    fs = db.first_stage
    g = torch.Generator().manual_seed(1)
    rows = torch.randint(0, db.num_entries, (500,), generator=g)
    for part in range(sk.NUM_PARTS):
        x = db.descriptors[rows, part].float()  # (n, D)
        q = db.descriptors[torch.randint(0, db.num_entries, (3,), generator=g), part].float()
        exact = x @ q.T
        approx = fs.rows[rows, part].float() @ fs.query(part, q).T
        err = (approx - exact).abs()
        # the error is the residual's dot product: |(x - x_hat) . q| <= |x - x_hat| |(I - B B^T) q|
        b, m = fs.basis[part], fs.mean[part]
        r_x = (x - m) - (x - m) @ b @ b.T
        r_q = q - q @ b @ b.T
        bound = r_x.norm(dim=1)[:, None] * r_q.norm(dim=1)[None]
        assert bool((err <= bound + 2e-3).all()), part
        assert float(err.mean()) < 0.03, (part, float(err.mean()))
    full = build_first_stage(db.descriptors[:400], FirstStageConfig(enabled=True, dims=db.descriptors.shape[-1]))
    x = db.descriptors[:400, 3].float()
    assert torch.allclose(full.rows[:, 3].float() @ full.query(3, x[:5]).T, x @ x[:5].T, atol=3e-3)


def test_two_stage_scores_are_exact_and_as_many_survivors_as_entries_give_the_exact_ranking(db):
    """The two-stage session's scores are exact D; with as many survivors as entries (more
    than the LSH candidates: the query takes every entry) it ranks as the exact session."""
    for e in (db.num_entries // 3, db.num_entries // 2, 2 * db.num_entries // 3):
        strokes = draw_entry(db, e, scale=1.2)
        exact = RetrievalSession(db, index="exact")
        two = RetrievalSession(db, index="lsh", survivors=64)
        wide = RetrievalSession(db, index="lsh", survivors=db.num_entries)
        one = RetrievalSession(db, index="lsh", survivors=0)
        assert two.two_stage and wide.two_stage and not one.two_stage
        for part, st in zip(sk.PART_NAMES, strokes):
            top_exact = {c.entry: c.score for c in exact.add_stroke(st, part)}
            top_two = two.add_stroke(st, part)
            scores = exact.scores()
            for c in top_two:
                assert c.score == pytest.approx(float(scores[c.entry]), abs=1e-5)
            a = wide.add_stroke(st, part)
            one.add_stroke(st, part)
            assert [c.score for c in a] == pytest.approx(sorted(top_exact.values(), reverse=True), abs=1e-5)
            assert {c.entry for c in a} == set(top_exact)  # (entries tied in score may swap places)
            assert len(set(top_exact) & {c.entry for c in top_two}) >= 14  # a small database: LSH loses a few
        assert two.rows_scored > 0 and two.num_scored >= 20


def test_undo_and_categories_in_two_stages(db):
    s = RetrievalSession(db, index="lsh", survivors=64, category="walk")
    strokes = draw_entry(db, db.num_entries // 2, scale=1.2)
    for part, st in zip(sk.PART_NAMES[:4], strokes):
        s.add_stroke(st, part)
    walk = db.categories.index("walk")
    assert all(int(db.pose_category[c.pose_id]) == walk for c in s.top())
    before = [c.entry for c in s.top()]
    s.add_stroke(strokes[4], "arm_r")
    assert [c.entry for c in s.undo()] == before
    with pytest.raises(ValueError, match="survivors"):
        RetrievalSession(db, survivors=-1)


def test_the_first_stage_is_saved_loaded_and_checked(db, db_file, tmp_path):
    loaded = load_database(db_file)
    fs, ref = loaded.first_stage, db.first_stage
    assert fs is not None and fs.dims == 48 and len(fs) == db.num_entries
    for name in ("mean", "basis", "rows", "explained"):
        assert torch.equal(getattr(fs, name), getattr(ref, name)), name
    # a stage whose rows do not match the database is refused, naming the file
    arrays = dict(np.load(db_file))
    arrays["first_stage.rows"] = arrays["first_stage.rows"][:, :-1]
    from sketchfit.database.store import sign_arrays

    arrays = sign_arrays(arrays)
    bad = tmp_path / "bad.npz"
    np.savez(bad, **arrays)
    with pytest.raises(DatabaseError, match="first stage is invalid"):
        load_database(bad)


def mapped_rss_kb(path) -> int:
    """This process's resident kB of the mappings of file ``path`` (/proc/self/smaps)."""
    total, inside = 0, False
    with open("/proc/self/smaps") as fh:
        for line in fh:
            head = line.split()
            if len(head) >= 5 and "-" in head[0] and not head[0].endswith(":"):
                inside = line.rstrip().endswith(str(path))
            elif inside and head[0] == "Rss:":
                total += int(head[1])
    return total


def test_released_pages_read_back_the_same(db_file):
    """release_pages drops the process's copies of the mapped descriptor pages (resident
    memory falls back), and later reads map them again from the file, with the same values
    (a session's results stay)."""
    import os

    loaded = load_database(db_file)
    strokes = draw_entry(loaded, loaded.num_entries // 2, scale=1.2)
    before = loaded.descriptors[::7, 2].clone()
    if os.path.exists("/proc/self/smaps"):
        full_kb = loaded.descriptors.numel() * 2 // 1024
        float(loaded.descriptors.float().sum())  # every page read
        assert mapped_rss_kb(db_file) > 0.9 * full_kb
        loaded.release_pages()
        assert mapped_rss_kb(db_file) < 0.3 * full_kb  # what stays: the first stage, read into memory or mapped
    s = RetrievalSession(loaded, index="lsh", survivors=64)
    tops = [[c.entry for c in s.add_stroke(st, part)] for part, st in zip(sk.PART_NAMES, strokes)]
    loaded.release_pages()
    assert torch.equal(loaded.descriptors[::7, 2], before)
    again = RetrievalSession(loaded, index="lsh", survivors=64)
    assert [[c.entry for c in again.add_stroke(st, part)] for part, st in zip(sk.PART_NAMES, strokes)] == tops


@pytest.mark.parametrize("index", ["scan", "lsh"])
def test_a_small_file_stays_mapped_and_a_large_one_is_read_with_pread_giving_the_same_results(
        db_file, monkeypatch, index):
    """Descriptors of at most ``RESIDENT_BYTES`` are gathered from the mapping, and the pages a
    session read stay resident; larger ones are read with pread (nothing mapped stays): the
    two give the same top lists, scores and all."""
    import os

    import sketchfit.database.store as store

    small = load_database(db_file)
    assert small.row_reader is None
    monkeypatch.setattr(store, "RESIDENT_BYTES", 0)
    large = load_database(db_file)
    assert large.row_reader is not None
    strokes = draw_entry(small, small.num_entries // 3, scale=1.2)

    def tops(loaded):
        s = RetrievalSession(loaded, index=index, survivors=32, **({"candidates": 64} if index == "scan" else {}))
        return [[(c.entry, c.score) for c in s.add_stroke(st, part)] for part, st in zip(sk.PART_NAMES, strokes)]

    large.release_pages()
    assert tops(small) == tops(large)
    if os.path.exists("/proc/self/smaps"):
        large.release_pages()
        small.release_pages()
        base = mapped_rss_kb(db_file)
        tops(large)  # pread: no descriptor page is mapped
        assert mapped_rss_kb(db_file) <= base + 64
        tops(small)  # gathered from the mapping
        grown = mapped_rss_kb(db_file)
        assert grown > base + 64
        small.release_pages(1 << 40)  # what a session tells it after a ranking: a small file keeps its pages
        assert mapped_rss_kb(db_file) == grown


def test_first_stage_settings_are_checked():
    with pytest.raises(ValueError, match="first_stage.dims"):
        FirstStageConfig(enabled=True, dims=0)
    with pytest.raises(ValueError, match="exceeds the descriptor length"):
        DatabaseConfig(first_stage=FirstStageConfig(enabled=True, dims=10_000))


@pytest.mark.slow
def test_per_part_lsh_functions_are_built_and_stored(tmp_path):
    """lsh.part_k gives each part's index its own k (the trunk's descriptors crowd together)."""
    part_k = (10, 9, 9, 8, 8, 7, 7)
    cfg = dataclasses.replace(SMALL, lsh=LSHConfig(enabled=True, part_k=part_k))
    db = build_database(cfg)
    assert tuple(index.family.k for index in db.lsh) == part_k
    loaded = load_database(save_database(db, tmp_path / "pk.npz"))
    assert tuple(index.family.k for index in loaded.lsh) == part_k and loaded.config.lsh.part_k == part_k
    with pytest.raises(ValueError, match="part_k must be 7 integers"):
        LSHConfig(part_k=(3, 4))
    with pytest.raises(ValueError, match="part_k must be 7 integers"):
        LSHConfig(part_k=(3, 4, 5, 6, 7, 8, 99))


def _tampered(db_file, path, name: str, change):
    """A copy of the database with first-stage array ``name`` changed and a valid checksum."""
    import io

    from sketchfit.database.store import sign_arrays

    with np.load(db_file, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    arrays[f"first_stage.{name}"] = change(arrays[f"first_stage.{name}"].copy())
    arrays = sign_arrays(arrays)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    path.write_bytes(buf.getvalue())
    return path


def _nan_at(a):
    a.reshape(-1)[a.size // 2] = np.nan
    return a


@pytest.mark.parametrize("name, change, says", [
    ("mean", _nan_at, "NaN"),
    ("basis", _nan_at, "NaN"),
    ("rows", _nan_at, "NaN"),
    ("explained", _nan_at, "NaN"),
    ("basis", lambda a: a * 3.0, "orthonormal"),
    ("basis", lambda a: a[:, :, :0], "directions"),
], ids=["nan-mean", "nan-basis", "nan-rows", "nan-explained", "scaled-basis", "zero-size-basis"])
def test_a_first_stage_with_bad_values_and_a_valid_checksum_is_refused_on_load(db_file, tmp_path, name, change, says):
    """Before: NaN loaded and the LSH hints were silently wrong; a zero-size basis was a
    TypeError inside the checksum."""
    from sketchfit.database.table import DatabaseError

    bad = _tampered(db_file, tmp_path / "bad.npz", name, change)
    with pytest.raises(DatabaseError, match=f"bad.npz: its first stage is invalid: .*{says}"):
        load_database(bad)


def test_the_tampering_itself_keeps_a_loadable_file(db_file, tmp_path):
    same = load_database(_tampered(db_file, tmp_path / "same.npz", "mean", lambda a: a))
    assert same.first_stage is not None


@pytest.mark.skipif(not os.path.exists("/proc/self/smaps"), reason="reads resident memory from /proc/self/smaps")
@pytest.mark.parametrize("advice", ["populate", "touch"])
def test_warm_up_maps_a_small_files_rows_in_and_a_large_ones_not(db_file, monkeypatch, advice):
    """A file small enough to stay mapped has its descriptors and first-stage rows mapped in
    by the warm-up (a page first read in a stroke costs a fault); a larger one maps nothing.
    Where the kernel refuses MADV_POPULATE_READ, one byte of every page is read instead."""
    import sketchfit.database.pages as pages
    import sketchfit.database.store as store
    from sketchfit.retrieval.session import warm_up

    if advice == "touch":
        monkeypatch.setattr(pages, "MADV_POPULATE_READ", None)
    small = load_database(db_file)
    small.release_pages()
    base = mapped_rss_kb(db_file)
    rows_kb = (small.descriptors.numel() + small.first_stage.rows.numel()) * 2 // 1024
    assert base < 0.5 * rows_kb
    warm_up(small)
    assert mapped_rss_kb(db_file) >= 0.95 * rows_kb
    assert small.release_pages.populate() >= rows_kb * 1024
    monkeypatch.setattr(store, "RESIDENT_BYTES", 0)
    large = load_database(db_file)
    small.release_pages()
    large.release_pages()
    base = mapped_rss_kb(db_file)  # what both keep: first-stage rows they read (the large one's open)
    assert large.release_pages.populate() == 0
    assert mapped_rss_kb(db_file) <= base + 64
