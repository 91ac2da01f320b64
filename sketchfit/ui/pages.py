"""A page on the server (:class:`Page`: its frozen state and what cannot be frozen beside it),
the pages by page id (:class:`PageStore`) and the bound on the memory they hold.

The page's direct calls (:mod:`sketchfit.ui.live`) carry no Gradio session, so every page
sends the id it made for itself; the store keeps each page's :class:`Page` under it, the
same object the page's ``gr.State`` holds.

A :class:`Page` holds its :class:`~sketchfit.ui.state.PageState` (frozen: every change is a
transition, :func:`~sketchfit.ui.state.apply`) and, beside it, four things that are not
frozen, each for a reason:

* ``lock``: the page's calls run in threads; every call that reads or changes the page holds it.
* ``session``: the :class:`~sketchfit.retrieval.session.RetrievalSession` fed the state's
  strokes. It scores one more stroke in milliseconds because it keeps the ranking of those
  before (about 1.5 MiB); a frozen copy per stroke, or rebuilding it from the strokes at
  every call, would re-score every stroke each time. :meth:`Page.draw` keeps it fed exactly
  the state's strokes.
* ``objective``: the fit's objective (its canvas frame, for drags), built at the first drag
  of a fit and kept while that fit is the state's: a cache of the fit and the strokes.
* ``watch``: the running fit's :class:`~sketchfit.refine.watch.FitWatch` (Cancel stops it),
  and ``download_dir``: the temporary folder of the downloads (a file-system resource,
  removed when the next downloads replace it or the page closes).
"""

from __future__ import annotations

import re
import shutil
import tempfile
import threading
import time
from collections import OrderedDict
from pathlib import Path

import numpy as np

from ..core import skeleton as sk
from ..database.table import PoseDatabase
from ..errors import SketchfitError
from ..formats.atomic import write_atomic, write_json
from ..formats.records import FitResult
from ..formats.sketch import Sketch
from ..formats.sketchfile import dumps_sketch
from ..mocap.bvh import write_bvh
from ..refine.objective import SketchObjective
from ..refine.watch import FitWatch
from ..render.mannequin import alternative_clips, write_glb
from ..retrieval import RetrievalSession
from .presets import UIPresets, default_presets
from .state import (
    CharacterChosen,
    Downloaded,
    FitDone,
    NewCanvas,
    PageState,
    Strokes,
    Verdict,
    apply,
    common_prefix,
    fit_verdict,
)

_PAGE_ID = re.compile(r"^[A-Za-z0-9_-]{8,64}$")


def write_downloads(sketch: Sketch, result: FitResult, folder: Path, character: str | None = None) -> dict[str, str]:
    """The downloads of ``result`` in ``folder``: BVH, GLB, the 3D view's GLB, the result and
    sketch JSON, by kind (:data:`~sketchfit.ui.state.DOWNLOAD_KINDS`); with a ``character``
    (a rig file), the pose on it in its own format, and the 3D view shows it instead of the
    mannequin (a glTF character as itself, a BVH one as a figure of its bones)."""
    folder.mkdir(parents=True, exist_ok=True)
    files = {
        "bvh": str(write_bvh(folder / "pose.bvh", result.pose.joint_rotations)),
        "glb": str(write_glb(folder / "pose.glb", result.pose.joint_rotations,
                             alternatives=alternative_clips(result.alternatives))),  # a clip each
        "result": str(write_json(folder / "pose.result.json", result.to_json())),
        "sketch": str(write_atomic(folder / "sketch.json", dumps_sketch(sketch))),
    }
    if character is not None:
        files.update(character_downloads(character, result.pose.joint_rotations, folder))
    else:  # the 3D view plays a file's first clip over and over: its file holds the pose still
        files["view"] = str(write_glb(folder / "view.glb", result.pose.joint_rotations, floor=True, animation=False))
    return files


def character_downloads(character: str, joint_rotations: np.ndarray, folder: Path) -> dict[str, str]:
    """The pose on the page's character: ``character`` (its own format) and ``view`` (what the 3D view shows)."""
    from ..rig import pose_rig, posed_suffix
    from ..rig.character import character_for
    from ..rig.figure import rig_figure_glb
    from ..rig.output import posed_bytes

    mapping = character_for(character)
    pose = pose_rig(mapping, joint_rotations)
    name = f"{mapping.rig.name}.posed{posed_suffix(mapping.rig)}"
    posed = write_atomic(folder / name, posed_bytes(pose))
    view = posed if mapping.rig.source_format == "gltf" else write_atomic(folder / "view.glb", rig_figure_glb(pose))
    return {"character": str(posed), "view": str(view)}


def _session(db: PoseDatabase, state: PageState) -> RetrievalSession:
    pre = state.presets
    return RetrievalSession(db, category=None if state.category == "any" else state.category, top_k=pre.top_k,
                            canvas_px=float(pre.canvas_px), order="free" if state.free else "fixed",
                            index="auto")  # LSH if built


