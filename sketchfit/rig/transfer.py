"""A fitted canonical pose put on a user's rig, bone directions exact, rest pose kept.

The rig's own rest pose is the reference: nothing assumes it is a T-pose, an A-pose or
ours, that its bones are unrolled, or that it is Y-up. Three steps:

1. **The rig's body frame.** From its rest pose, left is the thighs' line and up the line
   from their mid-point to the neck (each snapped to the file's nearest axis when within
   30°); ``M`` turns the file's world into the canonical one (x left, y up, z forward).
2. **Rotations carried over.** Each canonical segment's world rotation ``W_c`` of the fit
   is carried onto its rig joint as ``D_c = W_c A_c``, where ``A_c`` is the smallest turn
   from the rig's rest segment onto the canonical rest segment (the bone's swing, or the
   best turn of three bones for the pelvis and chest). A rig joint then turns by
   ``D @ rest_world``: its roll, and its twist, stay the rig's. Unmapped joints on a
   chain between two mapped ones turn with the segment they hang from (a clavicle with the
   chest), except that a joint's bend is spread over it and the links to its first child
   (:func:`arc_shares`: a chest's bend over the spine links up to the neck, a neck's over the
   head's links) so a spine of three links bends as one curve, not at one link; joints below
   keep their rest rotation.
3. **Directions made exact.** Top-down, each mapped joint turns so its bones point where the
   fit's do (the swing of one bone; a weighted Kabsch of three, a bone that nothing below
   can correct weighing most), then the unmapped links of each chain (a clavicle, extra
   spine links, a hip bone) turn, each by a share, until the chain's end lies on the
   target direction. Passes repeat until every mapped bone is within ``tol_deg``.

What is left is only what a rig cannot do: three bones leaving one rigid joint in other
proportions than ours (a chest without clavicles), or joints a BVH file gives fewer than
three rotation channels. :func:`bone_errors_deg` measures it per bone; it is 0 for every
rig in the tests.

Glossary: J joints of the rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial.transform import Rotation

from ..core import skeleton as sk
from ..core.kinematics import forward_kinematics_matrices
from ..core.rotations import kabsch, normalize, swing
from .mapping import RigMapping, path_between

_BONES = sk.bones()
_KIDS = {p: [c for q, c in _BONES if q == p] for p in range(sk.NUM_JOINTS)}
SNAP_DEG = 30.0
#: the spreads tried in turn: all of a bend spread along its chain, half, none
SPREADS = (1.0, 0.5, 0.0)


def canonical_world(local_rotations_aa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Canonical FK: ``(16, 3)`` positions (pelvis at the origin) and ``(16, 3, 3)`` world rotations."""
    loc = Rotation.from_rotvec(np.array(local_rotations_aa, np.float64).reshape(sk.NUM_JOINTS, 3)).as_matrix()
    off = torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64)
    pos, g = forward_kinematics_matrices(torch.from_numpy(loc)[None], off, sk.PARENTS)
    return pos[0].numpy(), g[0].numpy()


def _snap(axis: np.ndarray) -> np.ndarray:
    k = int(np.argmax(np.abs(axis)))
    snapped = np.zeros(3)
    snapped[k] = math.copysign(1.0, axis[k])
    return snapped if float(axis @ snapped) > math.cos(math.radians(SNAP_DEG)) else axis


def body_frame(mapping: RigMapping) -> np.ndarray:
    """``M``: the rotation from the rig file's world to the canonical world (rows: left, up, forward)."""
    pts = mapping.points(mapping.rig.world()[0])
    j = sk.JOINT_INDEX
    left = normalize(pts[j["hip_l"]] - pts[j["hip_r"]])
    up = pts[j["neck"]] - pts[j["pelvis"]]
    up = normalize(up - (up @ left) * left)
    frame = np.stack([left, up, np.cross(left, up)])
    snapped = np.stack([_snap(left), _snap(up)])
    if abs(snapped[0] @ snapped[1]) < 1e-9 and np.abs(snapped).max(axis=1).min() == 1.0:
        frame = np.stack([snapped[0], snapped[1], np.cross(snapped[0], snapped[1])])
    return frame


@dataclass(frozen=True, eq=False)
class RigPose:
    """A pose of a rig.

    Attributes:
        mapping: the rig and where the canonical joints sit on it.
        local_rotations: ``(J, 3, 3)`` the rig's local joint rotations (its rest rotations
            where a joint does not move).
        errors_deg: ``(15,)`` per canonical bone (:func:`sketchfit.core.skeleton.bones`), the
            angle between the rig's bone and the fit's.
        spread: how much of the bends was spread along the chains (1 all, 0 none: the
            spread is cut where a spread bend would push a bone out of reach of exactness).
    """

    mapping: RigMapping
    local_rotations: np.ndarray
    errors_deg: np.ndarray
    spread: float = 1.0

    @property
    def rig(self):
        return self.mapping.rig

    def world(self) -> tuple[np.ndarray, np.ndarray]:
        """The posed rig's joint positions ``(J, 3)`` (metres) and world rotations, in its file's world."""
        return self.rig.world(self.local_rotations)


