"""The pose database: its build config, the build stages, the table, storage, pose selection and
the LSH index the retrieval session uses."""

from __future__ import annotations

from .build import build_database
from .config import DatabaseConfig, LSHConfig, SourceConfig, ViewConfig, load_database_config
from .store import default_database, default_database_path, load_database, save_database
from .table import DatabaseError, PoseDatabase

__all__ = ["DatabaseConfig", "DatabaseError", "LSHConfig", "PoseDatabase", "SourceConfig", "ViewConfig", "build_database", "default_database", "default_database_path", "load_database", "load_database_config", "save_database"]
