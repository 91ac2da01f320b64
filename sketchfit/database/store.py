"""Saving and loading databases: one ``.npz`` (no pickle: loading cannot run code), written
atomically, with a format version and a CRC-32 checksum of every array; large arrays are
memory-mapped, not read. The default database is built into the user's cache on first use.

What is checked when (version 5 files):

* **build**: the file is written with a CRC-32 of every array (member ``integrity``), and,
  for the arrays of :data:`~sketchfit.database.integrity.LAZY_BYTES` or more, of their first and last MiB;
* **every open** (:func:`load_database`): the zip directory and every member's header and
  extent, the format and version, the CRC of every array under :data:`~sketchfit.database.integrity.LAZY_BYTES` (the
  metadata, the pose and entry tables, the LSH functions, the first stage's basis), the
  edge CRCs of the large ones (descriptors, LSH bucket tables, first-stage rows: a file cut
  short or overwritten at either end), and every shape, dtype and index range. A 1M-entry
  file opens in well under a second, its 10 GB of rows left on disk;
* **on demand** (:func:`verify_database`, ``sketchfit inspect-db --verify``): the CRC of
  every byte of every array, naming each damaged array, and the value checks of the large
  arrays (LSH tables ascending and in range, first-stage rows finite: on open only when they
  are under :data:`~sketchfit.database.integrity.LAZY_BYTES`).

Version 4 files (one checksum over everything) still read, checked in full on every open.
"""

from __future__ import annotations

import json
import os
import struct
import zipfile
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from ..config import from_dict, to_dict
from ..core import skeleton as sk
from ..errors import ConfigError
from ..formats.atomic import atomic_open
from ..render.frames import ImageFrame
from .build import build_database
from .compact import FirstStage
from .config import DatabaseConfig
from . import integrity
from .integrity import damaged, sign_arrays
from .pages import MappedPages
from .lsh import RangeLSHIndex
from .rowtasks import RowFile, RowReader
from .table import DatabaseError, PoseDatabase

FORMAT = "sketchfit-posedb"


VERSION = 5  # 2: entries sorted by entry_trunk_px, descriptors part-major; 3: per-part row-range LSH;
#             4: the image frame stored (a version 3 file reads with the default frame it was built in);
#             5: a CRC per array and of the large arrays' edges (member ``integrity``): fast opens
READABLE_VERSIONS = (3, 4, 5)


_TENSORS = ("rotations_aa", "joints", "pose_clip", "pose_frame", "pose_mirrored", "pose_category",
            "entry_pose", "entry_yaw", "entry_pitch", "entry_trunk_px", "descriptors")


def _part_major(descriptors: torch.Tensor) -> torch.Tensor:
    """``(P, 8, D)`` -> its ``(8, P, D)`` contiguous storage (no copy when it is stored so already)."""
    pm = descriptors.permute(1, 0, 2)
    return pm if pm.is_contiguous() else pm.contiguous()


#: what a build or a load records about the run, not the database: not stored, so that a
#: config gives the same file (the same bytes and checksum) however and wherever it was built
_RUN_INFO = ("build_seconds", "path")


def save_database(db: PoseDatabase, path: str | Path) -> Path:
    """Write ``db`` to ``path`` (.npz) atomically: a temporary file in the same folder, then a
    rename. The file depends only on the database (not on the build's run: see ``_RUN_INFO``)."""
    path = Path(path)
    arrays = {k: getattr(db, k).numpy() for k in _TENSORS if k != "descriptors"}
    arrays["descriptors"] = _part_major(db.descriptors).numpy()  # (8, P, D)
    meta = {
        "format": FORMAT, "version": VERSION, "clip_names": list(db.clip_names),
        "categories": list(db.categories), "config": to_dict(db.config),
        "info": {k: v for k, v in db.info.items() if k not in _RUN_INFO},
        "frame": {"size_px": db.frame.size_px, "radius_px": db.frame.radius_px, "px_per_m": db.frame.px_per_m},
    }
    for k, index in enumerate(db.lsh or ()):
        for name, a in index.to_arrays().items():
            arrays[f"lsh{k}.{name}"] = a
    if db.first_stage is not None:
        for name, a in db.first_stage.to_arrays().items():
            arrays[f"first_stage.{name}"] = a
    for k, g in enumerate(db.graph or ()):
        if g is not None:
            arrays[f"graph{k}.index"] = np.asarray(g.blob, dtype=np.uint8)
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode("utf-8"), dtype=np.uint8)
    arrays = sign_arrays(arrays)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path) as fh:
        np.savez(fh, **arrays)
    return path


