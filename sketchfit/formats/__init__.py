"""Files and records: strict JSON, DESIGN.md's records (candidates, poses, results, truth), the
sketch file, atomic writes."""

from __future__ import annotations

from .records import Candidate, DepthAlternative, FitResult, PoseRecord, Truth
from .sketch import Sketch, Stroke
from .sketchfile import dumps_sketch, load_sketch, parse_sketch, save_sketch

__all__ = ["Candidate", "DepthAlternative", "FitResult", "PoseRecord", "Sketch", "Stroke", "Truth", "dumps_sketch",
           "load_sketch", "parse_sketch", "save_sketch"]
