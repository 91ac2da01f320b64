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
        runs: G ``(start, stop)``: the rows of bin g.
        near_runs: ``(start, stop, g)``: consecutive rows whose nearer grid radius is g
            (``bin`` or ``bin + 1``: the LSH queries; :attr:`near` per entry).
    """

    implied: torch.Tensor
    alpha: torch.Tensor
    bin: torch.Tensor
    radii: torch.Tensor
    runs: tuple[tuple[int, int], ...]
    near_runs: tuple[tuple[int, int, int], ...]

    @classmethod
    def build(cls, trunk_px: float, entry_trunk_px: torch.Tensor, radius_px: float) -> ScaleGrid:
        """The grid of a sketch whose trunk is ``trunk_px`` canvas pixels long.

        Every ``(P,)`` array is made with as few fresh tensors as can be (at a million
        entries each costs its page faults: 19 ms a grid before, measured here).

        Args:
            trunk_px: the sketch's trunk length, canvas pixels.
            entry_trunk_px: ``(P,)`` the entries' projected trunk lengths, image pixels,
                ascending.
            radius_px: the ARP radius of the database's image frame, image pixels.
        """
        lo, hi = SCALE_RANGE
        implied = entry_trunk_px.clamp_min(1e-3).reciprocal_().mul_(trunk_px).clamp_(lo, hi)  # (P,)
        step = math.log(SCALE_GRID_STEP)
        t = implied.div(lo).log_().div_(step)
        base = torch.floor(t)
        g_lo = int(base.min())
        alpha = t.sub_(base).float()
        bins = base.sub_(g_lo).long()
        g_count = int(bins.max()) + 1 if bins.numel() else 1
        radii = lo * torch.exp(torch.arange(g_lo, g_lo + g_count + 1, dtype=torch.float64) * step) * radius_px
        # the scale falls along the rows: each bin is one run of rows, the last bin first
        counts = torch.bincount(bins, minlength=g_count)
        ends = torch.cumsum(counts.flip(0), 0).tolist()
        starts = [0] + ends[:-1]
        runs = tuple((starts[g_count - 1 - g], ends[g_count - 1 - g]) for g in range(g_count))
        return cls(implied, alpha, bins, radii, runs, _near_runs(runs, alpha))

    @property
    def near(self) -> torch.Tensor:
        """``(P,)`` long, each entry's nearer grid radius (``bin`` or ``bin + 1``), as
        :attr:`near_runs` says."""
        if not self.near_runs:
            return torch.zeros(0, dtype=torch.long)
        a, b, g = (torch.tensor(c, dtype=torch.long) for c in zip(*self.near_runs))
        return torch.repeat_interleave(g, b - a)

    @property
    def num_bins(self) -> int:
        """G: the bins in use (the grid has G + 1 radii)."""
        return len(self.runs)


def falls_below(alpha: torch.Tensor, cuts: torch.Tensor) -> list[int]:
    """Where a bin's run of ``alpha`` (falling along it) first drops below each of ``cuts``
    ``(n,)`` (falling): the count of its leading values ``>= cut``, per cut."""
    return torch.searchsorted(-alpha, -cuts, right=True).tolist()


def _near_runs(runs: tuple[tuple[int, int], ...], alpha: torch.Tensor) -> tuple[tuple[int, int, int], ...]:
    """``(start, stop, g)`` of the rows whose nearer grid radius is g: in bin g's run, the rows
    with ``alpha >= 0.5`` (they come first: ``alpha`` falls along a run) are nearer radius
    g + 1, the rest radius g; neighbouring pieces of one radius are one run."""
    out: list[list[int]] = []
    half = torch.tensor([0.5])
    for g in range(len(runs) - 1, -1, -1):  # the rows' order: the last bin first
        a, b = runs[g]
        if b <= a:
            continue
        k = a + falls_below(alpha[a:b], half)[0]
        for s, e, v in ((a, k, g + 1), (k, b, g)):
            if e <= s:
                continue
            if out and out[-1][2] == v and out[-1][1] == s:
                out[-1][1] = e
            else:
                out.append([s, e, v])
    return tuple((s, e, v) for s, e, v in out)
