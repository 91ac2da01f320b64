"""Benchmark-only code, outside the product path and still tested: brute-force search, the
general p-stable LSH index and its tuner."""

from __future__ import annotations

from .exact import ExactIndex, recall
from .lsh import LSHIndex
from .tune import LSHTuning, noisy_queries, tune_lsh

__all__ = ["ExactIndex", "LSHIndex", "LSHTuning", "noisy_queries", "recall", "tune_lsh"]
