"""DeepMimic humanoid clips as shipped in ``pybullet_data``.

A frame is ``[duration, root xyz, root quat, chest quat, neck quat, right_hip quat,
right_knee angle, right_ankle quat, right_shoulder quat, right_elbow angle,
left_hip quat, left_knee angle, left_ankle quat, left_shoulder quat, left_elbow angle]``
(44 numbers), quaternions ``w, x, y, z`` (pybullet's own DeepMimic code reorders them
to ``x, y, z, w``), knees and elbows revolute about their joint's z axis. Offsets come
from ``humanoid/humanoid.urdf`` at the ``globalScaling=0.25`` DeepMimic loads it with;
the frame is pybullet's: y up, the humanoid faces +x, its right is +z.
"""

from __future__ import annotations

import json
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..core.skeleton import DEEPMIMIC_SCALE, Skeleton
from ..errors import MotionFormatError
from .motion import Motion

#: (node, parent node, URDF joint that places it); head_top is the neck link's sphere top
NODES: tuple[tuple[str, str | None, str | None], ...] = (
    ("root", None, None),
    ("chest", "root", "chest"),
    ("neck", "chest", "neck"),
    ("head_top", "neck", None),
    ("right_hip", "root", "right_hip"),
    ("right_knee", "right_hip", "right_knee"),
    ("right_ankle", "right_knee", "right_ankle"),
    ("right_shoulder", "chest", "right_shoulder"),
    ("right_elbow", "right_shoulder", "right_elbow"),
    ("right_wrist", "right_elbow", "right_wrist"),
    ("left_hip", "root", "left_hip"),
    ("left_knee", "left_hip", "left_knee"),
    ("left_ankle", "left_knee", "left_ankle"),
    ("left_shoulder", "chest", "left_shoulder"),
    ("left_elbow", "left_shoulder", "left_elbow"),
    ("left_wrist", "left_elbow", "left_wrist"),
)
#: frame layout after duration and root position: (node, kind, width)
FRAME_LAYOUT: tuple[tuple[str, str, int], ...] = (
    ("root", "quat", 4), ("chest", "quat", 4), ("neck", "quat", 4),
    ("right_hip", "quat", 4), ("right_knee", "hinge", 1), ("right_ankle", "quat", 4),
    ("right_shoulder", "quat", 4), ("right_elbow", "hinge", 1),
    ("left_hip", "quat", 4), ("left_knee", "hinge", 1), ("left_ankle", "quat", 4),
    ("left_shoulder", "quat", 4), ("left_elbow", "hinge", 1),
)
FRAME_SIZE = 1 + 3 + sum(w for _, _, w in FRAME_LAYOUT)  # 44
CLIP_NAMES: tuple[str, ...] = (
    "walk", "run", "jump", "kick", "spinkick", "punch", "dance_a", "dance_b", "cartwheel",
    "backflip", "spin", "roll", "crawl", "getup_faceup", "getup_facedown",
)


def pybullet_data_dir() -> Path:
    """Folder of the ``pybullet_data`` package (no pybullet import needed)."""
    try:
        import pybullet_data
    except ImportError as e:  # pragma: no cover - pybullet is a dependency
        raise MotionFormatError("the pybullet package (which ships the default clips) is not installed") from e
    return Path(pybullet_data.getDataPath())


def default_clip_paths() -> list[Path]:
    """The 15 DeepMimic humanoid clips shipped in ``pybullet_data``, in CLIP_NAMES order."""
    d = pybullet_data_dir() / "data" / "motions"
    return [d / f"humanoid3d_{n}.txt" for n in CLIP_NAMES]


