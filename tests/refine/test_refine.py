"""Pose refinement (sketchfit.refine): the PSO and polish stages, methods as stage sequences,
freezing, limits, depth alternatives, bad input; and the step from retrieved candidates to a
refined pose (sketchfit.fitting.fitter.refine_candidates).
"""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch
from conftest import draw_entry

from sketchfit.core import skeleton as sk
from sketchfit.core.pose import clamp_pose, pose_limits
from sketchfit.database.poses import entry_poses
from sketchfit.errors import SketchfitError
from sketchfit.fitting.fitter import objective_for, refine_candidates
from sketchfit.formats.records import Candidate
from sketchfit.refine import PSO, Polish, RefineConfig, Seeds, SketchObjective, depth_alternatives, free_mask
from sketchfit.refine.depth import LIMBS
from sketchfit.refine.objective import Fitness, figure_placement
from sketchfit.render.frames import CanvasFrame
from sketchfit.retrieval import RetrievalSession

J = sk.JOINT_INDEX
LO, HI = pose_limits()
RANGED = HI > LO  # (16, 3) the angles with a range
TOL = 1e-12
#: light settings: the tests share a 2-core machine
_PSO_KEYS = {f.name for f in dataclasses.fields(PSO)}
_POLISH_KEYS = {"grad_steps": "steps", "lr": "lr", "prior_weight": "prior_weight", "chamfer_weight": "chamfer_weight"}


def make_config(**kw) -> RefineConfig:
    """A RefineConfig from flat keywords: the swarm's, the polish's (``grad_steps`` its steps) and the
    rest; everything not given is the shipped default (``RefineConfig()``: the 2D evidence term,
    four hypotheses polished, the figure's own placement). The tests give small counts
    (particles, iterations, steps) to stay quick; the method's terms stay the shipped ones."""
    pso = {k: kw.pop(k) for k in list(kw) if k in _PSO_KEYS}
    polish = {_POLISH_KEYS[k]: kw.pop(k) for k in list(kw) if k in _POLISH_KEYS}
    polish |= {k: kw.pop(k) for k in ("hypotheses", "placement", "plausibility", "scale_prior", "bone_lengths")
               if k in kw}
    return RefineConfig(pso=PSO(**pso), polish=Polish(**polish), **kw)


def paper_config(**kw) -> RefineConfig:
    """The paper's refinement (no 2D evidence term, one pose polished, no placement of its own),
    for the tests where the paper's method is the point."""
    return make_config(**{"evidence_weight": 0.0, "hypotheses": 1, "placement": False, **kw})


def check_fitness_never_drops(db, strokes, cands, cfg: RefineConfig, r, tol: float = 1e-12):
    """What refine() maximises (:class:`Fitness`: the score less the weighted 2D evidence; the
    score alone with the paper's settings) never drops: the history starts at the start pose's
    fitness, never falls, and ends at the returned pose's (at its placement). The ARP score
    itself may fall where the evidence term pulls the limbs onto the strokes. ``tol``: float64
    rounding of the same sums in another batch."""
    assert cfg.prior_weight == 0.0  # (the learned prior would be a third term)
    fitness = Fitness(objective_for(db, strokes, cands[0]), cfg.evidence_weight, cfg.direction_share)
    with torch.no_grad():
        start = float(fitness(candidate_pose(db, cands[0])[None])[0])
        end = float(fitness(r.pose[None], r.placement)[0])
    h = torch.tensor(r.history, dtype=torch.float64)
    assert r.history[0] == pytest.approx(start, abs=tol) and bool((h[1:] >= h[:-1]).all())
    assert end == pytest.approx(r.history[-1], abs=tol) and end >= start - tol
    return start, end


def run_pso(objective, seeds: torch.Tensor, config: RefineConfig = RefineConfig(), free=None, budget=None):
    """The swarm stage from ``seeds`` (the first is the start), its generator seeded by ``config.seed``."""
    return config.pso(objective, Seeds.of(seeds), free, torch.Generator().manual_seed(config.seed), budget)


def run_polish(objective, start: torch.Tensor, config: RefineConfig = RefineConfig(), free=None, prior_poses=None):
    """The polish stage from ``start``; without ``prior_poses`` there is no prior term."""
    polish = config.polish if prior_poses is not None else dataclasses.replace(config.polish, prior_weight=0.0)
    return polish(objective, Seeds(start, prior_poses if prior_poses is not None else start[None]), free, None, None)


def fit(db, strokes, cands, method="pso+grad", config: RefineConfig | None = None, **kw):
    return refine_candidates(db, strokes, cands, method, config or make_config(), **kw)[0]


def candidate_pose(db, c) -> torch.Tensor:
    return entry_poses(db, [c.entry if isinstance(c, Candidate) else int(c)])[0]


FAST = make_config(particles=8, iterations=6, grad_steps=12, freeze_threshold=None)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One intra-op thread: on a small, busy machine two spinning OpenMP threads make these
    small tensor ops several times slower (the file takes ~8 s instead of ~50 s)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


_RETRIEVED: dict = {}


def retrieve(db, strokes: dict[int, torch.Tensor], k: int = 6, weights=None):
    """Top-k candidates of an exact fixed-order session over the strokes (parts 0..n-1).

    Sessions are the slow part here (an exact scan per stroke), so results are cached
    per database and sketch.
    """
    assert sorted(strokes) == list(range(len(strokes)))
    key = (id(db), k, weights, tuple(tuple(strokes[p].flatten().tolist()) for p in sorted(strokes)))
    if key not in _RETRIEVED:
        s = RetrievalSession(db, index="exact", **({} if weights is None else {"weights": tuple(weights)}))
        for p in sorted(strokes):
            s.add_stroke(strokes[p])
        _RETRIEVED[key] = s.top(k)
    return _RETRIEVED[key]


def candidate_for(db, e: int, scale: float = 1.0, offset=(0.0, 0.0)) -> Candidate:
    """Entry e as a retrieved candidate in the frame draw_entry puts it in (no session needed)."""
    p = int(db.entry_pose[e])
    return Candidate(entry=e, pose_id=p, clip=db.clip_names[int(db.pose_clip[p])], frame=int(db.pose_frame[p]),
                     mirrored=bool(db.pose_mirrored[p]), yaw_deg=float(db.entry_yaw[e]),
                     pitch_deg=float(db.entry_pitch[e]), score=math.nan, scale=scale,
                     centre=(360.0 + offset[0], 360.0 + offset[1]))


def in_limits(db, e: int) -> bool:
    p = int(db.entry_pose[e])
    return not bool(sk.limit_violations(db.rotations_aa[p:p + 1].double().numpy()).any())


def within(x: torch.Tensor, tol: float = TOL) -> bool:
    return bool(((x >= LO - tol) & (x <= HI + tol)).all())


