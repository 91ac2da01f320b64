"""Retrieval by partial matching, stroke by stroke: :class:`RetrievalSession`."""

from __future__ import annotations

from .session import RetrievalSession

__all__ = ["RetrievalSession"]
