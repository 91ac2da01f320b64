"""Database builds on a Dask ``LocalCluster`` of 2 workers (issue 15, item 2): the same
file, array for array and byte for byte, as a serial build. Skipped with the reason without
the ``dask`` extra (``.ci/run`` installs it)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sketchfit.cli import main
from sketchfit.database.build import build_database
from sketchfit.database.build import local_map as build_local_map
from sketchfit.database.config import FirstStageConfig, GraphConfig, LSHConfig
from sketchfit.database.store import load_database, save_database
from tests.conftest import SMALL

pytest.importorskip("distributed", reason="the dask extra (pip install -e '.[dask]') runs these")

CONFIG = """\
sources:
  - {}
  - {path: %s}
selection: {threshold_m2: 0.008}
mirror: true
views: {yaws: 4, pitches: [0.0, 20.0]}
lsh: {enabled: true}
first_stage: {enabled: true, dims: 12}
graph: {enabled: true, max_share: 0.0, k: 32}
"""


@pytest.mark.slow
def test_a_dask_build_equals_the_serial_build_array_for_array(shared_data, tmp_path):
    """Two sources (the embedded clips and the CMU ASF/AMC folder: two kinds of reader), LSH
    and a first stage; blocks of 64 poses so that the describing runs as many tasks."""
    cfg_file = tmp_path / "db.yaml"
    cfg_file.write_text(CONFIG % (shared_data / "cmu_asf_amc"))
    serial, dask = tmp_path / "serial.npz", tmp_path / "dask.npz"
    assert main(["build-db", "--config", str(cfg_file), "--out", str(serial), "--quiet"]) == 0
    assert main(["build-db", "--config", str(cfg_file), "--out", str(dask), "--quiet", "--scheduler", "local:2"]) == 0
    a, b = np.load(serial), np.load(dask)
    assert sorted(a.files) == sorted(b.files)
    assert {"descriptors", "lsh6.packed", "first_stage.rows", "graph0.index", "graph6.index"} <= set(a.files)
    for name in a.files:
        assert a[name].dtype == b[name].dtype and np.array_equal(a[name], b[name]), name
    assert serial.read_bytes() == dask.read_bytes()  # the same checksum, the same file
    db = load_database(dask)
    assert db.num_entries == db.num_poses * 8 and db.first_stage is not None and len(db.clip_names) == 17


@pytest.mark.slow
def test_the_task_map_does_not_change_the_build(tmp_path, monkeypatch):
    """In process: a Dask build with small blocks (many tasks, finishing in any order) and a
    serial build with other blocks give the same arrays. The Dask build's descriptors go to
    a scratch file, which its workers read for the hashing and projection tasks (blocks of
    100 rows), and which is gone afterwards."""
    import distributed

    from sketchfit.database import build as build_module
    from sketchfit.database import rowtasks
    from sketchfit.database.dask_build import dask_map

    cfg = dataclasses.replace(SMALL, lsh=LSHConfig(enabled=True), first_stage=FirstStageConfig(enabled=True, dims=8),
                              graph=GraphConfig(enabled=True, max_share=0.0, sample=32, k=16))
    monkeypatch.setattr(rowtasks, "BLOCK_ROWS", 100)
    ref = build_database(cfg)
    monkeypatch.setattr(build_module, "SPILL_BYTES", 0)
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                  host="127.0.0.1") as cluster, distributed.Client(cluster) as client:
        seen = []
        db = build_database(cfg, batch=48, map_tasks=dask_map(client, window=3), scratch=scratch,
                            progress=lambda stage, done, total: seen.append((stage, done, total)))
    assert list(scratch.iterdir()) == []  # the scratch file is unlinked (its mapping holds the rows)
    blocks = -(-ref.num_entries // 100)
    assert ("hashing trunk", blocks, blocks) in seen and ("compacting leg_r", blocks, blocks) in seen
    for name in ("rotations_aa", "joints", "pose_category", "entry_pose", "entry_yaw", "entry_trunk_px", "descriptors"):
        assert np.array_equal(getattr(ref, name).numpy(), getattr(db, name).numpy()), name
    for x, y in zip(ref.lsh, db.lsh):
        assert np.array_equal(x.packed.numpy(), y.packed.numpy())
    assert np.array_equal(ref.first_stage.rows.numpy(), db.first_stage.rows.numpy())
    for x, y in zip(ref.graph, db.graph):  # built on the workers, each on one thread
        assert np.array_equal(np.asarray(x.blob), np.asarray(y.blob))
    assert ("graph index", 7, 7) in seen
    assert ("describing poses", -(-ref.num_poses // 48), -(-ref.num_poses // 48)) in seen
    path = save_database(db, tmp_path / "db.npz")
    assert path.read_bytes() == save_database(ref, tmp_path / "ref.npz").read_bytes()


def test_a_build_needs_a_reachable_scheduler(tmp_path, capsys):
    assert main(["build-db", "--out", str(tmp_path / "x.npz"), "--quiet", "--scheduler", "local:0"]) == 2
    assert "local:N needs a whole number of workers" in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_tasks_elsewhere_read_their_rows_from_the_file(tmp_path, small_db):
    """A task map that is not in this process gets each block as a place in the database file
    (a few numbers, not the rows); its rows read back equal the database's."""
    from sketchfit.database.rowtasks import RowBlock, RowFile, block_sources
    from sketchfit.database.store import descriptor_file

    path = save_database(small_db, tmp_path / "db.npz")
    row_file = descriptor_file(path)
    desc = small_db.descriptors
    assert row_file is not None and row_file.path == str(path)
    assert row_file.shape == (8, desc.shape[0], desc.shape[2])
    mapped = np.memmap(path, dtype=np.float16, mode="r", offset=row_file.offset, shape=row_file.shape)
    assert RowFile.of(mapped) == row_file and RowFile.of(mapped[1:]) is None  # a view is not the whole array

    def elsewhere(fn, args, stage, progress=None):  # a TaskMap without in_process: a cluster's
        yield from ((i, fn(*a)) for i, a in enumerate(args))

    got = block_sources(desc, 3, elsewhere, row_file, block=50)
    assert all(isinstance(src, RowBlock) for _, _, src in got) and got[-1][1] == desc.shape[0]
    for s, e, src in got:
        assert np.array_equal(src.read(), desc[s:e, 3].numpy())
    local = block_sources(desc, 3, build_local_map(), row_file, block=50)
    assert all(isinstance(src, np.ndarray) for _, _, src in local)  # threads here: views, no copies


