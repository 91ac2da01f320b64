"""Everything a database build depends on: its sources, pose selection, mirroring, views,
descriptor resolution, categories and LSH settings (stored in the database file).

Loaded strictly from YAML or TOML (:func:`load_database_config`; an unknown key is an error).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from ..descriptor.arp import ARPConfig
from .selection import DEFAULT_CATEGORIES, SelectionConfig


@dataclass(frozen=True)
class SourceConfig:
    """One mocap source. ``path`` None: the embedded DeepMimic clips; a file or a folder
    otherwise, searched recursively for the files a registered reader takes
    (:func:`sketchfit.mocap.load.motion_files`)."""

    path: str | None = None
    map: str | None = None
    asf: str | None = None
    unit_m: float | None = None
    fps: float | None = None
    category: str | None = None


@dataclass(frozen=True)
class ViewConfig:
    """``fixed``: ``yaws`` evenly spaced yaws x ``pitches``; ``optimal``: the ``k`` best per pose."""

    mode: str = "fixed"
    yaws: int = 12
    pitches: tuple[float, ...] = (0.0, 20.0)
    k: int = 4

    def __post_init__(self) -> None:
        if self.mode not in ("fixed", "optimal"):
            raise ValueError(f"views.mode must be 'fixed' or 'optimal', got {self.mode!r}")


@dataclass(frozen=True)
class LSHConfig:
    """p-stable LSH of each part's descriptors (:class:`sketchfit.database.lsh.RangeLSHIndex`),
    for the retrieval session's ``index="lsh"``: a stroke's candidates are the entries
    sharing a bucket with it in that part's index (at each entry's own radius), and
    entries met by any stroke so far compete by their exact score. The defaults (k = 14
    functions per table, L = 16 tables, bucket width U = 2 on unit descriptors) measured
    recall@20 0.97 against the exact session on the 100k benchmark database, scoring 7%
    of its part rows; k = 12 gives 0.99 at 11% (``scripts/tune_session_lsh.py`` prints
    the trade-off for a database). ``part_k``: one k per part instead (trunk first), for
    databases where the parts' descriptors spread differently: at a million entries the
    trunk's k = 14 buckets hold 19% of the entries, the arms' 0.7%.

    ``enabled: auto`` builds the index when the database has :data:`AUTO_LSH_ENTRIES` entries
    or more (:meth:`DatabaseConfig.resolved`)."""

    enabled: bool | str = False
    k: int = 14
    L: int = 16
    U: float = 2.0
    seed: int = 0
    part_k: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        _check_enabled("lsh", self.enabled)
        for name in ("k", "L"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 64:
                raise ValueError(f"lsh.{name} must be an integer in [1, 64], got {v!r}")
        if self.part_k and (len(self.part_k) != 7 or not all(
                isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= 64 for v in self.part_k)):
            raise ValueError(f"lsh.part_k must be 7 integers in [1, 64] (one per part, trunk first), got {self.part_k!r}")
        if not (math.isfinite(self.U) and self.U > 0):
            raise ValueError(f"lsh.U must be a positive number, got {self.U}")

    def part(self, k: int) -> int:
        """The functions per table of part ``k``'s index: ``part_k[k]``, or ``k`` for every part."""
        return self.part_k[k] if self.part_k else self.k


