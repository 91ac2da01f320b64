"""A descriptor variant written outside the package, as a researcher would: the ARP's bins
compressed by ``log1p`` before the usual centring and scaling (ink-heavy bins count less).
Registering it is all it takes to build a database with it, retrieve from that database and
refine against it (tests/database/test_descriptor_variant.py)."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from sketchfit.descriptor import Descriptor, normalize, register_descriptor


@register_descriptor
@dataclass(frozen=True)
class LogARP(Descriptor):
    """The ARP with each bin's ink ``log1p``-compressed, then normalised as usual."""

    name = "toy-log-arp"

    def normalize(self, desc: torch.Tensor) -> torch.Tensor:
        return normalize(torch.log1p(desc.clamp_min(0)))