def urdf_skeleton(urdf: str | Path | None = None, scale: float = DEEPMIMIC_SCALE) -> Skeleton:
    """The DeepMimic humanoid's tree from its URDF, offsets in metres (pybullet frame)."""
    path = Path(urdf) if urdf is not None else pybullet_data_dir() / "humanoid" / "humanoid.urdf"
    try:
        raw = path.read_bytes()
        # the shipped file has stray bytes after </robot>: parse up to the closing tag
        end = raw.rfind(b"</robot>")
        root = ET.fromstring(raw[: end + len(b"</robot>")] if end >= 0 else raw)
    except (OSError, ET.ParseError) as e:
        raise MotionFormatError(f"cannot read the humanoid URDF: {e}", path) from None
    joints = {}
    for jn in root.iter("joint"):
        org = jn.find("origin")
        xyz = [float(v) for v in org.get("xyz").split()] if org is not None else [0.0, 0.0, 0.0]
        joints[jn.get("name")] = xyz
    neck_link = next(ln for ln in root.iter("link") if ln.get("name") == "neck")
    col = neck_link.find("collision")
    sphere_y = float(col.find("origin").get("xyz").split()[1])
    radius = float(col.find("geometry/sphere").get("radius"))
    names = tuple(n for n, _, _ in NODES)
    parents = tuple(-1 if par is None else names.index(par) for _, par, _ in NODES)
    offsets = []
    for node, _, joint in NODES:
        if node == "root":
            offsets.append((0.0, 0.0, 0.0))
        elif node == "head_top":
            offsets.append((0.0, (sphere_y + radius) * scale, 0.0))
        else:
            offsets.append(tuple(v * scale for v in joints[joint]))
    return Skeleton(names, parents, tuple(offsets))


def read_deepmimic(path: str | Path, *, name: str | None = None) -> Motion:
    """Read a DeepMimic humanoid clip (``humanoid3d_*.txt``)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8-sig"))
    except FileNotFoundError:
        raise MotionFormatError("no such file", p) from None
    except IsADirectoryError:
        raise MotionFormatError("is a folder, not a motion file", p) from None
    except json.JSONDecodeError as e:
        raise MotionFormatError(f"not valid JSON: {e.msg}", p, e.lineno) from None
    except (OSError, UnicodeDecodeError) as e:
        raise MotionFormatError(f"cannot read: {e}", p) from None
    frames = doc.get("Frames") if isinstance(doc, dict) else None
    if not isinstance(frames, list):
        raise MotionFormatError("not a DeepMimic clip: no 'Frames' list", p)
    if not frames:
        raise MotionFormatError("the motion has no frames", p)
    for k, fr in enumerate(frames):
        if not isinstance(fr, list) or len(fr) != FRAME_SIZE:
            got = len(fr) if isinstance(fr, list) else type(fr).__name__
            raise MotionFormatError(f"frame {k} has {got} values, a DeepMimic humanoid frame has {FRAME_SIZE}", p)
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in fr):
            raise MotionFormatError(f"frame {k} holds a value that is not a number", p)
    data = np.asarray(frames, dtype=np.float64)
    if not np.isfinite(data).all():
        k = int(np.argmin(np.isfinite(data).all(axis=1)))
        raise MotionFormatError(f"frame {k} holds NaN or infinite values", p)

    skel = urdf_skeleton()
    names = skel.joint_names
    t, j = data.shape[0], skel.num_joints
    rots = np.broadcast_to(np.eye(3), (t, j, 3, 3)).copy()
    trans = np.broadcast_to(np.asarray(skel.offsets_m), (t, j, 3)).copy()
    trans[:, 0] = data[:, 1:4]
    col = 4
    for node, kind, width in FRAME_LAYOUT:
        vals = data[:, col:col + width]
        col += width
        k = names.index(node)
        if kind == "quat":
            norm = np.linalg.norm(vals, axis=1)
            if (norm < 1e-6).any():
                bad = int(np.argmax(norm < 1e-6))
                raise MotionFormatError(f"frame {bad}: {node} quaternion has zero length", p)
            rots[:, k] = Rotation.from_quat(vals / norm[:, None], scalar_first=True).as_matrix()
        else:
            rots[:, k] = Rotation.from_rotvec(vals[:, :1] * np.array([0.0, 0.0, 1.0])).as_matrix()
    durations = data[:, 0]
    positive = durations[durations > 0]
    if positive.size == 0:
        raise MotionFormatError("every frame has a non-positive duration", p)
    fps = 1.0 / float(np.median(positive))
    clip = name or (p.stem[len("humanoid3d_"):] if p.stem.startswith("humanoid3d_") else p.stem)
    loop = doc.get("Loop", "none")
    return Motion(name=clip, fps=fps, skeleton=skel, local_rotations=rots, local_translations_m=trans,
                  source_format="deepmimic", path=str(p), unit_m=1.0, unit_name="m",
                  info={"loop": loop, "raw_frames": data})


def is_deepmimic_file(path: str | Path) -> bool:
    """Cheap sniff: a JSON object with a 'Frames' key near the start."""
    try:
        with open(path, encoding="utf-8-sig", errors="replace") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    return head.lstrip().startswith("{") and '"Frames"' in head