def test_the_row_reader_reads_runs_and_single_rows_as_stored(tmp_path):
    """RowReader's preads (one per run of consecutive rows) give exactly the stored rows of
    the part asked for: single rows, runs, the first and last rows, none; a file cut short
    is an error, not zeros."""
    import torch

    from sketchfit.database.rowtasks import RowFile, RowReader

    a = np.random.default_rng(0).standard_normal((8, 300, 12)).astype(np.float16)
    path = tmp_path / "rows.bin"
    path.write_bytes(b"h" * 100 + a.tobytes())
    reader = RowReader(RowFile(str(path), 100, a.shape))
    out = torch.empty(300, 12, dtype=torch.float16)
    for part, rows in ((3, [0]), (3, [299]), (5, [0, 1, 2, 7, 8, 100, 299]), (0, list(range(300))), (7, [4, 6, 8]),
                       (2, [])):
        got = reader.rows(part, torch.tensor(rows, dtype=torch.long), out)
        assert got.shape == (len(rows), 12) and np.array_equal(got.numpy(), a[part, rows]), (part, rows)
    short = tmp_path / "short.bin"
    short.write_bytes(path.read_bytes()[:-24])  # the last row of part 7 cut
    with pytest.raises(OSError, match="cut short"):
        RowReader(RowFile(str(short), 100, a.shape)).rows(7, torch.tensor([298, 299]), out)
