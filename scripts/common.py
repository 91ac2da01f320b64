"""What the scripts share: a stopwatch and the machine's load, the held-out sets, markdown
tables and the Pillow line plot. Not part of the package; the scripts run as
``python scripts/x.py``, so ``scripts/`` is on ``sys.path`` and ``from common import ...`` works.

* hand-drawn sketches of database entries at a random place and size (:func:`place`,
  :func:`database_sketch`; :func:`sketch_of` makes seven strokes a ``Sketch`` for the ``Fitter``);
* timing: :class:`Stopwatch` (``with Stopwatch() as sw: ...; sw.seconds``, wall seconds by
  ``time.perf_counter``), :func:`load_average` (print it beside timings: other processes
  on this small machine skew them) and :func:`set_threads`;
* held-out sets: the default clips by name (:func:`default_clips`), a database without one of
  them (:func:`database_without`, the leave-one-clip-out loop: :func:`leave_one_clip_out`),
  the other studios' clips of ``../shared/data`` per split (:data:`SPLITS`,
  :func:`shared_files`), the fidelity sets (:func:`fidelity_sets`) and the grid's sources
  (:func:`grid_sources`);
* :func:`markdown_table`, :func:`line_plot`.
"""

from __future__ import annotations

import dataclasses
import os
import time
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: the other studios' clips (CMU BVH, CMU ASF/AMC, endorphin), beside the checkout
SHARED = ROOT.parent / "shared" / "data"
#: held-out sources per split: ``dev`` is tuned on, ``report`` only measured
SPLITS = {
    "dev": {"studios": ("cmu_bvh/131_01.bvh", "cmu_asf_amc/lambada.amc"), "loo": ("walk", "kick")},
    "report": {"studios": ("cmu_bvh/131_02.bvh", "cmu_asf_amc/pirouette.amc", "asf_amc_endorphin/walking.amc"),
               "loo": ("dance_a", "cartwheel", "jump")},
}


# ----------------------------------------------------------------------------- timing


class Stopwatch:
    """Wall seconds (``time.perf_counter``) of a ``with`` block: ``sw.seconds`` after it,
    :attr:`elapsed` while it runs."""

    def __init__(self) -> None:
        self.start = time.perf_counter()
        self.seconds = 0.0

    def __enter__(self) -> Stopwatch:
        self.start = time.perf_counter()
        return self

    def __exit__(self, *exc) -> None:
        self.seconds = time.perf_counter() - self.start

    @property
    def elapsed(self) -> float:
        return time.perf_counter() - self.start


