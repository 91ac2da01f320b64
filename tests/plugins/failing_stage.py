"""A refinement stage with a bug: it raises a ``RuntimeError``. Every fitting worker (the batch
pool, the Dask task, the app's fitting process and thread) must report it in the same words
(tests/fitting/test_worker.py)."""

from __future__ import annotations

from dataclasses import dataclass

from sketchfit.refine import register_stage


@register_stage
@dataclass(frozen=True)
class Explode:
    name = "explode"

    def __call__(self, objective, seeds, free, generator, budget_s=None):
        raise RuntimeError("kaboom in a researcher's stage")
