"""The GLB export: one skinned mannequin (triangles with normals, coloured per part) on the
skeleton as glTF nodes carrying the pose, a clip from the rest pose to the pose and one per
alternative. Read back with ``pygltflib``, skinned here as the glTF spec says
(:func:`gltf_check.skinned_primitives`), and checked by the Khronos glTF validator
(:mod:`gltf_check`; skipped with the reason when either is missing)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from gltf_check import (accessor_array, node_world_positions, reimported_joints, skin_matrices, skinned_primitives,
                        validate)

from sketchfit.core import skeleton as sk
from sketchfit.core.kinematics import forward_kinematics_euler, forward_kinematics_matrices
from sketchfit.core.pose import clamp_pose, local_rotvecs
from sketchfit.render.mannequin import alternative_clips, alternative_names, changed_parts, glb_bytes, joint_positions, write_glb
from sketchfit.render.palette import PART_HEX

ROOT = Path(__file__).resolve().parents[2]


def random_pose(seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    return clamp_pose(torch.randn(sk.NUM_JOINTS, 3, generator=g, dtype=torch.float64) * 0.6)


def test_the_skeleton_nodes_carry_the_pose(tmp_path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    for seed in range(3):
        pose = random_pose(seed)
        path = write_glb(tmp_path / f"p{seed}.glb", local_rotvecs(pose))
        joints = forward_kinematics_euler(pose[None])[0].numpy()
        assert np.abs(reimported_joints(path) - joints).max() < 1e-4
    g = pygltflib.GLTF2().load(str(path))
    names = [n.name for n in g.nodes]
    assert names[:sk.NUM_JOINTS] == list(sk.JOINT_NAMES)
    for j, p in enumerate(sk.PARENTS):  # the hierarchy is the skeleton's
        if p >= 0:
            assert j in g.nodes[p].children


def test_the_body_is_solid_and_coloured_per_part(tmp_path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    path = write_glb(tmp_path / "p.glb", local_rotvecs(random_pose(4)))
    g = pygltflib.GLTF2().load(str(path))
    blob = g.binary_blob()
    used = set()
    triangles = 0
    for mesh in g.meshes:
        for prim in mesh.primitives:
            assert prim.mode in (None, pygltflib.TRIANGLES)
            a = g.accessors[prim.attributes.NORMAL]
            bv = g.bufferViews[a.bufferView]
            n = np.frombuffer(blob[bv.byteOffset:bv.byteOffset + a.count * 12], dtype=np.float32).reshape(-1, 3)
            assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
            triangles += g.accessors[prim.indices].count // 3
            used.add(g.materials[prim.material].name)
    assert used == set(sk.PART_NAMES) and triangles > 3000
    colours = {m.name: m.pbrMetallicRoughness.baseColorFactor for m in g.materials}
    for k, part in enumerate(sk.PART_NAMES):  # the strokes' colours (sRGB hex -> linear factors)
        srgb = [int(PART_HEX[k][i:i + 2], 16) / 255 for i in (1, 3, 5)]
        assert np.allclose(np.array(colours[part][:3]) ** (1 / 2.2), srgb, atol=0.06)
    # one mesh, on a node of its own at the scene's root (glTF ignores a skinned mesh node's transform)
    body = [k for k, n in enumerate(g.nodes) if n.mesh is not None and n.skin is not None]
    assert len(g.meshes) == 1 and len(body) == 1 and body[0] in g.scenes[0].nodes
    assert all(body[0] not in (n.children or []) for n in g.nodes)
    node = g.nodes[body[0]]
    assert node.translation is None and node.rotation is None and node.matrix is None
    with pytest.raises(ValueError):
        glb_bytes(np.zeros((16, 2)))
    with pytest.raises(ValueError):
        glb_bytes(np.full((16, 3), np.nan))


def test_the_khronos_validator_finds_no_errors_or_warnings(tmp_path):
    a, b = local_rotvecs(random_pose(1)), local_rotvecs(random_pose(2))
    files = [write_glb(tmp_path / "a.glb", a),
             write_glb(tmp_path / "b.glb", b, floor=True),
             write_glb(tmp_path / "alts.glb", a, floor=True, alternatives=dict(zip(["arm_l", "leg_r"], [b, -a]))),
             write_glb(tmp_path / "still.glb", a, animation=False),
             write_glb(tmp_path / "rest.glb", np.zeros((16, 3)))]
    reports = validate(files)
    for report in reports:
        issues = report["issues"]
        assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, (report["file"], issues["messages"])
        assert report["info"]["totalTriangleCount"] > 3000 and report["info"]["hasSkins"]
        assert report["info"]["maxInfluences"] == 4  # one JOINTS_0/WEIGHTS_0 set
    assert [r["info"]["animationCount"] for r in reports] == [1, 1, 3, 0, 1]


def bent_pose() -> torch.Tensor:
    """Elbows, knees, hips, shoulders and the spine bent well into their ranges (Euler XZY by axis, degrees)."""
    x = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.float64)
    for name, deg in {"pelvis": (10, 40, -5), "chest": (40, 10, 15), "neck": (-20, 0, 0), "shoulder_l": (-40, 0, 80),
                      "elbow_l": (-120, 0, 0), "shoulder_r": (-90, 20, -30), "elbow_r": (-90, 0, 0),
                      "hip_l": (-90, 0, 15), "knee_l": (120, 0, 0), "hip_r": (30, 0, -20), "knee_r": (60, 0, 0)}.items():
        x[sk.JOINT_INDEX[name]] = torch.tensor(deg, dtype=torch.float64) * (np.pi / 180)
    return x


def _load(path):
    pygltflib = pytest.importorskip("pygltflib", reason="the independent glTF reader (test extra)")
    return pygltflib.GLTF2().load(str(path))


def _world(pose: torch.Tensor) -> tuple[np.ndarray, np.ndarray]:
    """Our kinematics' joints ``(16, 3)`` and world rotations ``(16, 3, 3)`` of a pose."""
    from scipy.spatial.transform import Rotation

    m = torch.from_numpy(Rotation.from_rotvec(local_rotvecs(pose)).as_matrix())
    pos, rot = forward_kinematics_matrices(m[None], torch.tensor(sk.REST_OFFSETS_M, dtype=torch.float64), sk.PARENTS)
    return pos[0].numpy(), rot[0].numpy()


