"""Pose refinement seeded from retrieval: the paper's particle swarm and gradient polish."""

from __future__ import annotations

from .pipeline import METHODS, RefineConfig, refine

__all__ = ["METHODS", "RefineConfig", "refine"]
