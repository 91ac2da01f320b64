"""Synthetic sketches with ground truth, from mocap: the input of ``sketchfit synth-sketches``.

:func:`synthesize` picks random ``(file, frame)`` pairs from motion files, a random view
and a random size and place on the canvas, and draws each pose the way a person copying
a stick figure would. For every sketch it writes

* ``DIR/<stem>.json``: a fixed-order sketch file of all 7 strokes (DESIGN.md, "Sketch
  file"; :func:`sketchfit.formats.sketch.save_sketch`), no ``category``;
* ``DIR/truth/<stem>.json``: the true joints before any drawing noise::

      {"clip": "walk", "frame": 12, "yaw_deg": 123.4, "pitch_deg": 8.1,
       "body_height_px": 402.7, "joint_names": [16 canonical names],
       "joints_camera": [[x, y, z] x 16], "joints_canvas": [[u, v] x 16],
       "source": "path/of/the/motion/file"}

``stem`` is ``<clip>_<frame:05d>_<i:03d>`` (``i`` the sketch's index, so stems are
unique; characters other than letters, digits, ``_``, ``-`` and ``.`` in a clip name
become ``_``). Every file is written atomically; the truth before its sketch, so a
sketch never exists without its truth.

Sampling (all from one seed; the same seed and arguments give the same files byte for byte)
-------------------------------------------------------------------------------------------
* clip: uniform over the given files (each file equally likely, however long), then
  frame: uniform over that file's frames (``frame`` is the 0-based frame index in the
  file). Draws are independent, so a pair may repeat (with another view and size).
* pose: the clip retargeted to the canonical skeleton
  (:func:`sketchfit.mocap.retarget.retarget`), canonical FK, then the heading removed
  (:func:`sketchfit.core.pose.remove_heading`: pelvis at the origin, facing +z).
* view: yaw uniform in ``[0, 360)`` and pitch uniform in ``[-10, 30]`` degrees by default
  (:class:`ViewSampling`); or uniform over the views of a given
  :class:`~sketchfit.render.views.ViewSet`. Yaw 0 sees the character's front, pitch > 0 looks
  down (:func:`sketchfit.render.views.camera_rotation`).
* size: ``body_height_px`` uniform in 40 %–75 % of the canvas by default. It is the
  height on the canvas of the canonical body standing (:func:`sketchfit.core.skeleton.body_height_m`,
  1.569 m), so one pixel scale ``px_per_m = body_height_px / body_height_m()`` holds for
  the whole sketch whatever the pose (a crouch is drawn smaller than a stand, as it
  would be). Where the posed figure would not fit the canvas less the margins at that
  size (a cartwheel seen broadside), the scale is reduced until it does, and the
  truth records the size actually used.
* placement: uniform over the pelvis positions that keep every true joint inside the
  canvas, ``margin_frac`` of the canvas away from its edges.

Projection (orthographic, as in :mod:`sketchfit.descriptor.describe`)::

    joints_camera = camera_rotation(yaw, pitch) @ joints_heading_removed   # metres, pelvis 0
    joints_canvas = pelvis_px + px_per_m * (x_cam, -y_cam)                 # pixels, y down (CanvasFrame.project)

Noise model (:mod:`sketchfit.fitting.noise`, :class:`~sketchfit.fitting.noise.NoiseConfig`)
---------------------------------------------------------------------------
The strokes are drawn by :func:`sketchfit.fitting.noise.draw_strokes` on the true 2D joints, in
this order (its randomness comes from a generator of its own per sketch, so changing the
noise never changes which poses, views and sizes are picked):

1. ``proportion`` (default 0.08): each bone's 2D vector is scaled by ``1 + N(0, proportion)``
   from the root outwards; the joints below a bone move with it (wrong proportions).
2. ``jitter`` (0.012): every joint moves by ``N(0, jitter * h)`` in x and in y, ``h`` the
   larger side of the 2D figure's bounding box (misplaced joints).
3. ``wobble`` (0.02): every segment bends sideways by two low-frequency sine waves of
   amplitude ``wobble * segment length``, zero at the joints (an unsteady hand).
4. ``spacing_px`` (6.0): the mouse samples a point every ``spacing_px`` pixels on average;
   ``spacing_jitter`` (0.5) makes each gap vary by up to ``+-50 %``; ``tremor_px`` (0.4)
   adds ``N(0, tremor_px)`` pixels of high-frequency noise to every sample.

:data:`sketchfit.fitting.noise.NO_NOISE` switches off 1–3, the tremor and the uneven gaps: the strokes run
exactly through the true joints, sampled evenly every ``spacing_px`` or closer. A stroke
follows the polyline of its part (DESIGN.md, "The seven strokes"); drawn points may
leave the canvas by a few pixels near its edge (the sketch contract allows that).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.pose import remove_heading
from ..errors import MotionFormatError, SketchfitError
from ..formats.atomic import write_json
from ..formats.records import TRUTH_KEYS, Truth
from ..formats.sketch import MAX_CANVAS_PX, Sketch, Stroke
from ..formats.sketchfile import save_sketch
from ..mocap.jointmap import JointMap, load_joint_map
from ..mocap.load import known_extensions, load_motion, motion_files as motion_files_in
from ..mocap.retarget import CanonicalMotion, retarget
from ..render.frames import DEFAULT_CANVAS_PX, CanvasFrame
from ..render.views import ViewSet, camera_rotation
from .noise import NoiseConfig, draw_sketch

__all__ = ["TRUTH_KEYS", "ViewSampling", "camera_joints", "sketch_stem", "synthesize"]


@dataclass(frozen=True)
class ViewSampling:
    """Ranges the random views are drawn from, degrees: yaw uniform in ``[yaw_deg[0], yaw_deg[1])``,
    pitch uniform in ``[pitch_deg[0], pitch_deg[1]]``."""

    yaw_deg: tuple[float, float] = (0.0, 360.0)
    pitch_deg: tuple[float, float] = (-10.0, 30.0)

    def __post_init__(self) -> None:
        for name, (lo_ok, hi_ok) in (("yaw_deg", (-720.0, 720.0)), ("pitch_deg", (-90.0, 90.0))):
            r = getattr(self, name)
            try:
                lo, hi = (float(v) for v in r)
            except (TypeError, ValueError):
                raise SketchfitError(f"views.{name} must be a (low, high) pair of degrees, got {r!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and lo_ok <= lo <= hi <= hi_ok):
                raise SketchfitError(
                    f"views.{name} must be finite with {lo_ok:g} <= low <= high <= {hi_ok:g}, got {r!r}")
            object.__setattr__(self, name, (lo, hi))


# ----------------------------------------------------------------------------- projection


def camera_joints(joints_world: np.ndarray, yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """Joints in a view's camera frame: ``(16, 3)`` metres, pelvis at the origin.

    Args:
        joints_world: ``(16, 3)`` canonical joints (the heading already removed when the
            view is to be relative to the character's front).
    """
    j = np.asarray(joints_world, dtype=np.float64)
    rot = camera_rotation(torch.tensor([float(yaw_deg)], dtype=torch.float64),
                          torch.tensor([float(pitch_deg)], dtype=torch.float64))[0].numpy()
    return (j - j[:1]) @ rot.T


def sketch_stem(clip: str, frame: int, index: int) -> str:
    """``<clip>_<frame:05d>_<index:03d>``, the clip name made safe for a file name."""
    safe = re.sub(r"[^A-Za-z0-9_.-]+", "_", clip).strip("._") or "clip"
    return f"{safe}_{frame:05d}_{index:03d}"


# ----------------------------------------------------------------------------- inputs


def _check_range(name: str, r, lo_ok: float, hi_ok: float, open_low: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in r)
    except (TypeError, ValueError):
        raise SketchfitError(f"{name} must be a (low, high) pair, got {r!r}") from None
    low_ok = lo > lo_ok if open_low else lo >= lo_ok
    if not (math.isfinite(lo) and math.isfinite(hi) and low_ok and lo <= hi <= hi_ok):
        raise SketchfitError(f"{name} must satisfy {lo_ok:g} {'<' if open_low else '<='} low <= high <= "
                             f"{hi_ok:g}, got {r!r}")
    return lo, hi


def _whole(name: str, v, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)):
        raise SketchfitError(f"{name} must be a whole number, got {v!r}")
    if v < low:
        raise SketchfitError(f"{name} must be at least {low}, got {int(v)}")
    return int(v)


def _expand_folders(motion_files: Iterable) -> list:
    """The inputs with every folder replaced by the motion files in it (:func:`~sketchfit.mocap.load.motion_files`)."""
    files = []
    for f in motion_files:
        if isinstance(f, CanonicalMotion) or not Path(f).is_dir():
            files.append(f if isinstance(f, CanonicalMotion) else Path(f))
            continue
        found = motion_files_in(f)
        if not found:
            raise MotionFormatError(f"the folder holds no motion file (of {', '.join(known_extensions())})", f)
        files += found
    return files


def _load_clips(files: list, joint_map: JointMap | None, asf, unit_m, fps) -> list[CanonicalMotion]:
    clips = []
    for p in files:
        if isinstance(p, CanonicalMotion):  # already on the canonical skeleton
            if p.num_frames < 1:
                raise SketchfitError(f"clip {p.name!r} has no frames")
            clips.append(p)
            continue
        motion = load_motion(p, asf=asf, unit_m=unit_m, fps=fps)
        if motion.num_frames < 1:
            raise MotionFormatError("motion has no frames", p)
        clips.append(retarget(motion, joint_map))
    return clips


# ----------------------------------------------------------------------------- synthesis


def synthesize(
    motion_files: Iterable[str | Path | CanonicalMotion] | str | Path | CanonicalMotion,
    out_dir: str | Path,
    count: int = 20,
    seed: int = 0,
    noise: NoiseConfig = NoiseConfig(),
    canvas_px: int = DEFAULT_CANVAS_PX,
    views: ViewSampling | ViewSet = ViewSampling(),
    joint_map: JointMap | str | Path | None = None,
    asf: str | Path | None = None,
    *,
    body_height_frac: tuple[float, float] = (0.40, 0.75),
    margin_frac: float = 0.02,
    unit_m: float | None = None,
    fps: float | None = None,
) -> list[Path]:
    """Write ``count`` synthetic sketches and their truth files into ``out_dir`` (see the module docstring).

    Args:
        motion_files: mocap files of any registered format (:data:`sketchfit.mocap.load.READERS`)
            or folders of them (:func:`sketchfit.mocap.load.motion_files`), or one file; a
            :class:`~sketchfit.mocap.retarget.CanonicalMotion` stands for a clip already on the
            canonical skeleton (poses made on purpose, e.g. by an evaluation).
        out_dir: the folder for the sketches; ``out_dir/truth`` gets the truth files. Both
            are created; files of the same names are replaced.
        count: how many sketches, >= 1.
        seed: the seed (a whole number >= 0).
        noise: the hand-drawing noise (:data:`sketchfit.fitting.noise.NO_NOISE` for exact strokes).
        canvas_px: width = height of the canvas, pixels.
        views: ranges of random yaw and pitch, or a fixed set of views to pick from.
        joint_map: map of the files' skeletons to the canonical one (a :class:`JointMap` or
            a YAML file); default the built-in map that fits each file.
        asf: the skeleton of .amc files (default: found beside each).
        body_height_frac: range of the standing body's height on the canvas, as a share
            of the canvas size.
        margin_frac: the true joints stay this share of the canvas away from its edges.
        unit_m, fps: passed to :func:`sketchfit.mocap.load.load_motion`.

    Returns:
        the sketch files written, in order.

    Raises:
        SketchfitError: a bad argument (``count`` < 1, no files, a bad range) or a file
            that cannot be written; MotionFormatError / JointMapError (both
            SketchfitErrors): a motion file that cannot be read or mapped, naming it.
    """
    count, seed, canvas_px = _whole("count", count, 1), _whole("seed", seed, 0), _whole("canvas_px", canvas_px, 16)
    heights, margin_frac = _check_synth_args(canvas_px, noise, views, body_height_frac, margin_frac)
    files, clips = _synth_clips(motion_files, joint_map, asf, unit_m, fps)
    out = Path(out_dir)
    truth_dir = out / "truth"
    try:
        truth_dir.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise SketchfitError(f"{truth_dir}: cannot create the output folder: {e.strerror or e}") from None

    pick = np.random.default_rng([seed, 0])  # clips, frames, views, sizes, places
    written: list[Path] = []
    for i in range(count):
        c = int(pick.integers(len(clips)))
        clip = clips[c]
        frame = int(pick.integers(clip.num_frames))
        yaw, pitch = _pick_view(pick, views)
        height_px = float(pick.uniform(*heights)) * canvas_px
        place = pick.uniform(0.0, 1.0, size=2)
        cam, canvas, height_px = _placed_joints(clip, frame, yaw, pitch, height_px, place, canvas_px, margin_frac)
        sketch, drawn_joints = _drawn_sketch(canvas, np.random.default_rng([seed, 1, i]), noise, canvas_px)
        stem = sketch_stem(clip.name, frame, i)
        source = str(files[c]) if isinstance(files[c], Path) else str(clip.source_path or clip.name)
        truth = Truth(clip.name, frame, yaw, pitch, height_px, cam, canvas, source, drawn_joints).to_json()
        try:
            write_json(truth_dir / f"{stem}.json", truth)
        except OSError as e:
            raise SketchfitError(f"{truth_dir / (stem + '.json')}: cannot write: {e.strerror or e}") from None
        save_sketch(sketch, out / f"{stem}.json")
        written.append(out / f"{stem}.json")
    return written


def _synth_clips(motion_files, joint_map, asf, unit_m, fps) -> tuple[list, list]:
    """:func:`synthesize`'s motion files (folders expanded) and their clips on the canonical skeleton."""
    if isinstance(motion_files, (str, Path, CanonicalMotion)):
        motion_files = [motion_files]
    files = _expand_folders(motion_files)
    if not files:
        raise SketchfitError("no motion files given: synthetic sketches need at least one clip")
    if isinstance(joint_map, (str, Path)):
        joint_map = load_joint_map(joint_map)
    return files, _load_clips(files, joint_map, asf, unit_m, fps)