def _read_arrays(path: Path) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz`` (no pickle). Large uncompressed members (``np.savez``
    stores them so) are memory-mapped copy-on-write instead of read into fresh memory:
    the page cache serves them, and a warm load of a 1 GB database takes well under a
    second instead of seconds of allocation and copying."""
    out: dict[str, np.ndarray] = {}
    with zipfile.ZipFile(path) as zf, open(path, "rb") as fh:
        size = os.fstat(fh.fileno()).st_size
        for info in zf.infolist():
            name = info.filename[:-4] if info.filename.endswith(".npy") else info.filename
            if info.compress_type == zipfile.ZIP_STORED and info.file_size >= 1 << 20:
                fh.seek(info.header_offset)
                local = fh.read(30)
                if len(local) < 30 or local[:4] != b"PK\x03\x04":
                    raise ValueError(f"member {info.filename} has no local header")
                n_name, n_extra = struct.unpack("<HH", local[26:30])
                fh.seek(info.header_offset + 30 + n_name + n_extra)
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                else:
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                if dtype.hasobject:
                    raise ValueError(f"member {info.filename} holds Python objects")
                offset = fh.tell()
                if offset + int(np.prod(shape)) * dtype.itemsize > size:
                    raise ValueError(f"member {info.filename} is cut short")
                out[name] = np.memmap(path, dtype=dtype, mode="c", offset=offset, shape=shape,
                                      order="F" if fortran else "C")
            else:
                with zf.open(info) as member:
                    out[name] = np.lib.format.read_array(member, allow_pickle=False)
    return out


#: a file whose descriptors take at most this many bytes keeps the pages its sessions read
#: mapped: they are gathered from the mapping, not read with ``pread`` nor let go (at 100k
#: entries, 0.9 GB, a stroke's exact re-scoring took 3.3-3.8 ms against 8.2-9.8 read with
#: ``pread``); a larger file's pages are read with ``pread`` (:data:`~.pages.RELEASE_BYTES`)
RESIDENT_BYTES = 1 << 30


def _row_reader(arrays: dict) -> RowReader | None:
    """A pread reader of the file's descriptors (None when they are not stored as one mapped array)."""
    rf = RowFile.of(arrays["descriptors"])
    return RowReader(rf) if rf is not None else None


def descriptor_file(path: str | Path) -> RowFile | None:
    """Where a database file keeps its part-major descriptors (build tasks on other workers read
    their blocks there: :mod:`~sketchfit.database.rowtasks`), or None (stored small or compressed)."""
    return RowFile.of(_open_arrays(Path(path))["descriptors"])


def _open_arrays(path: Path) -> dict[str, np.ndarray]:
    """A database file's arrays (large ones memory-mapped), or a DatabaseError saying why not."""
    if not path.is_file():
        raise DatabaseError(f"{path}: no such database file")
    try:
        return _read_arrays(path)
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
        raise DatabaseError(f"{path}: not a readable sketchfit database (truncated or corrupt: {e})") from None


def load_database(path: str | Path) -> PoseDatabase:
    """Read a database file, checking its format, version and checksum.

    Raises:
        DatabaseError: naming the file: missing, truncated or not a database, another
            version, or a checksum mismatch.
    """
    path = Path(path)
    arrays = _open_arrays(path)
    deep = "integrity" not in arrays  # a version 4 file is read in full anyway
    meta = _checked_meta(path, arrays)
    try:
        cfg = from_dict(DatabaseConfig, meta["config"])
    except ConfigError as e:
        raise DatabaseError(f"{path}: stored build config is invalid: {e}") from None
    frame = _stored_frame(meta.get("frame", {}), path)
    t = {k: torch.from_numpy(arrays[k]) for k in _TENSORS}
    t["descriptors"] = t["descriptors"].permute(1, 0, 2)  # stored part-major (8, P, D)
    p, dim = _check_tables(path, t, meta)
    lsh, first_stage = _stored_indexes(path, arrays, p, dim, deep)
    graph = _stored_graphs(path, arrays, first_stage, cfg)
    resident = arrays["descriptors"].nbytes <= RESIDENT_BYTES  # read from the mapping, pages kept
    rows = [arrays[n] for n in ("descriptors", "first_stage.rows") if n in arrays]
    release = MappedPages([arrays["descriptors"]] + [a for n, a in arrays.items() if n.endswith(".packed")], resident,
                          rows)
    release()  # the checks above read the LSH tables: they need not stay resident
    db = PoseDatabase(**t, clip_names=tuple(meta["clip_names"]), categories=tuple(meta["categories"]),
                      config=cfg, info=dict(meta.get("info", {}), path=str(path)), lsh=lsh, frame=frame,
                      first_stage=first_stage, release_pages=release, graph=graph,
                      row_reader=None if resident else _row_reader(arrays))
    _check_descriptor(db, path)
    return db


