"""Look at a GLB's skinned mannequin without a 3D tool: read it with pygltflib, pose its skinned
mesh as the glTF spec says (``tests/gltf_check.py``) and draw it with a small z-buffered,
flat-shaded orthographic rasteriser, from the front and from the side, side by side.

    python scripts/render_glb.py POSE.glb OUT.png [--size 480]
    python scripts/render_glb.py --bent OUT.png      # a bent pose: elbows, knees, hips, shoulders, spine
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def bent_pose():
    """``(16, 3)`` axis-angle rotations of a pose that bends every blended joint (degrees in the code)."""
    import torch

    from sketchfit.core import skeleton as sk
    from sketchfit.core.pose import local_rotvecs

    x = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.float64)  # Euler XZY angles indexed by axis (x, y, z)
    deg = {"pelvis": (0, 35, 0), "chest": (25, 0, 12), "neck": (-15, 0, 0), "shoulder_l": (-30, 0, 75),
           "elbow_l": (-100, 0, 0), "shoulder_r": (-70, 0, -20), "elbow_r": (-60, 0, 0),
           "hip_l": (-80, 0, 10), "knee_l": (95, 0, 0), "hip_r": (20, 0, -10), "knee_r": (45, 0, 0)}
    for name, v in deg.items():
        x[sk.JOINT_INDEX[name]] = torch.tensor(v, dtype=torch.float64) * (np.pi / 180)
    return local_rotvecs(x)


def _draw(tris: np.ndarray, colours: np.ndarray, size: int, lo: np.ndarray, scale: float) -> np.ndarray:
    """Rasterise ``(triangles, 3, 3)`` triangles (x right, y up, z to the viewer) with ``(triangles, 3)`` colours."""
    img = np.full((size, size, 3), 255.0)
    depth = np.full((size, size), -np.inf)
    n = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    shade = 0.35 + 0.65 * np.clip(n @ np.array([0.3, 0.5, 0.81]), 0.0, 1.0)
    px = (tris[..., :2] - lo) * scale
    px[..., 1] = size - 1 - px[..., 1]
    for t in np.flatnonzero(n[:, 2] > 0):  # faces towards the viewer
        (x0, y0), (x1, y1), (x2, y2) = px[t]
        xa, xb = int(max(min(x0, x1, x2), 0)), int(min(max(x0, x1, x2), size - 1)) + 1
        ya, yb = int(max(min(y0, y1, y2), 0)), int(min(max(y0, y1, y2), size - 1)) + 1
        if xa >= xb or ya >= yb:
            continue
        gx, gy = np.meshgrid(np.arange(xa, xb) + 0.5, np.arange(ya, yb) + 0.5)
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if abs(area) < 1e-12:
            continue
        w1 = ((gx - x0) * (y2 - y0) - (x2 - x0) * (gy - y0)) / area
        w2 = ((x1 - x0) * (gy - y0) - (gx - x0) * (y1 - y0)) / area
        w0 = 1 - w1 - w2
        inside = (w0 >= 0) & (w1 >= 0) & (w2 >= 0)
        z = w0 * tris[t, 0, 2] + w1 * tris[t, 1, 2] + w2 * tris[t, 2, 2]
        win = inside & (z > depth[ya:yb, xa:xb])
        depth[ya:yb, xa:xb][win] = z[win]
        img[ya:yb, xa:xb][win] = colours[t] * shade[t]
    return img


def render(glb: Path, out: Path, size: int = 480) -> None:
    import pygltflib
    from gltf_check import skinned_primitives
    from PIL import Image

    g = pygltflib.GLTF2().load(str(glb))
    tris, colours = [], []
    for prim, gp in zip(skinned_primitives(g), g.meshes[g.nodes[16].mesh].primitives):
        c = np.asarray(g.materials[gp.material].pbrMetallicRoughness.baseColorFactor[:3]) ** (1 / 2.2) * 255
        tris.append(prim["posed"][prim["triangles"]])
        colours.append(np.broadcast_to(c, (len(prim["triangles"]), 3)))
    t, c = np.concatenate(tris), np.concatenate(colours)
    side = t[..., [2, 1, 0]] * np.array([-1.0, 1.0, 1.0])  # seen from +x (the character's left when facing +z)
    views = []
    for v in (t, side):
        pts = v.reshape(-1, 3)
        lo, hi = pts[:, :2].min(0), pts[:, :2].max(0)
        scale = 0.9 * size / float((hi - lo).max())
        lo = lo - (size / scale - (hi - lo)) / 2
        views.append(_draw(v, c, size, lo, scale))
    Image.fromarray(np.concatenate(views, axis=1).astype(np.uint8)).save(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="GLB and PNG, or the PNG alone with --bent")
    ap.add_argument("--bent", action="store_true", help="write and draw a bent pose")
    ap.add_argument("--size", type=int, default=480)
    a = ap.parse_args()
    if a.bent:
        from sketchfit.render.mannequin import write_glb

        glb = write_glb(Path(tempfile.mkdtemp()) / "bent.glb", bent_pose())
        render(glb, Path(a.paths[-1]), a.size)
    else:
        render(Path(a.paths[0]), Path(a.paths[1]), a.size)


if __name__ == "__main__":
    main()