class _Solver:
    """The rig's pose in the canonical world, edited one world rotation at a time."""

    def __init__(self, mapping: RigMapping, frame: np.ndarray) -> None:
        self.m, self.rig, self.frame = mapping, mapping.rig, frame
        self.base = frame @ self.rig.base_rotation  # the root's parent, in the canonical world
        self.local = self.rig.rest_rotations.copy()
        self.movable = [self.rig.rotatable(j) for j in range(self.rig.num_joints)]
        self.update()

    def update(self) -> None:
        pos, g = self.rig.world(self.local)
        self.pos, self.g = pos @ self.frame.T, self.frame @ g

    def parent_world(self, j: int) -> np.ndarray:
        p = self.rig.parents[j]
        return self.base if p < 0 else self.g[p]

    def set_world(self, targets: np.ndarray) -> None:
        """Give every joint the world rotation ``targets[j]`` that its file can hold, top-down."""
        for j in range(self.rig.num_joints):
            if self.movable[j]:
                self.local[j] = self.parent_world(j).T @ targets[j]
            pw = self.parent_world(j)
            self.g[j] = pw @ self.local[j]
        self.update()

    def turn(self, j: int, rot: np.ndarray) -> None:
        """Turn joint ``j`` (and all below it) by the world rotation ``rot``."""
        self.local[j] = self.parent_world(j).T @ rot @ self.g[j]
        self.update()

    def points(self) -> np.ndarray:
        return self.m.points(self.pos)


def _carried_rotations(mapping: RigMapping, solver: _Solver, w: np.ndarray, spread: float) -> np.ndarray:
    """Step 2: the world rotation every rig joint gets before directions are made exact
    (``spread`` 1: bends spread by :func:`arc_shares`; 0: each at its mapped joint)."""
    rig, anchors = mapping.rig, mapping.anchors
    rest_pts = solver.points()
    canon_rest = np.asarray([[0.0, 0.0, 0.0]] * sk.NUM_JOINTS)
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            canon_rest[j] = canon_rest[p] + np.asarray(sk.REST_OFFSETS_M[j])
    d = np.empty((sk.NUM_JOINTS, 3, 3))
    for c in range(sk.NUM_JOINTS):
        kids = _KIDS[c]
        if not kids:
            d[c] = d[sk.PARENTS[c]]
            continue
        src = normalize(np.stack([rest_pts[k] - rest_pts[c] for k in kids]))
        dst = normalize(np.stack([canon_rest[k] - canon_rest[c] for k in kids]))
        a = swing(src[0], dst[0]) if len(kids) == 1 else kabsch(src, dst)
        d[c] = w[c] @ a
    delta: list[np.ndarray | None] = [None] * rig.num_joints
    for c, a in enumerate(anchors):
        if delta[a] is None:
            delta[a] = d[c]
    for p, c in _BONES:
        chain = path_between(rig.parents, anchors[p], anchors[c])
        q = sk.PARENTS[p]
        if chain and q >= 0 and c == _KIDS[p][0]:
            # p's bend (from its parent's segment) spread over p's joint and the links to its first child
            bend = Rotation.from_matrix(d[p] @ d[q].T).as_rotvec()
            shares = spread * arc_shares(len(chain)) + (1.0 - spread)
            for j, share in zip([anchors[p], *chain], shares):
                delta[j] = Rotation.from_rotvec(share * bend).as_matrix() @ d[q]
        for j in chain:  # other links turn with the segment they hang from (a clavicle with the chest)
            if delta[j] is None:
                delta[j] = d[p]
    for j in range(rig.num_joints):
        if delta[j] is None:
            p = rig.parents[j]
            delta[j] = np.eye(3) if mapping.roles[j] == "above" or p < 0 else delta[p]
    return np.stack(delta) @ solver.g


def arc_shares(links: int) -> np.ndarray:
    """How much of a joint's bend the joint and each of the ``links`` after it carry, cumulatively.

    A bend spread along a chain must leave the chain's chord (joint to the next mapped joint)
    where a single bend at the joint puts it. With equal segments the chord is the mean of the
    segments' directions, so cumulative shares ``W_i`` with mean 1 keep it; the smoothest such
    spread (least sum of squared bends) makes the bend at each joint proportional to its lever
    arm, ``k + 1 - i``. One link: 0.8 and 0.4 of the bend at the joint and the link; none: 1.
    """
    lever = np.arange(links + 1, 0, -1, dtype=np.float64)
    cumulative = np.cumsum(lever)
    return cumulative * (links + 1) / cumulative.sum()


def _links(mapping: RigMapping, solver: _Solver) -> dict[tuple[int, int], list[int]]:
    """Per canonical bone, the unmapped rig joints that may turn to correct it."""
    rig, anchors = mapping.rig, mapping.anchors
    anchor_set = set(anchors)
    out: dict[tuple[int, int], list[int]] = {}
    for p, kids in _KIDS.items():
        moves_p = set()
        for t in mapping.joints[p]:
            j = t
            while j >= 0:
                moves_p.add(j)
                j = rig.parents[j]
        used: set[int] = set()
        for c in kids:
            chain: list[int] = []
            for t in mapping.joints[c]:
                for j in path_between(rig.parents, anchors[p], t):
                    if j not in chain and j not in anchor_set and j not in moves_p and j not in used \
                            and solver.movable[j]:
                        chain.append(j)
            out[(p, c)] = sorted(chain)
            used.update(chain)
    return out


