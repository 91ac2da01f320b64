"""ARP descriptor speed on this CPU: database builds, one canvas stroke, one gradient step.

    python scripts/bench_descriptor.py [--dtype float32|float64] [--poses 500] [--repeats 5]

Three tables, each with its target:

1. database build: all 8 descriptors (7 parts + whole) of real poses (the default
   DeepMimic clips, evenly spaced frames) seen from ``fixed_views(12, (0, 20))`` (24
   views), projection included (:func:`sketchfit.descriptor.describe.pose_descriptors`), in
   (pose, view) per second, for the three methods; "soft" and "hard" on smaller
   batches (hard renders 8 one-pixel 480x480 images per pose-view). Target: "segments"
   >= 2,000 (pose, view)/s.
2. one canvas stroke: a mouse-like left-arm polyline of ~150 jittered points on the
   720 px canvas (resampled from a real pose's projected joints), through
   :func:`sketchfit.descriptor.softbin.arp_from_polylines`; median and p95 over ``--calls``
   calls. Target: <= 2 ms.
3. differentiable step for 50 poses: axis-angle rotations of a real clip (requires grad)
   -> forward kinematics -> front-view pixels -> :func:`descriptors_from_pixels` ->
   ``loss = -dist2(desc, target).sum()`` -> backward, per method; and the same from 2D
   pixel joints that require grad (no FK, no projection). Target: <= 15 ms.

Times are medians (and minima) of repeated runs after a warm-up; the targets are
judged on the median (the stroke's on its p95). Runs in well under a minute.
"""

from __future__ import annotations

import argparse
import statistics
from collections.abc import Callable

import numpy as np
import torch
from common import Stopwatch, timed

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics
from sketchfit.descriptor.arp import ARPConfig, dist2
from sketchfit.descriptor.describe import descriptors_from_pixels, pose_descriptors, stick_pixels
from sketchfit.descriptor.softbin import arp_from_polylines
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import CanonicalMotion, retarget
from sketchfit.render.frames import ImageFrame
from sketchfit.render.views import ViewSet, fixed_views

DB_TARGET = 2000.0  # (pose, view) / s, method "segments"
STROKE_TARGET_MS = 2.0
STEP_TARGET_MS = 15.0
CANVAS_PX = 720