class Page:
    """One page: its frozen :attr:`state` and the four things beside it that are not frozen
    (see the module docstring). Every method expects the caller to hold :attr:`lock`."""

    def __init__(self, presets: UIPresets | None = None):
        self.state = PageState(presets or default_presets())
        self.lock = threading.RLock()
        self.session: RetrievalSession | None = None
        self.watch: FitWatch | None = None
        self.download_dir: str | None = None
        self.character_dir: str | None = None  # the character's copy (it outlives the downloads)
        self._objective: tuple[FitResult, SketchObjective] | None = None

    def __repr__(self) -> str:
        s = self.state
        return f"Page({s.category!r}, free={s.free}, {len(s.strokes)} strokes, version {s.version})"

    # what the fit's objective and placement recovery read (:func:`sketchfit.ui.live._objective`)
    @property
    def presets(self) -> UIPresets:
        return self.state.presets

    @property
    def fit(self) -> FitResult | None:
        return self.state.fit

    @property
    def result(self) -> FitResult | None:
        return self.state.result

    @property
    def objective(self) -> SketchObjective | None:
        """The fit's objective if built for the state's fit, else None."""
        if self._objective is None or self._objective[0] is not self.state.fit:
            return None
        return self._objective[1]

    @objective.setter
    def objective(self, objective: SketchObjective | None) -> None:
        self._objective = None if objective is None else (self.state.fit, objective)

    # ------------------------------------------------------------------ transitions

    def new_canvas(self, category: str, free: bool, presets: UIPresets | None = None) -> PageState:
        """A clean canvas in another category, mode or presets; the downloads go."""
        self.release()
        self.session = None
        self.state = apply(self.state, NewCanvas(category or "any", free, presets or self.state.presets))
        return self.state

    def draw(self, db: PoseDatabase, strokes: list[np.ndarray]) -> PageState:
        """Bring the page to the page's stroke list ``strokes`` (a stroke more: scored; fewer:
        the session undoes; one redrawn: undone to there and scored from there; none: a fresh
        session), then :class:`~sketchfit.ui.state.Strokes`.

        Raises:
            SketchfitError: the session refused a stroke (its message; the page keeps the
                strokes it had, and so does the session).
        """
        t0 = time.perf_counter()
        old = self.state
        try:
            tops = self._feed(db, strokes)
        except (ValueError, SketchfitError) as e:  # back to the strokes the state has
            self.session = None
            self._feed(db, list(old.strokes))
            raise SketchfitError(f"{e}; the strokes were not changed") from None
        ev = Strokes(tuple(strokes), tops, tuple(self.session.parts), 1e3 * (time.perf_counter() - t0))
        self.state = apply(old, ev)
        return self.state

    def _feed(self, db: PoseDatabase, strokes: list[np.ndarray]):
        """Feed the session ``strokes`` (those it has in common with the state's kept); the
        top lists after each."""
        st = self.state
        keep = common_prefix(st.strokes, strokes) if self.session is not None else 0
        tops = list(st.tops[:keep])
        if self.session is None or (keep == 0 and self.session.num_strokes):  # cleared, or the first redrawn
            self.session = _session(db, st)
        while self.session.num_strokes > keep:  # undone, or changed from stroke `keep` on: back to there
            self.session.undo()
        for pts in strokes[keep:]:
            tops.append(tuple(self.session.add_stroke(pts)))
        return tuple(tops)

    def accept_fit(self, result: FitResult, started: PageState, out_dir: str | None = None) -> Verdict:
        """A fit begun on the state ``started`` ended with ``result``: the page takes it if
        :func:`~sketchfit.ui.state.fit_verdict` says so, and its downloads are written."""
        ev = FitDone.started(started, result)
        verdict = fit_verdict(self.state, ev)
        self.state = apply(self.state, ev)
        if verdict == "accepted":
            self.write_downloads(out_dir)
        return verdict

    def write_downloads(self, out_dir: str | None = None) -> PageState:
        """Write the downloads of the pose shown (into ``out_dir``, else a fresh temporary folder
        of the page's, the one before removed: Gradio has served or copied its files by then).

        Raises:
            SketchfitError: no pose is shown.
        """
        st = self.state
        if st.result is None:
            raise SketchfitError("fit a pose first")
        if out_dir:
            folder = Path(out_dir)
        else:
            self.release()
            self.download_dir = tempfile.mkdtemp(prefix="sketchfit-")
            folder = Path(self.download_dir)
        self.state = apply(st, Downloaded(st.result, write_downloads(st.sketch(), st.result, folder, st.character)))
        return self.state

    def choose_character(self, path: str | None, name: str | None = None) -> str:
        """Pose the character in the rig file ``path`` from now on (copied into the page's own
        folder, under ``name``; None: the mannequin only); the downloads of a pose shown are
        written again. Returns what was mapped (:meth:`~sketchfit.rig.RigMapping.report`).

        Raises:
            RigError, JointMapError: the file is not a rig that can be posed (the page keeps
                the character it had).
        """
        from ..rig.character import character_for

        kept, report = None, ""
        if path is not None:
            folder = Path(tempfile.mkdtemp(prefix="sketchfit-character-"))
            kept = folder / Path(name or path).name
            shutil.copyfile(path, kept)
            try:
                report = character_for(str(kept)).report()
            except Exception:
                shutil.rmtree(folder, ignore_errors=True)
                raise
        if self.character_dir is not None:  # the copy of the character it had
            shutil.rmtree(self.character_dir, ignore_errors=True)
        self.character_dir = str(kept.parent) if kept is not None else None
        self.state = apply(self.state, CharacterChosen(str(kept) if kept is not None else None))
        if self.state.result is not None:
            self.write_downloads()
        return report

    def character_view(self) -> str | None:
        """A GLB of the page's character at rest (itself, or a figure of a BVH's bones), or None."""
        if self.state.character is None:
            return None
        from ..rig import RigPose
        from ..rig.character import character_for
        from ..rig.figure import rig_figure_glb

        mapping = character_for(self.state.character)
        if mapping.rig.source_format == "gltf":
            return self.state.character
        rest = RigPose(mapping, mapping.rig.rest_rotations, np.zeros(len(sk.bones())))
        return str(write_atomic(Path(self.state.character).with_name("rest_view.glb"), rig_figure_glb(rest)))

    def release(self) -> None:
        """Remove the temporary download folder (the page closed or its downloads are replaced)."""
        if self.download_dir is not None:
            shutil.rmtree(self.download_dir, ignore_errors=True)
            self.download_dir = None


