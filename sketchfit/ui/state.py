"""A sketching page's state as one frozen record, and the pure transitions between states.

:class:`PageState` is everything the page shows and the server keeps of it: the canvas'
category and mode, the strokes and the hints retrieved after each, the fit and the pose
shown, the locked joints, the pose undo steps and the downloads of the pose shown.
:func:`apply` takes a state and an event (a small frozen record of what happened) and returns
the next state; it reads no file, runs no model and changes nothing it is given, so tests
call it directly. What the events carry was computed by the impure side beside the state
(:class:`~sketchfit.ui.pages.Page`: the retrieval session scores the strokes, the fit runs,
a drag solves its inverse kinematics, the downloads are written); the rules of what becomes
of the page are here, each once:

* :class:`Strokes`: the page's stroke list after a stroke, a redrawn stroke, an undo, a redo
  or Clear (the page sends the whole list after each). Any change forgets the fit and what
  hangs on it (the pose shown, the locks, the undo steps, the downloads) and counts a new
  sketch (``version``); the same list again changes nothing else.
* :class:`NewCanvas`: another category, mode or presets: a clean canvas.
* :class:`FitDone`: a fit ended; :func:`fit_verdict` says whether it becomes the page's.
* :class:`Downloaded`: the downloads of the pose shown were written.
* :class:`CharacterChosen`: the user's character (a rig file) to pose, or none; it stays over
  new sketches and canvases, and the pose shown is written onto it from then on.
* :class:`PoseDragged`, :class:`ToggleLock`, :class:`PickAlternative`, :class:`UndoPose`,
  :class:`RedoPose`: the pose edits after a fit.
* :class:`AlternativesFound`: the depth alternatives of a dragged pose were found.

The pose shown carries the other readings of its drawing: its ``alternatives`` (those of
the fit, or of the last drag's pose, found after the drag), each ``flipped`` relative to
the pose shown. :func:`readings` lays them out as the gallery shows them, the pose shown at
its own slot (``chosen_alternative``, 0 for the fit or a dragged pose): a pick shows another
slot and relabels the others relative to it, so the gallery keeps its order and always says
which limbs differ from the pose shown.

A transition that cannot apply (no fit to drag, nothing to undo) raises
:class:`~sketchfit.errors.SketchfitError` with what to do instead.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal

import numpy as np

from ..core import skeleton as sk
from ..errors import SketchfitError
from ..formats.records import Candidate, DepthAlternative, FitResult
from ..formats.sketch import Sketch, Stroke
from .presets import UIPresets, default_presets

#: pose undo steps (drags, picks of an alternative) a page keeps; the oldest go beyond
MAX_UNDO_STEPS = 100

#: the download kinds of a pose shown (:func:`~sketchfit.ui.pages.write_downloads`); with a
#: character, also ``character`` (the pose on it, in its own format)
DOWNLOAD_KINDS = ("bvh", "glb", "view", "result", "sketch")


def _no_files() -> Mapping[str, str]:
    return MappingProxyType({})


@dataclass(frozen=True, eq=False)
class PageState:
    """One page's state (compared by identity: a transition that changes nothing returns the
    state it was given).

    Attributes:
        presets: the app's presets (canvas size, hints per stroke, fitting settings).
        category: the category retrieved from ("any": all); free: free-hand mode (parts inferred).
        strokes: the strokes, each ``(N, 2)`` canvas pixels, in drawing order.
        tops: the hints (top retrieved candidates) after each stroke, one tuple per stroke.
        parts: the part of each stroke (drawn in order, or inferred in free hand).
        hints_ms: the server time of the last stroke update.
        version: counts the sketches (stroke lists, clean canvases); a fit started on another
            version is not kept.
        fit: the fitted result, or None; result: the pose shown (the fit, a depth alternative of
            it, or a drag of either), with the other readings of its drawing as its
            ``alternatives`` (:func:`readings`; none yet for a pose being dragged).
        locked: the locked joints (they stay put in drags and are held in later fits).
        undo_poses, redo_poses: the poses shown before the drags and picks undone or redone.
        files: the downloads last written, by kind (:data:`DOWNLOAD_KINDS`): of ``result``, or
            of the pose before a fit or a pose edit until theirs are written (:class:`Downloaded`);
            empty until the sketch's first fit.
        character: the user's character to pose (a BVH or glTF/GLB rig file the page keeps), or None.
    """

    presets: UIPresets = field(default_factory=default_presets)
    category: str = "any"
    free: bool = False
    strokes: tuple[np.ndarray, ...] = ()
    tops: tuple[tuple[Candidate, ...], ...] = ()
    parts: tuple[str, ...] = ()
    hints_ms: float = 0.0
    version: int = 0
    fit: FitResult | None = None
    result: FitResult | None = None
    locked: frozenset[int] = frozenset()
    undo_poses: tuple[FitResult, ...] = ()
    redo_poses: tuple[FitResult, ...] = ()
    files: Mapping[str, str] = field(default_factory=_no_files)
    character: str | None = None

    @property
    def next_part(self) -> str | None:
        """The part the next stroke must be (fixed order); None in free hand or when all are drawn."""
        if self.free or len(self.strokes) >= sk.NUM_PARTS:
            return None
        return sk.PART_NAMES[len(self.strokes)]

    def sketch(self) -> Sketch:
        """The page's strokes as a sketch (what a fit fits and the sketch download holds).

        Raises:
            SketchfitError: no stroke is drawn.
        """
        if not self.strokes:
            raise SketchfitError("draw at least one stroke first")
        size = self.presets.canvas_px
        return Sketch(size, size, [Stroke(p, s) for p, s in zip(self.parts, self.strokes)],
                      None if self.category == "any" else self.category, free_order=self.free)


# ----------------------------------------------------------------------------- events


@dataclass(frozen=True, eq=False)
class Strokes:
    """The page's strokes are now ``strokes`` (after a stroke, a redrawn one, an undo, a redo or
    Clear), with the hints the retrieval session gave after each (``tops``) and the parts it
    gave them; ``ms``: the server time it took."""

    strokes: tuple[np.ndarray, ...]
    tops: tuple[tuple[Candidate, ...], ...]
    parts: tuple[str, ...]
    ms: float = 0.0

    def __post_init__(self) -> None:
        if not len(self.strokes) == len(self.tops) == len(self.parts):
            raise ValueError(f"Strokes: {len(self.strokes)} strokes, {len(self.tops)} top lists and "
                             f"{len(self.parts)} parts; one of each per stroke")


@dataclass(frozen=True)
class NewCanvas:
    """A clean canvas in ``category``, free hand or not, with ``presets``."""

    category: str
    free: bool
    presets: UIPresets


@dataclass(frozen=True, eq=False)
class FitDone:
    """A fit ended with ``result``; it started on the page's sketch ``version`` with the joints
    ``locked`` then (held in the fit). :meth:`started` makes one from the state the fit began on."""

    result: FitResult
    version: int
    locked: frozenset[int] = frozenset()

    @classmethod
    def started(cls, state: PageState, result: FitResult) -> FitDone:
        return cls(result, state.version, state.locked)


@dataclass(frozen=True, eq=False)
class Downloaded:
    """The downloads of ``result`` were written (``files`` by kind)."""

    result: FitResult
    files: Mapping[str, str]


@dataclass(frozen=True)
class CharacterChosen:
    """Pose the character in the rig file ``path`` from now on (None: the mannequin only)."""

    path: str | None


@dataclass(frozen=True, eq=False)
class PoseDragged:
    """One step of a drag moved the pose shown to ``result``; ``first``: the drag's first step
    (the pose before it becomes an undo step)."""

    result: FitResult
    first: bool = False


@dataclass(frozen=True)
class ToggleLock:
    """Lock ``joint``, or unlock it if it is locked."""

    joint: int


@dataclass(frozen=True)
class PickAlternative:
    """Show reading ``index`` of the pose shown (:func:`readings`: the gallery's slot; 0 the
    fit's or the dragged pose's own)."""

    index: int


@dataclass(frozen=True, eq=False)
class AlternativesFound:
    """The depth alternatives of ``result`` (a dragged pose) were found: ``alternatives``, each
    ``flipped`` relative to it."""

    result: FitResult
    alternatives: tuple[DepthAlternative, ...]


@dataclass(frozen=True)
class UndoPose:
    """Back to the pose shown before the last drag or pick."""


@dataclass(frozen=True)
class RedoPose:
    """Forward to the pose the last :class:`UndoPose` left."""


Event = (Strokes | NewCanvas | FitDone | Downloaded | CharacterChosen | PoseDragged | ToggleLock | PickAlternative
         | UndoPose | RedoPose | AlternativesFound)


# ----------------------------------------------------------------------------- strokes


def same_stroke(a: np.ndarray, b: np.ndarray) -> bool:
    """The same stroke (within a millionth of a pixel: the page's numbers after a JSON round trip)."""
    return a.shape == b.shape and np.allclose(a, b, atol=1e-6)


def common_prefix(a: tuple[np.ndarray, ...] | list[np.ndarray], b: tuple[np.ndarray, ...] | list[np.ndarray]) -> int:
    """How many strokes at the start of ``a`` and ``b`` are the same."""
    n = 0
    while n < min(len(a), len(b)) and same_stroke(a[n], b[n]):
        n += 1
    return n


def _fit_gone(state: PageState, **changes) -> PageState:
    """``state`` with ``changes``, a new sketch version and no fit nor anything that hangs on it."""
    return dataclasses.replace(state, fit=None, result=None, locked=frozenset(), undo_poses=(), redo_poses=(),
                               files=_no_files(), version=state.version + 1, **changes)


def _strokes(state: PageState, ev: Strokes) -> PageState:
    same = len(ev.strokes) == len(state.strokes) == common_prefix(state.strokes, ev.strokes)
    if same:  # the same sketch: the fit and its edits stay
        return dataclasses.replace(state, tops=ev.tops, parts=ev.parts, hints_ms=ev.ms)
    return _fit_gone(state, strokes=ev.strokes, tops=ev.tops, parts=ev.parts, hints_ms=ev.ms)


def _new_canvas(state: PageState, ev: NewCanvas) -> PageState:
    return PageState(presets=ev.presets, category=ev.category or "any", free=ev.free, version=state.version + 1,
                     character=state.character)


def _character(state: PageState, ev: CharacterChosen) -> PageState:
    if ev.path == state.character:
        return state
    return dataclasses.replace(state, character=ev.path)


# ----------------------------------------------------------------------------- accepting a fit


def fitness(r: FitResult) -> float:
    """What a fit maximised (the score less the weighted 2D evidence: its history's last), or the score."""
    return float(r.history[-1]) if r.history else float(r.score)


Verdict = Literal["accepted", "stale", "kept"]


def fit_verdict(state: PageState, ev: FitDone) -> Verdict:
    """Whether a finished fit becomes the page's: ``"stale"`` when the sketch changed since it
    started (another stroke list or a clean canvas); ``"kept"`` when it is a fit again of the
    fit shown, with the same method and no joints held, that ends less fit than that one
    (Fit again never gives a worse pose of the same strokes: a fit cut short by its budget on a
    busy machine); else ``"accepted"``."""
    if ev.version != state.version:
        return "stale"
    prev = state.fit
    if (prev is not None and state.result is prev and not ev.locked and prev.method == ev.result.method
            and fitness(prev) > fitness(ev.result)):
        return "kept"
    return "accepted"


def _fit_done(state: PageState, ev: FitDone) -> PageState:
    if fit_verdict(state, ev) != "accepted":
        return state
    # the fit and the pose shown; the locks it held; no undo steps (its downloads: Downloaded)
    return dataclasses.replace(state, fit=ev.result, result=ev.result, locked=ev.locked, undo_poses=(),
                               redo_poses=())


def _downloaded(state: PageState, ev: Downloaded) -> PageState:
    if ev.result is not state.result:  # of a pose no longer shown
        return state
    missing = [k for k in DOWNLOAD_KINDS + (("character",) if state.character else ()) if k not in ev.files]
    if missing:
        raise ValueError(f"Downloaded: no {', '.join(missing)} file")
    return dataclasses.replace(state, files=MappingProxyType(dict(ev.files)))


# ----------------------------------------------------------------------------- pose edits


def _shown(state: PageState) -> FitResult:
    if state.result is None:
        raise SketchfitError("fit a pose first")
    return state.result


def _step(state: PageState, before: FitResult, result: FitResult) -> PageState:
    """Show ``result``; the pose ``before`` becomes an undo step (the oldest beyond
    :data:`MAX_UNDO_STEPS` go) and the redo steps go."""
    undo = (*state.undo_poses, before)[-MAX_UNDO_STEPS:]
    return dataclasses.replace(state, result=result, undo_poses=undo, redo_poses=())


def _dragged(state: PageState, ev: PoseDragged) -> PageState:
    before = _shown(state)
    if ev.first:
        return _step(state, before, ev.result)
    return dataclasses.replace(state, result=ev.result)


def _toggle_lock(state: PageState, ev: ToggleLock) -> PageState:
    _shown(state)
    if not 0 <= ev.joint < sk.NUM_JOINTS:
        raise SketchfitError("no such joint")
    return dataclasses.replace(state, locked=state.locked ^ {ev.joint})


#: the four limbs in skeleton order (a relabelled alternative lists its limbs so)
LIMB_NAMES = ("arm_l", "arm_r", "leg_l", "leg_r")


def readings(result: FitResult) -> tuple[DepthAlternative, ...]:
    """The readings of the pose shown's drawing, in the gallery's order: its alternatives with
    the pose shown itself (``flipped`` empty) at its own slot, ``chosen_alternative`` (0 when
    None: the fit or a dragged pose); every ``flipped`` relative to the pose shown."""
    k = result.chosen_alternative or 0
    alts = list(result.alternatives)
    return tuple(alts[:k] + [DepthAlternative((), result.score, result.pose)] + alts[k:])


def relabel(flipped: tuple[str, ...], by: tuple[str, ...]) -> tuple[str, ...]:
    """The limbs a reading ``flipped`` relative to one pose differs by from the reading ``by``
    (relative to the same pose): those that differ from one of them but not both."""
    return tuple(n for n in LIMB_NAMES if (n in flipped) != (n in by))


def _pick(state: PageState, ev: PickAlternative) -> PageState:
    shown = _shown(state)
    rs = readings(shown)
    if not 0 <= ev.index < len(rs):
        raise SketchfitError(f"no alternative {ev.index}")
    if ev.index == (shown.chosen_alternative or 0):
        return state  # shown already
    a = rs[ev.index]
    fit = state.fit
    if fit is not None and a.pose is fit.pose:
        pick = fit  # back to the fit itself
    else:
        others = tuple(DepthAlternative(relabel(b.flipped, a.flipped), b.score, b.pose)
                       for k, b in enumerate(rs) if k != ev.index)
        pick = dataclasses.replace(shown, pose=a.pose, score=a.score, alternatives=others,
                                   chosen_alternative=ev.index or None)
    return _step(state, shown, pick)  # one undo step, as a drag is


def _alternatives_found(state: PageState, ev: AlternativesFound) -> PageState:
    if ev.result is not state.result:  # of a pose no longer shown
        return state
    return dataclasses.replace(state, result=dataclasses.replace(ev.result, alternatives=tuple(ev.alternatives),
                                                                 chosen_alternative=None))


def _undo_pose(state: PageState, ev: UndoPose | RedoPose) -> PageState:
    redo = isinstance(ev, RedoPose)
    src = state.redo_poses if redo else state.undo_poses
    if state.result is None or not src:
        raise SketchfitError("nothing to " + ("redo" if redo else "undo"))
    dst = state.undo_poses if redo else state.redo_poses
    dst = (*dst, state.result)
    changes = {"undo_poses": dst, "redo_poses": src[:-1]} if redo else {"undo_poses": src[:-1], "redo_poses": dst}
    return dataclasses.replace(state, result=src[-1], **changes)


_TRANSITIONS: dict[type, Callable] = {
    Strokes: _strokes, NewCanvas: _new_canvas, FitDone: _fit_done, Downloaded: _downloaded, CharacterChosen: _character,
    PoseDragged: _dragged, ToggleLock: _toggle_lock, PickAlternative: _pick, UndoPose: _undo_pose,
    RedoPose: _undo_pose, AlternativesFound: _alternatives_found,
}


def apply(state: PageState, event: Event) -> PageState:
    """The state after ``event`` (see the module docstring); ``state`` itself when nothing changes.

    Raises:
        SketchfitError: the event cannot apply to this state (no fit to edit, nothing to
            undo, no such joint or alternative).
    """
    try:
        step = _TRANSITIONS[type(event)]
    except KeyError:
        raise TypeError(f"not a page event: {type(event).__name__}") from None
    return step(state, event)