def rotate_stroke(pts: torch.Tensor, deg: float) -> torch.Tensor:
    """The stroke turned about its first point."""
    a = math.radians(deg)
    rot = torch.tensor([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]], dtype=pts.dtype)
    return (pts - pts[0]) @ rot.T + pts[0]


@pytest.fixture(scope="module")
def case(db):
    """A full sketch of entry 300 and retrieved candidates that are *not* its pose (room to improve)."""
    strokes = dict(enumerate(draw_entry(db, 300, 1.0, (10.0, -20.0))))
    top = retrieve(db, strokes, k=8)
    pose_300 = int(db.entry_pose[300])
    cands = [c for c in top if c.pose_id != pose_300]
    assert len(cands) >= 3
    return strokes, cands


class Recorder:
    """Wraps an objective; keeps every batch it is asked to score (and the scores)."""

    def __init__(self, fn):
        self.fn, self.inputs, self.outputs = fn, [], []

    def __call__(self, x):
        f = self.fn(x)
        self.inputs.append(x.detach().clone())
        self.outputs.append(f.detach().clone())
        return f


def toy(target: torch.Tensor, free: torch.Tensor = RANGED):
    free_f = free.to(target.dtype)
    return lambda x: -((x - target) ** 2 * free_f).sum((1, 2))


