"""Pose refinement: particle swarm (the paper's Algorithm 1) seeded from retrieval, and
gradient polish through the differentiable pipeline.

A pose here is ``(16, 3)`` intrinsic XZY Euler angles in radians (the joint-limit
parametrisation of :mod:`sketchfit.core.skeleton`); row 0 is the root orientation in the
sketch's camera frame (x right, y up, z towards the viewer), so a pose is rendered by
forward kinematics and an orthographic projection onto the canvas, without a view.

The objective (:class:`SketchObjective`) is the partial-matching score of the paper's
eq. 5 over the strokes drawn, normalised by the weights of those strokes: the weighted
mean correlation ``dist2`` between each drawn stroke's ARP descriptor and the same
part of the pose's stick figure, both described on the canvas around the sketch's pelvis
at the retrieved entry's radius. 1 is a perfect fit. It is batched: B poses in one tensor
pass (FK -> projection -> raster-free ARP of the 15 segments -> D), differentiable.

* :func:`pso`: Algorithm 1. Particles are poses; particle i keeps its own best l_i and
  looks at the best j_i of its ring neighbourhood {i-1, i, i+1};
  ``v <- w v + c1 r1 (l - x) + c2 r2 (j - x)``, ``x <- x + v`` (r1, r2 uniform per
  coordinate; w = 1 and no clamp is the paper's update), then joint limits (clamp, or
  reflect off the bound). Seeds: the best match first, then the other candidates, then
  jittered copies of the seeds. Joints of parts that already match well are frozen.
* :func:`polish`: Adam on the angles, projected onto the joint limits after every step,
  with a prior pulling towards the nearest seed pose (the data) and an optional 2D term
  pulling the projected bones onto the strokes (chamfer); the best pose seen is returned,
  so it never scores below its start.
* :func:`depth_alternatives`: per-limb front/back flips that keep the 2D fit.
* :func:`refine`: one entry point for all methods.

Glossary: B poses (particles), J = 16 joints, D descriptor length.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..core import skeleton as sk
from ..core.kinematics import forward_kinematics, forward_kinematics_euler
from ..core.pose import clamp_pose, heading, local_rotvecs, matrix_to_euler, pose_limits
from ..core.rotations import rotvec_to_euler_xyz
from ..database.table import PoseDatabase
from ..descriptor.arp import ARPConfig, normalize
from ..descriptor.softbin import arp_from_polylines, arp_from_segments
from ..errors import SketchfitError
from ..formats.records import Candidate
from ..render.frames import ImageFrame
from ..render.polylines import chamfer as _chamfer
from ..render.polylines import resample
from ..render.sticks import segment_parts, stick_segments
from ..render.views import camera_rotation
from ..retrieval.session import seed_candidates

METHODS = ("none", "pso", "grad", "pso+grad")


@dataclass(frozen=True)
class RefineConfig:
    """Settings of :func:`refine` (loadable from a config file's ``refine:`` section).

    Attributes:
        particles, iterations: the swarm (the paper: 50 x 30).
        inertia: w of the velocity update (1.0: the paper's update); c1, c2: pulls
            towards the particle's own best and its ring's best.
        velocity_clamp: largest step per iteration as a share of each angle's range
            (None: no clamp).
        limits: ``"clamp"`` (stop at the bound, velocity zeroed) or ``"reflect"``.
        topology: whose best pulls a particle: ``"ring"`` (the paper's Algorithm 1: its
            neighbours by index, i - 1, i, i + 1) or ``"nearest"`` (itself and the
            ``neighbours - 1`` particles nearest to it in angle space, recomputed each
            iteration: pyswarms' LocalBestPSO; greedier, it measured better at small budgets).
        neighbours: neighbourhood size for ``"nearest"`` (itself included).
        init_spread_deg: standard deviation of the jitter of particles beyond the seeds.
        freeze_threshold: a drawn part whose seed matches at least this well (dist2)
            has its joints held fixed (None: nothing frozen).
        grad_steps, lr: gradient polish (Adam).
        prior_weight: weight of the squared angle distance (radians^2, mean over the
            free angles) to the nearest seed pose.
        chamfer_weight: weight of the 2D chamfer distance between strokes and projected
            parts (in units of the ARP radius); 0 turns it off.
        seed: random seed; the same seed gives the same pose.
    """

    particles: int = 20
    iterations: int = 30
    inertia: float = 0.729
    c1: float = 1.49445
    c2: float = 1.49445
    velocity_clamp: float | None = 0.2
    limits: str = "clamp"
    topology: str = "ring"
    neighbours: int = 3
    init_spread_deg: float = 8.0
    freeze_threshold: float | None = 0.9
    grad_steps: int = 60
    lr: float = 0.03
    prior_weight: float = 0.02
    chamfer_weight: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("particles", "iterations", "grad_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"refine.{name} must be a whole number >= 0, got {v!r}")
        for name in ("inertia", "c1", "c2", "init_spread_deg", "lr", "prior_weight", "chamfer_weight"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"refine.{name} must be a finite number >= 0, got {v!r}")
        if self.velocity_clamp is not None and not (math.isfinite(self.velocity_clamp) and self.velocity_clamp > 0):
            raise ValueError(f"refine.velocity_clamp must be positive or null, got {self.velocity_clamp!r}")
        if self.limits not in ("clamp", "reflect"):
            raise ValueError(f"refine.limits must be 'clamp' or 'reflect', got {self.limits!r}")
        if self.topology not in ("ring", "nearest"):
            raise ValueError(f"refine.topology must be 'ring' or 'nearest', got {self.topology!r}")
        if isinstance(self.neighbours, bool) or not isinstance(self.neighbours, int) or self.neighbours < 1:
            raise ValueError(f"refine.neighbours must be a whole number >= 1, got {self.neighbours!r}")


# ----------------------------------------------------------------------------- poses


def candidate_poses(db: PoseDatabase, candidates) -> torch.Tensor:
    """Database entries as poses in their views' camera frames, ``(S, 16, 3)`` float64, within the limits.

    Args:
        candidates: :class:`~sketchfit.retrieval.session.Candidate` s or entry indices.

    A pose's projection is its entry's stick image (heading removed, then the view's rotation).
    """
    from scipy.spatial.transform import Rotation

    e = torch.tensor([c.entry if isinstance(c, Candidate) else int(c) for c in candidates], dtype=torch.long)
    rot = db.rotations_aa[db.entry_pose[e].long()].double()  # (S, 16, 3) local, root with its heading
    psi = heading(forward_kinematics(rot)).numpy()
    r_h = Rotation.from_rotvec(np.stack([np.zeros_like(psi), -psi, np.zeros_like(psi)], -1)).as_matrix()
    r_cam = camera_rotation(db.entry_yaw[e].double(), db.entry_pitch[e].double()).numpy()
    root = r_cam @ r_h @ Rotation.from_rotvec(rot[:, 0].numpy()).as_matrix()
    out = np.empty((e.shape[0], sk.NUM_JOINTS, 3))
    out[:, 0] = matrix_to_euler(root)
    out[:, 1:] = rotvec_to_euler_xyz(rot[:, 1:].numpy())
    return clamp_pose(torch.from_numpy(out))


def candidate_pose(db: PoseDatabase, candidate: Candidate | int) -> torch.Tensor:
    """One entry as a pose, ``(16, 3)`` (see :func:`candidate_poses`)."""
    return candidate_poses(db, [candidate])[0]


# ----------------------------------------------------------------------------- objective


@dataclass
class SketchObjective:
    """The partial-matching score of poses against a sketch (see the module docstring).

    Args:
        strokes: ``{part index: (N, 2) canvas points}`` of the drawn strokes.
        centre: the canvas pixel of the sketch's pelvis; radius_px: the ARP radius R on the
            canvas (the retrieved entry's: its scale times the database's R).
        weights: the 7 part weights (only the drawn parts' count; renormalised).
        cfg: the database's ARP settings.
    """

    strokes: dict[int, torch.Tensor]
    centre: tuple[float, float]
    radius_px: float
    weights: tuple[float, ...] = tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS)
    cfg: ARPConfig = field(default_factory=ARPConfig)
    canvas_px: float = 720.0
    evaluations: int = 0

    def __post_init__(self) -> None:
        if not self.strokes:
            raise SketchfitError("the sketch has no stroke: nothing to refine against")
        self.parts = sorted(self.strokes)
        w = torch.tensor([self.weights[k] for k in self.parts], dtype=torch.float64)
        if not (w >= 0).all() or float(w.sum()) <= 0:
            raise ValueError(f"part weights of the drawn strokes must be >= 0 and not all 0, got {w.tolist()}")
        self.w = w / w.sum()
        # a fixed number of ink samples per segment (the longest bone's need at this radius),
        # so that a pose's score does not depend on the other poses of its batch
        frame = ImageFrame()
        longest = max(math.dist((0.0, 0.0, 0.0), o) for o in sk.REST_OFFSETS_M) * frame.px_per_m / frame.radius_px
        k = int(min(256, max(1, math.ceil(longest / (self.cfg.sample_spacing * self.cfg.sigma_px(1.0))))))
        self.cfg = dataclasses.replace(self.cfg, samples_per_segment=k)
        self.queries = torch.stack([
            normalize(arp_from_polylines([torch.as_tensor(self.strokes[k], dtype=torch.float64)], self.cfg,
                                         self.centre, self.radius_px, canvas_px=self.canvas_px))
            for k in self.parts])  # (K, D)
        frame = ImageFrame()
        self.px_per_m = frame.px_per_m * self.radius_px / frame.radius_px
        self._samples = {k: resample(torch.as_tensor(v, dtype=torch.float64), 32) for k, v in self.strokes.items()}

    def joints(self, x: torch.Tensor) -> torch.Tensor:
        """Poses ``(B, 16, 3)`` -> camera-frame joints ``(B, 16, 3)`` metres, pelvis at 0."""
        return forward_kinematics_euler(x)

    def pixels(self, x: torch.Tensor) -> torch.Tensor:
        """Poses ``(B, 16, 3)`` -> canvas joints ``(B, 16, 2)``."""
        j = self.joints(x)
        cx, cy = self.centre
        return torch.stack([cx + j[..., 0] * self.px_per_m, cy - j[..., 1] * self.px_per_m], dim=-1)

    def part_scores(self, x: torch.Tensor) -> torch.Tensor:
        """dist2 of each drawn part, ``(B, K)`` (K drawn parts, ascending part index)."""
        seg = stick_segments(self.pixels(x))
        d = arp_from_segments(seg, self.cfg, self.centre, self.radius_px, segment_parts(), sk.NUM_PARTS)
        d = normalize(d[:, self.parts])  # (B, K, D)
        return (d * self.queries.to(d)).sum(-1)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        """Scores ``(B,)`` of poses ``(B, 16, 3)``; higher is better, 1 is perfect."""
        self.evaluations += x.shape[0]
        return self.part_scores(x) @ self.w.to(x)

    def chamfer(self, x: torch.Tensor) -> torch.Tensor:
        """Mean over drawn parts of the chamfer distance strokes <-> projected parts, in R, ``(B,)``."""
        px = self.pixels(x)
        out = []
        for k in self.parts:
            j = [sk.JOINT_INDEX[c] for c in sk.PARTS[k][1]]
            out.append(_chamfer(self._samples[k].to(px)[None], resample(px[:, j], 32)))
        return torch.stack(out, -1).mean(-1) / self.radius_px


def _wrap(a: torch.Tensor) -> torch.Tensor:
    return torch.atan2(torch.sin(a), torch.cos(a))


def free_mask(objective: SketchObjective, start: torch.Tensor, threshold: float | None) -> torch.Tensor:
    """Which angles ``(16, 3)`` bool the search may change: angles with a range, moving a
    drawn part, and not all of whose drawn parts already match at least ``threshold``."""
    lo, hi = pose_limits(start.dtype)
    scores = objective.part_scores(start[None])[0]
    good = {k for k, s in zip(objective.parts, scores.tolist()) if threshold is not None and s >= threshold}
    drawn = set(objective.parts)
    mask = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.bool)
    moved = _moved_parts()
    for j in range(sk.NUM_JOINTS):
        affected = moved[j] & drawn
        if affected and not affected <= good:
            mask[j] = True
    return mask & (hi > lo)


@functools.cache
def _moved_parts() -> tuple[frozenset[int], ...]:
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


# ----------------------------------------------------------------------------- PSO


@dataclass(frozen=True)
class SearchResult:
    """Best pose ``(16, 3)`` of a search, its score, and the best score after each iteration."""

    pose: torch.Tensor
    score: float
    history: tuple[float, ...]
    evaluations: int
    nan_evaluations: int


def _score(objective, x: torch.Tensor) -> tuple[torch.Tensor, int]:
    f = objective(x)
    bad = ~torch.isfinite(f)
    return torch.where(bad, torch.full_like(f, -math.inf), f), int(bad.sum())


def pso(objective, seeds: torch.Tensor, cfg: RefineConfig = RefineConfig(), free: torch.Tensor | None = None,
        time_budget_s: float | None = None) -> SearchResult:
    """Particle swarm over poses (Algorithm 1, ring topology); maximises ``objective``.

    Args:
        objective: callable ``(B, 16, 3) -> (B,)``.
        seeds: ``(S, 16, 3)`` start poses, best first; particle i starts at seed i, the
            particles beyond the seeds at jittered seeds.
        free: ``(16, 3)`` bool, the angles the swarm may move (default: all with a range);
            the others take the first (best) seed's value in every particle, bit for bit
            (the parts it already matches well stay as it has them).
        time_budget_s: stop after this many seconds (checked once per iteration).
    """
    if cfg.particles < 1 or cfg.iterations < 0:
        raise ValueError(f"PSO needs at least 1 particle, got {cfg.particles} particles, {cfg.iterations} iterations")
    if seeds.dim() != 3 or seeds.shape[1:] != (sk.NUM_JOINTS, 3) or seeds.shape[0] < 1:
        raise ValueError(f"seeds must be (S >= 1, 16, 3), got {tuple(seeds.shape)}")
    t0 = time.perf_counter()
    dt = seeds.dtype
    lo, hi = pose_limits(dt)
    if free is None:
        free = hi > lo
    free_f = free.to(dt)
    gen = torch.Generator().manual_seed(int(cfg.seed))
    n = cfg.particles
    idx = torch.arange(n) % seeds.shape[0]
    x = clamp_pose(seeds[idx].clone())
    x = torch.where(free, x, clamp_pose(seeds[:1].clone()))  # frozen angles: the best match's, for everyone
    jitter = torch.randn(n, sk.NUM_JOINTS, 3, generator=gen, dtype=dt) * math.radians(cfg.init_spread_deg)
    jitter[: seeds.shape[0]] = 0
    x = clamp_pose(x + jitter * free_f)
    v = torch.zeros_like(x)
    f, nan = _score(objective, x)
    evals = n
    best_own, f_own = x.clone(), f.clone()
    vmax = None if cfg.velocity_clamp is None else cfg.velocity_clamp * (hi - lo).clamp_max(2 * math.pi)
    history = [float(f_own.max())]
    for _ in range(cfg.iterations):
        if time_budget_s is not None and time.perf_counter() - t0 >= time_budget_s:
            break
        if cfg.topology == "ring":
            ring = torch.stack([f_own.roll(1), f_own, f_own.roll(-1)])  # (3, N): i-1, i, i+1
            pick = ring.argmax(0)
            nb = (torch.arange(n) + pick - 1) % n
        else:  # the k particles nearest in angle space (itself first), the best own best among them
            flat = x.reshape(n, -1)
            near = torch.cdist(flat, flat).topk(min(cfg.neighbours, n), dim=1, largest=False).indices  # (N, k)
            nb = near.gather(1, f_own[near].argmax(1, keepdim=True)).squeeze(1)
        best_ring = best_own[nb]
        r1 = torch.rand(x.shape, generator=gen, dtype=dt)
        r2 = torch.rand(x.shape, generator=gen, dtype=dt)
        v = cfg.inertia * v + cfg.c1 * r1 * (best_own - x) + cfg.c2 * r2 * (best_ring - x)
        if vmax is not None:
            v = torch.maximum(torch.minimum(v, vmax), -vmax)
        v = v * free_f
        x = x + v
        if cfg.limits == "reflect":
            over, under = x > hi, x < lo
            x = torch.where(over, 2 * hi - x, torch.where(under, 2 * lo - x, x))
            v = torch.where(over | under, -v, v)
        hit = (x > hi) | (x < lo)
        x = clamp_pose(x)
        v = torch.where(hit, torch.zeros_like(v), v)
        f, bad = _score(objective, x)
        nan += bad
        evals += n
        better = f > f_own
        best_own = torch.where(better[:, None, None], x, best_own)
        f_own = torch.where(better, f, f_own)
        history.append(float(f_own.max()))
    i = int(f_own.argmax())
    if not math.isfinite(float(f_own[i])):
        raise SketchfitError("every pose the swarm tried scored NaN: the objective is broken")
    return SearchResult(best_own[i].clone(), float(f_own[i]), tuple(history), evals, nan)


# ----------------------------------------------------------------------------- gradient polish


def _masked_step(opt: torch.optim.Optimizer, x: torch.Tensor, loss: torch.Tensor, keep: torch.Tensor) -> None:
    """One optimiser step on ``x`` that moves only the angles where ``keep`` is True."""
    opt.zero_grad()
    loss.backward()
    with torch.no_grad():
        x.grad[~keep] = 0
    opt.step()


def polish(objective: SketchObjective, start: torch.Tensor, cfg: RefineConfig = RefineConfig(),
           free: torch.Tensor | None = None, prior_poses: torch.Tensor | None = None,
           time_budget_s: float | None = None) -> SearchResult:
    """Adam on the angles of one pose, projected onto the joint limits; the best pose seen.

    Args:
        start: ``(16, 3)``.
        prior_poses: ``(K, 16, 3)`` poses from the data (the seeds): the loss adds
            ``prior_weight`` times the mean squared angle distance to the nearest.
    """
    t0 = time.perf_counter()
    lo, hi = pose_limits(start.dtype)
    if free is None:
        free = hi > lo
    fixed = clamp_pose(start.detach().clone())
    x = fixed.clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=cfg.lr)
    best, f_best = x.detach().clone(), -math.inf
    history, evals, nan = [], 0, 0
    joints_free = free.clone()
    joints_free[0] = False  # the prior leaves the root orientation (the view) alone
    for step in range(cfg.grad_steps + 1):
        f = objective(x[None])[0]
        evals += 1
        fv = float(f.detach())
        if math.isfinite(fv) and fv > f_best:
            best, f_best = x.detach().clone(), fv
        elif not math.isfinite(fv):
            nan += 1
        history.append(f_best)
        if step == cfg.grad_steps or (time_budget_s is not None and time.perf_counter() - t0 >= time_budget_s):
            break
        if not math.isfinite(fv):
            break
        loss = -f
        if cfg.prior_weight > 0 and prior_poses is not None and joints_free.any():
            d = _wrap(x[None] - prior_poses.to(x))[:, joints_free]  # (K, F)
            loss = loss + cfg.prior_weight * (d ** 2).mean(-1).min()
        if cfg.chamfer_weight > 0:
            loss = loss + cfg.chamfer_weight * objective.chamfer(x[None])[0]
        _masked_step(opt, x, loss, free)
        with torch.no_grad():
            x.copy_(torch.where(free, clamp_pose(x), fixed))
    if not math.isfinite(f_best):
        raise SketchfitError("the start pose of the gradient polish scores NaN")
    return SearchResult(best, f_best, tuple(history), evals, nan)


# ----------------------------------------------------------------------------- depth alternatives

_LIMBS = (("arm_l", "shoulder_l", "elbow_l", "wrist_l"), ("arm_r", "shoulder_r", "elbow_r", "wrist_r"),
          ("leg_l", "hip_l", "knee_l", "ankle_l"), ("leg_r", "hip_r", "knee_r", "ankle_r"))


def depth_alternatives(objective: SketchObjective, pose: torch.Tensor, k: int = 4, steps: int = 300,
                       min_score_ratio: float = 0.97, max_shift_px: float = 3.0,
                       min_depth_change_m: float = 0.01) -> list[tuple[torch.Tensor, float, tuple[str, ...]]]:
    """Other 3D poses with the same 2D fit: limbs flipped front <-> back.

    Every combination of the four limbs is flipped by mirroring the limb's joints through
    the image-parallel plane of its root joint (the drawing does not change), and the
    limb's angles are solved for the flipped joints (batched Adam IK within the limits).
    A solution counts when its joints stay within ``max_shift_px`` of the drawing's on the
    canvas, some joint moves in depth by at least ``min_depth_change_m`` (a limb lying in
    the image plane has no other side) and it keeps ``min_score_ratio`` of the score.
    Returned best first, at most k in all, the input pose first (no flip).

    Returns:
        ``[(pose (16, 3), score, limbs flipped), ...]``.
    """
    import itertools

    base = objective.joints(pose[None])[0]
    combos = [c for r in range(1, 5) for c in itertools.combinations(range(4), r)]
    targets, masks = [], []
    lo, hi = pose_limits(pose.dtype)
    for combo in combos:
        t = base.clone()
        m = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.bool)
        for li in combo:
            _, root, mid, end = _LIMBS[li]
            r, a, b = sk.JOINT_INDEX[root], sk.JOINT_INDEX[mid], sk.JOINT_INDEX[end]
            for j in (a, b):
                t[j, 2] = 2 * base[r, 2] - base[j, 2]
            m[r] = True
            m[a] = True
        targets.append(t)
        masks.append(m & (hi > lo))
    targets_t, masks_t = torch.stack(targets), torch.stack(masks)
    x = pose.detach()[None].repeat(len(combos), 1, 1).clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=0.05)
    for _ in range(steps):
        loss = ((objective.joints(x) - targets_t) ** 2).sum()
        _masked_step(opt, x, loss, masks_t)
        with torch.no_grad():
            x.copy_(clamp_pose(x))
    with torch.no_grad():
        scores = objective(x)
        base_score = float(objective(pose[None])[0])
        shift = (objective.pixels(x) - objective.pixels(pose[None])).norm(dim=-1).amax(-1)  # (C,)
        depth = (objective.joints(x) - base[None])[..., 2].abs().amax(-1)
    out = [(pose.detach().clone(), base_score, ())]
    for i in scores.argsort(descending=True).tolist():
        if len(out) >= k:
            break
        s = float(scores[i])
        if (math.isfinite(s) and s >= min_score_ratio * base_score and float(shift[i]) <= max_shift_px
                and float(depth[i]) >= min_depth_change_m):
            out.append((x[i].detach().clone(), s, tuple(_LIMBS[li][0] for li in combos[i])))
    return out


# ----------------------------------------------------------------------------- one API


@dataclass(frozen=True)
class RefineResult:
    """A refined pose and how it was found.

    Attributes:
        pose: ``(16, 3)`` Euler angles (root in the camera frame).
        joints_camera: ``(16, 3)`` metres, pelvis at 0; joints_canvas: ``(16, 2)`` pixels.
        score: the objective (weighted mean dist2 of the drawn parts, 1 = perfect);
            start_score: the top retrieval's; part_scores: per part, NaN if not drawn.
        history: best score after each iteration / step (PSO then gradient).
        alternatives: depth alternatives ``[(pose, score, limbs flipped)]`` when asked.
    """

    method: str
    pose: torch.Tensor
    joints_camera: torch.Tensor
    joints_canvas: torch.Tensor
    score: float
    start_score: float
    part_scores: tuple[float, ...]
    history: tuple[float, ...]
    evaluations: int
    nan_evaluations: int
    seconds: float
    frozen: tuple[str, ...]
    alternatives: tuple = ()

    def pose_dict(self) -> dict:
        """The ``pose`` record of DESIGN.md's result file."""
        rv = local_rotvecs(self.pose)
        return {
            "joint_names": list(sk.JOINT_NAMES),
            "joints_camera": self.joints_camera.tolist(),
            "joints_canvas": self.joints_canvas.tolist(),
            "root_orientation": rv[0].tolist(),
            "joint_rotations": rv.tolist(),
            "euler_xzy_rad": self.pose.tolist(),
        }


def objective_for(db: PoseDatabase, strokes, candidate: Candidate, weights=None,
                  canvas_px: float = 720.0) -> SketchObjective:
    """The objective of a sketch in the frame of a retrieved candidate.

    Args:
        strokes: a :class:`~sketchfit.formats.sketch.Sketch`, or ``{part name or index: (N, 2) points}``.
    """
    if hasattr(strokes, "strokes"):
        if any(s.part is None for s in strokes.strokes):
            raise SketchfitError("the sketch has strokes without a part; infer them first (free-order session)")
        canvas_px = float(max(strokes.canvas_width, strokes.canvas_height))
        strokes = {s.part: s.points for s in strokes.strokes}
    parts = {}
    for name, pts in strokes.items():
        k = sk.PART_NAMES.index(name) if isinstance(name, str) else int(name)
        parts[k] = (pts.detach().double().clone() if torch.is_tensor(pts)
                    else torch.from_numpy(np.array(pts, dtype=np.float64)))
    frame = db.frame
    return SketchObjective(parts, tuple(candidate.centre), candidate.scale * frame.radius_px,
                           tuple(weights) if weights is not None else tuple([1.0 / sk.NUM_PARTS] * sk.NUM_PARTS),
                           db.arp, canvas_px)


def refine(db: PoseDatabase, strokes, candidates: list[Candidate], method: str = "pso+grad",
           cfg: RefineConfig = RefineConfig(), *, time_budget_s: float | None = None, weights=None,
           alternatives: int = 0, canvas_px: float = 720.0) -> RefineResult:
    """Refine the top retrieved pose to fit a sketch.

    Args:
        strokes: the sketch (see :func:`objective_for`).
        candidates: retrieved entries, best first (the seeds: the paper's p'_0 and the
            candidates kept after each stroke).
        method: ``"none"`` (the top candidate as is), ``"pso"``, ``"grad"`` or ``"pso+grad"``.
        time_budget_s: wall-clock budget (``pso+grad``: half each); the iteration and
            step counts of ``cfg`` still cap the work.
        alternatives: also return up to this many depth alternatives.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {', '.join(METHODS)}, got {method!r}")
    if not candidates:
        raise SketchfitError("no retrieved candidates to start from")
    t0 = time.perf_counter()
    obj = objective_for(db, strokes, candidates[0], weights, canvas_px)
    seeds_t = candidate_poses(db, seed_candidates([candidates]))
    with torch.no_grad():
        start_score = float(obj(seeds_t[:1])[0])
    free = free_mask(obj, seeds_t[0], cfg.freeze_threshold)
    pose, history, evals, nan = seeds_t[0], [start_score], 1, 0
    if method in ("pso", "pso+grad") and cfg.particles > 0 and cfg.iterations > 0:
        budget = None
        if time_budget_s is not None:  # the setup above counts; pso+grad gives PSO half of the rest
            left = time_budget_s - (time.perf_counter() - t0)
            budget = max(0.0, left / 2 if method == "pso+grad" else left)
        with torch.no_grad():
            r = pso(obj, seeds_t, cfg, free, budget)
        if r.score > history[-1]:
            pose = r.pose
        history += list(r.history)
        evals += r.evaluations
        nan += r.nan_evaluations
    elif method in ("pso", "pso+grad"):
        raise ValueError(f"PSO needs particles >= 1 and iterations >= 1, got {cfg.particles} and {cfg.iterations}")
    if method in ("grad", "pso+grad"):
        if cfg.grad_steps < 1:
            raise ValueError(f"gradient polish needs grad_steps >= 1, got {cfg.grad_steps}")
        budget = None if time_budget_s is None else time_budget_s - (time.perf_counter() - t0)
        r = polish(obj, pose, cfg, free, seeds_t, budget)
        pose = r.pose
        history += list(r.history)
        evals += r.evaluations
        nan += r.nan_evaluations
    with torch.no_grad():
        parts = obj.part_scores(pose[None])[0]
        score = float(parts @ obj.w)
        joints = obj.joints(pose[None])[0]
        canvas = obj.pixels(pose[None])[0]
    per_part = [math.nan] * sk.NUM_PARTS
    for k, s in zip(obj.parts, parts.tolist()):
        per_part[k] = s
    lo, hi = pose_limits()
    movable = (hi > lo).any(-1)
    frozen = tuple(sk.JOINT_NAMES[j] for j in range(sk.NUM_JOINTS) if movable[j] and not free[j].any())
    alts = tuple(depth_alternatives(obj, pose, alternatives)) if alternatives > 0 else ()
    return RefineResult(method, pose.detach(), joints, canvas, score, start_score, tuple(per_part), tuple(history),
                        evals, nan, time.perf_counter() - t0, frozen, alts)
