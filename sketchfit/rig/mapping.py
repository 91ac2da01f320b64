"""Where the 16 canonical joints sit on a user's rig, and what becomes of the rest.

The same joint maps that read mocap (:mod:`sketchfit.mocap.jointmap`: the built-in CMU,
endorphin, Mixamo-style and DeepMimic maps, or a YAML map) place the canonical joints on
the rig; when none fits, names and the tree are read (:func:`guess_joint_map`): a hand is
a sided joint named hand or wrist, its forearm and upper arm its nearest ancestors that are
not twist or roll bones, a leg the same from the foot, the neck the lowest neck above the
head, the pelvis the mid-point of the thighs, and the chest the spine joint halfway up from
the hips to the neck (where the canonical chest sits). :meth:`RigMapping.report` says what
was mapped and what was not.

Every rig joint that no canonical joint names is one of:

* ``between``: on the chain between two mapped joints (extra spine links, clavicles, a hip
  bone, the head below a head-top end): it turns with the segment it hangs from, takes a
  share of the bend of the mapped joint before it (:func:`sketchfit.rig.transfer.arc_shares`)
  and corrects the chain's direction;
* ``below``: under a mapped joint and not leading to another (fingers, toes, twist bones,
  the head's end): it keeps its rest rotation relative to its parent;
* ``above``: above the pelvis (an armature root at the floor): it keeps its rest pose.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..core import skeleton as sk
from ..errors import JointMapError, RigError
from ..mocap.jointmap import JointMap, builtin_maps, parse_joint_map
from .model import Rig

_LEFT = {"left", "l", "lt", "lft"}
_RIGHT = {"right", "r", "rt", "rgt"}
_HAND = {"hand", "wrist"}
_FOOT = {"foot", "ankle"}
_SKIP = {"twist", "roll", "tw", "share", "helper", "aux", "corrective"}
_FINGER = {"thumb", "index", "middle", "ring", "pinky", "little", "finger", "fingers", "toe", "toes", "ball", "end",
           "carpal", "metacarpal", "nub"}
_PARENT_OF_PART = {c: sk.JOINT_NAMES[p] for c, p in zip(sk.JOINT_NAMES, sk.PARENTS) if p >= 0}


def name_tokens(name: str) -> list[str]:
    """Lower-case words of a joint name: namespace dropped, split at case changes, digits and punctuation."""
    bare = name.rsplit(":", 1)[-1]
    spaced = re.sub(r"([a-z])([A-Z])", r"\1 \2", bare)
    spaced = re.sub(r"([A-Z]+)([A-Z][a-z])", r"\1 \2", spaced)
    return [t.lower() for t in re.split(r"[^A-Za-z]+", spaced) if t]


def side_of(name: str) -> tuple[str | None, list[str]]:
    """``("l" | "r" | None, the other words)`` of a joint name (``LeftArm``, ``upperarm_l``, ``lhand``, ``Hand.R``)."""
    words = name_tokens(name)
    side = None
    rest = []
    for w in words:
        if side is None and w in _LEFT:
            side = "l"
        elif side is None and w in _RIGHT:
            side = "r"
        else:
            rest.append(w)
    if side is None and rest and len(rest[0]) > 2 and rest[0][0] in "lr" and rest[0][1:] in (
            _HAND | _FOOT | {"hip", "femur", "tibia", "humerus", "radius", "shoulder", "collar", "clavicle", "arm",
                             "leg", "elbow", "knee", "thigh", "upleg", "forearm", "fingers", "thumb", "toe"}):
        side, rest = rest[0][0], [rest[0][1:]] + rest[1:]
    return side, rest


@dataclass(frozen=True, eq=False)
class RigMapping:
    """The canonical joints placed on a rig.

    Attributes:
        rig: the rig.
        joints: per canonical joint, the rig joints whose positions are averaged.
        map_name: the joint map used.
        how: how it was chosen (``"built-in map"``, ``"YAML map"``, ``"names"``).
        anchors: per canonical joint, the rig joint that carries its rotation (the lowest
            common ancestor of ``joints``).
        roles: per rig joint, ``"mapped"``, ``"between"``, ``"below"`` or ``"above"``.
    """

    rig: Rig
    joints: tuple[tuple[int, ...], ...]
    map_name: str
    how: str
    anchors: tuple[int, ...]
    roles: tuple[str, ...]

    def points(self, positions: np.ndarray) -> np.ndarray:
        """``(16, 3)`` canonical joint positions on the rig, from its ``(J, 3)`` joint positions."""
        return np.stack([positions[list(ix)].mean(axis=0) for ix in self.joints])

    def summary(self) -> str:
        """One line: the rig, the map, how many joints are mapped and what the others do."""
        names = self.rig.joint_names
        count = {r: [names[j] for j, x in enumerate(self.roles) if x == r and not self.rig.is_end_site(j)]
                 for r in ("between", "below", "above")}
        mapped = len({j for ix in self.joints for j in ix})
        parts = [f"{mapped} joints carry the 16 of the pose"]
        if count["between"]:
            parts.append(f"{len(count['between'])} share their chain's bend ({', '.join(count['between'][:4])}"
                         f"{', ...' if len(count['between']) > 4 else ''})")
        if count["below"]:
            parts.append(f"{len(count['below'])} keep their rest rotation")
        if count["above"]:
            parts.append(f"{len(count['above'])} above the pelvis stay put")
        return (f"{self.rig.name} ({self.rig.num_joints} joints, {self.how} {self.map_name!r}): "
                + "; ".join(parts))

    def report(self) -> str:
        """What was mapped onto which rig joints and what the unmapped joints do, as text lines."""
        names = self.rig.joint_names
        lines = [f"rig {self.rig.name!r} ({self.rig.num_joints} joints): {self.how} {self.map_name!r}"]
        for c, ix in zip(sk.JOINT_NAMES, self.joints):
            src = names[ix[0]] if len(ix) == 1 else "mean(" + ", ".join(names[i] for i in ix) + ")"
            lines.append(f"  {c:<11} <- {src}")
        groups = {"between": "between mapped joints, turn with their chain and share its bend",
                  "below": "keep their rest rotation",
                  "above": "keep their rest pose (above the pelvis)"}
        for role, what in groups.items():
            js = [names[j] for j, r in enumerate(self.roles) if r == role and not self.rig.is_end_site(j)]
            if js:
                shown = ", ".join(js[:12]) + (f", and {len(js) - 12} more" if len(js) > 12 else "")
                lines.append(f"  unmapped, {what}: {shown}")
        return "\n".join(lines)


def _ancestors(parents: tuple[int, ...], j: int) -> list[int]:
    out = []
    while j >= 0:
        out.append(j)
        j = parents[j]
    return out


def lowest_common_ancestor(parents: tuple[int, ...], joints: tuple[int, ...]) -> int:
    common = set(_ancestors(parents, joints[0]))
    for j in joints[1:]:
        common &= set(_ancestors(parents, j))
    return max(common)  # parents precede children, so the deepest has the largest index


def path_between(parents: tuple[int, ...], top: int, bottom: int) -> list[int]:
    """Joints strictly between ``top`` and its descendant ``bottom``, top-down (raises if not a descendant)."""
    up = _ancestors(parents, bottom)
    if top not in up:
        raise ValueError(f"joint {bottom} is not below joint {top}")
    return up[1:up.index(top)][::-1]


def _roles(rig: Rig, anchors: tuple[int, ...], joints: tuple[tuple[int, ...], ...]) -> tuple[str, ...]:
    parents = rig.parents
    roles = ["below"] * rig.num_joints
    for j in _ancestors(parents, anchors[0])[1:]:
        roles[j] = "above"
    for p, c in sk.bones():
        for t in joints[c]:
            for j in path_between(parents, anchors[p], t) if t != anchors[p] else []:
                roles[j] = "between"
    for ix in joints:
        for j in ix:
            roles[j] = "mapped"
    for a in anchors:
        roles[a] = "mapped"
    return tuple(roles)


def mapping_from(rig: Rig, joint_map: JointMap, how: str) -> RigMapping:
    """Resolve a joint map on a rig and check that its bones run down the rig's tree.

    Raises:
        JointMapError: the map lacks joints or places a canonical child above its parent.
    """
    joints = joint_map.resolve(rig.skeleton)
    parents = rig.parents
    anchors = tuple(lowest_common_ancestor(parents, ix) for ix in joints)
    names = rig.joint_names
    rest, _ = rig.world()
    for p, c in sk.bones():
        if anchors[p] not in _ancestors(parents, anchors[c]) or anchors[c] == anchors[p]:
            raise JointMapError(
                f"joint map {joint_map.name!r}: {sk.JOINT_NAMES[c]} ({names[anchors[c]]}) is not below "
                f"{sk.JOINT_NAMES[p]} ({names[anchors[p]]}) in the rig's hierarchy")
        a, b = (rest[list(joints[i])].mean(axis=0) for i in (p, c))
        if np.linalg.norm(b - a) < 1e-6:
            raise JointMapError(f"joint map {joint_map.name!r}: {sk.JOINT_NAMES[p]} and {sk.JOINT_NAMES[c]} "
                                f"sit at the same point of the rig's rest pose")
    return RigMapping(rig, joints, joint_map.name, how, anchors, _roles(rig, anchors, joints))


def _not_helper(rig: Rig, j: int) -> int:
    """``j``'s nearest ancestor that is not a twist/roll helper."""
    p = rig.parents[j]
    while p >= 0 and set(side_of(rig.joint_names[p])[1]) & _SKIP:
        p = rig.parents[p]
    if p < 0:
        raise RigError(f"{rig.joint_names[j]!r} has no parent bone to map")
    return p


