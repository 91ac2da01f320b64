"""The refinement objective: how well poses fit a sketch (the paper's eq. 5 as a score to maximise).

:class:`SketchObjective` is the partial-matching score over the strokes drawn, normalised
by the weights of those strokes: the weighted mean correlation ``dist2`` between each
drawn stroke's ARP descriptor and the same part of the pose's stick figure, both
described on the canvas around the sketch's pelvis at the frame's radius. 1 is a perfect
fit. It is batched (B poses in one tensor pass: FK -> projection -> raster-free ARP of the
15 segments -> D) and differentiable.

It is built from what the sketch gives, nothing else: the strokes, a
:class:`~sketchfit.render.frames.CanvasFrame` (where the figure sits on the canvas, and at
which scale), the part weights and the descriptor (the database's:
:class:`~sketchfit.descriptor.descriptor.Descriptor`, which describes the strokes and the
rendered poses alike). It is immutable and pure: scoring counts nothing (the stages count
their evaluations). It and :class:`Fitness` declare
:class:`~sketchfit.refine.stage.ChamferObjective`: the call convention a stage relies on
(:class:`~sketchfit.refine.stage.Objective`).

A pose here is ``(16, 3)`` intrinsic XZY Euler angles in radians (the joint-limit
parametrisation of :mod:`sketchfit.core.skeleton`); row 0 is the root orientation in the
sketch's camera frame (x right, y up, z towards the viewer), so a pose is rendered by
forward kinematics and the frame's orthographic projection, without a view.

Glossary: B poses, J = 16 joints, K drawn parts, D descriptor length.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import torch

from ..core import skeleton as sk
from ..core.kinematics import forward_kinematics_euler
from ..core.pose import pose_limits
from ..descriptor.arp import ARPConfig
from ..descriptor.descriptor import Descriptor, as_descriptor
from ..errors import SketchfitError
from ..render.frames import CanvasFrame, ImageFrame
from ..render.polylines import chamfer, corners, resample
from ..render.sticks import segment_parts, stick_segments
from .stage import ChamferObjective

if TYPE_CHECKING:
    from ..retrieval.record import Retrieval
    from .prior import PosePrior

#: stroke samples the chamfer term compares with each projected part
CHAMFER_SAMPLES = 32


#: every part weighs the same (the objective's default)
EQUAL_WEIGHTS = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)


@dataclass(frozen=True, eq=False)
class SketchObjective(ChamferObjective):
    """The partial-matching score of poses against a sketch (see the module docstring).

    Args:
        strokes: ``{part index: (N, 2) canvas points}`` of the drawn strokes (copied, float64).
        frame: where the sketch's figure sits on its canvas: the pelvis at ``centre_px``,
            the ARP radius ``frame.radius_px``, ``frame.px_per_m`` pixels per metre.
        weights: the 7 part weights (only the drawn parts' count; renormalised).
        descriptor: what describes strokes and poses: the database's
            (:attr:`~sketchfit.database.table.PoseDatabase.descriptor`); ARP settings: the
            default descriptor over them.

    Attributes:
        parts: the drawn parts, ascending; w: ``(K,)`` their normalised weights.
        queries: ``(K, D)`` the strokes' descriptors.
        descriptor: the descriptor given, with a fixed number of ink samples per segment
            (:meth:`~sketchfit.descriptor.descriptor.Descriptor.sampled_for`).
    """

    strokes: dict[int, torch.Tensor]
    frame: CanvasFrame
    weights: tuple[float, ...] = EQUAL_WEIGHTS
    descriptor: Descriptor = field(default_factory=Descriptor)

    takes_placement = True

    def __post_init__(self) -> None:
        if not self.strokes:
            raise SketchfitError("the sketch has no stroke: nothing to refine against")
        strokes = {int(k): torch.as_tensor(v, dtype=torch.float64).detach().clone() for k, v in self.strokes.items()}
        parts = tuple(sorted(strokes))
        w = torch.tensor([self.weights[k] for k in parts], dtype=torch.float64)
        if not (w >= 0).all() or float(w.sum()) <= 0:
            raise ValueError(f"part weights of the drawn strokes must be >= 0 and not all 0, got {w.tolist()}")
        # a fixed number of ink samples per segment (the longest bone's need at this radius),
        # so that a pose's score does not depend on the other poses of its batch
        image = self.frame.image
        longest = max(math.dist((0.0, 0.0, 0.0), o) for o in sk.REST_OFFSETS_M) * image.px_per_m / image.radius_px
        desc = as_descriptor(self.descriptor).sampled_for(longest)
        queries = torch.stack([
            desc.describe_polylines([strokes[p]], self.frame.centre_px, self.frame.radius_px, self.frame.size_px)
            for p in parts])  # (K, D)
        samples = {p: resample(v, CHAMFER_SAMPLES) for p, v in strokes.items()}
        bends = {p: corners(v) for p, v in strokes.items()}
        for name, value in (("strokes", strokes), ("parts", parts), ("w", w / w.sum()), ("descriptor", desc),
                            ("queries", queries), ("samples", samples), ("corners", bends),
                            ("_chains", chain_table(parts, samples, bends))):
            object.__setattr__(self, name, value)

    @property
    def arp(self) -> ARPConfig:
        """The ARP settings the descriptor describes with (its fixed sampling included)."""
        return self.descriptor.arp

    @classmethod
    def from_retrieval(cls, retrieval: Retrieval, image: ImageFrame, descriptor: Descriptor | ARPConfig,
                       weights: tuple[float, ...] | None = None) -> SketchObjective:
        """The objective of a retrieved sketch (:class:`~sketchfit.retrieval.record.Retrieval`):
        its strokes, in the frame of its best final candidate on the database's image frame
        ``image``, with the database's ``descriptor`` (default weights: equal)."""
        return cls(dict(retrieval.strokes), retrieval.frame(image),
                   tuple(weights) if weights is not None else EQUAL_WEIGHTS, descriptor)

    def joints(self, x: torch.Tensor) -> torch.Tensor:
        """Poses ``(B, 16, 3)`` -> camera-frame joints ``(B, 16, 3)`` metres, pelvis at 0."""
        return forward_kinematics_euler(x)

    def pixels(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """Poses ``(B, 16, 3)`` -> canvas joints ``(B, 16, 2)``.

        Args:
            placement: optional ``(3,)`` or ``(B, 3)``: ``(log scale, dx, dy)`` of the figure
                about the frame's centre (canvas px): the sketch's own scale and shift, beside
                the retrieved entry's (None: none, as zeros); or ``(3 + 16,)`` / ``(B, 3 + 16)``
                with the drawing's own bone lengths as well: the log scale of each joint's
                offset from its parent (:func:`figure_placement` keeps the first three).
        """
        if placement is None:
            return self.frame.project(self.joints(x))
        pl = placement.to(x).reshape(-1, placement.shape[-1])
        if pl.shape[-1] > 3:  # and the drawn length of each bone: log scale of each joint's offset
            px = self.frame.project(forward_kinematics_euler(x, bone_scale=torch.exp(pl[:, 3:]).expand(x.shape[0], -1)))
        else:
            px = self.frame.project(self.joints(x))
        c = px.new_tensor(self.frame.centre_px)
        return c + (px - c) * torch.exp(pl[:, 0])[:, None, None] + pl[:, None, 1:3]

    def part_scores(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """dist2 of each drawn part, ``(B, K)`` (K drawn parts, ascending part index)."""
        return self.part_scores_at(self.pixels(x, placement))

    def part_scores_at(self, px: torch.Tensor) -> torch.Tensor:
        """:meth:`part_scores` of canvas joints ``(B, 16, 2)`` (:meth:`pixels`)."""
        seg = stick_segments(px)
        d = self.descriptor.describe_segments(seg, self.frame.centre_px, self.frame.radius_px, segment_parts(),
                                              sk.NUM_PARTS)[:, list(self.parts)]  # (B, K, D)
        return (d * self.queries.to(d)).sum(-1)

    def __call__(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """Scores ``(B,)`` of poses ``(B, 16, 3)``; higher is better, 1 is perfect."""
        return self.part_scores(x, placement) @ self.w.to(x)

    def evidence(self, x: torch.Tensor, placement: torch.Tensor | None = None, eps_px: float = 2.0,
                 direction_share: float = 0.0) -> torch.Tensor:
        """How far the projected joints lie from where the strokes put them, in R, ``(B,)``.

        Each stroke is a known chain of joints: it is cut at the arc-length fractions of the
        pose's own projected bone lengths, interior joints move to a corner of the stroke near
        their cut (:func:`joint_evidence`), and every joint of the chain is pulled towards
        where the stroke puts it. Distances are robust (Charbonnier,
        ``sqrt(d^2 + eps^2) - eps``) and averaged over the drawn chains' joints.

        ``direction_share`` of the term compares directions instead of places: each projected
        bone's distance from the ray of its drawn bone (from the bone's start joint), so that a
        bone drawn too long or too short pulls the pose by its direction only. People get
        directions right far more often than lengths (a drawn length error moves every joint
        below it; it turns no bone).
        """
        return self.evidence_at(self.pixels(x, placement), eps_px, direction_share)

    def evidence_at(self, px: torch.Tensor, eps_px: float = 2.0, direction_share: float = 0.0) -> torch.Tensor:
        """:meth:`evidence` of canvas joints ``(B, 16, 2)`` (:meth:`pixels`). All drawn chains
        are cut in one batched call, padded to the longest chain (:func:`chain_table`)."""
        chains = self._chains
        chain = px[:, chains.joints]  # (B, K, L, 2): the chains, each padded with its last joint
        target = chain_evidence(chains.samples.to(px), chain, chains.corners.to(px), interior=chains.interior)
        d2 = ((chain - target) ** 2).sum(-1)
        jw = chains.joint_weights.to(px)  # (K, L): 1 / the chain's joints, 0 on the padding
        out = ((torch.sqrt(d2 + eps_px ** 2) - eps_px) * jw).sum(-1).mean(-1)  # the mean over the drawn chains
        if direction_share > 0:
            u = (target[..., 1:, :] - target[..., :-1, :]).detach()  # (B, K, L - 1, 2) the drawn bones
            length = u.norm(dim=-1, keepdim=True)
            u = u / length.clamp_min(1e-9)
            v = chain[..., 1:, :] - chain[..., :-1, :]
            along = (v * u).sum(-1, keepdim=True).clamp_min(0)
            e2 = ((v - along * u) ** 2).sum(-1)
            w = (length[..., 0] / (2 * eps_px)).clamp(max=1.0)  # a bone drawn a dot long has no direction
            turn = ((torch.sqrt(e2 + eps_px ** 2) - eps_px) * w * chains.bone_weights.to(px)).sum(-1).mean(-1)
            out = (1 - direction_share) * out + direction_share * turn
        return out / self.frame.radius_px

    def chamfer(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """Mean over drawn parts of the chamfer distance strokes <-> projected parts, in R, ``(B,)``."""
        px = self.pixels(x, placement)
        out = []
        for k in self.parts:
            j = [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]
            out.append(chamfer(self.samples[k].to(px)[None], resample(px[:, j], CHAMFER_SAMPLES)))
        return torch.stack(out, -1).mean(-1) / self.frame.radius_px


@dataclass(frozen=True, eq=False)
class Fitness(ChamferObjective):
    """What refinement maximises: the objective's score less ``evidence_weight`` times its 2D
    evidence distance (:meth:`SketchObjective.evidence`: the projected joints against where
    the strokes put them, in R). The ARP score alone barely pulls limbs onto the strokes;
    the evidence term makes the fit follow the drawing. With ``evidence_weight`` 0 it is the
    score itself (the paper's objective).

    Callable as ``fitness(x, placement=None) -> (B,)``; the objective's other methods are
    reachable through :attr:`objective`.
    """

    objective: SketchObjective
    evidence_weight: float = 0.0
    direction_share: float = 0.0
    prior: PosePrior | None = None
    prior_weight: float = 0.0

    takes_placement = True

    def __call__(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        obj = self.objective
        px = obj.pixels(x, placement)  # one forward kinematics for both terms
        f = obj.part_scores_at(px) @ obj.w.to(px)
        if self.evidence_weight > 0:
            f = f - self.evidence_weight * obj.evidence_at(px, direction_share=self.direction_share)
        if self.prior is not None and self.prior_weight > 0:
            f = f - self.prior_weight * self.prior.nll(x)
        return f

    def chamfer(self, x: torch.Tensor, placement: torch.Tensor | None = None) -> torch.Tensor:
        """The objective's :meth:`SketchObjective.chamfer`, ``(B,)``."""
        return self.objective.chamfer(x, placement)


def joint_evidence(stroke: torch.Tensor, chain: torch.Tensor, bends: torch.Tensor | None = None,
                   reach: float = 0.12) -> torch.Tensor:
    """Where a stroke puts the joints of its chain, ``(B, m + 1, 2)`` for chains ``(B, m + 1, 2)``.

    The stroke ``(n, 2)`` is cut at the arc-length fractions of each chain's bone lengths
    (its ends are the chain's end joints; differentiable in the chain). Where ``bends``
    (:func:`~sketchfit.render.polylines.corners` of the stroke: ``(C, 4)`` arc fraction, x,
    y, confidence) has a corner within ``reach`` (arc fraction) of an interior joint's cut,
    the joint's evidence moves to the nearest such corner by the corner's confidence: a bent
    elbow or knee is where the stroke turns, whatever the drawn bone lengths.
    """
    bends = None if bends is None or bends.shape[0] == 0 else bends[None]
    return chain_evidence(stroke[None], chain[:, None], bends, reach)[:, 0]


def chain_evidence(strokes: torch.Tensor, chains: torch.Tensor, bends: torch.Tensor | None = None,
                   reach: float = 0.12, interior: torch.Tensor | None = None) -> torch.Tensor:
    """:func:`joint_evidence` of G strokes at once: strokes ``(G, n, 2)``, chains
    ``(B, G, L, 2)``, bends ``(G, C, 4)`` (a stroke with fewer corners padded with rows of
    confidence 0 at an infinite arc fraction) or None -> ``(B, G, L, 2)``.

    ``interior`` ``(G, L)`` bool: the joints that may move to a corner (default: all but
    each chain's two ends); a chain padded with copies of its last joint (zero-length
    bones) is cut as the chain itself when its padding and last joint are not interior.
    """
    b, g, length = chains.shape[:3]
    n = strokes.shape[1]
    blen = (chains[..., 1:, :] - chains[..., :-1, :]).norm(dim=-1)  # (B, G, L - 1)
    cum = torch.cat([blen.new_zeros(b, g, 1), blen.cumsum(-1)], dim=-1)
    frac = cum / cum[..., -1:].clamp_min(1e-9)  # (B, G, L)
    seg = (strokes[:, 1:] - strokes[:, :-1]).norm(dim=-1)
    at = torch.cat([seg.new_zeros(g, 1), seg.cumsum(-1)], dim=-1).expand(b, g, n)  # (B, G, n)
    t = frac * at[..., -1:]
    i = torch.searchsorted(at.contiguous(), t.detach().contiguous(), right=True).clamp(1, n - 1)
    c0, c1 = at.gather(-1, i - 1), at.gather(-1, i)
    w = ((t - c0) / (c1 - c0).clamp_min(1e-12)).clamp(0, 1)[..., None]
    grp = torch.arange(g, device=strokes.device)[None, :, None]
    p0, p1 = strokes[grp, i - 1], strokes[grp, i]  # (B, G, L, 2)
    cut = p0 + w * (p1 - p0)
    if interior is None:
        interior = torch.zeros(g, length, dtype=torch.bool, device=strokes.device)
        interior[:, 1:-1] = True
    if bends is None or bends.shape[1] == 0 or not bool(interior.any()):
        return cut
    gap = (frac.detach()[..., None] - bends[:, None, :, 0]).abs()  # (B, G, L, C)
    gap = gap.masked_fill(~interior[..., None], math.inf)  # the ends are the stroke's ends
    near, c = gap.min(-1)
    picked = bends[grp, c]  # (B, G, L, 4): each joint's nearest corner
    conf = torch.where(near <= reach, picked[..., 3], torch.zeros_like(near))[..., None]
    return cut + conf * (picked[..., 1:3] - cut)


class ChainTable(NamedTuple):
    """The drawn chains side by side, padded to the longest (:func:`chain_table`).

    Attributes:
        joints: ``(K, L)`` joint indices, each chain padded with its last joint.
        samples: ``(K, n, 2)`` the strokes' samples; corners: ``(K, C, 4)`` their corners,
            padded with rows of confidence 0 at an infinite arc fraction.
        interior: ``(K, L)`` bool, the chains' interior joints (those that may move to a corner).
        joint_weights: ``(K, L)`` 1 / the chain's joints on its joints, 0 on the padding;
            bone_weights: ``(K, L - 1)`` the same for its bones.
    """

    joints: torch.Tensor
    samples: torch.Tensor
    corners: torch.Tensor
    interior: torch.Tensor
    joint_weights: torch.Tensor
    bone_weights: torch.Tensor


def chain_table(parts: tuple[int, ...], samples: dict[int, torch.Tensor],
                 bends: dict[int, torch.Tensor]) -> ChainTable:
    """The drawn parts' chains, strokes and corners as one padded table (:class:`ChainTable`)."""
    chains = [[sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]] for k in parts]
    longest = max(len(c) for c in chains)
    most = max(1, max(bends[k].shape[0] for k in parts))
    k = len(parts)
    joints = torch.tensor([c + [c[-1]] * (longest - len(c)) for c in chains])
    corners = torch.zeros(k, most, 4, dtype=torch.float64)
    corners[..., 0] = math.inf
    interior = torch.zeros(k, longest, dtype=torch.bool)
    jw = torch.zeros(k, longest, dtype=torch.float64)
    bw = torch.zeros(k, longest - 1, dtype=torch.float64)
    for r, (part, c) in enumerate(zip(parts, chains)):
        corners[r, :bends[part].shape[0]] = bends[part]
        interior[r, 1:len(c) - 1] = True
        jw[r, :len(c)] = 1.0 / len(c)
        bw[r, :len(c) - 1] = 1.0 / (len(c) - 1)
    return ChainTable(joints, torch.stack([samples[p] for p in parts]), corners, interior, jw, bw)


def figure_placement(placement: torch.Tensor | None) -> torch.Tensor | None:
    """The figure's own ``(log scale, dx, dy)`` of a placement (``(..., 3)``), without the
    drawing's bone lengths a gradient polish may have fitted beside it (:meth:`SketchObjective.pixels`):
    what places the pose itself, at the skeleton's lengths, on the canvas."""
    return None if placement is None else placement[..., :3]


def free_mask(objective: SketchObjective, start: torch.Tensor, threshold: float | None) -> torch.Tensor:
    """Which angles ``(16, 3)`` bool the search may change: angles with a range, moving a
    drawn part, and not all of whose drawn parts already match at least ``threshold``."""
    lo, hi = pose_limits(start.dtype, start.device)
    scores = objective.part_scores(start[None])[0]
    good = {k for k, s in zip(objective.parts, scores.tolist()) if threshold is not None and s >= threshold}
    drawn = set(objective.parts)
    mask = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.bool, device=start.device)
    moved = moved_parts()
    for j in range(sk.NUM_JOINTS):
        affected = moved[j] & drawn
        if affected and not affected <= good:
            mask[j] = True
    return mask & (hi > lo)


@functools.cache
def moved_parts() -> tuple[frozenset[int], ...]:
    """For each joint, the parts whose polyline changes on the canvas when it rotates (computed once)."""
    children: list[list[int]] = [[] for _ in sk.JOINT_NAMES]
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            children[p].append(j)

    def below(j: int) -> set[int]:
        out: set[int] = set()
        for c in children[j]:
            out |= {c} | below(c)
        return out

    parts = [{sk.JOINT_INDEX[c] for c in chain} for _, chain in sk.PARTS]
    return tuple(frozenset(k for k, joints in enumerate(parts) if joints & below(j)) for j in range(sk.NUM_JOINTS))
