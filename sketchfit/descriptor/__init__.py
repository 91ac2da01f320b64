"""The angular-radial partition (ARP) descriptor: from rasters, or raster-free from segments and
polylines; poses to their 8 descriptors."""

from __future__ import annotations

from .arp import ARPConfig, dist2, normalize
from .softbin import arp_from_polylines, arp_from_segments

__all__ = ["ARPConfig", "arp_from_polylines", "arp_from_segments", "dist2", "normalize"]