def _check_synth_args(canvas_px: int, noise, views, body_height_frac, margin_frac) -> tuple[tuple[float, float], float]:
    """:func:`synthesize`'s arguments checked: ``(body height range, margin share)``."""
    if canvas_px > MAX_CANVAS_PX:
        raise SketchfitError(f"canvas_px must be at most {MAX_CANVAS_PX}, got {canvas_px}")
    if not isinstance(noise, NoiseConfig):
        raise SketchfitError(f"noise must be a NoiseConfig, got {type(noise).__name__}")
    if not isinstance(views, (ViewSampling, ViewSet)):
        raise SketchfitError(f"views must be a ViewSampling or a ViewSet, got {type(views).__name__}")
    heights = _check_range("body_height_frac", body_height_frac, 0.0, 1.0, open_low=True)
    try:
        margin_frac = float(margin_frac)
    except (TypeError, ValueError):
        raise SketchfitError(f"margin_frac must be a number, got {margin_frac!r}") from None
    if not (math.isfinite(margin_frac) and 0.0 <= margin_frac < 0.25):
        raise SketchfitError(f"margin_frac must lie in [0, 0.25), got {margin_frac}")
    return heights, margin_frac


def _pick_view(pick: np.random.Generator, views) -> tuple[float, float]:
    """A view ``(yaw, pitch)`` degrees: one of a fixed set, or drawn from the ranges."""
    if isinstance(views, ViewSet):
        v = int(pick.integers(len(views)))
        return float(views.yaw_deg[v]), float(views.pitch_deg[v])
    yaw = float(pick.uniform(*views.yaw_deg))
    return yaw, float(pick.uniform(*views.pitch_deg))


