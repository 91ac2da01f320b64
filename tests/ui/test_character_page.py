"""A character on the app's page, without a browser (:meth:`sketchfit.ui.pages.Page.choose_character`)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from rigs import MIXAMO, humanoid, read_back_points, write_gltf_rig
from test_state import _cand, _fit

from sketchfit.errors import RigError
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.rig import bone_errors_deg, load_rig, map_rig
from sketchfit.rig.transfer import canonical_world

TOL_DEG = 1.0


def test_a_gltf_character_on_a_page_is_posed_and_shown_as_itself(tmp_path: Path) -> None:
    """The app's page (no browser): a GLB character's download is the posed copy, and so is the 3D view."""
    import pygltflib

    from sketchfit.ui.pages import Page
    from sketchfit.ui.state import FitDone, Strokes

    cm = retarget(load_motion(default_clip_paths()[2]))
    pose = cm.local_rotations_aa[cm.num_frames // 2]

    (tmp_path / "up").mkdir()
    glb = write_gltf_rig(tmp_path / "up" / "hero.glb", *humanoid(MIXAMO), roll_deg=45.0)
    page = Page()
    strokes = (np.array([[300.0, 100.0], [300.0, 300.0]]),)
    page.state = apply_all(page.state, [Strokes(strokes, ((_cand(0, 0.9),),), ("trunk",))])
    fit = _fit(0.8)
    fit = dataclasses.replace(fit, pose=dataclasses.replace(fit.pose, joint_rotations=pose), start_score=0.7)
    page.state = apply_all(page.state, [FitDone.started(page.state, fit)])
    report = page.choose_character(str(glb))
    assert "built-in map 'mixamo'" in report
    files = page.state.files
    assert files["view"] == files["character"] and files["character"].endswith("hero.posed.glb")
    assert Path(page.state.character).parent != glb.parent  # the page keeps its own copy
    mapping = map_rig(load_rig(glb))
    target, _ = canonical_world(pose)
    assert bone_errors_deg(read_back_points(Path(files["character"]), mapping), target).max() < TOL_DEG
    assert pygltflib.GLTF2().load(files["character"]).meshes  # the character's own mesh
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"nope")
    with pytest.raises(RigError):
        page.choose_character(str(bad))
    assert page.state.character is not None and Path(page.state.character).is_file()  # the old one kept
    from sketchfit.ui.pages import release

    kept = Path(page.state.character).parent
    release(page)
    assert not kept.exists()


def apply_all(state, events):
    from sketchfit.ui.state import apply

    for ev in events:
        state = apply(state, ev)
    return state