def _check_on_open(path: Path, arrays: dict) -> None:
    """What every open checks: the small arrays' CRCs, the large ones' edges (``arrays`` loses
    ``integrity`` or, in a version 4 file, ``checksum``, checked in full)."""
    bad, per_array = damaged(path, arrays, every_byte=False)
    if bad and per_array:
        raise DatabaseError(f"{path}: checksum mismatch in {', '.join(bad)}: the file is damaged; rebuild it")
    if bad:
        raise DatabaseError(f"{path}: checksum mismatch: the file is damaged; rebuild it")


def verify_database(path: str | Path) -> list[str]:
    """Every check there is (see the module docstring): the CRC of every byte of every array
    and the value checks of the large ones. Returns what is wrong, one line each, naming the
    array (empty: the file is sound).

    Raises:
        DatabaseError: the file cannot be opened as a database at all.
    """
    path = Path(path)
    arrays = _open_arrays(path)
    if "integrity" not in arrays and "checksum" not in arrays:
        raise DatabaseError(f"{path}: not a sketchfit database (no meta or checksum)")
    bad, per_array = damaged(path, arrays, every_byte=True)
    if per_array:
        problems = [f"array {k!r}: checksum mismatch ({arrays[k].size} values, {arrays[k].nbytes} bytes): damaged"
                    for k in bad]
    else:
        problems = ["checksum mismatch (a version 4 file has one checksum over every array: rebuild it to know "
                    "which)"] if bad else []
    if problems:
        return problems
    try:
        db = load_database(path)
    except DatabaseError as e:
        return [str(e)]
    for k, index in enumerate(db.lsh or ()):
        try:
            index.check_tables()
        except ValueError as e:
            problems.append(f"LSH index of part {sk.PART_NAMES[k]}: {e}")
    if db.first_stage is not None and not bool(torch.isfinite(db.first_stage.rows).all()):
        problems.append("first-stage rows hold NaN or infinite values")
    return problems


def _checked_meta(path: Path, arrays: dict) -> dict:
    """A database file's metadata, once its format, version, checksums (``arrays`` loses its
    ``integrity`` or ``checksum``), arrays and metadata keys are checked."""
    if "meta" not in arrays or ("checksum" not in arrays and "integrity" not in arrays):
        raise DatabaseError(f"{path}: not a sketchfit database (no meta or checksum)")
    try:
        meta = json.loads(arrays["meta"].tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError):
        raise DatabaseError(f"{path}: corrupt metadata") from None
    if not isinstance(meta, dict):
        raise DatabaseError(f"{path}: malformed metadata: expected an object, got {type(meta).__name__}")
    if meta.get("format") != FORMAT:
        raise DatabaseError(f"{path}: not a sketchfit pose database (format {meta.get('format')!r})")
    if meta.get("version") not in READABLE_VERSIONS:
        raise DatabaseError(f"{path}: database version {meta.get('version')} but this sketchfit reads versions "
                            f"{', '.join(map(str, READABLE_VERSIONS))}; rebuild it with `sketchfit build-db`")
    _check_on_open(path, arrays)
    missing = [k for k in _TENSORS if k not in arrays]
    if missing:
        raise DatabaseError(f"{path}: missing arrays {missing}")
    for key, kind in (("config", dict), ("clip_names", list), ("categories", list), ("info", dict), ("frame", dict)):
        if key in ("info", "frame") and key not in meta:
            continue
        if key not in meta:
            raise DatabaseError(f"{path}: malformed metadata: no {key!r}")
        if not isinstance(meta[key], kind) or (kind is list and not all(isinstance(v, str) for v in meta[key])):
            raise DatabaseError(f"{path}: malformed metadata: {key!r} must be "
                                f"{'a list of names' if kind is list else 'an object'}, got {meta[key]!r:.80}")
    return meta


def _check_tables(path: Path, t: dict, meta: dict) -> tuple[int, int]:
    """The tables' shapes agree, their indexes stay inside what they index and the entries are
    sorted: ``(entries P, descriptor length D)``."""
    shapes = {k: tuple(v.shape) for k, v in t.items()}
    p = shapes["entry_pose"][0]
    if (shapes["descriptors"][0] != p or any(shapes[k] != (p,) for k in ("entry_yaw", "entry_pitch", "entry_trunk_px"))
            or shapes["descriptors"][1] != 8):
        raise DatabaseError(f"{path}: inconsistent array shapes {shapes}")
    n_poses = shapes["rotations_aa"][0]
    for key, table, size, low in (("entry_pose", "poses", n_poses, 0),
                                  ("pose_clip", "clip_names", len(meta["clip_names"]), 0),
                                  ("pose_category", "categories", len(meta["categories"]), -1)):
        v = t[key]
        if v.numel() and (v.dtype.is_floating_point or int(v.min()) < low or int(v.max()) >= size):
            raise DatabaseError(f"{path}: malformed metadata: {key} indexes past its {table} ({size})")
    if p > 1 and bool((t["entry_trunk_px"][1:] < t["entry_trunk_px"][:-1]).any()):
        raise DatabaseError(f"{path}: entries are not sorted by entry_trunk_px")
    return p, shapes["descriptors"][2]


