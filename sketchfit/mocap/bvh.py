"""BVH files: a reader for any hierarchy, any channel order, 3 or 6 channels per joint, any
units, and a writer of canonical poses.

Rotation channels compose in the order they are listed (``Zrotation Yrotation
Xrotation`` means ``R = Rz @ Ry @ Rx``), in degrees. Position channels on any joint
set that joint's local translation (replacing its offset on the named axes), as
exporters that key every joint's position expect. End Sites become joints named
``<parent>_end``. Lengths are converted to metres: by ``unit_m`` when given, else the
unit (m, cm, mm, inch, CMU's inch/0.45) that makes the rest skeleton person-sized.

Writing (:func:`bvh_text`, :func:`write_bvh`): the canonical skeleton
(:func:`sketchfit.core.skeleton.canonical_skeleton`) in centimetres, joints by their
canonical names, every joint with ``Xrotation Zrotation Yrotation`` channels (the
skeleton's intrinsic XZY Euler order, degrees) and the root with three position channels
first. The leaf joints (head, wrists, ankles) end in an End Site with a length
(:data:`END_SITES_M`), so that a 3D tool draws them a bone (Blender's importer warns "zero
length bone" for a zero End Site and gives it a 1 mm stub): the head's 10 cm on along the
neck, a hand 8 cm on along the forearm, a foot 12 cm forward (+z, the way the rest pose
faces) at a right angle to the shin, lying on the floor when the figure stands, where a foot
along the shin would point into the ground. This reader, and independent ones, read the file
back to the same joint positions (the End Sites as ``<parent>_end`` joints beside them);
``sketchfit inspect`` maps it with the built-in ``sketchfit`` joint map. Files are written
atomically.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..core import skeleton as sk
from ..core.rotations import rotvec_to_euler
from ..core.skeleton import Skeleton
from ..errors import MotionFormatError
from ..formats.atomic import write_atomic
from ._text import read_lines
from .motion import Motion, infer_unit_m, rest_positions

_CHANNELS = {
    f"{axis}{kind}": (kind, axis)
    for axis in "XYZ"
    for kind in ("position", "rotation")
}


@dataclass
class _Node:
    name: str
    parent: int
    line: int
    offset: tuple[float, float, float] | None = None
    channels: list[tuple[str, str]] = field(default_factory=list)  # (kind, axis)
    end_site: bool = False


def _floats(tokens: list[str], path: str, line: int, what: str) -> list[float]:
    out = []
    for tok in tokens:
        try:
            v = float(tok)
        except ValueError:
            raise MotionFormatError(f"{what}: {tok!r} is not a number", path, line) from None
        if not math.isfinite(v):
            raise MotionFormatError(f"{what}: {tok!r} is not a finite number", path, line)
        out.append(v)
    return out


def _parse_hierarchy(lines: list[str], path: str) -> tuple[list[_Node], int]:
    """Parse up to MOTION; returns the nodes and the index of the MOTION line."""
    nodes: list[_Node] = []
    stack: list[int] = []  # open nodes
    pending: int | None = None  # node declared, waiting for its "{"
    seen_hierarchy = False
    for i, raw in enumerate(lines):
        ln = i + 1
        text = raw.strip()
        if not text:
            continue
        # a brace may share the line with a keyword: split it off
        parts = text.replace("{", " { ").replace("}", " } ").split()
        head = parts[0]
        key = head.upper()
        if key == "HIERARCHY":
            seen_hierarchy = True
            continue
        if not seen_hierarchy:
            raise MotionFormatError("not a BVH file: it must start with HIERARCHY", path, ln)
        if key == "MOTION":
            if stack or pending is not None:
                raise MotionFormatError("MOTION before the hierarchy's braces are closed", path, ln)
            if not nodes:
                raise MotionFormatError("the hierarchy has no ROOT", path, ln)
            return nodes, i
        if key in ("ROOT", "JOINT"):
            if pending is not None:
                raise MotionFormatError(f"expected '{{' after {nodes[pending].name!r}", path, ln)
            if key == "ROOT" and (stack or nodes):
                raise MotionFormatError("only one ROOT per file is supported", path, ln)
            if key == "JOINT" and not stack:
                raise MotionFormatError("JOINT outside of the ROOT's braces", path, ln)
            words = [w for w in parts[1:] if w != "{"]
            if not words:
                raise MotionFormatError(f"{head} without a name", path, ln)
            name = " ".join(words)
            nodes.append(_Node(name, stack[-1] if stack else -1, ln))
            pending = len(nodes) - 1
            if "{" in parts:
                stack.append(pending)
                pending = None
            continue
        if key == "END":
            if not stack:
                raise MotionFormatError("End Site outside of a joint", path, ln)
            nodes.append(_Node(nodes[stack[-1]].name + "_end", stack[-1], ln, end_site=True))
            pending = len(nodes) - 1
            if "{" in parts:
                stack.append(pending)
                pending = None
            continue
        if head == "{":
            if pending is None:
                raise MotionFormatError("unexpected '{'", path, ln)
            stack.append(pending)
            pending = None
            continue
        if head == "}":
            if not stack:
                raise MotionFormatError("unbalanced '}'", path, ln)
            node = nodes[stack.pop()]
            if node.offset is None:
                raise MotionFormatError(f"{node.name!r} has no OFFSET", path, node.line)
            continue
        if not stack:
            raise MotionFormatError(f"unexpected {head!r} outside of a joint", path, ln)
        node = nodes[stack[-1]]
        if key == "OFFSET":
            vals = _floats(parts[1:], path, ln, "OFFSET")
            if len(vals) != 3:
                raise MotionFormatError(f"OFFSET needs 3 numbers, got {len(vals)}", path, ln)
            node.offset = (vals[0], vals[1], vals[2])
        elif key == "CHANNELS":
            if node.end_site:
                raise MotionFormatError("an End Site cannot have CHANNELS", path, ln)
            try:
                count = int(parts[1])
            except (IndexError, ValueError):
                raise MotionFormatError("CHANNELS needs a count", path, ln) from None
            names = parts[2:]
            if count != len(names):
                raise MotionFormatError(f"CHANNELS says {count} but lists {len(names)} channels", path, ln)
            chans = []
            for n in names:
                norm = n[:1].upper() + n[1:].lower()
                if norm not in _CHANNELS:
                    raise MotionFormatError(f"unknown channel {n!r}", path, ln)
                chans.append(_CHANNELS[norm])
            if len(set(chans)) != len(chans):
                raise MotionFormatError("a channel is listed twice", path, ln)
            node.channels = chans
        else:
            raise MotionFormatError(f"unexpected {head!r} in the hierarchy", path, ln)
    raise MotionFormatError("file ends before MOTION (truncated hierarchy?)", path, len(lines))


def _header_value(lines: list[str], i: int, label: str, path: str) -> str:
    if i >= len(lines):
        raise MotionFormatError(f"file ends before '{label}' (truncated?)", path, len(lines))
    text = lines[i].strip()
    if not text.lower().startswith(label.lower()):
        raise MotionFormatError(f"expected '{label}', got {text[:40]!r}", path, i + 1)
    return text[len(label):].strip()


def read_bvh(path: str | Path, *, unit_m: float | None = None, name: str | None = None) -> Motion:
    """Read a BVH file.

    Args:
        path: the .bvh file.
        unit_m: metres per file unit; default inferred from the skeleton's size.
        name: clip name; default the file stem.

    Raises:
        MotionFormatError: with the file and line, for anything malformed.
    """
    p = Path(path)
    lines = read_lines(p)
    spath = str(p)
    if not any(line.strip() for line in lines):
        raise MotionFormatError("the file is empty", p)
    nodes, mline = _parse_hierarchy(lines, spath)

    # skip blank lines between MOTION and the headers
    i = mline + 1
    while i < len(lines) and not lines[i].strip():
        i += 1
    frames_txt = _header_value(lines, i, "Frames:", spath)
    try:
        n_frames = int(frames_txt)
    except ValueError:
        raise MotionFormatError(f"Frames: {frames_txt!r} is not a whole number", spath, i + 1) from None
    if n_frames <= 0:
        raise MotionFormatError(f"the motion has no frames (Frames: {n_frames})", spath, i + 1)
    i += 1
    ft_txt = _header_value(lines, i, "Frame Time:", spath)
    ft = _floats([ft_txt], spath, i + 1, "Frame Time")[0] if ft_txt else float("nan")
    if not (ft > 0 and math.isfinite(1.0 / ft)):
        raise MotionFormatError(f"Frame Time must be a positive number of seconds, got {ft_txt!r}", spath, i + 1)
    i += 1
    available = sum(1 for line in lines[i:] if line.strip())
    if available < n_frames:  # check before allocating: a corrupt count must not exhaust memory
        raise MotionFormatError(
            f"truncated: Frames says {n_frames} but the file holds {available} frame lines", spath, len(lines))

    n_ch = sum(len(n.channels) for n in nodes)
    data = np.empty((n_frames, n_ch))
    f = 0
    while f < n_frames:
        if i >= len(lines):
            raise MotionFormatError(f"truncated: Frames says {n_frames} but the file holds {f}", spath, len(lines))
        row = lines[i].split()
        if row:
            if len(row) != n_ch:
                raise MotionFormatError(
                    f"frame {f + 1} has {len(row)} values, the hierarchy declares {n_ch} channels", spath, i + 1)
            try:
                vals = np.array(row, dtype=np.float64)
            except ValueError:
                _floats(row, spath, i + 1, f"frame {f + 1}")
                raise  # pragma: no cover - _floats raises first
            if not np.isfinite(vals).all():
                bad = row[int(np.argmin(np.isfinite(vals)))]
                raise MotionFormatError(f"frame {f + 1}: {bad!r} is not a finite number", spath, i + 1)
            data[f] = vals
            f += 1
        i += 1
    for k in range(i, len(lines)):
        if lines[k].strip():
            raise MotionFormatError(f"more frame lines than Frames says ({n_frames})", spath, k + 1)

    return _build_motion(nodes, data, 1.0 / ft, spath, unit_m, name or p.stem)


def _build_motion(nodes: list[_Node], data: np.ndarray, fps: float, path: str,
                  unit_m: float | None, name: str) -> Motion:
    t, j = data.shape[0], len(nodes)
    offsets = np.array([n.offset for n in nodes], dtype=np.float64)
    rots = np.broadcast_to(np.eye(3), (t, j, 3, 3)).copy()
    trans = np.broadcast_to(offsets, (t, j, 3)).copy()
    col = 0
    orders = {}
    for k, node in enumerate(nodes):
        rot_axes, rot_cols = "", []
        for kind, axis in node.channels:
            if kind == "position":
                trans[:, k, "XYZ".index(axis)] = data[:, col]
            else:
                rot_axes += axis
                rot_cols.append(col)
            col += 1
        if rot_axes:
            rots[:, k] = Rotation.from_euler(rot_axes, data[:, rot_cols], degrees=True).as_matrix()
            orders[node.name] = rot_axes
    skel_units = Skeleton(tuple(n.name for n in nodes), tuple(n.parent for n in nodes),
                          tuple(map(tuple, offsets)))
    if unit_m is None:
        rest = rest_positions(skel_units)
        height = float(np.ptp(rest, axis=0).max())
        if height <= 0:
            raise MotionFormatError("the skeleton has zero size: cannot infer its units", path)
        unit_m, unit_name = infer_unit_m(height)
    else:
        if not (math.isfinite(unit_m) and unit_m > 0):
            raise ValueError(f"unit_m must be positive, got {unit_m}")
        unit_name = "given"
    skel = Skeleton(skel_units.joint_names, skel_units.parents, tuple(map(tuple, offsets * unit_m)))
    channels = {n.name: tuple(f"{axis}{kind}" for kind, axis in n.channels) for n in nodes}
    end_sites = tuple(n.name for n in nodes if n.end_site)
    return Motion(name=name, fps=fps, skeleton=skel, local_rotations=rots,
                  local_translations_m=trans * unit_m, source_format="bvh", path=path,
                  unit_m=unit_m, unit_name=unit_name,
                  info={"rotation_orders": orders, "channels": channels, "end_sites": end_sites})


# ----------------------------------------------------------------------------- writing

_ORDER = sk.EULER_ORDER  # "XZY": R = Rx @ Rz @ Ry

#: the End Site written under each leaf joint, metres in its rest frame (the rest pose's bones
#: are straight up or down: the head's goes on up the neck, a hand on down the forearm; a foot
#: points forward, +z)
END_SITES_M: dict[str, tuple[float, float, float]] = {
    "head": (0.0, 0.10, 0.0), "wrist_l": (0.0, -0.08, 0.0), "wrist_r": (0.0, -0.08, 0.0),
    "ankle_l": (0.0, 0.0, 0.12), "ankle_r": (0.0, 0.0, 0.12),
}


def bvh_text(local_rotations_aa: np.ndarray, root_translation_m: np.ndarray | None = None, fps: float = 30.0,
             unit_m: float = 0.01) -> str:
    """The BVH text of canonical poses.

    Args:
        local_rotations_aa: ``(T, 16, 3)`` or ``(16, 3)`` axis-angle local rotations (row 0 the root).
        root_translation_m: ``(T, 3)`` pelvis positions (default: at the origin).
        fps: frame rate.
        unit_m: metres per file unit (default centimetres).
    """
    rot = np.asarray(local_rotations_aa, dtype=np.float64)
    if rot.ndim == 2:
        rot = rot[None]
    if rot.ndim != 3 or rot.shape[1:] != (sk.NUM_JOINTS, 3):
        raise ValueError(f"rotations must be (T, 16, 3), got {rot.shape}")
    t = rot.shape[0]
    trans = np.zeros((t, 3)) if root_translation_m is None else np.asarray(root_translation_m, np.float64).reshape(t, 3)
    if not (np.isfinite(rot).all() and np.isfinite(trans).all()):
        raise ValueError("poses hold NaN or infinite values")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    children: list[list[int]] = [[] for _ in sk.JOINT_NAMES]
    for j, p in enumerate(sk.PARENTS):
        if p >= 0:
            children[p].append(j)
    channels = " ".join(f"{a}rotation" for a in _ORDER)
    lines: list[str] = ["HIERARCHY"]

    order: list[int] = []  # joints in the order their channels appear (depth first, as emitted)

    def emit(j: int, depth: int) -> None:
        order.append(j)
        pad = "  " * depth
        off = np.asarray(sk.REST_OFFSETS_M[j]) / unit_m if j > 0 else np.zeros(3)
        lines.append(f"{pad}{'ROOT' if j == 0 else 'JOINT'} {sk.JOINT_NAMES[j]}")
        lines.append(f"{pad}{{")
        lines.append(f"{pad}  OFFSET {off[0]:.6f} {off[1]:.6f} {off[2]:.6f}")
        if j == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition {channels}")
        else:
            lines.append(f"{pad}  CHANNELS 3 {channels}")
        for c in children[j]:
            emit(c, depth + 1)
        if not children[j]:
            e = np.asarray(END_SITES_M[sk.JOINT_NAMES[j]]) / unit_m
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {e[0]:.6f} {e[1]:.6f} {e[2]:.6f}",
                          f"{pad}  }}"])
        lines.append(f"{pad}}}")

    emit(0, 0)
    euler = np.degrees(rotvec_to_euler(rot.reshape(-1, 3), _ORDER)).reshape(t, sk.NUM_JOINTS, 3)
    axis = ["XYZ".index(a) for a in _ORDER]
    lines += ["MOTION", f"Frames: {t}", f"Frame Time: {1.0 / fps:.8f}"]
    for f in range(t):
        vals = list(trans[f] / unit_m)
        for j in order:
            vals += [euler[f, j, a] for a in axis]
        lines.append(" ".join(f"{v:.6f}" for v in vals))
    return "\n".join(lines) + "\n"


def write_bvh(path: str | Path, local_rotations_aa: np.ndarray, root_translation_m: np.ndarray | None = None,
              fps: float = 30.0, unit_m: float = 0.01) -> Path:
    """Write canonical poses as a BVH file (see :func:`bvh_text`), atomically."""
    return write_atomic(path, bvh_text(local_rotations_aa, root_translation_m, fps, unit_m))