def dist(x: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return ((x - target) ** 2 * RANGED).sum((-1, -2)).sqrt()


# ----------------------------------------------------------------------------- PSO on a toy objective


def test_pso_converges_on_a_toy_objective():
    target = LO + (HI - LO) * 0.35
    target[0] = torch.tensor([0.4, -1.0, 0.7], dtype=torch.float64)  # the root (range -pi..pi)
    assert within(target)
    g = torch.Generator().manual_seed(1)
    step = torch.where(torch.rand(3, 16, 3, generator=g, dtype=torch.float64) < 0.5, -0.6, 0.6).double()
    seeds = clamp_pose(target + step)
    start = dist(seeds, target)
    assert float(start.min()) > 2.0  # the seeds are far from the optimum
    cfg = make_config(particles=16, iterations=200, seed=0)  # 25 free angles: a ring swarm needs a while
    r = run_pso(toy(target), seeds, cfg)
    assert float(dist(r.pose, target)) < 0.1 * float(start.min())
    assert r.score > float(toy(target)(seeds).max())
    assert r.score == pytest.approx(float(toy(target)(r.pose[None])[0]), abs=1e-12)
    h = torch.tensor(r.history, dtype=torch.float64)
    assert len(r.history) == cfg.pso.iterations + 1 and bool((h[1:] >= h[:-1]).all())
    assert r.history[-1] == r.score and r.history[-1] > r.history[0]
    assert r.evaluations == cfg.pso.particles * (cfg.pso.iterations + 1) and r.nan_evaluations == 0
    assert within(r.pose)


def test_pso_particles_follow_the_best_of_their_ring():
    """Algorithm 1's first step with w = 0, c1 = 0: particle i moves from x_i towards the best of
    {i-1, i, i+1} (r2 * c2 <= 1 per coordinate: it lands between the two), and the ring's best stays put."""
    target = LO + (HI - LO) * 0.5
    offsets = torch.tensor([0.5, 0.1, 0.4, 0.3, 0.2, 0.45], dtype=torch.float64)  # distance to the target
    g = torch.Generator().manual_seed(9)
    direction = torch.randn(16, 3, generator=g, dtype=torch.float64).sign()
    seeds = target + offsets[:, None, None] * direction * RANGED
    assert within(seeds)
    rec = Recorder(toy(target))
    run_pso(rec, seeds, make_config(particles=6, iterations=1, inertia=0.0, c1=0.0, c2=1.0, velocity_clamp=None))
    x0, x1, f0 = rec.inputs[0], rec.inputs[1], rec.outputs[0]
    assert torch.equal(x0, seeds)
    n = 6
    for i in range(n):
        ring = [(i - 1) % n, i, (i + 1) % n]
        b = ring[int(torch.stack([f0[k] for k in ring]).argmax())]
        lo_b, hi_b = torch.minimum(x0[i], x0[b]), torch.maximum(x0[i], x0[b])
        assert bool(((x1[i] >= lo_b - TOL) & (x1[i] <= hi_b + TOL)).all()), i
        if b == i:
            assert torch.equal(x1[i], x0[i])
        else:
            assert float((x1[i] - x0[i]).abs().max()) > 0.01
            assert float(dist(x1[i], x0[b])) < float(dist(x0[i], x0[b]))


def test_nearest_topology_follows_the_best_of_the_particles_nearest_in_angle_space():
    """topology="nearest": particle i moves towards the best own-best among itself and its
    neighbours - 1 nearest particles (angle-space distance), not its index neighbours."""
    target = LO + (HI - LO) * 0.5
    offsets = torch.tensor([0.5, 0.1, 0.4, 0.3, 0.2, 0.45], dtype=torch.float64)
    g = torch.Generator().manual_seed(9)
    seeds = target + offsets[:, None, None] * torch.randn(6, 16, 3, generator=g, dtype=torch.float64).sign() * RANGED
    rec = Recorder(toy(target))
    cfg = make_config(particles=6, iterations=1, inertia=0.0, c1=0.0, c2=1.0, velocity_clamp=None,
                         topology="nearest", neighbours=3)
    run_pso(rec, seeds, cfg)
    x0, x1, f0 = rec.inputs[0], rec.inputs[1], rec.outputs[0]
    flat = x0.reshape(6, -1)
    differs = 0
    for i in range(6):
        near = torch.cdist(flat[i:i + 1], flat)[0].argsort()[:3].tolist()
        b = near[int(f0[near].argmax())]
        ring = [(i - 1) % 6, i, (i + 1) % 6]
        differs += b != ring[int(torch.stack([f0[k] for k in ring]).argmax())]
        lo_b, hi_b = torch.minimum(x0[i], x0[b]), torch.maximum(x0[i], x0[b])
        assert bool(((x1[i] >= lo_b - TOL) & (x1[i] <= hi_b + TOL)).all()), i
        if b == i:
            assert torch.equal(x1[i], x0[i])
    assert differs > 0  # the case tells the two topologies apart
    with pytest.raises(ValueError, match="topology"):
        make_config(topology="star")


def test_reflect_bounces_off_the_bound_where_clamp_stops_on_it():
    """Same seed, same random numbers: where clamp lands exactly on a bound, reflect lands inside."""
    frac = torch.tensor([0.1, 0.95], dtype=torch.float64)[:, None, None]
    seeds = LO + (HI - LO) * frac  # particle 1 (near the upper bounds) is the best: 0 overshoots towards it
    target = HI.clone()
    runs = {}
    for limits in ("clamp", "reflect"):
        rec = Recorder(toy(target))
        run_pso(rec, seeds, make_config(particles=2, iterations=1, inertia=0.0, c1=0.0, c2=2.0, velocity_clamp=None,
                                         limits=limits))
        runs[limits] = rec.inputs[1][0]  # particle 0 after one step
    clamp, reflect = runs["clamp"], runs["reflect"]
    hit = (clamp == HI) & RANGED
    assert int(hit.sum()) >= 3  # some coordinates did overshoot
    assert bool((reflect[hit] < HI[hit]).all()) and within(reflect)
    assert torch.equal(reflect[~hit], clamp[~hit])


# ----------------------------------------------------------------------------- joint limits


@pytest.mark.parametrize("limits", ["clamp", "reflect"])
def test_every_particle_stays_within_the_joint_limits(limits):
    """A target beyond the bounds presses the swarm onto them; no particle may cross."""
    target = HI + 1.0  # out of reach: the swarm piles up at the upper bounds
    seeds = clamp_pose(LO + (HI - LO) * torch.tensor([0.2, 0.5, 0.8], dtype=torch.float64)[:, None, None])
    rec = Recorder(toy(target))
    r = run_pso(rec, seeds, make_config(particles=10, iterations=25, velocity_clamp=None, limits=limits, seed=2))
    xs = torch.cat(rec.inputs)
    assert xs.shape[0] == 10 * 26
    assert within(xs)
    near = 1e-9 if limits == "clamp" else 1e-3  # clamp stops on the bound, reflect bounces off it
    assert int(((HI - xs) < near)[:, RANGED].sum()) > 0  # the bounds were actually reached
    assert within(r.pose) and torch.isfinite(r.pose).all()


def test_swarm_on_a_sketch_stays_within_the_joint_limits(db, case):
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    seeds = torch.stack([candidate_pose(db, c) for c in cands])
    for limits in ("clamp", "reflect"):
        rec = Recorder(obj)
        with torch.no_grad():
            run_pso(rec, seeds, make_config(particles=6, iterations=4, velocity_clamp=None, inertia=1.0,
                                             limits=limits, init_spread_deg=60.0))
        assert within(torch.cat(rec.inputs))


@pytest.mark.parametrize("method,limits", [("pso", "clamp"), ("grad", "clamp"), ("pso+grad", "clamp"),
                                           ("pso", "reflect"), ("pso+grad", "reflect")])
def test_refined_poses_respect_the_joint_limits(db, case, method, limits):
    strokes, cands = case
    cfg = make_config(particles=8, iterations=6, grad_steps=8, lr=0.2, freeze_threshold=None, limits=limits,
                         velocity_clamp=None, init_spread_deg=40.0)
    r = fit(db, strokes, cands, method, cfg)
    assert r.method == method
    assert within(r.pose) and torch.isfinite(r.pose).all()
    check_fitness_never_drops(db, strokes, cands, cfg, r)
    obj = objective_for(db, strokes, cands[0])
    with torch.no_grad():
        assert r.score == pytest.approx(float(obj(r.pose[None], r.placement)[0]), abs=1e-12)
        assert torch.allclose(r.joints_canvas, obj.pixels(r.pose[None], figure_placement(r.placement))[0], atol=1e-9)


def test_candidate_poses_are_within_the_limits(db):
    for e in range(0, db.num_entries, 41):
        assert within(candidate_pose(db, e))


# ----------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("method", ["pso", "pso+grad"])
def test_same_seed_same_pose_other_seed_other_pose(db, case, method):
    strokes, cands = case
    config = make_config(particles=8, iterations=5, grad_steps=5, freeze_threshold=None, init_spread_deg=15.0, seed=3)
    a = fit(db, strokes, cands, method, config)
    b = fit(db, strokes, cands, method, config)
    c = fit(db, strokes, cands, method, dataclasses.replace(config, seed=4))
    start, end = check_fitness_never_drops(db, strokes, cands, config, a)
    assert end > start  # the search moved away from the seed pose
    assert torch.equal(a.pose, b.pose) and a.score == b.score and a.history == b.history
    assert a.history != c.history  # another seed, another swarm
    if method == "pso":  # (after the swarm, the shipped polish's hypotheses may end at the same retrieved pose)
        assert not torch.equal(a.pose, c.pose)


# ----------------------------------------------------------------------------- freezing


def arm_l_free() -> torch.Tensor:
    free = torch.zeros(16, 3, dtype=torch.bool)
    free[[J["shoulder_l"], J["elbow_l"]]] = True
    return free & RANGED


def test_pso_keeps_frozen_angles_bit_identical(db, case):
    strokes, cands = case
    free = arm_l_free()
    g = torch.Generator().manual_seed(5)
    seed = clamp_pose(LO + (HI - LO) * torch.rand(16, 3, generator=g, dtype=torch.float64))  # odd values
    target = LO + (HI - LO) * 0.5
    for limits in ("clamp", "reflect"):
        rec = Recorder(toy(target))
        r = run_pso(rec, seed[None], make_config(particles=8, iterations=10, limits=limits), free)
        assert torch.equal(r.pose[~free], seed[~free])
        assert (r.pose[free] != seed[free]).all()
        for x in rec.inputs:  # every particle, every iteration
            assert torch.equal(x[:, ~free], seed[~free].expand(x.shape[0], -1))
    # several seeds: every particle holds the best (first) seed's frozen angles, so that the
    # parts it matches well stay matched whichever particle wins
    seeds = torch.stack([candidate_pose(db, c) for c in cands[:3]])
    assert not torch.equal(seeds[1][~free], seeds[0][~free])
    obj = objective_for(db, strokes, cands[0])
    rec = Recorder(obj)
    with torch.no_grad():
        r = run_pso(rec, seeds, make_config(particles=7, iterations=4, init_spread_deg=20.0), free)
    for x in rec.inputs:
        assert torch.equal(x[:, ~free], seeds[0][~free].expand(x.shape[0], -1))
    assert torch.equal(r.pose[~free], seeds[0][~free])


def test_polish_keeps_frozen_angles_bit_identical(db, case):
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    start = candidate_pose(db, cands[1])
    free = arm_l_free()
    r = run_polish(obj, start, make_config(grad_steps=15, lr=0.05), free, start[None])
    assert torch.equal(r.pose[~free], start[~free])
    assert (r.pose[free] != start[free]).any()
    assert r.score > float(obj(start[None])[0])


def bad_arm_sketch(db, e: int = 300) -> dict[int, torch.Tensor]:
    strokes = dict(enumerate(draw_entry(db, e)))
    strokes[3] = rotate_stroke(strokes[3], 35.0)  # arm_l no longer matches entry e (dist2 ~0.37)
    return strokes


def entry_objective(db, strokes: dict, scale: float = 1.0, offset=(0.0, 0.0)) -> SketchObjective:
    """The objective in the frame draw_entry put entry e in (no retrieval)."""
    return SketchObjective(strokes, CanvasFrame(centre_px=(360.0 + offset[0], 360.0 + offset[1]), scale=scale,
                                                image=db.frame), descriptor=db.descriptor)


def test_free_mask_freezes_the_joints_of_parts_that_match(db):
    obj = entry_objective(db, bad_arm_sketch(db))
    start = candidate_pose(db, 300)
    scores = dict(zip(obj.parts, obj.part_scores(start[None])[0].tolist()))
    assert scores[3] < 0.9 and all(s >= 0.9 for k, s in scores.items() if k != 3)  # precondition
    m = free_mask(obj, start, 0.9)
    # moving only well-matched parts: frozen
    for name in ("elbow_r", "shoulder_r", "neck", "hip_l", "knee_l", "hip_r", "knee_r"):
        assert not m[J[name]].any(), name
    # moving the bad arm (alone or among others): free where the angle has a range
    for name in ("elbow_l", "shoulder_l", "chest", "pelvis"):
        assert torch.equal(m[J[name]], RANGED[J[name]]), name
    assert not m[~RANGED].any()
    # a threshold everything passes freezes everything; one nothing passes frees every ranged angle
    assert not free_mask(obj, start, -1.0).any()
    assert torch.equal(free_mask(obj, start, 1.5), RANGED)


def test_free_mask_without_threshold_frees_every_joint_of_a_drawn_part(db):
    strokes = dict(enumerate(draw_entry(db, 300)))
    start = candidate_pose(db, 300)
    assert torch.equal(free_mask(entry_objective(db, strokes), start, None), RANGED)
    # only the trunk and the shoulder lines drawn: arms and legs move nothing drawn
    part = entry_objective(db, {k: strokes[k] for k in (0, 1, 2)})
    m = free_mask(part, start, None)
    for name in ("pelvis", "chest", "neck"):
        assert torch.equal(m[J[name]], RANGED[J[name]]), name
    for name in ("shoulder_l", "shoulder_r", "elbow_l", "elbow_r", "hip_l", "hip_r", "knee_l", "knee_r"):
        assert not m[J[name]].any(), name
    # legs only: the hips and knees are free, the arms and the upper body are not
    legs = free_mask(entry_objective(db, {k: strokes[k] for k in (5, 6)}), start, None)
    assert legs[[J["hip_l"], J["knee_l"], J["hip_r"], J["knee_r"], J["pelvis"]]].any(-1).all()
    assert not legs[[J["chest"], J["neck"], J["shoulder_l"], J["elbow_l"], J["shoulder_r"], J["elbow_r"]]].any()


def test_refine_holds_the_frozen_joints_of_the_seed(db):
    strokes = bad_arm_sketch(db)
    cands = [candidate_for(db, e) for e in (300, 1200, 2500)]
    cfg = make_config(particles=6, iterations=4, grad_steps=5, freeze_threshold=0.9)
    obj = objective_for(db, strokes, cands[0])
    seed = candidate_pose(db, cands[0])
    free = free_mask(obj, seed, cfg.freeze_threshold)
    assert free.any() and (RANGED & ~free).any()  # some joints free, some frozen
    r = fit(db, strokes, cands, "pso+grad", cfg)
    assert torch.equal(r.pose[~free], seed[~free])
    start, end = check_fitness_never_drops(db, strokes, cands, cfg, r)
    assert (r.pose[free] != seed[free]).any() and end > start  # the free ones did move
    movable = RANGED.any(-1)
    assert set(r.frozen) == {sk.JOINT_NAMES[j] for j in range(16) if movable[j] and not free[j].any()}


# ----------------------------------------------------------------------------- gradient polish


def polish_case(db, case):
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    seeds = torch.stack([candidate_pose(db, c) for c in cands[:3]])
    g = torch.Generator().manual_seed(7)
    perturbed = clamp_pose(seeds[0] + 0.4 * torch.randn(16, 3, generator=g, dtype=torch.float64))
    random_pose = clamp_pose(LO + (HI - LO) * torch.rand(16, 3, generator=g, dtype=torch.float64))
    return obj, seeds, (seeds[0], seeds[2], perturbed, random_pose)


def test_the_papers_polish_never_scores_below_its_start(db, case):
    """The paper's polish (one pose, no placement): its best is never below the start."""
    obj, seeds, starts = polish_case(db, case)
    settings = [paper_config(grad_steps=8),
                # overshoots, and other terms dominate the loss: the last step is not the best
                paper_config(grad_steps=8, lr=0.5, prior_weight=5.0, chamfer_weight=1.0)]
    for start in starts:
        with torch.no_grad():
            f0 = float(obj(start[None])[0])
        for cfg in settings:
            r = run_polish(obj, start, cfg, prior_poses=seeds)
            assert r.score >= f0
            assert within(r.pose)
            with torch.no_grad():
                assert r.score == float(obj(r.pose[None], r.placement)[0])
            h = torch.tensor(r.history, dtype=torch.float64)
            assert h[0] == f0 and bool((h[1:] >= h[:-1]).all()) and len(r.history) <= cfg.polish.steps + 1


def test_the_shipped_polish_keeps_the_best_of_its_hypotheses(db, case):
    """The shipped polish (four hypotheses: the start and the next seeds that differ from it, the
    sketch's own placement): its history is the best of the hypotheses, from the best of their
    starts, never falling; the pose it returns and its runners-up are scored at their own
    placements, and the best of them is where the history ends (the plausibility choice may
    return another hypothesis than the best scored)."""
    obj, seeds, starts = polish_case(db, case)
    settings = [make_config(grad_steps=8), make_config(grad_steps=8, lr=0.5, prior_weight=5.0, chamfer_weight=1.0)]
    for start in starts:
        hyp = clamp_pose(torch.stack([start] + [p for p in seeds if not torch.equal(p, start)][:3]))
        with torch.no_grad():
            f0 = float(obj(hyp).max())
        for cfg in settings:
            assert cfg.polish.hypotheses == 4 and cfg.polish.placement  # the shipped polish
            r = run_polish(obj, start, cfg, prior_poses=seeds)
            assert within(r.pose) and r.placement is not None and len(r.runners_up) == hyp.shape[0] - 1
            h = torch.tensor(r.history, dtype=torch.float64)
            assert r.history[0] == pytest.approx(f0, abs=1e-12) and bool((h[1:] >= h[:-1]).all())
            assert len(r.history) <= cfg.polish.steps + 1
            with torch.no_grad():
                assert r.score == pytest.approx(float(obj(r.pose[None], r.placement)[0]), abs=1e-12)
                for p, sc, pl in r.runners_up:
                    assert within(p) and sc == pytest.approx(float(obj(p[None], pl)[0]), abs=1e-12)
            assert max([r.score] + [sc for _, sc, _ in r.runners_up]) == pytest.approx(r.history[-1], abs=1e-12)


def test_refine_grad_never_lowers_the_fitness(db, case):
    strokes, cands = case
    improved = []
    for cfg in (make_config(grad_steps=4, freeze_threshold=None),
                make_config(grad_steps=4, lr=0.5, prior_weight=5.0, freeze_threshold=None)):
        r = fit(db, strokes, cands, "grad", cfg)
        assert math.isfinite(r.score)
        start, end = check_fitness_never_drops(db, strokes, cands, cfg, r)
        improved.append(end > start)
    assert improved[0]  # it does improve


# ----------------------------------------------------------------------------- candidate poses, objective


def test_candidate_pose_projects_to_the_entry_stick_figure(db):
    plain = [e for e in range(5, db.num_entries, 97) if in_limits(db, e) and not db.pose_mirrored[db.entry_pose[e]]]
    mirrored = [e for e in range(5, db.num_entries, 97) if in_limits(db, e) and db.pose_mirrored[db.entry_pose[e]]]
    entries = plain[:4] + mirrored[:4]
    assert len(entries) == 8
    for i, e in enumerate(entries):
        scale, centre = 0.7 + 0.15 * i, (300.0 + 11.0 * i, 420.0 - 9.0 * i)
        obj = SketchObjective({0: torch.tensor([[0.0, 0.0], [1.0, 1.0]])}, CanvasFrame(centre_px=centre, scale=scale))
        px = db.entry_pixels(e)[0]
        want = (px - px[J["pelvis"]]) * scale + torch.tensor(centre, dtype=torch.float64)
        got = obj.pixels(candidate_pose(db, e)[None])[0]
        assert float((got - want).norm(dim=-1).max()) < 1e-3, e


@pytest.mark.parametrize("e,scale,offset,n", [(300, 1.1, (25.0, -10.0), 4), (1201, 0.9, (-30.0, 15.0), 5)])
def test_candidates_and_top_score_match_the_session(db, e, scale, offset, n):
    w = (0.3, 0.05, 0.05, 0.15, 0.15, 0.15, 0.15)
    strokes = dict(enumerate(draw_entry(db, e, scale, offset)[:n]))
    cands = retrieve(db, strokes, k=10, weights=w)
    assert any(c.mirrored for c in cands) and any(not c.mirrored for c in cands)
    for c in cands:
        if not in_limits(db, c.entry):
            continue
        obj = objective_for(db, strokes, c)
        px = db.entry_pixels(c.entry)[0]
        want = (px - px[J["pelvis"]]) * c.scale + torch.tensor(c.centre, dtype=torch.float64)
        got = obj.pixels(candidate_pose(db, c)[None])[0]
        assert float((got - want).norm(dim=-1).max()) < 1e-3, c.entry
    top = objective_for(db, strokes, cands[0], weights=w)
    with torch.no_grad():
        f = float(top(candidate_pose(db, cands[0])[None])[0])
    # the session interpolates the stroke's descriptor between grid radii; the objective
    # describes it at the entry's own scale
    assert f == pytest.approx(cands[0].score / sum(w[:n]), abs=3e-3)
    assert fit(db, strokes, cands, "none", weights=w).start_score == pytest.approx(f, abs=1e-12)


def batch_case(db, case):
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    g = torch.Generator().manual_seed(8)
    base = torch.stack([candidate_pose(db, c) for c in cands[:3]])
    poses = torch.cat([base, clamp_pose(base + 0.3 * torch.randn(base.shape, generator=g, dtype=torch.float64))])
    return obj, poses


def test_the_objective_is_batched(db, case):
    obj, poses = batch_case(db, case)
    with torch.no_grad():
        batch, parts, px, joints = obj(poses), obj.part_scores(poses), obj.pixels(poses), obj.joints(poses)
        for i in range(poses.shape[0]):
            one = poses[i:i + 1]
            # scores agree to float rounding
            assert float(batch[i]) == pytest.approx(float(obj(one)[0]), abs=1e-9)
            assert torch.allclose(parts[i], obj.part_scores(one)[0], atol=1e-9)
            assert torch.allclose(px[i], obj.pixels(one)[0], atol=1e-12)
            assert torch.allclose(joints[i], obj.joints(one)[0], atol=1e-12)
            # a batch of copies of one pose is that pose's score, exactly
            assert torch.allclose(obj(one.repeat(3, 1, 1)), obj(one).expand(3), atol=1e-12, rtol=0)
    assert float((batch[:, None] - batch[None]).abs().max()) > 0.01  # distinct poses, distinct scores
    assert torch.allclose(batch, parts @ obj.w, atol=1e-12) and float(batch.max()) <= 1.0 + 1e-9
    with pytest.raises(dataclasses.FrozenInstanceError):  # immutable: scoring counts nothing, changes nothing
        obj.parts = ()


def test_a_pose_scores_the_same_alone_and_in_a_batch(db, case):
    obj, poses = batch_case(db, case)
    with torch.no_grad():
        batch = obj(poses)
        alone = torch.cat([obj(poses[i:i + 1]) for i in range(poses.shape[0])])
    assert torch.allclose(batch, alone, atol=1e-9, rtol=0)


# ----------------------------------------------------------------------------- depth alternatives


def farthest_point_gaps(obj, alts):
    """Each alternative's mean bone-direction angle (deg) to the nearest of those before it."""
    from sketchfit.core.kinematics import bone_directions

    with torch.no_grad():
        d = bone_directions(obj.joints(torch.stack([a.pose for a in alts])))
    ang = torch.rad2deg(torch.acos(torch.einsum("pbc,qbc->pqb", d, d).clamp(-1, 1))).mean(-1)
    return [float(ang[i, :i].min()) for i in range(1, len(alts))]


def check_alternatives(obj, pose, alts, k, px_tol=3.0, z_min=0.01):
    assert 2 <= len(alts) <= k
    p0, s0, l0 = alts[0].pose, alts[0].score, alts[0].flipped
    assert torch.equal(p0, pose) and l0 == () and alts[0].kind == "fit"
    assert len({frozenset(a.flipped) for a in alts}) == len(alts)  # one per set of limbs
    if all(a.kind == "flip" for a in alts[1:]):  # farthest-point order: each one's gap to those before shrinks
        gaps = farthest_point_gaps(obj, alts)
        assert all(g1 <= g0 + 1e-9 for g0, g1 in zip(gaps, gaps[1:])), gaps
    with torch.no_grad():
        assert s0 == pytest.approx(float(obj(pose[None])[0]), abs=1e-12)
        base_j, base_px = obj.joints(pose[None])[0], obj.pixels(pose[None])[0]
        for p, s, limbs in ((a.pose, a.score, a.flipped) for a in alts[1:] if a.kind == "flip"):
            assert limbs and s >= 0.97 * s0 and within(p)
            assert s == pytest.approx(float(obj(p[None])[0]), abs=1e-12)
            j, px = obj.joints(p[None])[0], obj.pixels(p[None])[0]
            flipped = {J[n] for limb in limbs for n in LIMBS[[x[0] for x in LIMBS].index(limb)][2:]}
            others = [i for i in range(16) if i not in flipped]
            assert float((j[:, 2] - base_j[:, 2]).abs().max()) > z_min, limbs  # a different 3D pose
            assert float((px - base_px).norm(dim=-1).max()) < px_tol, limbs  # the same drawing
            assert torch.allclose(j[others], base_j[others], atol=1e-9)  # only the flipped limbs move


def test_depth_alternatives_keep_the_drawing_and_change_the_depth(db):
    strokes = dict(enumerate(draw_entry(db, 1200, 1.0, (10.0, -20.0))))
    cands = [candidate_for(db, 1200, 1.0, (10.0, -20.0))]
    r = fit(db, strokes, cands, "none", alternatives=4)
    assert torch.equal(r.pose, candidate_pose(db, 1200))
    obj = objective_for(db, strokes, cands[0])
    check_alternatives(obj, r.pose, r.alternatives, 4)
    alts = depth_alternatives(obj, r.pose, 3)
    check_alternatives(obj, r.pose, alts, 3)
    # all 15 flips are tried; the score ratio keeps only those that still fit, best first
    every = depth_alternatives(obj, r.pose, 16, min_score_ratio=0.0, max_shift_px=math.inf, min_depth_change_m=0.0)
    assert len(every) == 16 and len({a.flipped for a in every}) == 16
    kept = depth_alternatives(obj, r.pose, 16)
    assert 2 <= len(kept) < 16 and all(a.score >= 0.97 * kept[0].score for a in kept)
    # the first alternative is the most different of those kept, not the best scored
    gaps = farthest_point_gaps(obj, kept)
    assert gaps[0] == max(farthest_point_gaps(obj, [kept[0], a])[0] for a in kept[1:])


def test_the_alternatives_are_the_most_different_readings_not_near_copies_of_the_fit(db):
    strokes = dict(enumerate(draw_entry(db, 1200)))
    obj, pose = entry_objective(db, strokes), candidate_pose(db, 1200)
    every = depth_alternatives(obj, pose, 16, min_score_ratio=0.0, max_shift_px=math.inf, min_depth_change_m=0.0)
    arm = next(a for a in every if a.flipped == ("arm_l",))
    four = next(a for a in every if len(a.flipped) == 4)
    assert arm.score > four.score  # the near reading fits better, the far one differs more
    others = [(arm.pose, None), (four.pose, None)]
    alts = depth_alternatives(obj, pose, 2, steps=0, min_score_ratio=0.0, others=others)
    assert alts[1].flipped == four.flipped  # the farthest, whatever the scores
    both = depth_alternatives(obj, pose, 3, steps=0, min_score_ratio=0.0, others=others)
    assert [a.flipped for a in both[1:]] == [four.flipped, ("arm_l",)]
    # other hypotheses come before flips of the fit, unless asked otherwise
    kw = dict(min_score_ratio=0.0, max_shift_px=math.inf, others=[(arm.pose, None)])
    first = depth_alternatives(obj, pose, 3, **kw)
    assert [a.kind for a in first] == ["fit", "hypothesis", "flip"]
    pooled = depth_alternatives(obj, pose, 2, hypotheses_first=False, **kw)
    assert pooled[1].kind == "flip" and len(pooled[1].flipped) >= 2  # farther than one arm


def test_depth_alternatives_k1_is_the_pose_alone(db):
    strokes = dict(enumerate(draw_entry(db, 1200)))
    obj = entry_objective(db, strokes)
    assert len(depth_alternatives(obj, candidate_pose(db, 1200), 1, steps=5)) == 1


def test_other_hypotheses_become_alternatives_naming_the_limbs_that_differ(db):
    from sketchfit.refine.depth import differing_limbs

    strokes = dict(enumerate(draw_entry(db, 1200)))
    obj, pose = entry_objective(db, strokes), candidate_pose(db, 1200)
    every = depth_alternatives(obj, pose, 16, min_score_ratio=0.0, max_shift_px=math.inf, min_depth_change_m=0.0)
    arm = next(a.pose for a in every if a.flipped == ("arm_l",))
    legs = next(a.pose for a in every if a.flipped == ("leg_l", "leg_r"))
    assert differing_limbs(obj, pose, pose) == ()
    assert differing_limbs(obj, pose, arm) == ("arm_l",)
    # no IK steps: the flips are the pose itself and drop out; the same pose as a hypothesis too
    alts = depth_alternatives(obj, pose, 4, steps=0, min_score_ratio=0.0, others=[(pose, None), (legs, None),
                                                                                   (arm, None)])
    assert [a.kind for a in alts] == ["fit", "hypothesis", "hypothesis"]
    assert {a.flipped for a in alts[1:]} == {("arm_l",), ("leg_l", "leg_r")}
    assert alts[1].flipped == ("leg_l", "leg_r")  # two limbs differ more than one: the farther first
    # a demanding score ratio keeps only what still fits the drawing as well
    strict = depth_alternatives(obj, pose, 4, steps=0, min_score_ratio=1.0 + 1e-9, others=[(arm, None)])
    assert len(strict) == 1


def test_the_polish_returns_its_other_hypotheses_next_best_first(db):
    strokes = dict(enumerate(draw_entry(db, 1200, 1.0, (10.0, -20.0))))
    obj = entry_objective(db, strokes)
    seeds = torch.stack([candidate_pose(db, e) for e in (1210, 1200, 3000, 4000)])
    r = Polish(steps=5, hypotheses=3)(obj, Seeds.of(seeds), None)
    assert len(r.runners_up) == 2
    assert not any(torch.equal(p, r.pose) for p, _, _ in r.runners_up)
    with torch.no_grad():  # each with the best score it reached, at its own placement
        for p, s, pl in r.runners_up:
            assert s == pytest.approx(float(obj(p[None], pl)[0]), abs=1e-9)


def test_depth_alternatives_are_never_the_pose_again(db):
    strokes = dict(enumerate(draw_entry(db, 4000)))
    obj, pose = entry_objective(db, strokes), candidate_pose(db, 4000)
    check_alternatives(obj, pose, depth_alternatives(obj, pose, 4), 4, px_tol=math.inf)


@pytest.mark.parametrize("e", [300, 2500])
def test_depth_alternatives_keep_the_drawing_within_a_few_pixels(db, e):
    strokes = dict(enumerate(draw_entry(db, e)))
    obj, pose = entry_objective(db, strokes), candidate_pose(db, e)
    check_alternatives(obj, pose, depth_alternatives(obj, pose, 4), 4, z_min=0.0)


# ----------------------------------------------------------------------------- bad input


def test_an_empty_sketch_is_an_error(db, case):
    _, cands = case
    with pytest.raises(SketchfitError, match="no stroke"):
        fit(db, {}, cands, "pso", FAST)
    with pytest.raises(SketchfitError, match="no stroke"):
        SketchObjective({}, CanvasFrame())
    with pytest.raises(SketchfitError, match="no retrieved candidates"):
        fit(db, {0: draw_entry(db, 300)[0]}, [], "pso", FAST)


def test_one_stroke_is_enough(db):
    trunk = {0: draw_entry(db, 300, 1.0, (5.0, 5.0))[0]}
    cands = retrieve(db, trunk, k=5)
    for method in ("pso", "grad", "pso+grad"):
        cfg = make_config(particles=6, iterations=4, grad_steps=6)
        r = fit(db, trunk, cands, method, cfg)
        assert math.isfinite(r.score) and within(r.pose)
        check_fitness_never_drops(db, trunk, cands, cfg, r)
        assert math.isfinite(r.part_scores[0]) and all(math.isnan(s) for s in r.part_scores[1:])
        assert {"elbow_l", "elbow_r", "knee_l", "knee_r", "hip_l", "shoulder_r"} <= set(r.frozen)


def test_bad_method_and_work_counts_are_value_errors(db, case):
    strokes, cands = case
    for cfg in (make_config(particles=0), make_config(iterations=0)):
        for method in ("pso", "pso+grad"):
            with pytest.raises(ValueError, match="PSO"):
                fit(db, strokes, cands, method, cfg)
    for method in ("grad", "pso+grad"):
        with pytest.raises(ValueError, match="polish.steps"):
            fit(db, strokes, cands, method, make_config(particles=4, iterations=2, grad_steps=0))
    with pytest.raises(ValueError, match="method"):
        fit(db, strokes, cands, "annealing", FAST)
    with pytest.raises(ValueError, match="PSO"):
        run_pso(toy(torch.zeros(16, 3, dtype=torch.float64)), torch.zeros(1, 16, 3, dtype=torch.float64),
              make_config(particles=0))
    with pytest.raises(ValueError, match="seeds"):
        run_pso(toy(torch.zeros(16, 3, dtype=torch.float64)), torch.zeros(0, 16, 3, dtype=torch.float64))
    # "none" does no search: zero counts are fine there
    r = fit(db, strokes, cands, "none", make_config(particles=0, iterations=0, grad_steps=0))
    assert torch.equal(r.pose, candidate_pose(db, cands[0])) and r.score == r.start_score


@pytest.mark.parametrize("stage,bad", [
    (PSO, {"particles": -1}), (PSO, {"iterations": -3}), (Polish, {"steps": -1}), (PSO, {"particles": 2.5}),
    (PSO, {"particles": True}), (PSO, {"limits": "bounce"}), (PSO, {"velocity_clamp": 0}),
    (PSO, {"velocity_clamp": -0.1}), (PSO, {"velocity_clamp": math.inf}), (PSO, {"inertia": -0.5}),
    (Polish, {"lr": math.nan}), (PSO, {"c1": math.inf}), (Polish, {"prior_weight": -1.0}),
    (RefineConfig, {"seed": -1}), (RefineConfig, {"freeze_threshold": math.nan})])
def test_invalid_refine_config_values_are_value_errors(stage, bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        stage(**bad)


def test_joint_evidence_puts_the_joints_where_an_exact_stroke_has_them(db):
    """Strokes drawn exactly through entry e: its pose's evidence distance is ~0, a pose with the
    left arm turned is far off on that arm, and the evidence of a chain is the chain itself."""
    from sketchfit.refine.objective import joint_evidence

    strokes = dict(enumerate(draw_entry(db, 1200, 1.0, (5.0, 5.0))))
    obj = entry_objective(db, strokes, 1.0, (5.0, 5.0))
    pose = candidate_pose(db, 1200)
    bent = pose.clone()
    bent[J["shoulder_l"], 0] += 0.8
    with torch.no_grad():
        near, far = obj.evidence(torch.stack([pose, bent])).tolist()
        chain = obj.pixels(pose[None])[:, [J[c] for c in sk.PARTS[3][1]]]
        assert torch.allclose(joint_evidence(obj.samples[3], chain), chain, atol=1.0)
    assert near < 2e-3 and far > 10 * near


def test_polish_finds_the_sketch_own_scale(db):
    """Limbs drawn 15 % larger than the trunk implies: the polish's placement grows the figure
    (instead of bending the limbs to reach), and follows the strokes closer than without it."""
    e, centre = 1200, torch.tensor([360.0, 360.0], dtype=torch.float64)
    strokes = {k: (v if k == 0 else centre + (v - centre) * 1.15) for k, v in enumerate(draw_entry(db, e))}
    obj = entry_objective(db, strokes)
    start = candidate_pose(db, e)
    fitness = Fitness(obj, 8.0)
    fixed = Polish(steps=40, placement=False, hypotheses=1)(fitness, Seeds.of(start[None]), None, None, None)
    placed = Polish(steps=40, hypotheses=1, bone_lengths=0.0)(fitness, Seeds.of(start[None]), None, None, None)
    assert placed.placement is not None and placed.placement.shape == (3,)
    assert math.exp(float(placed.placement[0])) > 1.05
    with torch.no_grad():
        assert float(obj.evidence(placed.pose[None], placed.placement)[0]) < float(obj.evidence(fixed.pose[None])[0])
    assert fixed.placement is None


def test_polish_finds_the_drawing_own_bone_lengths(db):
    """The same limbs drawn 15 % long, with the drawing's bone lengths free (``bone_lengths``): the
    limbs' bones come out about 15 % longer than the skeleton's in the drawing (the figure's
    scale times each bone's), the trunk's stroke keeps its length, and the strokes are followed
    closer than at the skeleton's lengths."""
    e, centre = 1200, torch.tensor([360.0, 360.0], dtype=torch.float64)
    strokes = {k: (v if k == 0 else centre + (v - centre) * 1.15) for k, v in enumerate(draw_entry(db, e))}
    obj = entry_objective(db, strokes)
    start = candidate_pose(db, e)
    fitness = Fitness(obj, 8.0)
    plain = Polish(steps=40, hypotheses=1, bone_lengths=0.0)(fitness, Seeds.of(start[None]), None, None, None)
    free = Polish(steps=40, hypotheses=1, bone_lengths=0.01)(fitness, Seeds.of(start[None]), None, None, None)
    assert free.placement.shape == (3 + sk.NUM_JOINTS,)
    drawn = torch.exp(free.placement[0] + free.placement[3:])  # each joint's offset as drawn / the skeleton's
    limbs = [J[n] for n in ("elbow_l", "wrist_l", "elbow_r", "wrist_r", "knee_l", "ankle_l", "knee_r", "ankle_r")]
    assert float(drawn[limbs].mean()) == pytest.approx(1.15, abs=0.04)
    assert float(drawn[J["chest"]]) == pytest.approx(1.0, abs=0.06)
    with torch.no_grad():
        assert float(obj.evidence(free.pose[None], free.placement)[0]) < float(obj.evidence(plain.pose[None],
                                                                                            plain.placement)[0])


def test_the_shipped_refinement_follows_the_strokes_closer_than_the_papers(db):
    """The shipped refinement maximises the score less the weighted 2D evidence: its history
    never drops, and on a sketch whose left arm is drawn turned, the fit's joints follow the
    strokes better than the paper's refinement (the ARP score alone) does."""
    strokes = bad_arm_sketch(db)
    cands = [candidate_for(db, e) for e in (300, 1200, 2500)]
    paper = fit(db, strokes, cands, "pso+grad", paper_config(particles=8, iterations=8, grad_steps=30))
    drawn = fit(db, strokes, cands, "pso+grad", make_config(particles=8, iterations=8, grad_steps=30))
    assert drawn.placement is not None and paper.placement is None  # (the two settings do differ)
    h = torch.tensor(drawn.history)
    assert bool((h[1:] >= h[:-1]).all())
    obj = objective_for(db, strokes, cands[0])
    with torch.no_grad():
        e_paper = float(obj.evidence(paper.pose[None], paper.placement)[0])
        e_drawn = float(obj.evidence(drawn.pose[None], drawn.placement)[0])
    assert e_drawn < e_paper


def test_polishing_several_hypotheses_keeps_the_best(db, case):
    """hypotheses=3 polishes the start and the next two seeds in one batch: the first evolves as
    it does alone, so the best of the three scores at least as well; the evaluations triple."""
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    seeds = Seeds.of(torch.stack([candidate_pose(db, c) for c in cands[:3]]))
    one = Polish(steps=10, placement=False, hypotheses=1)(obj, seeds, None, None, None)
    three = Polish(steps=10, placement=False, hypotheses=3, plausibility=0.0)(obj, seeds, None, None, None)
    assert three.score >= one.score - 1e-9 and three.evaluations == 3 * one.evaluations
    with torch.no_grad():
        assert three.score == pytest.approx(float(obj(three.pose[None])[0]), abs=1e-12)
    with pytest.raises(ValueError, match="hypotheses"):
        Polish(hypotheses=0)


def test_stages_follow_the_dtype_of_their_seeds_and_draw_only_from_their_generator():
    """float32 seeds give float32 poses (masks, jitter and random numbers are made like the
    seeds), and the one generator passed in is the only randomness: the same generator state,
    the same swarm; the global generator untouched."""
    target = (LO + (HI - LO) * 0.4).float()
    seeds = clamp_pose(target + torch.tensor([0.3, -0.3], dtype=torch.float32)[:, None, None])
    objective = toy(target, RANGED)
    before = torch.random.get_rng_state()
    a = PSO(particles=5, iterations=3)(objective, Seeds.of(seeds), None, torch.Generator().manual_seed(7), None)
    b = PSO(particles=5, iterations=3)(objective, Seeds.of(seeds), None, torch.Generator().manual_seed(7), None)
    assert torch.equal(torch.random.get_rng_state(), before)
    assert a.pose.dtype == torch.float32 and torch.equal(a.pose, b.pose)
    p = Polish(steps=3, prior_weight=0.1)(objective, Seeds.of(seeds), None, None, None)
    assert p.pose.dtype == torch.float32 and p.score >= float(objective(seeds[:1])[0])


def test_nan_scores_are_counted_and_never_returned():
    """Rows 1 and 3 of every batch score NaN; the best finite pose wins."""
    target = LO + (HI - LO) * 0.4
    base = toy(target)

    def flaky(x):
        f = base(x).clone()
        f[[1, 3]] = math.nan
        return f

    rec = Recorder(flaky)
    seeds = clamp_pose(target + torch.tensor([0.5, -0.5], dtype=torch.float64)[:, None, None])
    cfg = make_config(particles=6, iterations=8)
    r = run_pso(rec, seeds, cfg)
    assert r.nan_evaluations == 2 * (cfg.pso.iterations + 1)
    assert math.isfinite(r.score) and torch.isfinite(r.pose).all()
    xs, fs = torch.cat(rec.inputs), torch.cat(rec.outputs)
    best = int(torch.where(torch.isnan(fs), -math.inf, fs).argmax())
    assert r.score == float(fs[best]) and torch.equal(r.pose, xs[best])
    assert all(math.isfinite(h) for h in r.history)


def test_nan_in_the_polish_is_counted_and_the_best_finite_pose_kept(db, case):
    strokes, cands = case
    obj = objective_for(db, strokes, cands[0])
    calls = []

    def late_nan(x):
        calls.append(1)
        f = obj(x)
        return f * math.nan if len(calls) > 4 else f

    start = candidate_pose(db, cands[0])
    r = run_polish(late_nan, start, make_config(grad_steps=20))
    assert r.nan_evaluations == 1 and len(calls) == 5  # stops at the first NaN
    assert math.isfinite(r.score) and torch.isfinite(r.pose).all() and r.score >= float(obj(start[None])[0])


def test_an_objective_that_is_nan_everywhere_is_an_error(db, case):
    _, cands = case

    def nowhere(x):
        return torch.full(x.shape[:1], math.nan, dtype=x.dtype)

    seeds = torch.stack([candidate_pose(db, c) for c in cands[:2]])
    with pytest.raises(SketchfitError, match="NaN"):
        run_pso(nowhere, seeds, make_config(particles=5, iterations=5))
    with pytest.raises(SketchfitError, match="NaN"):
        run_polish(nowhere, seeds[0], make_config(grad_steps=5))


@pytest.mark.filterwarnings("ignore:The given NumPy array is not writable")
def test_a_sketch_object_brings_its_canvas_size(db):
    from sketchfit.formats.sketch import Sketch, Stroke

    big = [s + 1200.0 for s in draw_entry(db, 300)]  # beyond 2 x 720 px: "far outside" a 720 px canvas
    sketch = Sketch(2000, 2000, [Stroke(sk.PART_NAMES[k], big[k].numpy()) for k in range(7)])
    cands = [candidate_for(db, 300, 1.0, (1200.0, 1200.0))]
    want = fit(db, sketch, cands, "none", canvas=(2000, 2000)).score  # works when told the size
    assert want > 0.99
    assert fit(db, sketch, cands, "none").score == want  # ValueError: "far outside the 720 px canvas"