def test_the_skin_puts_the_joints_and_the_body_where_the_pose_has_them(tmp_path):
    rest_joints, _ = _world(torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.float64))
    worst_joint = worst_rigid = 0.0
    for k, pose in enumerate([bent_pose()] + [random_pose(s) for s in range(3)]):
        g = _load(write_glb(tmp_path / f"p{k}.glb", local_rotvecs(pose)))
        joints, rots = _world(pose)
        skin = g.skins[0]
        assert [g.nodes[j].name for j in skin.joints] == list(sk.JOINT_NAMES) and g.nodes[skin.skeleton].name == "pelvis"
        mats = skin_matrices(g)
        # a vertex exactly at each joint of the rest pose, weight 1 to that joint, lands on the pose's joint
        at_joints = np.einsum("jab,jb->ja", mats, np.concatenate([rest_joints, np.ones((16, 1))], 1))[:, :3]
        worst_joint = max(worst_joint, float(np.abs(at_joints - joints).max()))
        for prim in skinned_primitives(g):  # a vertex wholly on one joint turns rigidly about it
            one = prim["weights"][:, 0] == 1.0
            j = prim["joints"][one, 0]
            expect = joints[j] + np.einsum("vab,vb->va", rots[j], prim["rest"][one] - rest_joints[j])
            worst_rigid = max(worst_rigid, float(np.abs(prim["posed"][one] - expect).max()))
    assert worst_joint < 1e-4 and worst_rigid < 1e-4, (worst_joint, worst_rigid)


def test_the_forearm_moves_with_the_wrist_and_the_skin_bends_without_tearing(tmp_path):
    straight = torch.zeros(sk.NUM_JOINTS, 3, dtype=torch.float64)
    bent = straight.clone()
    bent[sk.JOINT_INDEX["elbow_l"], 0] = -np.pi / 2
    joints = {}
    arm = {}
    for name, pose in (("straight", straight), ("bent", bent)):
        g = _load(write_glb(tmp_path / f"{name}.glb", local_rotvecs(pose)))
        arm[name] = next(p for p, m in zip(skinned_primitives(g), g.meshes[0].primitives)
                         if g.materials[m.material].name == "arm_l")
        joints[name] = _world(pose)[0]
    fore = (arm["bent"]["joints"][:, 0] == sk.JOINT_INDEX["elbow_l"]) & (arm["bent"]["weights"][:, 0] == 1.0)
    upper = (arm["bent"]["joints"][:, 0] == sk.JOINT_INDEX["shoulder_l"]) & (arm["bent"]["weights"][:, 0] == 1.0)
    assert fore.sum() > 100 and upper.sum() > 100
    w = sk.JOINT_INDEX["wrist_l"]
    moved = np.linalg.norm(arm["bent"]["posed"][fore] - arm["straight"]["posed"][fore], axis=1)
    assert moved.max() > 0.2  # the forearm swung forwards ...
    assert np.allclose(np.linalg.norm(arm["bent"]["posed"][fore] - joints["bent"][w], axis=1),
                       np.linalg.norm(arm["straight"]["posed"][fore] - joints["straight"][w], axis=1), atol=1e-5)  # ... with the wrist
    assert np.abs(arm["bent"]["posed"][upper] - arm["straight"]["posed"][upper]).max() < 1e-6  # the upper arm stayed
    # in a strongly bent pose no edge of the skin stretches past 2.5 times its rest length (2.2 seen, at a hip)
    g = _load(write_glb(tmp_path / "b.glb", local_rotvecs(bent_pose())))
    for prim in skinned_primitives(g):
        t = prim["triangles"]
        edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
        rest = np.linalg.norm(prim["rest"][edges[:, 0]] - prim["rest"][edges[:, 1]], axis=1)
        posed = np.linalg.norm(prim["posed"][edges[:, 0]] - prim["posed"][edges[:, 1]], axis=1)
        ok = rest > 1e-6
        assert (posed[ok] / rest[ok]).max() < 2.5


