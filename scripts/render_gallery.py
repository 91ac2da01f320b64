"""PNGs of the stick renderer and of optimal views, for a person to look at.

    python scripts/render_gallery.py [--out /tmp/gallery] [--cell 160]

Writes, under ``--out``:

* ``parts_grid.png``: three real poses (a walk, a cartwheel and a kick frame of the
  default DeepMimic clips), each from two views (yaw 0 pitch 0 and yaw 60 pitch 20),
  one row per (pose, view); the columns are the eight hard stick images of
  :func:`sketchfit.descriptor.describe.stick_images` (the seven parts, then the whole body),
  rendered at 480 px and shrunk by max-pooling the ink so that one-pixel lines stay
  visible. The faint grey circle is the outermost ARP circle (radius R).
* ``optimal_views_cartwheel.png``, ``optimal_views_walk.png``: for one inverted
  cartwheel frame and one walk frame, the k = 4 views that
  :func:`sketchfit.render.views.optimal_views` picks (best first), and for contrast the two
  worst views of the same default candidates by :func:`sketchfit.render.views.view_scores`.

Pillow only (plus torch for the renderer); a few seconds on a laptop CPU.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from common import Stopwatch
from PIL import Image, ImageDraw, ImageFont

from sketchfit.core import skeleton as sk
from sketchfit.core.pose import remove_heading
from sketchfit.descriptor.describe import WHOLE, stick_images, stick_pixels
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.render.frames import ImageFrame
from sketchfit.render.views import ViewSet, fixed_views, optimal_views, view_scores

INK = (0, 0, 0)
PAPER = (255, 255, 255)
BORDER = (190, 190, 190)
CIRCLE = (232, 232, 232)
TEXT = (40, 40, 40)
GRID_VIEWS = ViewSet((0.0, 60.0), (0.0, 20.0))
#: optimal_views' own default candidates (kept in step with sketchfit.render.views.optimal_views)
DEFAULT_CANDIDATES = fixed_views(24, (-10.0, 10.0, 30.0))


@dataclass(frozen=True)
class Pose:
    """One frame of a clip: ``joints`` ``(16, 3)`` world metres."""

    clip: str
    frame: int
    joints: np.ndarray


def font(size: int) -> ImageFont.ImageFont:
    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1 has one bitmap size
        return ImageFont.load_default()


def clip_joints(name: str) -> np.ndarray:
    """``(T, 16, 3)`` canonical joints of the default clip ``humanoid3d_<name>.txt``."""
    path = next(p for p in default_clip_paths() if p.name == f"humanoid3d_{name}.txt")
    return retarget(load_motion(path)).joint_positions()


def pick_poses() -> dict[str, Pose]:
    """A mid-stride walk frame, the middle inverted cartwheel frame and the kick's highest kick."""
    walk = clip_joints("walk")
    cart = clip_joints("cartwheel")
    kick = clip_joints("kick")
    rel = cart - cart[:, :1]
    inverted = np.flatnonzero(rel[:, sk.JOINT_INDEX["head"], 1] < 0.0)
    f_cart = int(inverted[len(inverted) // 2]) if len(inverted) else cart.shape[0] // 2
    ankles = [sk.JOINT_INDEX["ankle_l"], sk.JOINT_INDEX["ankle_r"]]
    height = (kick[:, ankles, 1] - kick[:, :1, 1]).max(axis=1)
    f_kick = int(np.argmax(height))
    # the walk frame with the widest stride (ankles furthest apart), away from the clip's ends
    stride = np.linalg.norm(walk[:, ankles[0]] - walk[:, ankles[1]], axis=-1)
    lo, hi = walk.shape[0] // 4, 3 * walk.shape[0] // 4
    f_walk = lo + int(np.argmax(stride[lo:hi]))
    return {
        "walk": Pose("walk", f_walk, walk[f_walk]),
        "cartwheel": Pose("cartwheel", f_cart, cart[f_cart]),
        "kick": Pose("kick", f_kick, kick[f_kick]),
    }


def shrink(ink: torch.Tensor, factor: int) -> np.ndarray:
    """``(..., H, W)`` 0/1 ink to an 8-bit black-on-white image ``H/factor`` wide: max-pool the ink."""
    lead = ink.shape[:-2]
    x = ink.reshape(-1, 1, *ink.shape[-2:]).float()
    if factor > 1:
        x = F.max_pool2d(x, factor)
    x = x.reshape(*lead, *x.shape[-2:])
    return (255.0 * (1.0 - x.clamp(0, 1))).round().to(torch.uint8).numpy()


def paste_cell(canvas: Image.Image, gray: np.ndarray, xy: tuple[int, int], radius_px: float | None) -> None:
    """Paste one stick image with the ARP circle underneath and a thin border around it."""
    cell = Image.fromarray(gray, mode="L").convert("RGB")
    if radius_px is not None:
        # the circle goes under the ink: draw it on white, then keep the darker pixel
        under = Image.new("RGB", cell.size, PAPER)
        c = (cell.size[0] - 1) / 2.0
        ImageDraw.Draw(under).ellipse((c - radius_px, c - radius_px, c + radius_px, c + radius_px),
                                      outline=CIRCLE)
        cell = Image.fromarray(np.minimum(np.asarray(cell), np.asarray(under)))
    canvas.paste(cell, xy)
    x, y = xy
    ImageDraw.Draw(canvas).rectangle((x - 1, y - 1, x + cell.size[0], y + cell.size[1]), outline=BORDER)


def out_of_frame(joints: torch.Tensor, views: ViewSet, frame: ImageFrame) -> int:
    """How many projected joints fall outside the image (should be 0: the frame's scale forbids it)."""
    px = stick_pixels(joints, views, frame)
    return int(((px < -0.5) | (px > frame.size_px - 0.5)).any(-1).sum())


def parts_grid(poses: dict[str, Pose], frame: ImageFrame, cell: int, out: Path) -> Path:
    factor = max(1, round(frame.size_px / cell))
    joints = torch.tensor(np.stack([p.joints for p in poses.values()]), dtype=torch.float32)
    imgs = stick_images(joints, GRID_VIEWS, frame)  # (B, V, 8, H, W)
    small = shrink(imgs, factor)
    side = small.shape[-1]
    r_small = frame.radius_px / factor
    bad = out_of_frame(joints, GRID_VIEWS, frame)
    if bad:
        print(f"warning: {bad} projected joints fall outside the {frame.size_px} px image")

    f_head, f_row, f_note = font(15), font(13), font(12)
    left, top, gap, foot = 150, 34, 6, 40
    cols = sk.PART_NAMES + ("whole",)
    w = left + len(cols) * (side + gap) + gap
    rows = [(k, v) for k in range(len(poses)) for v in range(len(GRID_VIEWS))]
    h = top + len(rows) * (side + gap) + foot
    canvas = Image.new("RGB", (w, h), PAPER)
    draw = ImageDraw.Draw(canvas)
    for c, name in enumerate(cols):
        x = left + c * (side + gap) + side // 2
        draw.text((x, top // 2), name, fill=TEXT, font=f_head, anchor="mm")
    pose_list = list(poses.values())
    for r, (k, v) in enumerate(rows):
        y = top + r * (side + gap)
        p = pose_list[k]
        label = (f"{p.clip}\nframe {p.frame}\nyaw {GRID_VIEWS.yaw_deg[v]:g}\u00b0\n"
                 f"pitch {GRID_VIEWS.pitch_deg[v]:g}\u00b0")
        draw.multiline_text((10, y + side // 2), label, fill=TEXT, font=f_row, anchor="lm", spacing=4)
        for c in range(len(cols)):
            paste_cell(canvas, small[k, v, c], (left + c * (side + gap), y), r_small)
    note = (f"hard one-pixel stick images at {frame.size_px} px, ink max-pooled {factor}x{factor} to {side} px; "
            f"grey circle: outermost ARP circle (R = {frame.radius_px:g} px). Yaw 0 sees the character's front, "
            f"so its left ( _l ) is on the image's right.")
    draw.text((10, h - foot // 2), note, fill=TEXT, font=f_note, anchor="lm")
    canvas.save(out)
    return out


def view_strip(pose: Pose, frame: ImageFrame, cell: int, k: int, worst: int, out: Path) -> tuple[Path, list[str]]:
    joints = torch.tensor(pose.joints[None], dtype=torch.float32)
    best = optimal_views(joints, k)[0]
    cand = DEFAULT_CANDIDATES
    scores = view_scores(remove_heading(joints), cand)[0]
    order = torch.argsort(scores).tolist()  # worst first
    bad_idx = order[:worst]
    bad = ViewSet(tuple(cand.yaw_deg[v] for v in bad_idx), tuple(cand.pitch_deg[v] for v in bad_idx))
    best_scores = view_scores(remove_heading(joints), best)[0].tolist()
    bad_scores = [float(scores[v]) for v in bad_idx]
    views = ViewSet(best.yaw_deg + bad.yaw_deg, best.pitch_deg + bad.pitch_deg)
    factor = max(1, round(frame.size_px / cell))
    small = shrink(stick_images(joints, views, frame)[0, :, WHOLE], factor)  # (V, h, w)
    side = small.shape[-1]
    n_best = len(best)

    f_title, f_cap = font(16), font(13)
    gap, top, cap, sep = 10, 40, 44, 30
    w = gap + len(views) * (side + gap) + sep
    h = top + side + cap
    canvas = Image.new("RGB", (w, h), PAPER)
    draw = ImageDraw.Draw(canvas)
    draw.text((gap, top // 2),
              f"{pose.clip} frame {pose.frame}: optimal_views(k={k}) best first, and the {worst} worst of "
              f"{len(cand)} default candidates", fill=TEXT, font=f_title, anchor="lm")
    lines = []
    for i in range(len(views)):
        x = gap + i * (side + gap) + (sep if i >= n_best else 0)
        y = top
        paste_cell(canvas, small[i], (x, y), frame.radius_px / factor)
        yaw, pitch = views.yaw_deg[i], views.pitch_deg[i]
        if i < n_best:
            head, score = f"optimal #{i + 1}", best_scores[i]
        else:
            head, score = f"WORST #{i - n_best + 1}", bad_scores[i - n_best]
        colour = TEXT if i < n_best else (170, 30, 30)
        draw.text((x + side // 2, y + side + 12), head, fill=colour, font=f_cap, anchor="mm")
        draw.text((x + side // 2, y + side + 30), f"yaw {yaw:g}  pitch {pitch:g}  score {score:.3f}",
                  fill=colour, font=f_cap, anchor="mm")
        lines.append(f"{head}: yaw {yaw:g} pitch {pitch:g} score {score:.3f}")
    xs = gap + n_best * (side + gap) + sep // 2 - gap // 2
    draw.line((xs, top - 4, xs, top + side + cap - 6), fill=BORDER, width=2)
    canvas.save(out)
    return out, lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=Path("/tmp/gallery"))
    ap.add_argument("--cell", type=int, default=160, help="shown size of a parts-grid cell, px (480 / integer)")
    ap.add_argument("--view-cell", type=int, default=240, help="shown size of an optimal-view cell, px")
    args = ap.parse_args()
    total = Stopwatch()
    args.out.mkdir(parents=True, exist_ok=True)
    frame = ImageFrame()
    poses = pick_poses()
    print("| file | contents |")
    print("|---|---|")
    grid = parts_grid(poses, frame, args.cell, args.out / "parts_grid.png")
    rows = ", ".join(f"{p.clip} frame {p.frame}" for p in poses.values())
    print(f"| {grid} | {rows}; views yaw/pitch {list(zip(GRID_VIEWS.yaw_deg, GRID_VIEWS.pitch_deg))} |")
    for name in ("cartwheel", "walk"):
        path, lines = view_strip(poses[name], frame, args.view_cell, 4, 2, args.out / f"optimal_views_{name}.png")
        print(f"| {path} | {poses[name].clip} frame {poses[name].frame}: " + "; ".join(lines) + " |")
    print(f"\n{total.elapsed:.1f} s")


if __name__ == "__main__":
    main()
