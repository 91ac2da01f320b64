"""From joints to pixels: image and canvas frames, views, hard and soft stick rasters."""

from __future__ import annotations

from .frames import ImageFrame
from .views import ViewSet, fixed_views

__all__ = ["ImageFrame", "ViewSet", "fixed_views"]
