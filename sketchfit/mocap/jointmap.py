"""Joint-name maps from a source skeleton to the canonical one.

A map is a YAML file::

    name: my_rig
    up: y                      # the source's up axis: y (default) or z
    joints:                    # every canonical joint must be mapped
      pelvis: {mean: [LeftUpLeg, RightUpLeg]}   # the midpoint of several source joints
      chest: Spine1                              # one source joint
      head: [HeadTop_End, Head_end]              # alternatives: the first the skeleton has
      ...

A namespace prefix before ``:`` in source names is ignored when matching
(``mixamorig:Hips`` matches ``Hips``). Built-in maps live in ``sketchfit/jointmaps``;
:func:`builtin_map_for` picks the first that fits a skeleton.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import yaml

from ..core.skeleton import JOINT_NAMES, Skeleton
from ..errors import JointMapError

_KEYS = {"name", "description", "up", "joints"}


@dataclass(frozen=True)
class JointMap:
    """Where each canonical joint sits on a source skeleton.

    Attributes:
        name: map name.
        joints: per canonical joint (in canonical order), the alternatives; each
            alternative is a tuple of source names whose positions are averaged.
        up: the source's up axis, ``"y"`` or ``"z"``.
        source: the file the map came from.
    """

    name: str
    joints: tuple[tuple[tuple[str, ...], ...], ...]
    up: str = "y"
    description: str = ""
    source: str = ""

    def _match(self, skeleton: Skeleton) -> tuple[list[tuple[int, ...]], list[str]]:
        lookup: dict[str, int] = {}
        for i, n in enumerate(skeleton.joint_names):
            lookup.setdefault(n, i)
            lookup.setdefault(_bare(n), i)
        found, missing = [], []
        for cname, alternatives in zip(JOINT_NAMES, self.joints):
            for alt in alternatives:
                idx = [lookup.get(n, lookup.get(_bare(n))) for n in alt]
                if all(i is not None for i in idx):
                    found.append(tuple(idx))
                    break
            else:
                missing.append(f"{cname} ({' or '.join('+'.join(a) for a in alternatives)})")
        return found, missing

    def missing_joints(self, skeleton: Skeleton) -> list[str]:
        """Canonical joints this map cannot place on a skeleton (with the names it looked for)."""
        return self._match(skeleton)[1]

    def resolve(self, skeleton: Skeleton) -> tuple[tuple[int, ...], ...]:
        """Source joint indices averaged for each canonical joint.

        Raises:
            JointMapError: listing every canonical joint the skeleton lacks.
        """
        found, missing = self._match(skeleton)
        if missing:
            raise JointMapError(
                f"joint map {self.name!r} does not fit this skeleton: no source joint for "
                f"{len(missing)} canonical joint(s): {', '.join(missing)}")
        return tuple(found)


def _bare(name: str) -> str:
    return name.rsplit(":", 1)[-1]


def _alternatives(value: object, where: str) -> tuple[tuple[str, ...], ...]:
    def one(v: object) -> tuple[str, ...]:
        if isinstance(v, str) and v.strip():
            return (v.strip(),)
        if isinstance(v, dict):
            if set(v) != {"mean"} or not isinstance(v["mean"], list) or not v["mean"] \
                    or not all(isinstance(s, str) and s for s in v["mean"]):
                raise JointMapError(f"{where}: a dict value must be {{mean: [name, ...]}}, got {v!r}")
            return tuple(v["mean"])
        raise JointMapError(f"{where}: expected a joint name, a list of alternatives or {{mean: [...]}}, got {v!r}")

    if isinstance(value, list):
        if not value:
            raise JointMapError(f"{where}: empty list of alternatives")
        return tuple(one(v) for v in value)
    return (one(value),)


def parse_joint_map(doc: object, source: str = "<map>") -> JointMap:
    """Build a :class:`JointMap` from a parsed YAML document (strict: unknown keys are errors)."""
    if not isinstance(doc, dict):
        raise JointMapError(f"{source}: a joint map must be a mapping with a 'joints' key")
    unknown = set(doc) - _KEYS
    if unknown:
        raise JointMapError(f"{source}: unknown key(s) {sorted(unknown)}; allowed: {sorted(_KEYS)}")
    joints = doc.get("joints")
    if not isinstance(joints, dict):
        raise JointMapError(f"{source}: 'joints' must map canonical joint names to source joints")
    bad = [k for k in joints if k not in JOINT_NAMES]
    if bad:
        raise JointMapError(f"{source}: unknown canonical joint(s) {bad}; canonical joints are {list(JOINT_NAMES)}")
    missing = [k for k in JOINT_NAMES if k not in joints]
    if missing:
        raise JointMapError(f"{source}: the map does not say where these canonical joints are: {missing}")
    up = doc.get("up", "y")
    if up not in ("y", "z"):
        raise JointMapError(f"{source}: 'up' must be y or z, got {up!r}")
    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise JointMapError(f"{source}: 'name' must be a string")
    return JointMap(
        name=name,
        joints=tuple(_alternatives(joints[k], f"{source}: joints.{k}") for k in JOINT_NAMES),
        up=up,
        description=str(doc.get("description", "")),
        source=source,
    )


def load_joint_map(path: str | Path) -> JointMap:
    """Read a joint map YAML file."""
    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise JointMapError(f"{p}: no such joint map file") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        line = f":{mark.line + 1}" if mark is not None else ""
        raise JointMapError(f"{p}{line}: not valid YAML") from None
    except OSError as e:
        raise JointMapError(f"{p}: cannot read: {e.strerror}") from None
    return parse_joint_map(doc, str(p))


def builtin_maps() -> list[JointMap]:
    """The maps shipped with sketchfit, in the order they are tried."""
    order = ("deepmimic", "cmu_bvh", "cmu_asf", "endorphin", "mixamo", "sketchfit")
    pkg = resources.files("sketchfit.mocap") / "jointmaps"
    out = []
    for name in order:
        f = pkg / f"{name}.yaml"
        out.append(parse_joint_map(yaml.safe_load(f.read_text(encoding="utf-8")), f"builtin:{name}"))
    return out


def builtin_map_for(skeleton: Skeleton) -> JointMap:
    """The first built-in map that fits a skeleton.

    Raises:
        JointMapError: none fits; the message names the closest map and what it lacks.
    """
    maps = builtin_maps()
    missing = [(m, m.missing_joints(skeleton)) for m in maps]
    for m, miss in missing:
        if not miss:
            return m
    best, miss = min(missing, key=lambda x: len(x[1]))
    raise JointMapError(
        "no built-in joint map fits this skeleton; write a YAML map (see sketchfit/mocap/jointmap.py) and give it "
        "with --map (inspect, synth-sketches) or as the source's `map:` (a build-db config). "
        f"Closest is {best.name!r}, which lacks: {', '.join(miss)}")