def _topmost(rig: Rig, candidates: list[int]) -> int | None:
    return min(candidates, key=lambda j: (len(_ancestors(rig.parents, j)), j)) if candidates else None


def guess_joint_map(rig: Rig) -> JointMap:
    """A joint map read from the rig's joint names and tree (see the module docstring).

    Raises:
        JointMapError: a hand, foot or head cannot be found; the message lists what was found.
    """
    names = rig.joint_names
    words = [side_of(n) for n in names]
    found: dict[str, str | list[str] | dict] = {}
    missing = []
    ends: dict[str, int] = {}
    for side in ("l", "r"):
        for part, keys in (("wrist", _HAND), ("ankle", _FOOT)):
            cands = [j for j, (s, w) in enumerate(words) if s == side and set(w) & keys
                     and not set(w) & (_FINGER | _SKIP) and not rig.is_end_site(j)]
            j = _topmost(rig, cands)
            if j is None:
                missing.append(f"{part}_{side} (a {'left' if side == 'l' else 'right'} joint named "
                               f"{' or '.join(sorted(keys))})")
                continue
            ends[f"{part}_{side}"] = j
    heads = [j for j, (_, w) in enumerate(words) if "head" in w and not rig.is_end_site(j)
             and not set(w) & {"end", "top", "nub"}]
    head = _topmost(rig, heads)
    if head is None:
        missing.append("head (a joint named head)")
    if missing:
        raise JointMapError("the rig's joint names do not say where these are: " + "; ".join(missing)
                            + ". Write a YAML joint map (see sketchfit/mocap/jointmap.py) and give it with --rig-map")
    for side in ("l", "r"):
        wrist, ankle = ends[f"wrist_{side}"], ends[f"ankle_{side}"]
        elbow = _not_helper(rig, wrist)
        knee = _not_helper(rig, ankle)
        found.update({f"wrist_{side}": names[wrist], f"elbow_{side}": names[elbow],
                      f"shoulder_{side}": names[_not_helper(rig, elbow)], f"ankle_{side}": names[ankle],
                      f"knee_{side}": names[knee], f"hip_{side}": names[_not_helper(rig, knee)]})
    kids = rig.children()
    tops = [k for k in kids[head] if rig.is_end_site(k) or set(words[k][1]) & {"end", "top", "nub"}]
    found["head"] = names[tops[0]] if tops else names[head]
    up_head = _ancestors(rig.parents, head)[1:]
    necks = [j for j in up_head if "neck" in words[j][1]]
    neck = necks[-1] if necks else up_head[0]
    found["neck"] = names[neck]
    hip_l, hip_r = (names.index(found[f"hip_{s}"]) for s in ("l", "r"))
    found["pelvis"] = {"mean": [names[hip_l], names[hip_r]]}
    rest, _ = rig.world()
    base = lowest_common_ancestor(rig.parents, (hip_l, hip_r))
    spine = path_between(rig.parents, base, neck) if base in _ancestors(rig.parents, neck) else []
    if not spine:
        raise JointMapError(f"the rig has no spine joint between the hips ({names[base]}) and the neck "
                            f"({names[neck]}) to carry the chest; write a YAML joint map and give it with --rig-map")
    mid = 0.5 * (rest[[hip_l, hip_r]].mean(axis=0) + rest[neck])
    chest = min(spine, key=lambda j: float(np.linalg.norm(rest[j] - mid)))
    found["chest"] = names[chest]
    return parse_joint_map({"name": "names", "joints": found}, "names")


def map_rig(rig: Rig, joint_map: JointMap | None = None) -> RigMapping:
    """Place the canonical joints on a rig: the given map, else the first built-in that fits, else the names.

    Raises:
        JointMapError: the given map does not fit, or no map fits and the names say too little.
    """
    if joint_map is not None:
        return mapping_from(rig, joint_map, "YAML map")
    for m in builtin_maps():
        if not m.missing_joints(rig.skeleton):
            try:
                return mapping_from(rig, m, "built-in map")
            except JointMapError:
                continue
    return mapping_from(rig, guess_joint_map(rig), "names")
