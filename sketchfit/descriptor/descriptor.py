"""The descriptor as one object: what the database build, the retrieval kernel and the
refinement objective call to describe strokes and poses, and the variants by name.

A :class:`Descriptor` wraps the ARP settings (:class:`~sketchfit.descriptor.arp.ARPConfig`)
and states the three steps every user of a descriptor goes through:

* :meth:`Descriptor.polylines`: strokes on a canvas (mouse samples) -> raw ``(D,)`` or ``(G, D)``;
* :meth:`Descriptor.segments`: line segments (a posed stick figure, batched, differentiable)
  -> raw ``(B, D)`` or ``(B, K, D)``;
* :meth:`Descriptor.normalize`: raw -> what is stored and compared (centred, unit length:
  ``a @ b`` is the correlation dist2);

and what the pipeline calls, each the two steps in one: :meth:`~Descriptor.describe_polylines`
(the retrieval kernel's and the objective's stroke queries), :meth:`~Descriptor.describe_segments`
and :meth:`~Descriptor.describe_poses` (the database's entries: the 7 parts and the whole body).
Its layout is :attr:`~Descriptor.length` (D) and :attr:`~Descriptor.bins` (M x N).

A variant is a subclass that overrides some of the three steps, registered by name
(:func:`register_descriptor`)::

    from sketchfit.descriptor import Descriptor, normalize, register_descriptor

    @register_descriptor
    @dataclass(frozen=True)
    class LogARP(Descriptor):
        name = "log-arp"
        def normalize(self, desc):
            return normalize(torch.log1p(desc.clamp_min(0)))

``build_database(cfg, descriptor="log-arp")`` builds with it, the database records the name
(:attr:`~sketchfit.database.table.PoseDatabase.descriptor` gives it back, also after a save
and a load in a process that registered it), and retrieval and refinement describe strokes
and poses with it. A variant is made from the ARP settings alone (``cls(arp)``): its own
choices are class constants.

Glossary: B batch, S segments, K parts, G radii, V views, M x N bins (rings x sectors), D = M N.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

import torch

from ..core import skeleton as sk
from ..render.frames import ImageFrame
from ..render.sticks import stick_segments
from ..render.views import ViewSet
from .arp import ARPConfig, normalize
from .describe import NUM_IMAGES, stick_descriptors, stick_pixels
from .softbin import arp_from_polylines, arp_from_segments

#: the name of the paper's descriptor, the default
DEFAULT_DESCRIPTOR = "arp"


@dataclass(frozen=True)
class Descriptor:
    """The ARP descriptor with Gaussian soft binning (see the module docstring).

    Args:
        arp: the ARP settings (a database's: :attr:`~sketchfit.database.table.PoseDatabase.arp`).

    Attributes:
        name: the name the class is registered under (:func:`register_descriptor`).
    """

    arp: ARPConfig = ARPConfig()

    name: ClassVar[str] = DEFAULT_DESCRIPTOR

    def __post_init__(self) -> None:
        if not isinstance(self.arp, ARPConfig):
            raise ValueError(f"a descriptor wraps an ARPConfig, got {self.arp!r:.80}")

    # ------------------------------------------------------------------ layout

    @property
    def length(self) -> int:
        """D, the length of one descriptor (a database row)."""
        return self.arp.size

    @property
    def bins(self) -> tuple[int, int]:
        """``(M, N)``: rings x sectors."""
        return (self.arp.radial, self.arp.angular)

    # ------------------------------------------------------------------ the steps a variant overrides

    def polylines(self, polylines: list[torch.Tensor], centre, radius, canvas_px: float | None = None) -> torch.Tensor:
        """Raw descriptor of free-hand polylines (:func:`~sketchfit.descriptor.softbin.arp_from_polylines`).

        Args:
            polylines: ``(N_i, 2)`` point tensors in pixels, N_i >= 2, described together.
            centre: ``(2,)`` pixels; radius: R in pixels, a number or ``(G,)`` radii.
            canvas_px: the canvas size, if known (points far outside it are an error).

        Returns:
            ``(D,)``, or ``(G, D)`` for G radii.
        """
        return arp_from_polylines(polylines, self.arp, centre, radius, canvas_px=canvas_px)

    def segments(self, seg: torch.Tensor, centre, radius, parts: tuple[int, ...] | None = None,
                 num_parts: int | None = None) -> torch.Tensor:
        """Raw descriptor of line segments (:func:`~sketchfit.descriptor.softbin.arp_from_segments`),
        differentiable in them.

        Args:
            seg: ``(B, S, 2, 2)`` pixels; centre: ``(2,)`` or ``(B, 2)``; radius: scalar or ``(B,)``.
            parts: optional part of each segment (then one descriptor per part, ``num_parts`` of them).

        Returns:
            ``(B, D)``, or ``(B, K, D)`` with parts.
        """
        return arp_from_segments(seg, self.arp, centre, radius, parts, num_parts)

    def normalize(self, desc: torch.Tensor) -> torch.Tensor:
        """Raw ``(*, D)`` -> compared ``(*, D)``: centred and unit length, so that a dot
        product is the correlation dist2 (:func:`~sketchfit.descriptor.arp.normalize`)."""
        return normalize(desc)

    # ------------------------------------------------------------------ what the pipeline calls

    def describe_polylines(self, polylines: list[torch.Tensor], centre, radius,
                           canvas_px: float | None = None) -> torch.Tensor:
        """:meth:`normalize` of :meth:`polylines`: ``(D,)``, or ``(G, D)`` for G radii."""
        return self._checked(self.normalize(self.polylines(polylines, centre, radius, canvas_px)))

    def describe_segments(self, seg: torch.Tensor, centre, radius, parts: tuple[int, ...] | None = None,
                          num_parts: int | None = None) -> torch.Tensor:
        """:meth:`normalize` of :meth:`segments`: ``(B, D)``, or ``(B, K, D)`` with parts."""
        return self._checked(self.normalize(self.segments(seg, centre, radius, parts, num_parts)))

    def describe_poses(self, joints: torch.Tensor, views: ViewSet, frame: ImageFrame = ImageFrame(), *,
                       heading: bool = True) -> torch.Tensor:
        """The database entries' descriptors of poses seen from views: ``(B, V, 8, D)``,
        index ``k < 7`` part k, index 7 the whole body (the parts' raw sum), each normalised.

        Args:
            joints: ``(B, 16, 3)`` world positions; heading: remove each pose's heading first
                (:func:`~sketchfit.descriptor.describe.stick_pixels`).
        """
        px = stick_pixels(joints, views, frame, heading=heading)
        b, v = px.shape[:2]
        raw = stick_descriptors(stick_segments(px.reshape(b * v, sk.NUM_JOINTS, 2)), frame, self.segments)
        return self._checked(self.normalize(raw.reshape(b, v, NUM_IMAGES, raw.shape[-1])))

    def sampled_for(self, longest: float) -> Descriptor:
        """This descriptor with a fixed number of ink samples per segment in :meth:`segments`:
        what a segment ``longest`` long (in units of R) needs. A batch's descriptors then do
        not depend on which poses share the batch (the objective's poses are scored alike
        alone and in a swarm)."""
        if not (math.isfinite(longest) and longest >= 0):
            raise ValueError(f"the longest segment must be a finite length >= 0, got {longest!r}")
        k = int(min(256, max(1, math.ceil(longest / (self.arp.sample_spacing * self.arp.sigma_px(1.0))))))
        return dataclasses.replace(self, arp=dataclasses.replace(self.arp, samples_per_segment=k))

    def _checked(self, desc: torch.Tensor) -> torch.Tensor:
        if desc.shape[-1] != self.length:
            raise ValueError(f"descriptor {self.name!r} gave rows of {desc.shape[-1]} values; its length is {self.length}")
        return desc


#: descriptor name -> its class (the built-in one registered below)
DESCRIPTORS: dict[str, type[Descriptor]] = {}


def register_descriptor(cls: type) -> type:
    """Make descriptor class ``cls`` (a frozen dataclass subclass of :class:`Descriptor`, made
    as ``cls(arp)``) known by its ``name``. Usable as a class decorator. A name taken by
    another class is an error (the same class again is not)."""
    if not (isinstance(cls, type) and issubclass(cls, Descriptor) and dataclasses.is_dataclass(cls)):
        raise ValueError(f"a descriptor must be a dataclass subclass of Descriptor, got {cls!r}")
    name = cls.name
    if not isinstance(name, str) or not name or name.strip() != name or " " in name:
        raise ValueError(f"descriptor class {cls.__name__} needs a name without spaces, got {name!r}")
    if name in DESCRIPTORS and DESCRIPTORS[name] is not cls:
        raise ValueError(f"descriptor name {name!r} is taken by {DESCRIPTORS[name]!r}")
    DESCRIPTORS[name] = cls
    return cls


def descriptor_for(name: str, arp: ARPConfig = ARPConfig()) -> Descriptor:
    """The registered descriptor ``name`` over the ARP settings ``arp``. An unknown name is an
    error that lists the known ones."""
    if name not in DESCRIPTORS:
        raise ValueError(f"unknown descriptor {name!r}; registered: {', '.join(sorted(DESCRIPTORS))} "
                         "(a variant's module must be imported to register it)")
    return DESCRIPTORS[name](arp)


def as_descriptor(d: Descriptor | ARPConfig | None) -> Descriptor:
    """A :class:`Descriptor` as is; ARP settings as the default descriptor over them; None: the default."""
    if d is None:
        return Descriptor()
    if isinstance(d, ARPConfig):
        return Descriptor(d)
    if isinstance(d, Descriptor):
        return d
    raise ValueError(f"expected a Descriptor or an ARPConfig, got {d!r:.80}")


register_descriptor(Descriptor)
