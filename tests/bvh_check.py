"""Reading BVH files back for tests with an independent reader (``bvhio``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest


def bvhio_positions(path: Path, frames: np.ndarray) -> tuple[dict[str, np.ndarray], float]:
    """World positions per joint name ``(len(frames), 3)`` from bvhio, and its rest-pose height.

    End sites are included as ``<parent>_end``: bvhio keeps them only as an offset on the
    leaf joint, in the BVH joint frame; its hierarchy joints are re-oriented along their
    bone (``BvhJoint.getRotation()``), so the offset is turned back into that frame first.
    """
    bvhio = pytest.importorskip("bvhio")
    glm = pytest.importorskip("glm")
    bvh = bvhio.readAsBvh(str(path))
    end_local = {j.Name: glm.inverse(j.getRotation()) * glm.vec3(j.EndSite)
                 for j, _, _ in bvh.Root.layout() if not j.Children}
    root = bvhio.convertBvhToHierarchy(bvh.Root).loadRestPose(recursive=True)
    joints = [j for j, _, _ in root.layout()]
    rest_y = [j.PositionWorld.y for j in joints]
    height = max(rest_y) - min(rest_y)

    out: dict[str, list] = {}
    for f in frames:
        root.loadPose(int(f), recursive=True)
        for j in joints:
            out.setdefault(j.Name, []).append(np.array(j.PositionWorld, dtype=np.float64))
            if j.Name in end_local:
                out.setdefault(j.Name + "_end", []).append(
                    np.array(j.pointToWorld(end_local[j.Name]), dtype=np.float64))
    return {k: np.stack(v) for k, v in out.items()}, height
