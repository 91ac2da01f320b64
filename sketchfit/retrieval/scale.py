"""The scale grid: at which scale each database entry is compared with a sketch.

If the sketch were entry j, its trunk would be entry j's projected trunk (stored in the
database, :attr:`~sketchfit.database.table.PoseDatabase.entry_trunk_px`) times the
sketch's scale, so entry j's *implied* scale is the sketch's trunk length over entry j's.
Each stroke is described once per radius of a geometric grid (steps of 10 %), and entry j,
between grid radii c_j and c_j + 1 (``alpha_j`` of the way, in log scale), is scored
against the stroke's descriptor interpolated between the two
(:func:`sketchfit.retrieval.kernel.combine`). The database keeps its entries sorted by
projected trunk length (ascending), so implied scales fall along the rows and the
entries of one grid bin are one contiguous run of rows (the bins descend along them).

Glossary: P entries, G grid bins (G + 1 radii).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

#: the geometric grid of scales (sketch pixels per database pixel) entries are compared at
SCALE_GRID_STEP = 1.1
SCALE_RANGE = (0.15, 6.0)


@dataclass(frozen=True, eq=False)
class ScaleGrid:
    """Where every entry of a database sits on the scale grid, for one sketch trunk length.

    Attributes:
        implied: ``(P,)`` each entry's scale (sketch pixels per database pixel), clamped
            to :data:`SCALE_RANGE`.
        alpha: ``(P,)`` float32, where the entry lies between grid radii ``bin`` and
            ``bin + 1`` (0 to 1, in log scale).
        bin: ``(P,)`` long, the grid bin of each entry (0 to G - 1).
        radii: ``(G + 1,)`` float64, the grid radii in canvas pixels (the ARP radius of
            the database's image frame times each grid scale).
        near: ``(P,)`` long, each entry's nearer grid radius (``bin`` or ``bin + 1``: the
            LSH queries).
        runs: G ``(start, stop)``: the rows of bin g.
        near_runs: ``(start, stop, g)``: consecutive rows whose nearer grid radius is g.
    """

    implied: torch.Tensor
    alpha: torch.Tensor
    bin: torch.Tensor
    radii: torch.Tensor
    near: torch.Tensor
    runs: tuple[tuple[int, int], ...]
    near_runs: tuple[tuple[int, int, int], ...]

    @classmethod
    def build(cls, trunk_px: float, entry_trunk_px: torch.Tensor, radius_px: float) -> ScaleGrid:
        """The grid of a sketch whose trunk is ``trunk_px`` canvas pixels long.

        Args:
            trunk_px: the sketch's trunk length, canvas pixels.
            entry_trunk_px: ``(P,)`` the entries' projected trunk lengths, image pixels,
                ascending.
            radius_px: the ARP radius of the database's image frame, image pixels.
        """
        lo, hi = SCALE_RANGE
        implied = (trunk_px / entry_trunk_px.clamp_min(1e-3)).clamp(lo, hi)  # (P,)
        step = math.log(SCALE_GRID_STEP)
        t = torch.log(implied / lo) / step
        base = torch.floor(t)
        g_lo = int(base.min())
        alpha = (t - base).float()
        bins = (base - g_lo).long()
        g_count = int(bins.max()) + 1 if bins.numel() else 1
        radii = lo * torch.exp(torch.arange(g_lo, g_lo + g_count + 1, dtype=torch.float64) * step) * radius_px
        near = bins + (alpha >= 0.5).long()
        # the scale falls along the rows: each bin is one run of rows, the last bin first
        counts = torch.bincount(bins, minlength=g_count)
        ends = torch.cumsum(counts.flip(0), 0).tolist()
        starts = [0] + ends[:-1]
        runs = tuple((starts[g_count - 1 - g], ends[g_count - 1 - g]) for g in range(g_count))
        vals, n_counts = torch.unique_consecutive(near, return_counts=True)
        ends = torch.cumsum(n_counts, 0).tolist()
        near_runs = tuple((a, b, int(v)) for a, b, v in zip([0] + ends[:-1], ends, vals.tolist()))
        return cls(implied, alpha, bins, radii, near, runs, near_runs)

    @property
    def num_bins(self) -> int:
        """G: the bins in use (the grid has G + 1 radii)."""
        return len(self.runs)
