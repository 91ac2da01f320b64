"""Files and records: strict JSON, DESIGN.md's records (candidates, poses, results, truth), the
sketch file, atomic writes, GLB."""

from __future__ import annotations

from .records import Candidate, DepthAlternative, FitResult, PoseRecord, Truth
from .sketch import Sketch, Stroke, load_sketch, save_sketch

__all__ = ["Candidate", "DepthAlternative", "FitResult", "PoseRecord", "Sketch", "Stroke", "Truth", "load_sketch",
           "save_sketch"]
