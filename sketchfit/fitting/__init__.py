"""Sketch files to poses: the one fitter (:class:`Fitter`), batch fitting, synthetic sketches
with ground truth, evaluation against it, overlays."""

from __future__ import annotations

from .batch import FitConfig, load_fit_config, run_fit
from .fitter import FitSettings, Fitter, objective_for, refine_candidates

__all__ = ["FitConfig", "FitSettings", "Fitter", "load_fit_config", "objective_for", "refine_candidates", "run_fit"]
