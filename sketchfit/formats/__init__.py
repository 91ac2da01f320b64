"""Files and records: the sketch file, atomic writes, GLB."""

from __future__ import annotations

from .sketch import Sketch, Stroke, load_sketch, save_sketch

__all__ = ["Sketch", "Stroke", "load_sketch", "save_sketch"]