def test_the_weights_are_valid_and_blend_across_the_joints(tmp_path):
    g = _load(write_glb(tmp_path / "p.glb", local_rotvecs(random_pose(5))))
    pairs = set()
    for prim in g.meshes[0].primitives:
        a = g.accessors[prim.attributes.WEIGHTS_0]
        assert a.componentType == 5126 and a.type == "VEC4" and getattr(prim.attributes, "JOINTS_1", None) is None  # 4 influences at most
        w = accessor_array(g, prim.attributes.WEIGHTS_0).astype(np.float64)
        slots = accessor_array(g, prim.attributes.JOINTS_0)
        assert (w >= 0).all() and np.abs(w.sum(1) - 1).max() < 1e-6
        assert slots.max() < len(g.skins[0].joints)
        for row_j, row_w in zip(slots, w):
            used = row_j[row_w > 0]
            assert len(set(used.tolist())) == len(used)  # no joint twice
            if len(used) == 2 and row_w[row_w > 0].min() > 0.2:
                pairs.add(tuple(sorted(sk.JOINT_NAMES[g.skins[0].joints[j]] for j in used)))
    for s in "lr":  # blended: the elbows, knees, shoulders, hips; the spine at the chest and the neck
        assert {(f"elbow_{s}", f"shoulder_{s}"), (f"hip_{s}", f"knee_{s}"), ("chest", f"shoulder_{s}"),
                (f"hip_{s}", "pelvis")} <= pairs, pairs
    assert {("chest", "pelvis"), ("chest", "neck")} <= pairs


def test_the_clips_go_from_the_rest_pose_to_the_pose_and_its_alternatives(tmp_path):
    a, b = local_rotvecs(random_pose(6)), local_rotvecs(bent_pose())
    names = alternative_names(a, [b, a, a])
    assert names[0] == "root+trunk+arm_l+arm_r+leg_l+leg_r" and names[1:] == ["same", "same#2"]
    other = a.copy()
    other[sk.JOINT_INDEX["knee_r"]] *= 0.5
    assert changed_parts(a, other) == ["leg_r"]
    g = _load(write_glb(tmp_path / "p.glb", a, alternatives={"leg_r": other}))
    assert [c.name for c in g.animations] == ["pose", "leg_r"]
    for clip, target in zip(g.animations, (a, other)):
        assert sorted(ch.target.node for ch in clip.channels) == list(range(sk.NUM_JOINTS))
        for ch in clip.channels:
            assert ch.target.path == "rotation"
            s = clip.samplers[ch.sampler]
            assert accessor_array(g, s.input)[:, 0].tolist() == [0.0, 1.0] and s.interpolation == "LINEAR"
            q = accessor_array(g, s.output).astype(np.float64)
            assert np.allclose(q[0], [0, 0, 0, 1])  # the rest pose at 0 s
            g.nodes[ch.target.node].rotation = q[1].tolist()  # the clip's end, as a viewer would show it
        pos = node_world_positions(g)
        assert np.abs(np.stack([pos[n] for n in sk.JOINT_NAMES]) - joint_positions(target)).max() < 1e-4
    flips = [SimpleNamespace(flipped=("arm_l", "leg_r"), pose=SimpleNamespace(joint_rotations=b)),
             SimpleNamespace(flipped=("arm_l", "leg_r"), pose=SimpleNamespace(joint_rotations=other))]
    clips = alternative_clips(tuple(flips))  # a fit's depth alternatives, named by the limbs they flipped
    assert list(clips) == ["arm_l+leg_r", "arm_l+leg_r#2"] and clips["arm_l+leg_r#2"] is other
    with pytest.raises(ValueError):
        glb_bytes(a, alternatives={"pose": b})
    with pytest.raises(ValueError):
        glb_bytes(a, alternatives={"x": b}, animation=False)
    assert not _load(write_glb(tmp_path / "s.glb", a, animation=False)).animations