def release(page: Page | None) -> None:
    """:meth:`Page.release` of ``page`` if any, and its character's copy (the ``gr.State``'s delete callback)."""
    if page is not None:
        page.release()
        if page.character_dir is not None:
            shutil.rmtree(page.character_dir, ignore_errors=True)
            page.character_dir = None


class PageStore:
    """The pages by page id, and a bound on the memory they hold.

    * A page that said hello (:meth:`bind`: its Gradio session's ``gr.State`` holds the same
      object) is kept until that session ends (:meth:`forget`, the state's delete callback):
      never dropped while its page is open, however many other pages come and go.
    * An id seen only in direct calls (no page said hello with it) is kept among the
      ``max_pages`` most recently used such ids; older ones are forgotten.
    * Memory: only the ``max_warm`` most recently used pages keep their retrieval session's
      ranking (:meth:`~sketchfit.retrieval.session.RetrievalSession.release`: about 1.5 MiB
      each on the default database); the others keep their strokes, fit and undo steps and
      rebuild the ranking from their strokes at their next call (the same hints, one
      re-scoring later). API sessions' pages (:meth:`adopt`) count among them too.
    """

    def __init__(self, presets: UIPresets | None = None, max_pages: int = 64, max_warm: int = 32):
        self.presets, self.max_pages, self.max_warm = presets or default_presets(), max_pages, max_warm
        self._pages: OrderedDict[str, Page] = OrderedDict()
        self._bound: set[str] = set()
        self._warm: OrderedDict[int, Page] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, page_id) -> Page:
        """The page ``page_id`` (a new one for a new id).

        Raises:
            SketchfitError: not a page id (8-64 letters, digits, ``-`` or ``_``).
        """
        if not isinstance(page_id, str) or not _PAGE_ID.match(page_id):
            raise SketchfitError("not a page id")
        with self._lock:
            page = self._pages.get(page_id)
            if page is None:
                page = self._pages[page_id] = Page(self.presets)
                self._evict_unbound()
            self._pages.move_to_end(page_id)
        self.touch(page)
        return page

    def bind(self, page_id) -> Page:
        """The page ``page_id`` said hello from its Gradio session: it is kept until
        :meth:`forget` (see the class docstring)."""
        page = self.get(page_id)
        with self._lock:
            if self._pages.get(page_id) is page:
                self._bound.add(page_id)
        return page

    def adopt(self, page: Page) -> Page:
        """A page made outside the store (an API session's): its memory is bounded with the others'."""
        self.touch(page)
        return page

    def touch(self, page: Page) -> None:
        """``page`` is in use: the most recently used; the least recently used beyond
        ``max_warm`` release their rankings (those busy now are left for later)."""
        with self._lock:
            self._warm[id(page)] = page
            self._warm.move_to_end(id(page))
            over = list(self._warm.values())[:max(0, len(self._warm) - self.max_warm)]
        for p in over:
            if p.lock.acquire(blocking=False):
                try:
                    if p.session is not None:
                        p.session.release()
                    with self._lock:
                        self._warm.pop(id(p), None)
                finally:
                    p.lock.release()

    def _evict_unbound(self) -> None:
        unbound = [k for k in self._pages if k not in self._bound]
        for k in unbound[:max(0, len(unbound) - self.max_pages)]:
            page = self._pages.pop(k)
            self._warm.pop(id(page), None)
            page.release()

    def forget(self, page: Page | None) -> None:
        """Drop a page (it closed) and remove its downloads."""
        with self._lock:
            for k in [k for k, v in self._pages.items() if v is page]:
                del self._pages[k]
                self._bound.discard(k)
            self._warm.pop(id(page), None)
        release(page)

    def __len__(self) -> int:
        return len(self._pages)

    @property
    def warm(self) -> int:
        """Pages holding their ranking now."""
        return len(self._warm)
