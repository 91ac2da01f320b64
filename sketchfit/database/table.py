"""The pose database as tensors: representative mocap poses, their views and their ARP descriptors.

Glossary: Q poses, P (pose, view) entries, D descriptor length.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import torch

from ..core import skeleton as sk
from ..descriptor.arp import ARPConfig
from ..descriptor.describe import stick_pixels
from ..descriptor.descriptor import DEFAULT_DESCRIPTOR, Descriptor, descriptor_for
from ..errors import SketchfitError
from ..render.frames import ImageFrame
from ..render.views import ViewSet
from .compact import FirstStage
from .config import DatabaseConfig
from .lsh import RangeLSHIndex


class DatabaseError(SketchfitError):
    """A database file is missing, truncated, of another version, or fails its checksum."""


@dataclass(frozen=True, eq=False)
class PoseDatabase:
    """A built database (tensors on the CPU).

    Attributes:
        rotations_aa: ``(Q, 16, 3)`` canonical local rotations (row 0 the root, heading kept).
        joints: ``(Q, 16, 3)`` joint positions, pelvis at the origin, heading removed.
        pose_clip, pose_frame: ``(Q,)`` source clip index and frame.
        pose_mirrored: ``(Q,)`` bool, the pose is a mirror image.
        pose_category: ``(Q,)`` index into ``categories`` (-1: none).
        clip_names, categories: names.
        entry_pose: ``(P,)`` pose of each entry; entry_yaw, entry_pitch: ``(P,)`` its view, degrees.
        entry_trunk_px: ``(P,)`` length of the entry's projected trunk polyline, pixels of
            the 480 px frame: a sketch's trunk against it gives the sketch's scale.
        descriptors: ``(P, 8, D)`` float16, each normalised (:func:`sketchfit.descriptor.arp.normalize`);
            rows 0..6 the parts, row 7 the whole body. A view of part-major storage
            ``(8, P, D)``: ``descriptors[:, k]`` is contiguous.
        config: the build config.
        frame: the image frame the entries were rendered and described in (stored in the file).
        info: what the build recorded (source files, build time, the file read; the
            descriptor's name, for a variant: see :attr:`descriptor`).
        lsh: one :class:`~sketchfit.database.lsh.RangeLSHIndex` per part (index k over
            part k's descriptors), or None.
        first_stage: the compact part descriptors a large database ranks with first
            (:class:`~sketchfit.database.compact.FirstStage`), or None.
        graph: per part, the :class:`~sketchfit.database.graph.GraphIndex` that generates its
            candidates instead of its LSH index (a crowded part), or None; None: no graphs.
        release_pages: for a database read from a file: drops this process's resident
            copies of the file's memory-mapped descriptor and LSH table pages (the operating
            system's page cache keeps them; a later read maps them again): ``release_pages()`` at
            once, ``release_pages(read_bytes)`` once a session's reads add up (the store's
            ``RELEASE_BYTES``; never for a file small enough to stay mapped, its
            ``RESIDENT_BYTES``), and ``release_pages.populate()`` maps such a small file's
            rows in at once (:class:`~sketchfit.database.pages.MappedPages`). None: nothing to release.
        row_reader: for a database read from a file that stores its descriptors uncompressed
            and too large to stay mapped (over the store's ``RESIDENT_BYTES``): reads scattered
            descriptor rows with ``pread``
            (:class:`~sketchfit.database.rowtasks.RowReader`), which a session's exact
            re-scoring uses instead of the mapping; None: rows are gathered from the tensor.

    Entries are sorted by ``entry_trunk_px`` (ascending), so that the entries a sketch
    compares at one scale are a contiguous run (:mod:`sketchfit.retrieval.session`).
    """

    rotations_aa: torch.Tensor
    joints: torch.Tensor
    pose_clip: torch.Tensor
    pose_frame: torch.Tensor
    pose_mirrored: torch.Tensor
    pose_category: torch.Tensor
    clip_names: tuple[str, ...]
    categories: tuple[str, ...]
    entry_pose: torch.Tensor
    entry_yaw: torch.Tensor
    entry_pitch: torch.Tensor
    entry_trunk_px: torch.Tensor
    descriptors: torch.Tensor
    config: DatabaseConfig
    info: dict = field(default_factory=dict)
    lsh: tuple[RangeLSHIndex, ...] | None = None
    frame: ImageFrame = ImageFrame()
    first_stage: FirstStage | None = None
    release_pages: Callable[..., None] | None = None
    graph: tuple | None = None
    row_reader: object | None = None

    @property
    def candidate_indexes(self) -> tuple | None:
        """Per part, what generates its candidates in an LSH session: its graph index where it
        has one, else its LSH index (None without LSH)."""
        if self.lsh is None:
            return None
        if self.graph is None:
            return self.lsh
        return tuple(g if g is not None else x for g, x in zip(self.graph, self.lsh))

    @property
    def num_poses(self) -> int:
        return int(self.rotations_aa.shape[0])

    @property
    def num_entries(self) -> int:
        return int(self.entry_pose.shape[0])

    @property
    def arp(self) -> ARPConfig:
        """The ARP settings of the build (``config.descriptor``)."""
        return self.config.descriptor

    @property
    def descriptor(self) -> Descriptor:
        """What the entries were described with, and what strokes and poses compared with them
        must be described with: the registered descriptor of the name ``info["descriptor"]``
        (a variant's build records it; default :class:`~sketchfit.descriptor.descriptor.Descriptor`)
        over :attr:`arp`. Its :attr:`~sketchfit.descriptor.descriptor.Descriptor.length` is the
        D of :attr:`descriptors`.

        Raises:
            ValueError: the name is not registered in this process.
        """
        return descriptor_for(self.info.get("descriptor", DEFAULT_DESCRIPTOR), self.arp)

    def entry_pixels(self, entries) -> torch.Tensor:
        """Entries' 2D joints in :attr:`frame`'s pixels, ``(E, 16, 2)`` float64 (one projection per view).

        Args:
            entries: an entry index or ``(E,)`` indices.
        """
        entries = torch.as_tensor(entries, dtype=torch.long).reshape(-1)
        out = torch.empty(entries.shape[0], sk.NUM_JOINTS, 2, dtype=torch.float64)
        views = torch.stack([self.entry_yaw[entries], self.entry_pitch[entries]], dim=1)
        uniq, inverse = torch.unique(views, dim=0, return_inverse=True)
        for v in range(uniq.shape[0]):
            sel = (inverse == v).nonzero().squeeze(1)
            poses = self.entry_pose[entries[sel]].long()
            vs = ViewSet((float(uniq[v, 0]),), (float(uniq[v, 1]),))
            out[sel] = stick_pixels(self.joints[poses].double(), vs, self.frame, heading=False)[:, 0]
        return out

    def entry_category(self) -> torch.Tensor:
        """``(P,)`` category index of each entry."""
        return self.pose_category[self.entry_pose]

    def category_mask(self, category: str | None) -> torch.Tensor | None:
        """Entries of a category (None or "any": no mask). Raises for an unknown category."""
        if category in (None, "", "any"):
            return None
        if category not in self.categories:
            raise SketchfitError(f"unknown category {category!r}; the database has: {', '.join(self.categories)}")
        return self.entry_category() == self.categories.index(category)
