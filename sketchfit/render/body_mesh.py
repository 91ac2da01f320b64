"""The mannequin's body as one skinned mesh in the rest pose: surfaces, skin weights, parts.

The body is built where the skeleton stands in its rest pose (:mod:`sketchfit.core.skeleton`:
upright, facing +z, arms and legs straight down), from a few pieces: one tube through each
straight chain of bones (the spine from the pelvis to the neck, each arm from the shoulder to
the wrist, each leg from the hip to the ankle), a tube for each collarbone, hip bone and the
neck, the head sphere, and a ball at every joint. A tube is a surface of revolution with
round ends and rings every :data:`RING_STEP_M`, so it can bend where its bones meet.

Skin weights follow the bones: a vertex of a tube belongs to the joint whose node carries the
bone it lies on (a joint's rotation turns the bones to its children: the forearm is the
elbow's, the upper arm the shoulder's), and across every joint inside or at the end of a tube
(elbows, knees, shoulders, hips, the spine's chest and neck) the weight passes smoothly from
one to the other over :data:`BLEND_HALF_WIDTH_M` either side, so a bent joint bends the skin
instead of breaking it. Each joint's ball is rigid on its joint and fills the inside of the
bend. At most two joints share a vertex; weights are float32 summing to 1.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ..core import skeleton as sk

#: the radius of each bone's tube, by the joint it ends at (metres)
BONE_RADIUS_M: dict[str, float] = {
    "chest": 0.085, "neck": 0.075, "head": 0.035, "shoulder_l": 0.04, "shoulder_r": 0.04,
    "elbow_l": 0.045, "wrist_l": 0.037, "elbow_r": 0.045, "wrist_r": 0.037,
    "hip_l": 0.06, "knee_l": 0.065, "ankle_l": 0.05, "hip_r": 0.06, "knee_r": 0.065, "ankle_r": 0.05,
}
#: the head: a sphere of the humanoid's head radius on the neck -> head bone (the head joint is its top)
HEAD_RADIUS_M = 0.41 * sk.DEEPMIMIC_SCALE
#: a joint's ball, relative to the widest bone that meets there
BALL_SCALE = 1.08
#: how far either side of a joint the skin weight passes from one bone to the next (metres)
BLEND_HALF_WIDTH_M: dict[str, float] = {
    "chest": 0.06, "neck": 0.04, "shoulder_l": 0.035, "shoulder_r": 0.035, "elbow_l": 0.055, "elbow_r": 0.055,
    "hip_l": 0.045, "hip_r": 0.045, "knee_l": 0.065, "knee_r": 0.065,
}
#: the spacing of a tube's rings along its axis (metres)
RING_STEP_M = 0.02

#: the part (stroke colour) of the bone that ends at each joint; the pelvis is the trunk's
JOINT_PART: dict[str, str] = {
    "pelvis": "trunk", "chest": "trunk", "neck": "trunk", "head": "trunk",
    "shoulder_l": "shoulder_l", "elbow_l": "arm_l", "wrist_l": "arm_l",
    "shoulder_r": "shoulder_r", "elbow_r": "arm_r", "wrist_r": "arm_r",
    "hip_l": "leg_l", "knee_l": "leg_l", "ankle_l": "leg_l", "hip_r": "leg_r", "knee_r": "leg_r", "ankle_r": "leg_r",
}

_CAP_RINGS, _SEGMENTS = 6, 16  # rings per round end, vertices around


@dataclass(frozen=True)
class PartMesh:
    """The body's triangles of one part (one colour), in the rest pose, metres.

    Attributes:
        part: the stroke part whose colour it has (:data:`sketchfit.core.skeleton.PART_NAMES`).
        positions: ``(vertices, 3)`` float32.
        normals: ``(vertices, 3)`` float32, unit.
        triangles: ``(triangles, 3)`` vertex indices, counter-clockwise from outside.
        joints: ``(vertices, 4)`` joint indices of the influences (unused ones 0).
        weights: ``(vertices, 4)`` float32 weights, largest first, summing to 1.
    """

    part: str
    positions: np.ndarray
    normals: np.ndarray
    triangles: np.ndarray
    joints: np.ndarray
    weights: np.ndarray


def rest_joints_m() -> np.ndarray:
    """``(16, 3)`` the joints in the rest pose (pelvis at the origin)."""
    pos = np.zeros((sk.NUM_JOINTS, 3))
    for j, p in enumerate(sk.PARENTS):
        pos[j] = (pos[p] if p >= 0 else 0.0) + np.asarray(sk.REST_OFFSETS_M[j])
    return pos


def _from_y(v: np.ndarray) -> np.ndarray:
    """The rotation taking +y to the unit vector ``v``."""
    y = np.array([0.0, 1.0, 0.0])
    c = float(y @ v)
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])
    k = np.cross(y, v)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + kx + kx @ kx / (1 + c)


def tube(start: np.ndarray, end: np.ndarray, profile: list[tuple[float, float]]) -> tuple[np.ndarray, ...]:
    """A round-ended tube along the segment ``start`` -> ``end`` (a sphere if they coincide).

    Args:
        start, end: ``(3,)`` the axis.
        profile: ``(distance from start, radius)`` points, increasing, from 0 to the axis'
            length; the radius in between is linear, the ends are half spheres of the end radii.

    Returns:
        positions ``(vertices, 3)``, unit normals ``(vertices, 3)``, triangles ``(triangles, 3)`` (counter-clockwise
        from outside) and each vertex's distance along the axis from ``start`` ``(vertices,)``
        (negative and past the length on the round ends).
    """
    start, end = np.asarray(start, dtype=np.float64), np.asarray(end, dtype=np.float64)
    length = float(np.linalg.norm(end - start))
    ts, rs = np.array([p[0] for p in profile]), np.array([p[1] for p in profile])
    lat = np.linspace(-math.pi / 2, 0.0, _CAP_RINGS + 1)
    rings = [(rs[0] * math.sin(a), rs[0] * math.cos(a), math.sin(a), math.cos(a)) for a in lat]  # (t, r, ny, nr)
    if length > 1e-9:
        slope = np.diff(rs) / np.maximum(np.diff(ts), 1e-12)
        for t in np.linspace(0.0, length, max(2, int(math.ceil(length / RING_STEP_M)) + 1))[1:]:
            k = min(int(np.searchsorted(ts, t, side="right")) - 1, len(slope) - 1)
            n = np.array([-slope[k], 1.0]) / math.hypot(slope[k], 1.0)
            rings.append((t, float(np.interp(t, ts, rs)), n[0], n[1]))
    rings += [(length + rs[-1] * math.sin(a), rs[-1] * math.cos(a), math.sin(a), math.cos(a))
              for a in np.linspace(0.0, math.pi / 2, _CAP_RINGS + 1)[1:]]
    ring = np.asarray(rings)
    lon = np.linspace(0, 2 * math.pi, _SEGMENTS + 1)[:-1]
    around = np.stack([np.cos(lon), np.zeros_like(lon), -np.sin(lon)], -1)  # (S, 3)
    axis_t = np.repeat(ring[:, 0], len(lon))
    p = (ring[:, None, 1:2] * around[None] + ring[:, None, 0:1] * np.array([0.0, 1.0, 0.0])).reshape(-1, 3)
    n = (ring[:, None, 3:4] * around[None] + ring[:, None, 2:3] * np.array([0.0, 1.0, 0.0])).reshape(-1, 3)
    rot = _from_y((end - start) / length if length > 1e-9 else np.array([0.0, 1.0, 0.0]))
    p, n = p @ rot.T + start, n @ rot.T
    return (*_close(p, n, len(ring), len(lon)), axis_t)


def _close(p: np.ndarray, n: np.ndarray, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangles of ``rows`` rings of ``cols`` vertices, the poles' rings (all on one point) kept."""
    i, j = np.meshgrid(np.arange(rows - 1), np.arange(cols), indexing="ij")
    a, b = i * cols + j, i * cols + (j + 1) % cols
    c, d = a + cols, b + cols
    t = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    area = np.linalg.norm(np.cross(p[t[:, 1]] - p[t[:, 0]], p[t[:, 2]] - p[t[:, 0]]), axis=1)
    return p, n / np.linalg.norm(n, axis=1, keepdims=True), t[area > 1e-12]


