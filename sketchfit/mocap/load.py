"""Mocap readers by file extension: the one table (:data:`READERS`) that :func:`load_motion`
and every folder scan (:func:`motion_files`: database sources, ``synth-sketches`` folders)
read, so a file is found by a scan exactly when it loads alone.

Built in:

* ``.bvh``: :func:`sketchfit.mocap.bvh.read_bvh`
* ``.amc``: :func:`sketchfit.mocap.asfamc.read_amc`; its skeleton is ``asf`` when given,
  else the ``.asf`` of the same stem beside it, else the only ``.asf`` in its folder
  (:func:`find_asf`). An ``.asf`` alone is refused: it holds no motion.
* ``.txt`` / ``.json`` holding a DeepMimic ``Frames`` list:
  :func:`sketchfit.mocap.deepmimic.read_deepmimic` (other ``.txt`` and ``.json`` files are
  not motion files: the reader sniffs the content, :func:`~sketchfit.mocap.deepmimic.is_deepmimic_file`).

A format from outside the package is one call when a plugin module is imported
(``--plugin MODULE`` on the command line, ``plugins:`` in a config; :mod:`sketchfit.plugins`)::

    from sketchfit.mocap import Motion, register_reader

    def read_toy(path, **options):   # options: asf, unit_m, fps (None where not given)
        ...
        return Motion(...)

    register_reader("toy", [".toy"], read_toy)

after which :func:`load_motion`, ``sketchfit inspect``, ``synth-sketches`` and database
sources (files or folders) read ``.toy`` files, and error messages list it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..errors import MotionFormatError
from .asfamc import read_amc, read_asf
from .bvh import read_bvh
from .deepmimic import default_clip_paths, is_deepmimic_file, read_deepmimic
from .motion import Motion

__all__ = ["READERS", "MotionReader", "default_clip_paths", "find_asf", "is_deepmimic_file", "is_motion_file",
           "known_extensions", "load_motion", "motion_files", "read_amc", "read_asf", "read_bvh", "read_deepmimic",
           "reader_for", "register_reader"]


@dataclass(frozen=True)
class MotionReader:
    """One motion file format.

    Attributes:
        name: the format's name, also the ``source_format`` of the motions it reads.
        extensions: lower-case suffixes with their dot (``(".txt", ".json")``).
        read: ``read(path, *, asf, unit_m, fps) -> Motion`` (options not given are None; a
            reader ignores those it has no use for); malformed files raise MotionFormatError.
        accepts: ``accepts(path) -> bool``, a cheap look at the content where other files
            share the extensions (DeepMimic's ``.txt``); None: every file of its extensions.
        description: how error messages name the format (default: its extensions).
        companions: suffixes of files the format needs beside its motion files (the ``.asf``
            skeleton of an ``.amc``); they are no motion files: a scan skips them and loading
            one alone is refused, naming the format's own extensions.
    """

    name: str
    extensions: tuple[str, ...]
    read: Callable[..., Motion]
    accepts: Callable[[Path], bool] | None = None
    description: str = ""
    companions: tuple[str, ...] = ()

    def reads(self, path: Path) -> bool:
        """Whether this reader takes ``path`` (its extension, then its content when sniffed)."""
        return path.suffix.lower() in self.extensions and (self.accepts is None or bool(self.accepts(path)))


#: format name -> its reader, in registration order (the built-in ones first)
READERS: dict[str, MotionReader] = {}


def _suffixes(what: str, name: str, values: Sequence[str]) -> tuple[str, ...]:
    if isinstance(values, str):
        values = (values,)
    out = tuple(str(e).lower() for e in values)
    if any(not e.startswith(".") or len(e) < 2 or e.strip() != e for e in out):
        raise ValueError(f"reader {name!r}: {what} must be suffixes like '.bvh', got {list(values)!r}")
    return out


def register_reader(name: str, extensions: Sequence[str], read: Callable[..., Motion],
                    accepts: Callable[[Path], bool] | None = None, *, description: str | None = None,
                    companions: Sequence[str] = ()) -> MotionReader:
    """Make a motion format known to :func:`load_motion` and :func:`motion_files` (the fields
    are :class:`MotionReader`'s). Registering the same reader again is no error; a name taken
    by another reader is, and so is a second reader of an extension unless one of the two
    sniffs the content (``accepts``): sniffing readers are asked first.

    Returns:
        the registered reader.
    """
    if not isinstance(name, str) or not name or name.strip() != name:
        raise ValueError(f"a reader needs a name without surrounding spaces, got {name!r}")
    exts = _suffixes("extensions", name, extensions)
    comps = _suffixes("companions", name, companions)
    if not exts or not callable(read) or (accepts is not None and not callable(accepts)):
        raise ValueError(f"reader {name!r}: needs at least one extension, a callable read and a callable or "
                         f"no accepts, got {list(exts)!r}, {read!r}, {accepts!r}")
    reader = MotionReader(name, exts, read, accepts, description or "/".join(exts), comps)
    if name in READERS:
        if READERS[name] == reader:
            return READERS[name]
        raise ValueError(f"reader name {name!r} is taken by {READERS[name]!r}")
    for other in READERS.values():
        clash = [e for e in exts if e in other.extensions and accepts is None and other.accepts is None]
        clash += [e for e in exts if e in other.companions] + [e for e in comps if e in other.extensions]
        if clash:
            raise ValueError(f"reader {name!r}: {clash[0]} files are read by {other.name!r} already (a second "
                             "reader of an extension needs an `accepts` that looks at the content)")
    READERS[name] = reader
    return reader


def reader_for(path: str | Path) -> MotionReader | None:
    """The reader of a file: the first registered one whose extensions and content take it,
    readers that sniff the content asked first; None when no reader takes it."""
    p = Path(path)
    ext = p.suffix.lower()
    candidates = sorted((r for r in READERS.values() if ext in r.extensions), key=lambda r: r.accepts is None)
    return next((r for r in candidates if r.reads(p)), None)


def is_motion_file(path: str | Path) -> bool:
    """Whether ``path`` is a file that :func:`load_motion` has a reader for."""
    return Path(path).is_file() and reader_for(path) is not None


def motion_files(folder: str | Path) -> list[Path]:
    """Every motion file under ``folder`` (recursively, sorted): the files a reader takes
    (:func:`reader_for`); others (notes, ``.asf`` skeletons, JSON that is not a clip) are skipped."""
    return sorted(q for q in Path(folder).rglob("*") if is_motion_file(q))


def known_extensions() -> list[str]:
    """The suffixes of every registered format, in registration order."""
    return list(dict.fromkeys(e for r in READERS.values() for e in r.extensions))


def formats_expected() -> str:
    """The registered formats as an error message lists them: ``.bvh, .amc, ...``."""
    return ", ".join(r.description for r in READERS.values())


def load_motion(path: str | Path, *, asf: str | Path | None = None, unit_m: float | None = None,
                fps: float | None = None) -> Motion:
    """Read any registered mocap file into a :class:`~sketchfit.mocap.motion.Motion`.

    Args:
        path: a file one of :data:`READERS` takes (.bvh, .amc, DeepMimic .txt/.json, a plugin's).
        asf: the skeleton of an .amc (default: found beside it).
        unit_m: metres per file unit (BVH and ASF); default inferred.
        fps: frame rate of an .amc (default 120, CMU's rate); ignored for other formats.

    Raises:
        MotionFormatError: the file is missing, of an unknown kind, or malformed.
    """
    p = Path(path)
    if not p.exists():
        raise MotionFormatError("no such file", p)
    if p.is_dir():
        raise MotionFormatError("is a folder, not a motion file", p)
    reader = reader_for(p)
    if reader is None:
        ext = p.suffix.lower()
        owner = next((r for r in READERS.values() if ext in r.companions), None)
        if owner is not None:
            raise MotionFormatError(f"an {ext} holds no motion, it goes beside {owner.name} motion files: give its "
                                    f"{'/'.join(owner.extensions)} motion file", p)
        sniffed = [r.name for r in READERS.values() if ext in r.extensions]
        what = f": the {' and '.join(sniffed)} reader of {ext} files does not take its content" if sniffed else ""
        raise MotionFormatError(f"unknown motion format{what} (expected {formats_expected()})", p)
    motion = reader.read(p, asf=asf, unit_m=unit_m, fps=fps)
    if not isinstance(motion, Motion):
        raise MotionFormatError(f"the {reader.name!r} reader returned a {type(motion).__name__}, not a Motion", p)
    return motion


def find_asf(amc: str | Path, asf: str | Path | None = None) -> Path:
    """The skeleton file of an AMC motion (see the module docstring)."""
    amc = Path(amc)
    if asf is not None:
        asf = Path(asf)
        if not asf.is_file():
            raise MotionFormatError("no such ASF file (given with --asf or a source's `asf:`)", asf)
        return asf
    same = amc.with_suffix(".asf")
    if same.is_file():
        return same
    for alt in (amc.with_suffix(".ASF"),):
        if alt.is_file():
            return alt
    candidates = sorted(q for q in amc.parent.glob("*") if q.suffix.lower() == ".asf")
    if len(candidates) == 1:
        return candidates[0]
    if not candidates:
        raise MotionFormatError(
            f"no skeleton for this AMC: no {same.name} and no .asf in its folder; give one with --asf "
            "(inspect, synth-sketches) or as the source's `asf:` (a build-db config)", amc)
    names = ", ".join(c.name for c in candidates)
    raise MotionFormatError(f"no {same.name} and several .asf files in its folder ({names}); pick one with --asf "
                            "(inspect, synth-sketches) or as the source's `asf:` (a build-db config)", amc)


def _read_bvh(path: Path, *, unit_m: float | None = None, **_) -> Motion:
    return read_bvh(path, unit_m=unit_m)


def _read_amc(path: Path, *, asf: str | Path | None = None, unit_m: float | None = None,
              fps: float | None = None, **_) -> Motion:
    return read_amc(path, find_asf(path, asf), fps=120.0 if fps is None else fps, unit_m=unit_m)


def _read_deepmimic(path: Path, **_) -> Motion:
    return read_deepmimic(path)


register_reader("bvh", [".bvh"], _read_bvh)
register_reader("asf/amc", [".amc"], _read_amc, description=".amc (with its .asf)", companions=[".asf"])
register_reader("deepmimic", [".txt", ".json"], _read_deepmimic, is_deepmimic_file,
                description="a DeepMimic .txt/.json")