def times_s(fn: Callable[[], object], repeats: int, warmup: int = 1) -> list[float]:
    """Wall times of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    out = []
    for _ in range(repeats):
        out.append(timed(fn)[1])
    return out


def load_clips() -> list[CanonicalMotion]:
    return [retarget(load_motion(p)) for p in default_clip_paths()]


def real_poses(clips: list[CanonicalMotion], n: int) -> np.ndarray:
    """``(n, 16, 3)`` joints: evenly spaced frames over all default clips."""
    joints = np.concatenate([c.joint_positions() for c in clips])
    idx = np.linspace(0, len(joints) - 1, min(n, len(joints))).round().astype(int)
    return joints[idx]


def verdict(ok: bool) -> str:
    return "yes" if ok else "**no**"


def bench_database(joints: torch.Tensor, args: argparse.Namespace, cfg: ARPConfig, frame: ImageFrame) -> None:
    views = fixed_views(12, (0.0, 20.0))
    print(f"\n### 1. Database build: 8 descriptors (7 parts + whole, {cfg.radial}x{cfg.angular}) "
          f"per (pose, view), {len(views)} views, projection included\n")
    print("| method | poses x views | (pose, view) | median s | min s | (pose, view) / s (median) | target |")
    print("|---|---|---:|---:|---:|---:|---|")
    for method, n_poses, repeats in (("segments", args.poses, args.repeats),
                                     ("soft", args.soft_poses, args.repeats),
                                     ("hard", args.hard_poses, max(1, args.repeats // 2))):
        j = joints[:n_poses]
        ts = times_s(lambda: pose_descriptors(j, views, cfg, frame, method), repeats)
        dt = statistics.median(ts)
        n = j.shape[0] * len(views)
        rate = n / dt
        target = f">= {DB_TARGET:,.0f}: {verdict(rate >= DB_TARGET)}" if method == "segments" else "(for contrast)"
        print(f"| {method} | {j.shape[0]} x {len(views)} | {n:,} | {dt:.3f} | {min(ts):.3f} | {rate:,.0f} | {target} |")


def mouse_stroke(joints: torch.Tensor, n_points: int, jitter_px: float, gen: torch.Generator) -> torch.Tensor:
    """A left-arm stroke as a mouse would sample it: ``(n_points, 2)`` canvas pixels.

    The pose's front-view shoulder -> elbow -> wrist on the 720 px canvas, resampled at
    equal arc-length steps, with Gaussian jitter of ``jitter_px``.
    """
    frame = ImageFrame().scaled(CANVAS_PX)
    px = stick_pixels(joints[None], ViewSet((0.0,), (0.0,)), frame)[0, 0]  # (16, 2)
    chain = px[[sk.JOINT_INDEX[n] for n in dict(sk.PARTS)["arm_l"]]]
    seg = chain[1:] - chain[:-1]
    cum = torch.cat([chain.new_zeros(1), seg.norm(dim=-1).cumsum(0)])
    s = torch.linspace(0.0, float(cum[-1]), n_points, dtype=px.dtype)
    i = (torch.searchsorted(cum, s, right=True) - 1).clamp(0, len(seg) - 1)
    t = ((s - cum[i]) / (cum[i + 1] - cum[i]).clamp_min(1e-9))[:, None]
    pts = chain[i] + t * seg[i]
    return pts + jitter_px * torch.randn(pts.shape, generator=gen, dtype=pts.dtype)


def bench_stroke(joints: torch.Tensor, args: argparse.Namespace, cfg: ARPConfig) -> None:
    gen = torch.Generator().manual_seed(0)
    stroke = mouse_stroke(joints, args.stroke_points, 0.7, gen)
    length = float((stroke[1:] - stroke[:-1]).norm(dim=-1).sum())

    def call() -> torch.Tensor:
        return arp_from_polylines([stroke], cfg, centre=(359.5, 359.5), radius=360.0, canvas_px=CANVAS_PX)

    ms = np.array(times_s(call, args.calls, warmup=10)) * 1e3
    med, p95 = float(np.median(ms)), float(np.percentile(ms, 95))
    print(f"\n### 2. One canvas stroke: arm_l, {stroke.shape[0]} jittered points, {length:.0f} px long, "
          f"{CANVAS_PX} px canvas, {args.calls} calls\n")
    print("| call | median ms | p95 ms | target |")
    print("|---|---:|---:|---|")
    print(f"| arp_from_polylines | {med:.3f} | {p95:.3f} | <= {STROKE_TARGET_MS:g} ms: "
          f"{verdict(p95 <= STROKE_TARGET_MS)} (p95) |")


def bench_step(rotations: torch.Tensor, target_rotations: torch.Tensor, args: argparse.Namespace,
               cfg: ARPConfig, frame: ImageFrame) -> None:
    front = ViewSet((0.0,), (0.0,))
    print(f"\n### 3. Differentiable step, {rotations.shape[0]} poses, front view: forward + backward of "
          f"loss = -dist2(desc, target).sum()\n")
    print("| method | from | median ms / step | min ms | target |")
    print("|---|---|---:|---:|---|")
    variants = (("segments", "segments", cfg),
                ("segments, samples 1.5 sigma apart", "segments", ARPConfig(sample_spacing=1.5)),
                ("soft", "soft", cfg))
    for name, method, cfg in variants:
        with torch.no_grad():
            target = descriptors_from_pixels(stick_pixels(forward_kinematics(target_rotations), front, frame)[:, 0],
                                             cfg, frame, method)
            px0 = stick_pixels(forward_kinematics(rotations), front, frame)[:, 0]
        rot = rotations.clone().requires_grad_(True)
        px = px0.clone().requires_grad_(True)

        def from_rotations() -> None:
            rot.grad = None
            joints = forward_kinematics(rot)
            d = descriptors_from_pixels(stick_pixels(joints, front, frame)[:, 0], cfg, frame, method)
            (-dist2(d, target).sum()).backward()

        def from_pixels() -> None:
            px.grad = None
            d = descriptors_from_pixels(px, cfg, frame, method)
            (-dist2(d, target).sum()).backward()

        for label, fn, leaf in (("axis-angle (FK + projection)", from_rotations, rot),
                                ("2D pixel joints", from_pixels, px)):
            ts = times_s(fn, args.step_repeats, warmup=3)
            ms = statistics.median(ts) * 1e3
            if leaf.grad is None or not torch.isfinite(leaf.grad).all():
                raise RuntimeError(f"{name} / {label}: no finite gradient reached the input")
            print(f"| {name} | {label} | {ms:.2f} | {min(ts) * 1e3:.2f} | <= {STEP_TARGET_MS:g} ms: "
                  f"{verdict(ms <= STEP_TARGET_MS)} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dtype", choices=("float32", "float64"), default="float32")
    ap.add_argument("--poses", type=int, default=500, help="poses in the 'segments' database build")
    ap.add_argument("--soft-poses", type=int, default=10, help="poses in the 'soft' database build")
    ap.add_argument("--hard-poses", type=int, default=1, help="poses in the 'hard' database build")
    ap.add_argument("--repeats", type=int, default=5, help="timed repeats of each database build")
    ap.add_argument("--calls", type=int, default=200, help="timed calls of the stroke descriptor")
    ap.add_argument("--stroke-points", type=int, default=150)
    ap.add_argument("--step-batch", type=int, default=50)
    ap.add_argument("--step-repeats", type=int, default=30)
    args = ap.parse_args()
    dtype = getattr(torch, args.dtype)
    total = Stopwatch()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, dtype {args.dtype}")

    cfg, frame = ARPConfig(), ImageFrame()
    clips = load_clips()
    joints = torch.tensor(real_poses(clips, args.poses), dtype=dtype)
    bench_database(joints, args, cfg, frame)

    walk = next(c for c in clips if c.name.endswith("walk"))
    bench_stroke(torch.tensor(walk.joint_positions()[walk.num_frames // 2], dtype=dtype), args, cfg)

    dance = max(clips, key=lambda c: c.num_frames if "dance" in c.name else 0)
    aa = torch.tensor(dance.local_rotations_aa, dtype=dtype)
    b = args.step_batch
    if aa.shape[0] < 2 * b:
        raise SystemExit(f"clip {dance.name} has {aa.shape[0]} frames, fewer than 2 x --step-batch = {2 * b}")
    bench_step(aa[:b], aa[-b:], args, cfg, frame)
    print(f"\ntotal {total.elapsed:.0f} s")


if __name__ == "__main__":
    main()
