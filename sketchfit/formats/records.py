"""The records of DESIGN.md's contracts, in one file: frozen dataclasses with ``to_json`` / ``from_json``.

* :class:`Candidate`: one retrieved database entry (the result file's ``candidates``);
* :class:`PoseRecord`: a fitted pose (the result file's ``pose``);
* :class:`DepthAlternative`: the same drawing with limbs flipped in depth;
* :class:`FitResult`: the result file of one sketch;
* :class:`Truth`: the ground truth of a synthetic sketch (``synth-sketches``' ``truth/<stem>.json``).

``to_json`` gives plain JSON values in the files' key order; ``from_json`` checks a parsed
document strictly (:mod:`sketchfit.formats.jsonio`) and raises
:class:`~sketchfit.errors.FormatError` naming the file and the key at fault. Keys beyond
the contract are ignored when read (DESIGN.md: extra keys are welcome).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..core import skeleton as sk
from ..errors import FormatError
from . import jsonio as J

PathLike = str | Path | None

#: the keys of a truth file, in the order written
TRUTH_KEYS = ("clip", "frame", "yaw_deg", "pitch_deg", "body_height_px", "joint_names", "joints_camera",
              "joints_canvas", "source", "joints_drawn")


def _floats(a: np.ndarray) -> list:
    return np.asarray(a, dtype=np.float64).tolist()


@dataclass(frozen=True)
class Candidate:
    """One retrieved database entry, and where it sits on the sketch's canvas.

    Attributes:
        entry: the database row; pose_id: its pose; clip, frame: where the pose comes
            from; mirrored: the pose is a mirror image; yaw_deg, pitch_deg: its view.
        score: its partial-matching score D after the strokes so far.
        scale: sketch pixels per database image pixel at which it was compared.
        centre: the canvas pixel where its pelvis sits (the sketch's centre).
    """

    entry: int
    pose_id: int
    clip: str
    frame: int
    mirrored: bool
    yaw_deg: float
    pitch_deg: float
    score: float
    scale: float
    centre: tuple[float, float] = (0.0, 0.0)

    def to_json(self) -> dict:
        """The result file's candidate record."""
        return {"pose_id": self.pose_id, "entry": self.entry, "clip": self.clip, "frame": self.frame,
                "mirrored": self.mirrored, "view": {"yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg},
                "score": self.score, "scale": self.scale, "centre_px": list(self.centre)}

    @classmethod
    def from_json(cls, doc: Any, where: str = "candidate", path: PathLike = None) -> Candidate:
        J.obj(doc, where, path)
        k = lambda name: J.key_of(where, name)
        view = J.field(doc, "view", where, path)
        centre = J.vector(J.field(doc, "centre_px", where, path), 2, k("centre_px"), path)
        return cls(
            entry=J.whole(J.field(doc, "entry", where, path), k("entry"), path, low=0),
            pose_id=J.whole(J.field(doc, "pose_id", where, path), k("pose_id"), path, low=0),
            clip=J.text(J.field(doc, "clip", where, path), k("clip"), path, what="the clip's name"),
            frame=J.whole(J.field(doc, "frame", where, path), k("frame"), path, low=0),
            mirrored=J.boolean(J.field(doc, "mirrored", where, path), k("mirrored"), path),
            yaw_deg=J.number(J.field(view, "yaw_deg", k("view"), path), k("view.yaw_deg"), path),
            pitch_deg=J.number(J.field(view, "pitch_deg", k("view"), path), k("view.pitch_deg"), path),
            score=J.number(J.field(doc, "score", where, path), k("score"), path, allow_nan=True),
            scale=J.number(J.field(doc, "scale", where, path), k("scale"), path, nonneg=True),
            centre=(float(centre[0]), float(centre[1])))


@dataclass(frozen=True, eq=False)
class PoseRecord:
    """A pose of the canonical skeleton in a sketch's camera frame and on its canvas.

    Attributes:
        joints_camera: ``(16, 3)`` metres, pelvis at the origin (x right, y up, z to the viewer).
        joints_canvas: ``(16, 2)`` the same joints on the sketch's canvas, pixels.
        joint_rotations: ``(16, 3)`` axis-angle local rotations; row 0 is the root
            orientation in the camera frame.
        euler_xzy_rad: ``(16, 3)`` the same as intrinsic XZY Euler angles indexed by axis
            (the refinement's parametrisation), or None when the file does not say.
        placement: ``(log scale, dx, dy)`` that moves the figure from the fit's frame
            (:class:`FitFrame`: the best retrieved entry's place) onto ``joints_canvas``: scaled
            about the frame's centre, then shifted by ``(dx, dy)`` canvas pixels; ``(0, 0, 0)``
            when the frame alone places it; None when the file does not say.
    """

    joints_camera: np.ndarray
    joints_canvas: np.ndarray
    joint_rotations: np.ndarray
    euler_xzy_rad: np.ndarray | None = None
    placement: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if self.placement is not None:
            pl = tuple(float(v) for v in self.placement)
            if len(pl) != 3 or not all(math.isfinite(v) for v in pl):
                raise ValueError(f"a placement is three finite numbers (log scale, dx, dy), got {self.placement!r}")
            object.__setattr__(self, "placement", pl)

    @property
    def root_orientation(self) -> np.ndarray:
        """``(3,)`` axis-angle: the root's rotation in the camera frame."""
        return self.joint_rotations[0]

    def to_json(self) -> dict:
        out = {"joint_names": list(sk.JOINT_NAMES), "joints_camera": _floats(self.joints_camera),
               "joints_canvas": _floats(self.joints_canvas), "root_orientation": _floats(self.root_orientation),
               "joint_rotations": _floats(self.joint_rotations)}
        if self.euler_xzy_rad is not None:
            out["euler_xzy_rad"] = _floats(self.euler_xzy_rad)
        if self.placement is not None:
            out["placement"] = {"log_scale": self.placement[0], "shift_px": list(self.placement[1:])}
        return out

    @classmethod
    def from_json(cls, doc: Any, where: str = "pose", path: PathLike = None) -> PoseRecord:
        J.obj(doc, where, path)
        k = lambda name: J.key_of(where, name)
        J.joint_names(J.field(doc, "joint_names", where, path), k("joint_names"), path)
        cam = J.joint_array(J.field(doc, "joints_camera", where, path), 3, k("joints_camera"), path)
        can = J.joint_array(J.field(doc, "joints_canvas", where, path), 2, k("joints_canvas"), path)
        J.vector(J.field(doc, "root_orientation", where, path), 3, k("root_orientation"), path)
        rot = J.joint_array(J.field(doc, "joint_rotations", where, path), 3, k("joint_rotations"), path)
        return cls(cam, can, rot, *cls.optional_json(doc, where, path))

    @staticmethod
    def optional_json(doc: Mapping, where: str, path: PathLike = None) -> tuple[np.ndarray | None, tuple | None]:
        """The optional keys of a pose's document: ``(euler_xzy_rad, placement)``, None where absent."""
        k = lambda name: J.key_of(where, name)
        euler = doc.get("euler_xzy_rad")
        if euler is not None:
            euler = J.joint_array(euler, 3, k("euler_xzy_rad"), path)
        placement = None
        if doc.get("placement") is not None:
            pl = J.obj(doc["placement"], k("placement"), path)
            log_scale = J.number(J.field(pl, "log_scale", k("placement"), path), k("placement") + ".log_scale", path)
            dx, dy = J.vector(J.field(pl, "shift_px", k("placement"), path), 2, k("placement") + ".shift_px", path)
            placement = (log_scale, float(dx), float(dy))
        return euler, placement


@dataclass(frozen=True)
class FitFrame:
    """Where a fit's figure sits on the sketch's canvas before its own placement: the best
    retrieved entry's place (:meth:`~sketchfit.retrieval.record.Retrieval.frame`), the frame
    of the objective the pose was refined against.

    Attributes:
        canvas_px: the canvas ``(width, height)``.
        centre_px: ``(x, y)`` canvas pixel of the pelvis.
        scale: canvas pixels per pixel of the database's image frame.
        px_per_m: canvas pixels per metre of the body.
    """

    canvas_px: tuple[int, int]
    centre_px: tuple[float, float]
    scale: float
    px_per_m: float

    def to_json(self) -> dict:
        return {"canvas_px": list(self.canvas_px), "centre_px": list(self.centre_px), "scale": self.scale,
                "px_per_m": self.px_per_m}

    @classmethod
    def from_json(cls, doc: Any, where: str = "frame", path: PathLike = None) -> FitFrame:
        J.obj(doc, where, path)
        k = lambda name: J.key_of(where, name)
        size = J.array_of(J.field(doc, "canvas_px", where, path), k("canvas_px"), path)
        if len(size) != 2:
            raise FormatError(f"expected [width, height], got {len(size)} numbers", path, k("canvas_px"))
        w, h = (J.whole(v, f"{k('canvas_px')}[{i}]", path, low=1) for i, v in enumerate(size))
        cx, cy = J.vector(J.field(doc, "centre_px", where, path), 2, k("centre_px"), path)
        scale, ppm = (J.number(J.field(doc, name, where, path), k(name), path) for name in ("scale", "px_per_m"))
        if not (scale > 0 and ppm > 0):
            raise FormatError(f"scale and px_per_m must be > 0, got {scale} and {ppm}", path, where)
        return cls((w, h), (float(cx), float(cy)), scale, ppm)


@dataclass(frozen=True, eq=False)
class DepthAlternative:
    """The fitted drawing with some limbs flipped front <-> back.

    Attributes:
        flipped: the limbs flipped (part names, e.g. ``("arm_l", "leg_r")``).
        score: its score (as :attr:`FitResult.score`).
        pose: the flipped pose.
    """

    flipped: tuple[str, ...]
    score: float
    pose: PoseRecord

    def to_json(self) -> dict:
        p = self.pose.to_json()
        out = {"flipped": list(self.flipped), "score": self.score, "joint_rotations": p["joint_rotations"],
               "joints_camera": p["joints_camera"], "joints_canvas": p["joints_canvas"]}
        for key in ("euler_xzy_rad", "placement"):
            if key in p:
                out[key] = p[key]
        return out

    @classmethod
    def from_json(cls, doc: Any, where: str = "alternative", path: PathLike = None) -> DepthAlternative:
        J.obj(doc, where, path)
        k = lambda name: J.key_of(where, name)
        flipped = J.array_of(J.field(doc, "flipped", where, path), k("flipped"), path)
        limbs = {"arm_l", "arm_r", "leg_l", "leg_r"}
        for i, name in enumerate(flipped):
            if name not in limbs:
                raise FormatError(f"expected a limb ({', '.join(sorted(limbs))}), got {J.describe(name)}", path,
                                  f"{k('flipped')}[{i}]")
        rot = J.joint_array(J.field(doc, "joint_rotations", where, path), 3, k("joint_rotations"), path)
        cam = J.joint_array(J.field(doc, "joints_camera", where, path), 3, k("joints_camera"), path)
        can = J.joint_array(J.field(doc, "joints_canvas", where, path), 2, k("joints_canvas"), path)
        return cls(tuple(flipped), J.number(J.field(doc, "score", where, path), k("score"), path),
                   PoseRecord(cam, can, rot, *PoseRecord.optional_json(doc, where, path)))


@dataclass(frozen=True, eq=False)
class FitResult:
    """The result of fitting one sketch (DESIGN.md, "Result file").

    Attributes:
        sketch: the sketch file (or other origin) fitted.
        candidates: the top retrieved entries after the last stroke, best first.
        pose: the fitted pose.
        score: dist2 of the sketch's and the pose's descriptors (weighted mean over the
            drawn parts; 1 = perfect).
        method: the refinement method.
        retrieval_ms, refinement_ms: wall-clock time of the two steps.
        start_score: the top retrieved pose's score (NaN when unknown).
        part_scores: per drawn part.
        parts: the part of each stroke, in drawing order (free-order sketches: as inferred).
        seed: the refinement's random seed; evaluations: poses scored.
        frozen_joints: joints held fixed; history: best score after each step.
        alternatives: depth alternatives other than the fitted pose, each the most different from
            the fit and those before it (:func:`~sketchfit.refine.depth.depth_alternatives`);
            in the UI's files, the other readings of ``pose``'s drawing, each ``flipped``
            relative to ``pose`` (after a pick, the pose it replaced among them; after a drag,
            those found for the dragged pose).
        chosen_alternative: set when the pose is one of the alternatives (the UI's pick): the
            pose's slot among the readings (the alternatives with the pose put in at that slot).
        retrieved: the descriptor ranking's top list when ``candidates`` is another order
            (re-ranked); empty when they are the same.
        database: the database file fitted against (``"default"``: the default database).
        stopped: the fit was stopped before its end (the UI's Cancel): the best pose it had
            found by then (written only when true).
        settings: every fitting setting the result was fitted with
            (:meth:`~sketchfit.fitting.fitter.FitSettings.to_json`), or None (older files):
            what a resumed batch run compares with its own.
        frame: the frame the pose and its alternatives were refined in (their ``placement``
            is relative to it), or None (older files).
    """

    sketch: str
    candidates: tuple[Candidate, ...]
    pose: PoseRecord
    score: float
    method: str
    retrieval_ms: float
    refinement_ms: float
    start_score: float = math.nan
    part_scores: dict[str, float] | None = None
    parts: tuple[str, ...] = ()
    seed: int | None = None
    evaluations: int | None = None
    frozen_joints: tuple[str, ...] = ()
    history: tuple[float, ...] = ()
    alternatives: tuple[DepthAlternative, ...] = ()
    chosen_alternative: int | None = None
    retrieved: tuple[Candidate, ...] = ()
    database: str | None = None
    stopped: bool = False
    settings: dict | None = None
    frame: FitFrame | None = None

    @property
    def timing_ms(self) -> float:
        """Retrieval and refinement together, milliseconds."""
        return self.retrieval_ms + self.refinement_ms

    def to_json(self) -> dict:
        out: dict[str, Any] = {
            "sketch": self.sketch, "candidates": [c.to_json() for c in self.candidates], "pose": self.pose.to_json(),
            "score": self.score, "method": self.method,
            "timing_ms": {"retrieval": self.retrieval_ms, "refinement": self.refinement_ms},
            "start_score": self.start_score, "part_scores": dict(self.part_scores or {}), "parts": list(self.parts),
            "seed": self.seed, "evaluations": self.evaluations, "frozen_joints": list(self.frozen_joints),
            "history": list(self.history), "alternatives": [a.to_json() for a in self.alternatives],
        }
        if self.chosen_alternative is not None:
            out["chosen_alternative"] = self.chosen_alternative
        if self.retrieved:
            out["retrieved"] = [c.to_json() for c in self.retrieved]
        if self.database is not None:
            out["database"] = self.database
        if self.stopped:
            out["stopped"] = True
        if self.settings is not None:
            out["settings"] = self.settings
        if self.frame is not None:
            out["frame"] = self.frame.to_json()
        return out

    @classmethod
    def from_json(cls, doc: Any, path: PathLike = None) -> FitResult:
        """A result document; the keys DESIGN.md requires must be there, the others may."""
        J.document(doc, path)
        sketch = J.string(J.field(doc, "sketch", None, path), "sketch", path, what="the sketch file's path")
        cands = J.array_of(J.field(doc, "candidates", None, path), "candidates", path)
        pose = PoseRecord.from_json(J.field(doc, "pose", None, path), "pose", path)
        score = J.number(J.field(doc, "score", None, path), "score", path)
        method = J.text(J.field(doc, "method", None, path), "method", path, what="the method's name")
        timing = J.field(doc, "timing_ms", None, path)
        J.obj(timing, "timing_ms", path)
        ret = J.number(J.field(timing, "retrieval", "timing_ms", path), "timing_ms.retrieval", path, nonneg=True)
        ref = J.number(J.field(timing, "refinement", "timing_ms", path), "timing_ms.refinement", path, nonneg=True)
        opt = _Optional(doc, path)
        return cls(
            sketch=sketch, candidates=tuple(Candidate.from_json(c, f"candidates[{i}]", path) for i, c in enumerate(cands)),
            pose=pose, score=score, method=method, retrieval_ms=ret, refinement_ms=ref,
            start_score=opt.number("start_score", math.nan),
            part_scores=opt.scores("part_scores"), parts=opt.names("parts"),
            seed=opt.whole("seed"), evaluations=opt.whole("evaluations"),
            frozen_joints=opt.names("frozen_joints"), history=opt.numbers("history"),
            alternatives=tuple(DepthAlternative.from_json(a, f"alternatives[{i}]", path)
                               for i, a in enumerate(J.array_of(doc.get("alternatives", []), "alternatives", path))),
            chosen_alternative=opt.whole("chosen_alternative"),
            retrieved=tuple(Candidate.from_json(c, f"retrieved[{i}]", path)
                            for i, c in enumerate(J.array_of(doc.get("retrieved", []), "retrieved", path))),
            database=opt.string("database"), stopped=opt.flag("stopped"),
            settings=None if doc.get("settings") is None else dict(J.obj(doc["settings"], "settings", path)),
            frame=None if doc.get("frame") is None else FitFrame.from_json(doc["frame"], "frame", path))


class _Optional:
    """Reads the optional keys of a result document (absent or null: the default)."""

    def __init__(self, doc: dict, path: PathLike):
        self.doc, self.path = doc, path

    def number(self, key: str, default: float) -> float:
        v = self.doc.get(key)
        return default if v is None else J.number(v, key, self.path, allow_nan=True)

    def flag(self, key: str) -> bool:
        v = self.doc.get(key)
        if v is None:
            return False
        if not isinstance(v, bool):
            raise FormatError(f"{self.path or 'result'}: {key} must be true or false, got {v!r}")
        return v

    def whole(self, key: str) -> int | None:
        v = self.doc.get(key)
        return None if v is None else J.whole(v, key, self.path, low=0)

    def string(self, key: str) -> str | None:
        v = self.doc.get(key)
        return None if v is None else J.string(v, key, self.path)

    def names(self, key: str) -> tuple[str, ...]:
        return tuple(J.text(v, f"{key}[{i}]", self.path)
                     for i, v in enumerate(J.array_of(self.doc.get(key) or [], key, self.path)))

    def numbers(self, key: str) -> tuple[float, ...]:
        return tuple(J.number(v, f"{key}[{i}]", self.path, allow_nan=True)
                     for i, v in enumerate(J.array_of(self.doc.get(key) or [], key, self.path)))

    def scores(self, key: str) -> dict[str, float]:
        v = self.doc.get(key) or {}
        J.obj(v, key, self.path)
        return {name: J.number(s, f"{key}.{name}", self.path, allow_nan=True) for name, s in v.items()}


@dataclass(frozen=True, eq=False)
class Truth:
    """The ground truth of a synthetic sketch: the true joints before any drawing noise.

    Attributes:
        clip, frame: the mocap frame drawn; yaw_deg, pitch_deg: the view.
        body_height_px: the standing body's height on the canvas at the scale drawn.
        joints_camera: ``(16, 3)`` metres in the view's camera frame, pelvis at 0.
        joints_canvas: ``(16, 2)`` canvas pixels.
        source: the motion file.
        joints_drawn: ``(16, 2)`` the joints the strokes were drawn through (after the drawing
            noise's proportion error and jitter: the sketch's own 2D error), or None.
    """

    clip: str
    frame: int
    yaw_deg: float
    pitch_deg: float
    body_height_px: float
    joints_camera: np.ndarray
    joints_canvas: np.ndarray
    source: str = ""
    joints_drawn: np.ndarray | None = None

    def to_json(self) -> dict:
        return {"clip": self.clip, "frame": self.frame, "yaw_deg": self.yaw_deg, "pitch_deg": self.pitch_deg,
                "body_height_px": self.body_height_px, "joint_names": list(sk.JOINT_NAMES),
                "joints_camera": _floats(self.joints_camera), "joints_canvas": _floats(self.joints_canvas),
                "source": self.source, **({} if self.joints_drawn is None else {"joints_drawn": _floats(self.joints_drawn)})}

    @classmethod
    def from_json(cls, doc: Any, path: PathLike = None) -> Truth:
        J.document(doc, path)
        clip = J.string(J.field(doc, "clip", None, path), "clip", path, what="the clip's name")
        frame = J.field(doc, "frame", None, path)
        if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
            raise FormatError(f"expected a frame index >= 0, got {J.describe(frame)}", path, "frame")
        yaw = J.number(J.field(doc, "yaw_deg", None, path), "yaw_deg", path)
        pitch = J.number(J.field(doc, "pitch_deg", None, path), "pitch_deg", path)
        height = J.number(J.field(doc, "body_height_px", None, path), "body_height_px", path)
        if height <= 0:
            raise FormatError(f"expected a positive size, got {height:g}", path, "body_height_px")
        J.joint_names(J.field(doc, "joint_names", None, path), "joint_names", path)
        cam = J.joint_array(J.field(doc, "joints_camera", None, path), 3, "joints_camera", path)
        can = J.joint_array(J.field(doc, "joints_canvas", None, path), 2, "joints_canvas", path)
        source = doc.get("source", "")
        drawn = doc.get("joints_drawn")
        drawn = None if drawn is None else J.joint_array(drawn, 2, "joints_drawn", path)
        return cls(clip, frame, yaw, pitch, height, cam, can, source if isinstance(source, str) else "", drawn)
