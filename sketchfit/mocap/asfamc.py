"""ASF/AMC reader (Acclaim): CMU's VICON ASF 1.10 and other exporters.

Each bone's local rotation is ``C @ M @ C^-1``: ``C`` from the bone's ``axis`` line,
``M`` from the AMC values, both composed about fixed axes in the order listed
(``axis 0 0 20 XYZ`` and ``dof rx ry rz`` apply x first: ``Rz @ Ry @ Rx``). Bone
directions are in the global frame of the rest pose. The joint of a bone sits at its
start (the end of its parent bone); leaf bones get an end joint ``<bone>_end``.
Bones without dofs (exporters' dummy bones) and zero-length bones are kept as they
are. ``length`` and ``angle`` units are honoured; lengths become metres by ``unit_m``
when given, else by the unit (m, cm, inch/length, ...) that makes the skeleton
person-sized.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.skeleton import Skeleton
from ..errors import MotionFormatError
from ._text import read_lines
from .motion import Motion, infer_unit_m, rest_positions

_ROT_DOFS = ("rx", "ry", "rz")
_TRANS_DOFS = ("tx", "ty", "tz")


@dataclass
class AsfBone:
    name: str
    line: int
    direction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    length: float = 0.0
    axis: tuple[float, float, float] = (0.0, 0.0, 0.0)
    axis_order: str = "XYZ"
    dof: tuple[str, ...] = ()


@dataclass
class AsfSkeleton:
    """The parsed ASF: bones by name, hierarchy, root, units."""

    path: str
    name: str = ""
    length_unit: float = 1.0
    angle_deg: bool = True
    root_order: tuple[str, ...] = ("tx", "ty", "tz", "rx", "ry", "rz")
    root_axis_order: str = "XYZ"
    root_orientation: tuple[float, float, float] = (0.0, 0.0, 0.0)
    bones: dict[str, AsfBone] = field(default_factory=dict)
    children: dict[str, list[str]] = field(default_factory=dict)


def _num(tok: str, path: str, line: int, what: str) -> float:
    try:
        v = float(tok)
    except ValueError:
        raise MotionFormatError(f"{what}: {tok!r} is not a number", path, line) from None
    if math.isnan(v):
        raise MotionFormatError(f"{what}: NaN", path, line)
    return v


def _vec3(toks: list[str], path: str, line: int, what: str) -> tuple[float, float, float]:
    if len(toks) < 3:
        raise MotionFormatError(f"{what} needs 3 numbers", path, line)
    x, y, z = (_num(t, path, line, what) for t in toks[:3])
    if not all(map(math.isfinite, (x, y, z))):
        raise MotionFormatError(f"{what} must be finite", path, line)
    return (x, y, z)


def _order(tok: str, path: str, line: int) -> str:
    o = tok.upper()
    if len(o) != 3 or sorted(o) != ["X", "Y", "Z"]:
        raise MotionFormatError(f"rotation order must be a permutation of XYZ, got {tok!r}", path, line)
    return o


def read_asf(path: str | Path) -> AsfSkeleton:
    """Parse an ASF skeleton file."""
    p = Path(path)
    lines = read_lines(p, "ASF file")
    sp = str(p)
    asf = AsfSkeleton(path=sp)
    section = None
    bone: AsfBone | None = None
    in_limits = False
    saw_hierarchy = False
    for i, raw in enumerate(lines):
        ln = i + 1
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        toks = text.split()
        key = toks[0].lower()
        if key.startswith(":"):
            section = key
            in_limits = False
            if key == ":name" and len(toks) > 1:
                asf.name = " ".join(toks[1:])
            elif key == ":hierarchy":
                saw_hierarchy = True
            elif key in (":units", ":root", ":bonedata", ":documentation", ":version"):
                pass
            else:
                pass  # unknown sections are skipped (exporters add their own)
            continue
        if section == ":units":
            if key == "length":
                asf.length_unit = _num(toks[1] if len(toks) > 1 else "", sp, ln, "length unit")
                if not (math.isfinite(asf.length_unit) and asf.length_unit > 0):
                    raise MotionFormatError("length unit must be a positive finite number", sp, ln)
            elif key == "angle":
                unit = toks[1].lower() if len(toks) > 1 else ""
                if unit not in ("deg", "rad"):
                    raise MotionFormatError(f"angle unit must be deg or rad, got {unit!r}", sp, ln)
                asf.angle_deg = unit == "deg"
        elif section == ":root":
            if key == "order":
                order = tuple(t.lower() for t in toks[1:])
                bad = [t for t in order if t not in _ROT_DOFS + _TRANS_DOFS]
                if bad or len(set(order)) != len(order):
                    raise MotionFormatError(f"bad root order {' '.join(toks[1:])!r}", sp, ln)
                asf.root_order = order
            elif key == "axis":
                asf.root_axis_order = _order(toks[1] if len(toks) > 1 else "", sp, ln)
            elif key == "orientation":
                asf.root_orientation = _vec3(toks[1:], sp, ln, "root orientation")
        elif section == ":bonedata":
            if key == "begin":
                bone = AsfBone(name="", line=ln)
                in_limits = False
            elif key == "end":
                if bone is None or not bone.name:
                    raise MotionFormatError("bone without a name", sp, ln)
                if bone.name in asf.bones or bone.name == "root":
                    raise MotionFormatError(f"bone {bone.name!r} defined twice", sp, ln)
                asf.bones[bone.name] = bone
                bone = None
            elif bone is None:
                raise MotionFormatError(f"{toks[0]!r} outside of a begin/end block", sp, ln)
            elif key == "name":
                bone.name = toks[1] if len(toks) > 1 else ""
                in_limits = False
            elif key == "direction":
                bone.direction = _vec3(toks[1:], sp, ln, "direction")
            elif key == "length":
                bone.length = _num(toks[1] if len(toks) > 1 else "", sp, ln, "length")
                if not (math.isfinite(bone.length) and bone.length >= 0):
                    raise MotionFormatError("bone length must be a non-negative number", sp, ln)
            elif key == "axis":
                bone.axis = _vec3(toks[1:], sp, ln, "axis")
                bone.axis_order = _order(toks[4], sp, ln) if len(toks) > 4 else "XYZ"
            elif key == "dof":
                dof = tuple(t.lower() for t in toks[1:])
                bad = [t for t in dof if t not in _ROT_DOFS + _TRANS_DOFS + ("l",)]
                if bad:
                    raise MotionFormatError(f"unknown dof {bad[0]!r} in bone {bone.name!r}", sp, ln)
                unsupported = [t for t in dof if t not in _ROT_DOFS]
                if unsupported:
                    raise MotionFormatError(
                        f"dof {unsupported[0]!r} on bone {bone.name!r} is not supported (only rx ry rz)", sp, ln)
                bone.dof = dof
            elif key == "limits" or in_limits:
                in_limits = True  # limits are informative only
            # id, bodymass, cofmass and others are ignored
        elif section == ":hierarchy":
            if key in ("begin", "end"):
                continue
            parent, kids = toks[0], toks[1:]
            if parent != "root" and parent not in asf.bones:
                raise MotionFormatError(f"hierarchy names unknown bone {parent!r}", sp, ln)
            for k in kids:
                if k not in asf.bones:
                    raise MotionFormatError(f"hierarchy names unknown bone {k!r}", sp, ln)
            asf.children.setdefault(parent, []).extend(kids)
    if not asf.bones:
        raise MotionFormatError("no bones in :bonedata (not an ASF file, or truncated?)", sp)
    if not saw_hierarchy or "root" not in asf.children:
        raise MotionFormatError("no :hierarchy with a root line (truncated?)", sp)
    return asf


def _rot(order: str, angles_by_axis: np.ndarray) -> np.ndarray:
    """Rotations about fixed axes applied in ``order`` (x of 'XYZ' first); angles radians ``(T, 3)`` by axis."""
    idx = ["XYZ".index(a) for a in order]
    return Rotation.from_euler(order.lower(), angles_by_axis[..., idx]).as_matrix()


def read_amc(amc_path: str | Path, asf: AsfSkeleton | str | Path, *, fps: float = 120.0,
             unit_m: float | None = None, name: str | None = None) -> Motion:
    """Read an AMC motion on an ASF skeleton.

    Args:
        amc_path: the .amc file.
        asf: the parsed skeleton or the path of its .asf.
        fps: AMC files do not store their rate; CMU's are 120 fps.
        unit_m: metres per ASF length unit; default inferred.
        name: clip name; default the AMC stem.
    """
    if not isinstance(asf, AsfSkeleton):
        asf = read_asf(asf)
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number, got {fps}")
    if unit_m is not None and not (math.isfinite(unit_m) and unit_m > 0):
        raise ValueError(f"unit_m must be a positive number, got {unit_m}")
    p = Path(amc_path)
    lines = read_lines(p, "AMC file")
    sp = str(p)

    # the node tree: root, the bones parents-first (breadth-first), an end joint per leaf bone
    parent_of: dict[str, str] = {}
    for b, kids in asf.children.items():
        for c in kids:
            if c in parent_of or c == "root":
                raise MotionFormatError(f"bone {c!r} appears twice in the hierarchy", asf.path)
            parent_of[c] = b
    queue = ["root"]
    order = []
    while queue:
        b = queue.pop(0)
        order.append(b)
        queue.extend(asf.children.get(b, []))
    reached = set(order)
    missing = [b for b in asf.bones if b not in reached]
    if missing:
        raise MotionFormatError(f"bone {missing[0]!r} is not in the :hierarchy", asf.path)
    leaves = [b for b in order if b != "root" and not asf.children.get(b)]
    names = order + [b + "_end" for b in leaves]
    index = {n: i for i, n in enumerate(names)}
    parents = [-1] + [index[parent_of[b]] for b in order[1:]] + [index[b] for b in leaves]

    def bone_vec(b: str) -> np.ndarray:
        if b == "root":
            return np.zeros(3)
        bone = asf.bones[b]
        d = np.asarray(bone.direction)
        n = np.linalg.norm(d)
        return d / n * bone.length if n > 0 else np.zeros(3)

    offsets = np.zeros((len(names), 3))
    for i, b in enumerate(order[1:], start=1):
        offsets[i] = bone_vec(parent_of[b])
    for k, b in enumerate(leaves):
        offsets[len(order) + k] = bone_vec(b)

    # frames
    ang_scale = math.pi / 180.0 if asf.angle_deg else 1.0
    frames: list[dict[str, list[float]]] = []
    cur: dict[str, list[float]] | None = None
    expect = {b: len(asf.bones[b].dof) for b in asf.bones}
    expect["root"] = len(asf.root_order)
    for i, raw in enumerate(lines):
        ln = i + 1
        text = raw.split("#", 1)[0].strip()
        if not text:
            continue
        if text.startswith(":"):
            key = text.lower()
            if key.startswith(":degrees"):
                ang_scale = math.pi / 180.0
            elif key.startswith(":radians"):
                ang_scale = 1.0
            continue
        toks = text.split()
        if len(toks) == 1 and toks[0].isdigit():
            cur = {}
            frames.append(cur)
            continue
        if cur is None:
            raise MotionFormatError(f"{toks[0]!r} before the first frame number", sp, ln)
        bname = toks[0]
        if bname not in expect:
            raise MotionFormatError(f"bone {bname!r} is not in the ASF skeleton {Path(asf.path).name}", sp, ln)
        vals = toks[1:]
        if len(vals) != expect[bname]:
            raise MotionFormatError(
                f"bone {bname!r} has {len(vals)} values, its dofs need {expect[bname]}", sp, ln)
        nums = []
        for v in vals:
            x = _num(v, sp, ln, f"bone {bname!r}")
            if not math.isfinite(x):
                raise MotionFormatError(f"bone {bname!r}: {v!r} is not a finite number", sp, ln)
            nums.append(x)
        cur[bname] = nums
    if not frames:
        raise MotionFormatError("the motion has no frames", sp)
    if not frames[-1]:
        raise MotionFormatError("the last frame is empty (truncated file?)", sp)

    t, j = len(frames), len(names)
    rots = np.broadcast_to(np.eye(3), (t, j, 3, 3)).copy()
    trans = np.broadcast_to(offsets, (t, j, 3)).copy()
    deg = math.pi / 180.0 if asf.angle_deg else 1.0
    for b in order:
        if b == "root":
            dof, axis, axis_order = asf.root_order, np.asarray(asf.root_orientation), asf.root_axis_order
        else:
            bone = asf.bones[b]
            dof, axis, axis_order = bone.dof, np.asarray(bone.axis), bone.axis_order
        if not dof:
            continue  # dummy bone: C I C^-1 = I
        vals = np.array([f.get(b, [0.0] * len(dof)) for f in frames], dtype=np.float64)  # (T, n)
        rot_dofs = [d for d in dof if d in _ROT_DOFS]
        if rot_dofs:
            angles = np.zeros((t, 3))
            seq = ""
            for d in rot_dofs:
                angles[:, "xyz".index(d[1])] = vals[:, dof.index(d)] * ang_scale
                seq += d[1].upper()
            idx = ["XYZ".index(a) for a in seq]
            m = Rotation.from_euler(seq.lower(), angles[:, idx]).as_matrix()
            c = _rot(axis_order, axis[None] * deg)[0]
            rots[:, index[b]] = c @ m @ c.T
        for d in dof:
            if d in _TRANS_DOFS:  # root only (bones reject translation dofs)
                trans[:, index[b], "xyz".index(d[1])] = vals[:, dof.index(d)]

    skel_units = Skeleton(tuple(names), tuple(parents), tuple(map(tuple, offsets)))
    if unit_m is None:
        height = float(np.ptp(rest_positions(skel_units), axis=0).max())
        if height <= 0:
            raise MotionFormatError("the skeleton has zero size: cannot infer its units", asf.path)
        unit_m, unit_name = infer_unit_m(height, {f"inch/{asf.length_unit:g}": 0.0254 / asf.length_unit})
    else:
        unit_name = "given"
    skel = Skeleton(skel_units.joint_names, skel_units.parents, tuple(map(tuple, offsets * unit_m)))
    return Motion(name=name or p.stem, fps=fps, skeleton=skel, local_rotations=rots,
                  local_translations_m=trans * unit_m, source_format="asf/amc", path=sp,
                  unit_m=unit_m, unit_name=unit_name,
                  info={"asf": asf.path, "asf_name": asf.name, "length_unit": asf.length_unit})