def _placed_joints(clip, frame: int, yaw: float, pitch: float, height_px: float, place, canvas_px: int,
                   margin_frac: float) -> tuple[np.ndarray, np.ndarray, float]:
    """A clip's frame seen from ``(yaw, pitch)``, at ``height_px`` (less if the figure would not
    fit inside the margins) and at the place ``place`` (two shares of the room left):
    ``(camera joints (16, 3) m, canvas joints (16, 2) px, the body height px)``."""
    body_m, size = sk.body_height_m(), float(canvas_px)
    margin = margin_frac * size
    avail = size - 2.0 * margin
    world = clip.joint_positions(np.array([frame]))
    posed = remove_heading(torch.from_numpy(world))[0].numpy()
    cam = camera_joints(posed, yaw, pitch)
    lo, hi = cam[:, :2].min(axis=0), cam[:, :2].max(axis=0)
    extent = np.maximum(hi - lo, 1e-9)
    px_per_m = min(height_px / body_m, float(avail / extent[0]), float(avail / extent[1]))
    # pelvis x in [margin - s*min_x, size - margin - s*max_x]; y flips (canvas y down)
    x0, x1 = margin - px_per_m * lo[0], size - margin - px_per_m * hi[0]
    y0, y1 = margin + px_per_m * hi[1], size - margin + px_per_m * lo[1]
    pelvis = (x0 + float(place[0]) * max(x1 - x0, 0.0), y0 + float(place[1]) * max(y1 - y0, 0.0))
    canvas = CanvasFrame.at_px_per_m(canvas_px, canvas_px, pelvis, px_per_m).project(torch.from_numpy(cam)).numpy()
    return cam, canvas, px_per_m * body_m


def _drawn_sketch(canvas: np.ndarray, draw: np.random.Generator, noise, canvas_px: int) -> tuple[Sketch, np.ndarray]:
    """The strokes drawn through canvas joints ``(16, 2)`` with the hand's ``noise``: the
    sketch and the joints the strokes went through."""
    drawn_strokes, drawn_joints = draw_sketch(canvas, draw, noise)
    strokes = []
    for (part, _), pts in zip(sk.PARTS, drawn_strokes):
        if len(pts) < 2:  # a part seen exactly end-on: a dot
            pts = np.concatenate([pts, pts[-1:]])
        strokes.append(Stroke(part, pts))
    return Sketch(canvas_px, canvas_px, tuple(strokes)), drawn_joints
