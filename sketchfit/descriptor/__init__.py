"""The angular-radial partition (ARP) descriptor: from rasters, or raster-free from segments and
polylines; poses to their 8 descriptors; :class:`Descriptor`, the one object the database,
retrieval and refinement describe with, and its variants by name."""

from __future__ import annotations

from .arp import ARPConfig, dist2, normalize
from .descriptor import DESCRIPTORS, Descriptor, as_descriptor, descriptor_for, register_descriptor
from .softbin import arp_from_polylines, arp_from_segments

__all__ = ["ARPConfig", "DESCRIPTORS", "Descriptor", "arp_from_polylines", "arp_from_segments", "as_descriptor",
           "descriptor_for", "dist2", "normalize", "register_descriptor"]
