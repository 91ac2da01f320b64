"""From joints to pixels: image and canvas frames, views, hard and soft stick rasters, and the
skinned mannequin of a pose as GLB (:mod:`sketchfit.render.body_mesh`, :mod:`sketchfit.render.mannequin`)."""

from __future__ import annotations

from .frames import ImageFrame
from .views import ViewSet, fixed_views

__all__ = ["ImageFrame", "ViewSet", "fixed_views"]