def chain_weights(axis_t: np.ndarray, joints: list[int], breaks: list[tuple[float, float]]) -> np.ndarray:
    """Weights along a tube: ``joints[k]`` from break ``k - 1`` to break ``k``, blended at each break.

    Args:
        axis_t: ``(vertices,)`` distances along the tube's axis.
        joints: K + 1 joint indices, in order along the axis.
        breaks: K ``(distance, half width)`` of the joints where one bone ends and the next starts.

    Returns:
        ``(vertices, 16)`` weights summing to 1 (a smoothstep over each break's width).
    """
    def step(t: float, h: float) -> np.ndarray:  # 0 before t - h, 1 after t + h
        x = np.clip((axis_t - t + h) / (2 * h), 0.0, 1.0)
        return x * x * (3 - 2 * x)

    s = [np.ones_like(axis_t)] + [step(t, h) for t, h in breaks] + [np.zeros_like(axis_t)]
    w = np.zeros((len(axis_t), sk.NUM_JOINTS))
    for k, j in enumerate(joints):
        w[:, j] += s[k] - s[k + 1]
    return w


def four_influences(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices, 16)`` weights as glTF's ``JOINTS_0`` ``(vertices, 4)`` uint8 and ``WEIGHTS_0`` ``(vertices, 4)``
    float32: the four largest, largest first, summing to 1 in float32 (unused slots: joint 0,
    weight 0)."""
    order = np.argsort(-w, axis=1, kind="stable")[:, :4]
    top = np.take_along_axis(w, order, axis=1)
    top = np.where(top > 1e-6, top, 0.0)
    top = (top / top.sum(1, keepdims=True)).astype(np.float32)
    top[:, 0] = np.float32(1.0) - top[:, 1:].sum(1, dtype=np.float32)
    return np.where(top > 0, order, 0).astype(np.uint8), top


def _pieces() -> list[tuple[str, tuple[np.ndarray, ...], np.ndarray]]:
    """Every piece of the body: ``(part, (positions, normals, triangles), (vertices, 16) weights)``."""
    P, J, R, H = rest_joints_m(), sk.JOINT_INDEX, BONE_RADIUS_M, BLEND_HALF_WIDTH_M
    out = []

    def chain(names: list[str], carriers: list[str], breaks: list[str], radii: list[float], part: str) -> None:
        """A tube through the joints ``names`` (straight at rest) whose bones ``carriers`` carry,
        one after the other, handing over at the joints ``breaks``."""
        d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P[[J[n] for n in names]], axis=0), axis=1))])
        *surface, t = tube(P[J[names[0]]], P[J[names[-1]]], list(zip(d.tolist(), radii)))
        at = [(float(d[names.index(b)]), H[b]) for b in breaks]
        out.append((part, tuple(surface), chain_weights(t, [J[c] for c in carriers], at)))

    chain(["pelvis", "chest", "neck"], ["pelvis", "chest", "neck"], ["chest", "neck"],
          [R["chest"], R["chest"], R["neck"]], "trunk")
    for s in "lr":
        sh, el, wr, hip, kn, an = (f"{n}_{s}" for n in ("shoulder", "elbow", "wrist", "hip", "knee", "ankle"))
        chain(["chest", sh], ["chest", sh], [sh], [R[sh]] * 2, sh)
        chain([sh, el, wr], ["chest", sh, el], [sh, el], [R[el], 0.5 * (R[el] + R[wr]), R[wr]], f"arm_{s}")
        chain(["pelvis", hip], ["pelvis", hip], [hip], [R[hip]] * 2, f"leg_{s}")
        chain([hip, kn, an], ["pelvis", hip, kn], [hip, kn], [R[kn], 0.5 * (R[kn] + R[an]), R[an]], f"leg_{s}")
    centre = P[J["neck"]] + (P[J["head"]] - P[J["neck"]]) * (1 - HEAD_RADIUS_M / np.linalg.norm(P[J["head"]] - P[J["neck"]]))
    *surface, t = tube(P[J["neck"]], centre, [(0.0, R["head"]), (float(np.linalg.norm(centre - P[J["neck"]])), R["head"])])
    out.append(("trunk", tuple(surface), chain_weights(t, [J["chest"], J["neck"]], [(0.0, 0.5 * H["neck"])])))
    out.append(("trunk", tuple(tube(centre, centre, [(0.0, HEAD_RADIUS_M)])[:3]), _rigid(J["neck"])))
    for j, name in enumerate(sk.JOINT_NAMES):  # the balls
        if name != "head":
            widest = max([R.get(name, R["chest"])] + [R[sk.JOINT_NAMES[c]] for c, p in enumerate(sk.PARENTS) if p == j])
            out.append((JOINT_PART[name], tuple(tube(P[j], P[j], [(0.0, BALL_SCALE * widest)])[:3]), _rigid(j)))
    return out


def _rigid(j: int) -> np.ndarray:
    w = np.zeros((1, sk.NUM_JOINTS))
    w[0, j] = 1.0
    return w


@functools.cache
def body_parts() -> tuple[PartMesh, ...]:
    """The body, one :class:`PartMesh` per part in :data:`~sketchfit.core.skeleton.PART_NAMES`
    order (built once: it is the same for every pose)."""
    merged: dict[str, list] = {p: [] for p in sk.PART_NAMES}
    for part, (p, n, t), w in _pieces():
        merged[part].append((p, n, t, np.broadcast_to(w, (len(p), sk.NUM_JOINTS))))
    out = []
    for part, pieces in merged.items():
        base = np.cumsum([0] + [len(q[0]) for q in pieces])[:-1]
        joints, weights = four_influences(np.concatenate([q[3] for q in pieces]))
        out.append(PartMesh(part, np.concatenate([q[0] for q in pieces]).astype(np.float32),
                            np.concatenate([q[1] for q in pieces]).astype(np.float32),
                            np.concatenate([q[2] + b for q, b in zip(pieces, base)]), joints, weights))
    return tuple(out)