def timed(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` -> ``(its result, wall seconds)``."""
    with Stopwatch() as sw:
        out = fn(*args, **kwargs)
    return out, sw.seconds


def load_average() -> str:
    """The machine's 1-minute load average, to print beside timings."""
    try:
        return f"{os.getloadavg()[0]:.2f}"
    except OSError:
        return "?"


def set_threads(n: int) -> str:
    """Set torch's thread count (0: leave the default); returns a line for the report."""
    import torch

    if n > 0:
        torch.set_num_threads(n)
    return f"torch threads: {torch.get_num_threads()}, load average at start: {load_average()}"


# ----------------------------------------------------------------------------- hand-drawn sketches


def place(db, px: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Database joints (its image frame) -> a random size (0.8 to 1.5) and place (+-60 px)
    on the 720 px canvas."""
    from sketchfit.render.frames import CanvasFrame

    return CanvasFrame(scale=rng.uniform(0.8, 1.5), image=db.frame).place(px) + rng.uniform(-60, 60, size=2)


def sketch_of(strokes: Sequence[np.ndarray]):
    """Seven strokes in the fixed part order -> a fixed-order ``Sketch`` on the default canvas."""
    from sketchfit.core import skeleton as sk
    from sketchfit.formats import Sketch, Stroke
    from sketchfit.render.frames import DEFAULT_CANVAS_PX

    return Sketch(DEFAULT_CANVAS_PX, DEFAULT_CANVAS_PX,
                  tuple(Stroke(part, np.asarray(st, dtype=np.float64)) for part, st in zip(sk.PART_NAMES, strokes)))


def database_sketch(db, entry: int, rng: np.random.Generator, noise=None):
    """Entry ``entry`` of ``db`` drawn by hand (``sketchfit.fitting.noise``, default noise) at
    a random place and size on the canvas: a fixed-order ``Sketch``."""
    from sketchfit.fitting.noise import NoiseConfig, draw_strokes

    px = place(db, db.entry_pixels(entry)[0].numpy(), rng)
    return sketch_of(draw_strokes(px, rng, noise or NoiseConfig()))


# ----------------------------------------------------------------------------- held-out sets


def default_clips() -> dict[str, Path]:
    """The default DeepMimic clips by short name (``walk``, ``kick``, ...)."""
    from sketchfit.mocap import default_clip_paths

    return {p.stem.replace("humanoid3d_", ""): p for p in default_clip_paths()}


def database_without(clip: str):
    """A database of the default settings built from every default clip but ``clip``."""
    from sketchfit.database import DatabaseConfig, SourceConfig, build_database

    others = tuple(SourceConfig(path=str(p)) for name, p in default_clips().items() if name != clip)
    return build_database(dataclasses.replace(DatabaseConfig(), sources=others))


def leave_one_clip_out(clips: Sequence[str]) -> Iterator[tuple[str, object, Path]]:
    """Leave one clip out: ``(clip, database of the other default clips, the clip's file)`` for each."""
    paths = default_clips()
    for clip in clips:
        yield clip, database_without(clip), paths[clip]


def shared_files(names: Sequence[str]) -> list[Path]:
    """Those of ``names`` (paths under ``../shared/data``) that are there."""
    return [SHARED / f for f in names if (SHARED / f).is_file()]


def fidelity_sets(args, tmp: Path):
    """The fidelity scripts' held-out sets, drawn by ``sketchfit.fitting.synth.synthesize``
    (default noise, seed ``args.seed``): ``(set name, database, [(sketch file, truth file)])``.

    * other studios: ``args.per_source`` sketches per clip of both splits' studios against
      the default database;
    * leave one clip out: ``args.per_clip`` sketches of each of ``args.loo`` (comma-separated)
      against a database of the other default clips.
    """
    from sketchfit.database import default_database
    from sketchfit.fitting.synth import synthesize

    files = shared_files(SPLITS["dev"]["studios"] + SPLITS["report"]["studios"])
    if files and args.per_source > 0:
        out = tmp / "shared"
        paths = synthesize(files, out, count=args.per_source * len(files), seed=args.seed)
        yield "other studios", default_database(), [(p, out / "truth" / p.name) for p in paths]
    for name, db, path in leave_one_clip_out([c for c in args.loo.split(",") if c]):
        out = tmp / name
        paths = synthesize([path], out, count=args.per_clip, seed=args.seed)
        yield f"without {name}", db, [(p, out / "truth" / p.name) for p in paths]


LIMB_JOINTS = ("shoulder_l", "elbow_l", "shoulder_r", "elbow_r", "hip_l", "knee_l", "hip_r", "knee_r")


def unusual(clip, rng: np.random.Generator, turn_deg: float = 35.0):
    """A clip (``CanonicalMotion``) mirrored left to right with every limb joint turned by up
    to ``turn_deg`` per axis, within its joint limits."""
    import torch
    from scipy.spatial.transform import Rotation

    from sketchfit.core import skeleton as sk
    from sketchfit.core.rotations import euler_to_matrix, rotvec_to_euler
    from sketchfit.database.selection import mirror_rotations

    rot = mirror_rotations(clip.local_rotations_aa)
    lim = sk.limits_tensor().numpy()
    out = rot.copy()
    for name in LIMB_JOINTS:
        j = sk.JOINT_INDEX[name]
        eul = rotvec_to_euler(rot[:, j])  # (T, 3) by axis
        eul = eul + np.radians(rng.uniform(-turn_deg, turn_deg, size=eul.shape))
        eul = np.clip(eul, lim[j, :, 0], lim[j, :, 1])
        m = euler_to_matrix(torch.from_numpy(eul), sk.EULER_ORDER).numpy()
        out[:, j] = Rotation.from_matrix(m).as_rotvec()
    return dataclasses.replace(clip, name=f"{clip.name}_unusual", local_rotations_aa=out)


def grid_sources(split: str, wanted: Sequence[str], seed: int):
    """The grid's held-out sources of a split: ``(source, database, [clips or files])`` for
    ``studios`` (the split's other-studio files, default database), ``unusual`` (those clips
    made unusual, :func:`unusual`) and ``loo`` (each of the split's default clips against a
    database of the others)."""
    from sketchfit.database import default_database
    from sketchfit.mocap.load import load_motion
    from sketchfit.mocap.retarget import retarget

    studio = shared_files(SPLITS[split]["studios"])
    if "studios" in wanted and studio:
        yield "studios", default_database(), studio
    if "unusual" in wanted and studio:
        rng = np.random.default_rng([seed, 7])
        yield "unusual", default_database(), [unusual(retarget(load_motion(p)), rng) for p in studio]
    if "loo" in wanted:
        for _, db, path in leave_one_clip_out(SPLITS[split]["loo"]):
            yield "loo", db, [path]


# ----------------------------------------------------------------------------- markdown


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[object]], left: int = 1) -> str:
    """A markdown table: the first ``left`` columns left-aligned, the others right-aligned
    (cells as given: format numbers before)."""
    lines = ["| " + " | ".join(str(h) for h in header) + " |",
             "|" + "---|" * left + "---:|" * (len(header) - left)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- plot (Pillow only)

COLOURS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: bitmap font only
        return ImageFont.load_default()


def _nice_step(span: float, ticks: int = 6) -> float:
    raw = max(span, 1e-12) / max(ticks, 1)
    mag = 10 ** np.floor(np.log10(raw))
    for m in (1, 2, 2.5, 5, 10):
        if raw <= m * mag:
            return float(m * mag)
    return float(10 * mag)


def line_plot(path: str, series: dict[str, Sequence[tuple[float, float]]], *, title: str, x_label: str,
              y_label: str, markers: dict[str, Sequence[tuple[float, float]]] | None = None,
              reference: tuple[str, float] | None = None, legend: str = "lower right") -> None:
    """A line plot (Pillow only): one line per ``series`` label of ``(x, y)`` points, the x axis
    from 0; ``markers[label]``: dots in that line's colour; ``reference``: ``(label, y)`` of a
    dashed grey line across; the legend in the ``lower right`` or ``upper right`` corner."""
    from PIL import Image, ImageDraw

    markers = markers or {}
    w, h = 960, 620
    left, right, top, bottom = 100, 30, 60, 80
    img = Image.new("RGB", (w, h), "white")
    d = ImageDraw.Draw(img)
    f_small, f_big = _font(16), _font(20)
    pts = [p for s in series.values() for p in s] + [p for s in markers.values() for p in s]
    x_max = max(x for x, _ in pts)
    ys = np.array([y for _, y in pts] + ([reference[1]] if reference else []))
    y_lo, y_hi = float(ys.min()), float(ys.max())
    pad = 0.06 * max(y_hi - y_lo, 1e-3)
    step = _nice_step(y_hi - y_lo + 2 * pad)
    y_lo, y_hi = np.floor((y_lo - pad) / step) * step, np.ceil((y_hi + pad) / step) * step
    xstep = _nice_step(x_max, 5) if x_max >= 5 or x_max < 1 else 1
    x_hi = np.ceil(x_max / xstep - 1e-9) * xstep

    def sx(v: float) -> float:
        return left + (w - left - right) * v / max(x_hi, 1e-12)

    def sy(v: float) -> float:
        return h - bottom - (h - top - bottom) * (v - y_lo) / (y_hi - y_lo)

    digits = max(0, -int(np.floor(np.log10(step)))) + (1 if step / 10 ** np.floor(np.log10(step)) == 2.5 else 0)
    y = y_lo
    while y <= y_hi + 1e-9:
        d.line([(left, sy(y)), (w - right, sy(y))], fill=(225, 225, 225))
        d.line([(left - 6, sy(y)), (left, sy(y))], fill="black")
        d.text((left - 10, sy(y)), f"{y:.{digits}f}", fill="black", font=f_small, anchor="rm")
        y += step
    x = 0.0
    while x <= x_hi + 1e-9:
        d.line([(sx(x), top), (sx(x), h - bottom)], fill=(235, 235, 235))
        d.line([(sx(x), h - bottom), (sx(x), h - bottom + 6)], fill="black")
        d.text((sx(x), h - bottom + 10), f"{x:g}", fill="black", font=f_small, anchor="mt")
        x += xstep
    d.rectangle([left, top, w - right, h - bottom], outline="black")
    d.text(((left + w - right) / 2, h - 30), x_label, fill="black", font=f_big, anchor="mm")
    d.text((w / 2, 25), title, fill="black", font=f_big, anchor="mm")
    lab = Image.new("RGB", (h - top - bottom, 30), "white")
    ImageDraw.Draw(lab).text((lab.width / 2, 15), y_label, fill="black", font=f_big, anchor="mm")
    lab = lab.rotate(90, expand=True)
    img.paste(lab, (12, int((top + h - bottom) / 2 - lab.height / 2)))

    grey = (120, 120, 120)
    if reference:
        for xx in range(left, w - right, 14):
            d.line([(xx, sy(reference[1])), (min(xx + 7, w - right), sy(reference[1]))], fill=grey, width=2)
    for k, (label, line) in enumerate(series.items()):
        col = COLOURS[k % len(COLOURS)]
        d.line([(sx(a), sy(b)) for a, b in line], fill=col, width=3)
        for a, b in markers.get(label, ()):
            d.ellipse([sx(a) - 5, sy(b) - 5, sx(a) + 5, sy(b) + 5], fill=col, outline="black")

    items = [(label, COLOURS[k % len(COLOURS)], False) for k, label in enumerate(series)]
    if reference:
        items.append((reference[0], grey, True))
    lw, lh = 12 + 52 + max(int(d.textlength(t, font=f_small)) for t, _, _ in items), 26 * len(items) + 12
    x0 = w - right - lw - 12
    y0 = h - bottom - lh - 12 if legend == "lower right" else top + 12
    d.rectangle([x0, y0, x0 + lw, y0 + lh], fill="white", outline="black")
    for i, (text, col, dashed) in enumerate(items):
        yy = y0 + 19 + 26 * i
        if dashed:
            d.line([(x0 + 10, yy), (x0 + 20, yy)], fill=col, width=2)
            d.line([(x0 + 30, yy), (x0 + 40, yy)], fill=col, width=2)
        else:
            d.line([(x0 + 10, yy), (x0 + 40, yy)], fill=col, width=3)
        d.text((x0 + 52, yy), text, fill="black", font=f_small, anchor="lm")
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    img.save(path)