@dataclass(frozen=True)
class FirstStageConfig:
    """A compact copy of the part descriptors for large databases
    (:class:`sketchfit.database.compact.FirstStage`): each part's descriptors projected on
    their ``dims`` principal components (fitted on up to ``sample`` rows), float16. The
    retrieval session ranks with them first and re-scores its best ``survivors`` entries
    exactly from the full descriptors, which it then reads only for those rows.

    ``enabled: auto`` builds it with the LSH index when the database has
    :data:`AUTO_FIRST_STAGE_ENTRIES` entries or more (:meth:`DatabaseConfig.resolved`)."""

    enabled: bool | str = False
    dims: int = 128
    sample: int = 65536

    def __post_init__(self) -> None:
        _check_enabled("first_stage", self.enabled)
        for name, low in (("dims", 1), ("sample", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"first_stage.{name} must be an integer >= {low}, got {v!r}")


#: ``enabled: auto``: an LSH index from this many entries (at 100k it scores 7 % of the part
#: rows at recall@20 0.97; below, the exact scan of a part takes a few milliseconds)
AUTO_LSH_ENTRIES = 50_000
#: ``enabled: auto``: a first stage from this many entries (the full descriptors pass 1.7 GB: more
#: than a stroke can read in milliseconds or a process should hold; at 1M they are 8.6 GB)
AUTO_FIRST_STAGE_ENTRIES = 200_000


def _check_enabled(section: str, v) -> None:
    if not (isinstance(v, bool) or v == "auto"):
        raise ValueError(f"{section}.enabled must be true, false or auto, got {v!r}")


@dataclass(frozen=True)
class GraphConfig:
    """A graph index (HNSW over the first stage: :class:`sketchfit.database.graph.GraphIndex`)
    as the candidate generator of each crowded part: one whose LSH buckets admit, on average
    over a sample of ``sample`` entries, more than ``max_share`` of all rows (measured at build
    time). Needs the LSH index and the first stage. ``k``: candidates per grid radius."""

    enabled: bool = False
    max_share: float = 0.02
    sample: int = 256
    k: int = 512

    def __post_init__(self) -> None:
        if not (isinstance(self.max_share, (int, float)) and 0.0 <= self.max_share <= 1.0):
            raise ValueError(f"graph.max_share must be a share between 0 and 1, got {self.max_share!r}")
        for name, low in (("sample", 1), ("k", 1)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < low:
                raise ValueError(f"graph.{name} must be an integer >= {low}, got {v!r}")


@dataclass(frozen=True)
class DatabaseConfig:
    """Everything a database build depends on (stored in the file).

    ``plugins``: modules (or ``.py`` files, relative to the config file) the build imports
    first, in every worker too: they register the mocap readers
    (:func:`sketchfit.mocap.load.register_reader`) of formats the sources hold. Loading a
    database file imports none of them.
    """

    sources: tuple[SourceConfig, ...] = (SourceConfig(),)
    selection: SelectionConfig = SelectionConfig(threshold_m2=0.002)
    mirror: bool = True
    views: ViewConfig = ViewConfig()
    descriptor: ARPConfig = ARPConfig()
    categories: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_CATEGORIES))
    lsh: LSHConfig = LSHConfig()
    first_stage: FirstStageConfig = FirstStageConfig()
    graph: GraphConfig = GraphConfig()
    plugins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.plugins, tuple) or not all(isinstance(m, str) and m for m in self.plugins):
            raise ValueError(f"plugins must be a list of module names or .py files, got {self.plugins!r}")
        if self.first_stage.enabled and self.first_stage.dims > self.descriptor.size:
            raise ValueError(f"first_stage.dims ({self.first_stage.dims}) exceeds the descriptor length "
                             f"({self.descriptor.size})")
        if not self.sources:
            raise ValueError("a database needs at least one source")
        if self.graph.enabled and not (self.lsh.enabled and self.first_stage.enabled):
            raise ValueError("graph.enabled needs lsh.enabled and first_stage.enabled (the graph indexes the first "
                             "stage of the parts whose LSH buckets are crowded)")

    def resolved(self, entries: int) -> DatabaseConfig:
        """This config with every ``enabled: auto`` decided for a database of ``entries``
        entries (what a build stores: the file says what it holds).

        Raises:
            ValueError: a graph asked for where ``auto`` chose no LSH index or first stage.
        """
        lsh = self.lsh.enabled if self.lsh.enabled != "auto" else entries >= AUTO_LSH_ENTRIES
        fs = self.first_stage.enabled
        fs = lsh and entries >= AUTO_FIRST_STAGE_ENTRIES if fs == "auto" else fs
        if self.graph.enabled and not (lsh and fs):
            raise ValueError(f"graph.enabled needs an LSH index and a first stage, and 'auto' built "
                             f"{'neither' if not (lsh or fs) else 'no LSH index' if not lsh else 'no first stage'} "
                             f"for {entries} entries")
        return dataclasses.replace(self, lsh=dataclasses.replace(self.lsh, enabled=lsh),
                                   first_stage=dataclasses.replace(self.first_stage, enabled=fs))


def load_database_config(path: str | Path) -> DatabaseConfig:
    """Read a database build config (YAML/TOML); unknown keys and wrong types are errors.
    Relative source paths and plugin files are relative to the config file."""
    from ..config import load_config

    cfg = load_config(path, DatabaseConfig)
    # relative source paths are relative to the config file
    base = Path(path).resolve().parent
    fixed = []
    for s in cfg.sources:
        repl = {}
        for key in ("path", "map", "asf"):
            v = getattr(s, key)
            if v is not None and not Path(v).is_absolute():
                repl[key] = str(base / v)
        fixed.append(dataclasses.replace(s, **repl))
    plugins = tuple(str(base / m) if m.endswith(".py") and not Path(m).is_absolute() else m for m in cfg.plugins)
    return dataclasses.replace(cfg, sources=tuple(fixed), plugins=plugins)
