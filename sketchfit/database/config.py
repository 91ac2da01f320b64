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
    (searched recursively for .bvh / .amc / DeepMimic .txt) otherwise."""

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
    the trade-off for a database)."""

    enabled: bool = False
    k: int = 14
    L: int = 16
    U: float = 2.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("k", "L"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 64:
                raise ValueError(f"lsh.{name} must be an integer in [1, 64], got {v!r}")
        if not (math.isfinite(self.U) and self.U > 0):
            raise ValueError(f"lsh.U must be a positive number, got {self.U}")


@dataclass(frozen=True)
class DatabaseConfig:
    """Everything a database build depends on (stored in the file)."""

    sources: tuple[SourceConfig, ...] = (SourceConfig(),)
    selection: SelectionConfig = SelectionConfig(threshold_m2=0.002)
    mirror: bool = True
    views: ViewConfig = ViewConfig()
    descriptor: ARPConfig = ARPConfig()
    categories: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_CATEGORIES))
    lsh: LSHConfig = LSHConfig()

    def __post_init__(self) -> None:
        if not self.sources:
            raise ValueError("a database needs at least one source")


def load_database_config(path: str | Path) -> DatabaseConfig:
    """Read a database build config (YAML/TOML); unknown keys and wrong types are errors."""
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
    return dataclasses.replace(cfg, sources=tuple(fixed))
