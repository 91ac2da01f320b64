"""The fitted pose on a user's rig: every mapped bone points where the fit's does (within 1°),
read back from the written file by readers that are not ours (bvhio; pygltflib with the node
transforms composed in the test), on the rigs of ``../shared/data`` and on rigs made here
(an A-pose with rolled bones, Mixamo names, Z-up centimetres, twist bones, fingers, toes)."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
from gltf_check import node_world_matrices, skinned_primitives, validate_or_skip
from rigs import BANDAI, MIXAMO, UNREAL, Z_UP, humanoid, read_back_points, write_bvh_rig, write_gltf_rig
from scipy.spatial.transform import Rotation

from sketchfit.core import skeleton as sk
from sketchfit.errors import JointMapError, RigError
from sketchfit.mocap.deepmimic import default_clip_paths
from sketchfit.mocap.load import load_motion
from sketchfit.mocap.retarget import retarget
from sketchfit.rig import bone_errors_deg, load_rig, map_rig, pose_rig, write_posed
from sketchfit.rig.bvh_rig import write_rig_bvh
from sketchfit.rig.transfer import canonical_world

TOL_DEG = 1.0
SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "data"


@pytest.fixture(scope="module")
def poses() -> list[np.ndarray]:
    """Real poses, far from any rest pose: frames of the default clips (flips, cartwheels, kicks, dances)."""
    out = []
    rng = np.random.default_rng(3)
    for path in default_clip_paths()[::2]:
        cm = retarget(load_motion(path))
        out += [cm.local_rotations_aa[f] for f in rng.choice(cm.num_frames, 3, replace=False)]
    return out


def _shared(rel: str) -> Path:
    p = SHARED / rel
    if not p.is_file():
        pytest.skip(f"shared mocap data not found at {p} (it lives outside the repo)")
    return p


def _make(kind: str, tmp: Path) -> Path:
    """A rig file of the given kind (see the parametrisation below)."""
    if kind == "cmu_bvh":
        return _shared("cmu_bvh/131_01.bvh")
    if kind in ("cmu_asf_as_bvh", "endorphin_as_bvh"):
        src = _shared("cmu_asf_amc/lambada.amc" if kind.startswith("cmu") else "asf_amc_endorphin/walking.amc")
        rig = load_rig(src)
        return write_rig_bvh(tmp / f"{kind}.bvh", rig, rig.rest_rotations)
    if kind == "a_pose_rolled_gltf":
        return write_gltf_rig(tmp / "a_pose.glb", *humanoid(UNREAL, arms_down_deg=45.0), roll_deg=170.0)
    if kind == "mixamo_bvh":
        return write_bvh_rig(tmp / "mixamo.bvh", *humanoid(MIXAMO, height_m=1.65, shoulder_width=1.3), unit_m=0.01)
    if kind == "z_up_cm_bvh":
        return write_bvh_rig(tmp / "z_up.bvh", *humanoid(BANDAI, arms_down_deg=20.0), frame=Z_UP, unit_m=0.01,
                             order="XYZ")
    if kind == "z_up_cm_gltf":
        # an FBX-style export: the armature node turns Z-up to glTF's Y-up and scales centimetres to metres
        return write_gltf_rig(tmp / "z_up.glb", *humanoid(MIXAMO, height_m=1.9), roll_deg=60.0,
                              armature_rotation=Z_UP.T, armature_scale=0.01, animation=True)
    raise AssertionError(kind)


RIGS = ["cmu_bvh", "cmu_asf_as_bvh", "endorphin_as_bvh", "a_pose_rolled_gltf", "mixamo_bvh", "z_up_cm_bvh",
        "z_up_cm_gltf"]


@pytest.mark.parametrize("kind", RIGS)
def test_every_mapped_bone_follows_the_fit_on_every_rig(kind: str, poses, tmp_path: Path) -> None:
    rig = load_rig(_make(kind, tmp_path))
    mapping = map_rig(rig)
    worst = 0.0
    for k, aa in enumerate(poses):
        pose = pose_rig(mapping, aa)
        out = write_posed(tmp_path / f"posed_{k}{'.glb' if rig.source_format == 'gltf' else '.bvh'}", pose)
        target, _ = canonical_world(aa)
        err = bone_errors_deg(read_back_points(out, mapping), target)
        worst = max(worst, float(err.max()))
        bones = [f"{sk.JOINT_NAMES[p]}-{sk.JOINT_NAMES[c]}" for p, c in sk.bones()]
        assert err.max() < TOL_DEG, (kind, k, dict(zip(bones, err.round(3))))
    assert worst < TOL_DEG


@pytest.mark.parametrize("kind,how", [("a_pose_rolled_gltf", "names"), ("mixamo_bvh", "built-in map"),
                                      ("z_up_cm_bvh", "names"), ("z_up_cm_gltf", "built-in map")])
def test_the_report_says_what_was_mapped_and_what_not(kind: str, how: str, tmp_path: Path) -> None:
    mapping = map_rig(load_rig(_make(kind, tmp_path)))
    report = mapping.report()
    assert mapping.how == how
    names = mapping.rig.joint_names
    for c, ix in zip(sk.JOINT_NAMES, mapping.joints):
        assert any(line.split()[0] == c and all(names[i] in line for i in ix) for line in report.splitlines()[1:])
    if kind == "a_pose_rolled_gltf":
        assert mapping.joints[sk.JOINT_INDEX["elbow_l"]] == (names.index("lowerarm_l"),)  # not the twist bone
        roles = dict(zip(names, mapping.roles))
        assert roles["clavicle_l"] == roles["spine_01"] == "between"
        assert roles["upperarm_twist_01_l"] == roles["index_01_l"] == roles["ball_r"] == "below"
        assert roles["root"] == "above"
        assert "share its bend" in report and "keep their rest rotation" in report and "clavicle_l" in report


def test_a_three_link_spine_shares_the_chests_bend(tmp_path: Path) -> None:
    """Three spine links, the chest found on the middle one (halfway from the hips to the neck):
    a bend at the chest is carried by the chest's link and the link above it as one curve (the
    shares of :func:`arc_shares`, the same way round), not by one link, while every chord stays
    within 1°. The link below stays straight: the hips-to-chest chord is rigid with the pelvis
    in the fit, so bending it would move that bone."""
    from sketchfit.rig.transfer import arc_shares

    rig = load_rig(write_bvh_rig(tmp_path / "spine.bvh", *humanoid(UNREAL)))
    names = rig.joint_names
    mapping = map_rig(rig)
    assert mapping.joints[sk.JOINT_INDEX["chest"]] == (names.index("spine_02"),)
    links = [names.index(n) for n in ("spine_01", "spine_02", "spine_03")]
    expected = np.concatenate([[0.0], np.diff(np.concatenate([[0.0], arc_shares(1)]))])  # 0, 0.8, 0.4
    for bend_deg, axis in ((30.0, [1.0, 0.0, 0.0]), (45.0, [0.0, 0.0, 1.0]), (40.0, [0.0, 1.0, 0.0])):
        aa = np.zeros((16, 3))
        aa[sk.JOINT_INDEX["chest"]] = np.radians(bend_deg) * np.asarray(axis)  # forward, sideways, a twist
        pose = pose_rig(mapping, aa)
        bends = [Rotation.from_matrix(rig.rest_rotations[j].T @ pose.local_rotations[j]).as_rotvec() for j in links]
        angles = np.degrees([np.linalg.norm(b) for b in bends])
        np.testing.assert_allclose(angles, expected * bend_deg, atol=0.25 * bend_deg)
        assert angles[1] < 0.95 * bend_deg and angles[2] > 0.3 * bend_deg  # shared, not one link's kink
        assert bends[1] @ bends[2] > 0  # one curve, no S
        assert pose.errors_deg.max() < TOL_DEG and pose.spread == 1.0


def test_joints_below_keep_their_rest_rotation_and_the_root_its_place(tmp_path: Path, poses) -> None:
    rig = load_rig(_make("a_pose_rolled_gltf", tmp_path))
    mapping = map_rig(rig)
    pose = pose_rig(mapping, poses[4])
    for j, role in enumerate(mapping.roles):
        if role in ("below", "above"):
            np.testing.assert_allclose(pose.local_rotations[j], rig.rest_rotations[j], atol=1e-9)
    rest_pos, _ = rig.world()
    posed_pos, _ = pose.world()
    root = rig.joint_names.index("root")
    np.testing.assert_allclose(posed_pos[root], rest_pos[root], atol=1e-12)


def test_the_pose_does_not_depend_on_the_rigs_bone_rolls_or_rest_arms(tmp_path: Path, poses) -> None:
    """Rolls change the joints' frames, not where the posed joints go; a T-pose and an A-pose
    version of one rig end in the same pose."""
    rigs = [load_rig(write_gltf_rig(tmp_path / f"r{k}.glb", *humanoid(UNREAL, arms_down_deg=a), roll_deg=r, seed=k))
            for k, (a, r) in enumerate([(0.0, 0.0), (0.0, 170.0), (45.0, 90.0)])]
    for aa in poses[:6]:
        positions = [pose_rig(map_rig(r), aa).world()[0] for r in rigs]
        arms = [rigs[0].joint_names.index(n) for n in ("lowerarm_l", "hand_l", "lowerarm_r", "hand_r")]
        np.testing.assert_allclose(positions[1], positions[0], atol=1e-6)
        np.testing.assert_allclose(positions[2][arms], positions[0][arms], atol=2e-3)


@pytest.mark.parametrize("kind,frame", [("z_up_cm_bvh", Z_UP), ("z_up_cm_gltf", np.eye(3)), ("mixamo_bvh", np.eye(3))])
def test_the_rig_stands_in_its_own_world(kind: str, frame: np.ndarray, tmp_path: Path, poses) -> None:
    """A Z-up file's pose is Z-up: in the file's world every mapped bone points along the fit's
    direction turned into that world (not only relative to the pelvis)."""
    mapping = map_rig(load_rig(_make(kind, tmp_path)))
    for aa in poses[:5]:
        pose = pose_rig(mapping, aa)
        pts = mapping.points(pose.world()[0])
        target, _ = canonical_world(aa)
        for p, c in sk.bones():
            a, b = pts[c] - pts[p], frame @ (target[c] - target[p])
            cos = a @ b / np.linalg.norm(a) / np.linalg.norm(b)
            assert math.degrees(math.acos(min(1.0, cos))) < TOL_DEG


def test_the_gltf_copy_changes_only_joint_rotations(tmp_path: Path, poses) -> None:
    import pygltflib

    src = _make("z_up_cm_gltf", tmp_path)
    before = hashlib.sha256(src.read_bytes()).hexdigest()
    rig = load_rig(src)
    pose = pose_rig(map_rig(rig), poses[2])
    out = write_posed(tmp_path / "posed.glb", pose)
    assert hashlib.sha256(src.read_bytes()).hexdigest() == before  # the user's file untouched
    a, b = pygltflib.GLTF2().load(str(src)), pygltflib.GLTF2().load(str(out))
    ja, jb = json.loads(a.to_json()), json.loads(b.to_json())
    for key in ("meshes", "materials", "skins", "scenes"):
        assert ja[key] == jb[key], key
    assert a.binary_blob() == b.binary_blob()
    assert a.animations and not b.animations  # the clip on the joints would fight the pose
    for key in ("accessors", "bufferViews"):  # the clip's two of each stay, unused
        assert ja[key] == jb[key], key
    changed = [i for i, (m, n) in enumerate(zip(ja["nodes"], jb["nodes"])) if m != n]
    assert set(changed) <= set(rig.gltf_nodes) and changed
    for i in changed:
        dm, dn = ja["nodes"][i], jb["nodes"][i]
        assert {k for k in dm.keys() | dn.keys() if dm.get(k) != dn.get(k)} == {"rotation"}
    # the mesh follows: every box stays rigid on its joint (linear blend skinning, written in the test)
    world = node_world_matrices(b)
    prim = skinned_primitives(b, "body")[0]
    mats = {j: world[b.nodes[j].name] for j in set(prim["joints"][:, 0])}
    ibm = {j: np.linalg.inv(node_world_matrices(a)[a.nodes[j].name]) for j in mats}
    for v in range(0, len(prim["rest"]), 97):
        j = prim["joints"][v, 0]
        expect = (mats[j] @ ibm[j] @ np.append(prim["rest"][v], 1.0))[:3]
        np.testing.assert_allclose(prim["posed"][v], expect, atol=1e-4)
    report = validate_or_skip(out)
    if report is not None:
        assert report["issues"]["numErrors"] == 0, report["issues"]["messages"][:5]


def test_the_bvh_copy_keeps_the_rigs_hierarchy(tmp_path: Path, poses) -> None:
    src = _shared("cmu_bvh/131_01.bvh")
    rig = load_rig(src)
    out = write_posed(tmp_path / "posed.bvh", pose_rig(map_rig(rig), poses[0]))
    src_lines = src.read_text().splitlines()
    out_lines = out.read_text().splitlines()
    cut = [next(i for i, line in enumerate(t) if line.strip() == "MOTION") for t in (src_lines, out_lines)]
    hier = [[line.split() for line in t[:k]] for t, k in zip((src_lines, out_lines), cut)]
    assert len(hier[0]) == len(hier[1])
    for x, y in zip(*hier):  # names, nesting, channel orders the same; offsets the same numbers
        if x and x[0] == "OFFSET":
            np.testing.assert_allclose(np.array(x[1:], float), np.array(y[1:], float), rtol=1e-9, atol=1e-12)
        else:
            assert x == y
    assert out_lines[cut[1] + 1] == "Frames: 1"
    with pytest.raises(ValueError, match="rig's own file"):
        write_posed(src, pose_rig(map_rig(rig), poses[0]))


def test_rigs_that_cannot_be_posed_say_why(tmp_path: Path) -> None:
    with pytest.raises(RigError, match="no such rig file"):
        load_rig(tmp_path / "missing.bvh")
    broken = tmp_path / "broken.glb"
    broken.write_bytes(b"glTF not really")
    with pytest.raises(RigError, match="not a readable glTF"):
        load_rig(broken)
    names, parents, pos = humanoid(UNREAL)
    plain = write_gltf_rig(tmp_path / "plain.glb", names, parents, pos)
    import pygltflib

    g = pygltflib.GLTF2().load(str(plain))
    g.skins = []
    g.nodes[-1].skin = None
    g.save(str(tmp_path / "noskin.glb"))
    with pytest.raises(RigError, match="no skin"):
        load_rig(tmp_path / "noskin.glb")
    g = pygltflib.GLTF2().load(str(plain))
    g.nodes[3].scale = [1.0, 2.0, 1.0]
    g.save(str(tmp_path / "stretched.glb"))
    with pytest.raises(RigError, match="not uniform"):
        load_rig(tmp_path / "stretched.glb")
    anon = write_bvh_rig(tmp_path / "anon.bvh", [f"j{i}" for i in range(len(names))], parents, pos)
    with pytest.raises(JointMapError, match="wrist_l.*YAML joint map"):
        map_rig(load_rig(anon))


@pytest.mark.parametrize("name,side,words", [
    ("LeftArm", "l", ["arm"]), ("mixamorig:RightForeArm", "r", ["fore", "arm"]), ("upperarm_l", "l", ["upperarm"]),
    ("Hand.R", "r", ["hand"]), ("lhand", "l", ["hand"]), ("RThumb", "r", ["thumb"]),
    ("UpperLeg_L", "l", ["upper", "leg"]), ("L_Foot", "l", ["foot"]), ("spine_02", None, ["spine"]),
    ("Hips", None, ["hips"]), ("rfemur", "r", ["femur"]),
])
def test_left_and_right_naming_schemes(name: str, side: str | None, words: list[str]) -> None:
    from sketchfit.rig.mapping import side_of

    assert side_of(name) == (side, words)