def _stored_indexes(path: Path, arrays: dict, p: int, dim: int, deep: bool) -> tuple[tuple | None, FirstStage | None]:
    """The file's per-part LSH index and first stage, each None when the file has none; their
    tables' values are checked when small, or always with ``deep``."""

    def small(name: str) -> bool:
        return arrays[name].nbytes < integrity.LAZY_BYTES

    lsh = None
    if any(n.startswith("lsh") for n in arrays):
        try:
            lsh = tuple(RangeLSHIndex.from_arrays({n.split(".", 1)[1]: a for n, a in arrays.items()
                                                   if n.startswith(f"lsh{k}.")},
                                                  deep=deep or small(f"lsh{k}.packed"))
                        for k in range(sk.NUM_PARTS))
            if any(len(x) != p or x.dim != dim for x in lsh):
                raise ValueError("its size does not match the database")
        except ValueError as e:
            raise DatabaseError(f"{path}: its LSH index is invalid: {e}") from None
    first_stage = None
    if any(n.startswith("first_stage.") for n in arrays):
        try:
            first_stage = FirstStage.from_arrays({n.split(".", 1)[1]: a for n, a in arrays.items()
                                                  if n.startswith("first_stage.")}, p, dim,
                                                 deep=deep or small("first_stage.rows"))
        except ValueError as e:
            raise DatabaseError(f"{path}: its first stage is invalid: {e}") from None
    return lsh, first_stage


def _stored_graphs(path: Path, arrays: dict, first_stage: FirstStage | None, cfg: DatabaseConfig) -> tuple | None:
    """The file's graph indexes (per part, None where a part has none), or None without any;
    each is read into faiss on its first search."""
    names = sorted(n for n in arrays if n.startswith("graph"))
    if not names:
        return None
    from .graph import GraphIndex

    if first_stage is None:
        raise DatabaseError(f"{path}: it has graph indexes but no first stage")
    graphs: list = [None] * sk.NUM_PARTS
    for n in names:
        try:
            k = int(n[len("graph"):].split(".", 1)[0])
            if not 0 <= k < sk.NUM_PARTS or n != f"graph{k}.index":
                raise ValueError
        except ValueError:
            raise DatabaseError(f"{path}: unknown array {n!r}") from None
        graphs[k] = GraphIndex.of_stage(first_stage, k, arrays[n], cfg.graph.k)
    return tuple(graphs)


def _check_descriptor(db: PoseDatabase, path: Path) -> None:
    """The database's descriptor is registered here and its rows have its length."""
    name = db.info.get("descriptor")
    if name is not None and not isinstance(name, str):
        raise DatabaseError(f"{path}: malformed metadata: info.descriptor must be a name, got {name!r:.80}")
    try:
        d = db.descriptor
    except ValueError as e:
        raise DatabaseError(f"{path}: built with another descriptor: {e}") from None
    if d.length != db.descriptors.shape[-1]:
        raise DatabaseError(f"{path}: descriptors of length {db.descriptors.shape[-1]}, but its descriptor "
                            f"{d.name!r} gives {d.length}")


def _stored_frame(doc, path: Path) -> ImageFrame:
    """The image frame a file stores (a version 3 file has none: the default it was built in)."""
    if not isinstance(doc, dict) or set(doc) - {"size_px", "radius_px", "px_per_m"}:
        raise DatabaseError(f"{path}: its stored image frame is malformed: {doc!r}")
    try:
        return ImageFrame(**doc)
    except (TypeError, ValueError) as e:
        raise DatabaseError(f"{path}: its stored image frame is invalid: {e}") from None


def default_database_path() -> Path:
    """Where the default database lives: ``$SKETCHFIT_CACHE`` or the user's cache folder."""
    root = os.environ.get("SKETCHFIT_CACHE") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "sketchfit")
    return Path(root) / f"default-v{VERSION}.npz"


def default_database(progress: Callable[[str, int, int], None] | None = None) -> PoseDatabase:
    """The default database (DeepMimic clips), built into the cache on first use."""
    path = default_database_path()
    if path.is_file():
        try:
            return load_database(path)
        except DatabaseError:
            pass  # stale or damaged: rebuild
    db = build_database(DatabaseConfig(), progress)
    save_database(db, path)
    return db