def _ray_point(p: np.ndarray, d: np.ndarray, x: np.ndarray, r: float, near: float) -> np.ndarray:
    """The point of the ray ``p + t d`` (t >= 0) at distance ``r`` from ``x`` nearest ``t = near``
    (else the ray's point closest to ``x``)."""
    w = p - x
    b = float(w @ d)
    disc = b * b - float(w @ w) + r * r
    if disc < 0:
        return p + max(-b, 0.0) * d
    roots = [t for t in (-b - math.sqrt(disc), -b + math.sqrt(disc)) if t >= 0]
    t = min(roots, key=lambda t: abs(t - near)) if roots else max(-b, 0.0)
    return p + t * d


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b)))


def _errors(points: np.ndarray, target: np.ndarray) -> np.ndarray:
    return np.array([_angle_deg(points[c] - points[p], target[c] - target[p]) for p, c in _BONES])


def _correct(mapping: RigMapping, solver: _Solver, target: np.ndarray, links: dict, tol_deg: float,
             every_joint: bool) -> None:
    """Step 3, one pass top-down; a mapped joint whose bones all have links of their own turns
    only when ``every_joint`` (they correct its bones without undoing the shares of its bend)."""
    anchors = mapping.anchors
    for p in range(sk.NUM_JOINTS):
        kids = _KIDS[p]
        if not kids:
            continue
        a = anchors[p]
        if solver.movable[a] and (every_joint or not all(links[(p, k)] for k in kids)):
            pts = solver.points()
            u = normalize(np.stack([pts[k] - pts[p] for k in kids]))
            d = normalize(np.stack([target[k] - target[p] for k in kids]))
            if len(kids) == 1:
                rot = swing(u[0], d[0])
            else:
                # a bone nothing below can correct must come out exact; of the others the spine's
                # continuation (the first child) leads, since a clavicle turns further than a spine link
                rot = kabsch(u, d, np.array([1e-3 if links[(p, k)] and i else 0.1 if links[(p, k)] else 1.0
                                             for i, k in enumerate(kids)]))
            solver.turn(a, rot)
        for k in kids:
            chain = links[(p, k)]
            d = normalize(target[k] - target[p])
            for _ in range(8):
                for i, j in enumerate(chain):
                    pts = solver.points()
                    if _angle_deg(pts[k] - pts[p], d) < tol_deg * 1e-3:
                        break
                    x = solver.pos[j]
                    end = pts[k]
                    goal = _ray_point(pts[p], d, x, float(np.linalg.norm(end - x)), float(np.linalg.norm(end - pts[p])))
                    full = Rotation.from_matrix(swing(end - x, goal - x)).as_rotvec()
                    solver.turn(j, Rotation.from_rotvec(full / (len(chain) - i)).as_matrix())
                else:
                    continue
                break


def pose_rig(mapping: RigMapping, local_rotations_aa: np.ndarray, *, tol_deg: float = 1e-4,
             max_passes: int = 12) -> RigPose:
    """Put a canonical pose (``(16, 3)`` axis-angle local rotations, row 0 the root) on a rig.

    The rig stays where its file puts its root; only rotations change.
    """
    target, w = canonical_world(local_rotations_aa)
    frame = body_frame(mapping)
    best = None
    for spread in SPREADS:
        solver = _Solver(mapping, frame)
        solver.set_world(_carried_rotations(mapping, solver, w, spread))
        links = _links(mapping, solver)
        for n in range(max_passes):
            _correct(mapping, solver, target, links, tol_deg, every_joint=n >= 3)
            if _errors(solver.points(), target).max() < tol_deg:
                break
        err = _errors(solver.points(), target)
        if best is None or err.max() < best.errors_deg.max():
            best = RigPose(mapping, solver.local.copy(), err, spread)
        if err.max() < tol_deg:
            break
    return best


def pelvis_frame(points: np.ndarray) -> np.ndarray:
    """The pelvis frame of canonical joint positions ``(16, 3)``: rows left (thigh line), up (to the chest), forward."""
    j = sk.JOINT_INDEX
    left = normalize(points[j["hip_l"]] - points[j["hip_r"]])
    up = points[j["chest"]] - points[j["pelvis"]]
    up = normalize(up - (up @ left) * left)
    return np.stack([left, up, np.cross(left, up)])


def bone_errors_deg(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """``(15,)`` angles between the canonical bones of two ``(16, 3)`` joint sets, each in its own pelvis frame.

    Independent of how either is turned or placed in its world: the rig's file may be Z-up
    and the fit in the camera's frame.
    """
    a = points @ pelvis_frame(points).T
    b = reference @ pelvis_frame(reference).T
    return _errors(a, b)
