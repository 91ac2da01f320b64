"""What retrieval hands refinement: :class:`Retrieval`, one frozen record (as PyTorch3D's
rasterizer hands its shader ``Fragments``).

A sketch's retrieval ends with its strokes by part, each in its chain's order, the canvas,
the descriptor's top list after every stroke and the final candidates (that list re-ranked
by the strokes' geometry). Refinement needs nothing else: its objective is built from the
record (:meth:`~sketchfit.refine.objective.SketchObjective.from_retrieval`, in the frame of
the best final candidate, :meth:`Retrieval.frame`) and its seeds are the record's
(:attr:`Retrieval.seeds`), so nothing after retrieval goes back to the session.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch

from ..core import skeleton as sk
from ..formats.records import Candidate
from ..render.frames import CanvasFrame, ImageFrame


@dataclass(frozen=True, eq=False)
class Retrieval:
    """One sketch's retrieval.

    Attributes:
        strokes: ``{part index: (N, 2) float64 canvas pixels}``, every drawn part's stroke in
            its chain's order (:func:`~sketchfit.retrieval.orient.orient`), whichever end it was
            drawn from.
        canvas_px: the canvas ``(width, height)``.
        lists: the descriptor's top list after each stroke, in drawing order, best first.
        final: the final candidates, best first (the last top list re-ranked, or that list).
        parts: the part of each stroke, in drawing order (free-order sketches: as inferred or
            labelled).
    """

    strokes: Mapping[int, torch.Tensor]
    canvas_px: tuple[int, int]
    lists: tuple[tuple[Candidate, ...], ...]
    final: tuple[Candidate, ...]
    parts: tuple[str, ...]

    def __post_init__(self) -> None:
        if not self.final:
            raise ValueError("a retrieval needs at least one final candidate")
        if len(self.lists) != len(self.parts):
            raise ValueError(f"one top list per stroke: {len(self.lists)} lists for {len(self.parts)} strokes")
        bad = sorted(set(self.strokes) - set(range(sk.NUM_PARTS)))
        if bad:
            raise ValueError(f"stroke parts are indices 0..{sk.NUM_PARTS - 1}, got {bad}")

    @property
    def top(self) -> Candidate:
        """The best final candidate (its frame is the objective's)."""
        return self.final[0]

    @property
    def seeds(self) -> tuple[Candidate, ...]:
        """The refinement's seeds: the final candidates, then the top lists after the earlier
        strokes, latest first, each entry once (:func:`seed_candidates`)."""
        return tuple(seed_candidates(list(self.lists[:-1]) + [list(self.final)]))

    def frame(self, image: ImageFrame) -> CanvasFrame:
        """Where the best final candidate sits on the canvas: its pelvis at the candidate's
        centre, the database's image frame ``image`` at the candidate's scale."""
        w, h = self.canvas_px
        return CanvasFrame(w, h, tuple(self.top.centre), self.top.scale, image=image)


def seed_candidates(top_lists) -> list[Candidate]:
    """The seeds of the paper's PSO from the top lists after each stroke: the final list
    first, then the lists after the earlier strokes, latest first; each entry once."""
    seen: set[int] = set()
    out = []
    for lst in reversed(list(top_lists)):
        for c in lst:
            if c.entry not in seen:
                seen.add(c.entry)
                out.append(c)
    return out
