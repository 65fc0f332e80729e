"""The skinned MakeHuman performer (bench.body.human): mesh, rig, weights, T-pose, skinning, retargeting."""

import json

import numpy as np
import pytest

from bench.body import human as H
from bench.motion.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS, to_canonical
from bench.motion.resample import positions_at


@pytest.fixture(scope="module")
def body() -> H.HumanBody:
    return H.load_human()


def _bone_angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float[F, 17]: angle between the canonical bone directions of two [F, 18, 3] poses."""

    def dirs(p):
        d = p[:, 1:] - p[:, CANONICAL_PARENTS[1:]]
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    return np.degrees(np.arccos(np.clip(np.sum(dirs(a) * dirs(b), axis=-1), -1.0, 1.0)))


_BONE = {name: k - 1 for k, name in enumerate(CANONICAL_JOINTS) if k}  # bone named by its child joint
_COLLARS = [_BONE["left_shoulder"], _BONE["right_shoulder"]]
_TOES = [_BONE["left_toe"], _BONE["right_toe"]]
_LIMBS = [_BONE[f"{s}_{j}"] for s in ("left", "right") for j in ("knee", "ankle", "elbow", "wrist")]


def test_obj_counts_units_and_axes():
    obj = H.read_obj()
    assert obj.vertices_m.shape == (19158, 3)
    groups = np.array(obj.groups)[obj.quad_group]
    assert np.sum(groups == "body") == 13378
    assert np.sum(groups == "helper-l-eye") == np.sum(groups == "helper-r-eye") == 70
    # decimetres -> metres: a person about 1.7 m tall along Y (up)
    assert 1.5 < np.ptp(obj.vertices_m[:, 1]) < 1.9
    assert np.ptp(obj.vertices_m[:, 0]) < 1.2 and np.ptp(obj.vertices_m[:, 2]) < 0.5


def test_mesh_kept_groups_and_faces(body):
    assert body.faces.shape == (2 * (13378 + 2 * 70), 3) and body.faces.dtype == np.int32
    assert body.rest_vertices_m.shape == (13524, 3)
    assert body.faces.min() == 0 and body.faces.max() == body.num_vertices - 1
    assert len(np.unique(body.faces)) == body.num_vertices  # no unused vertex (joint cubes dropped)
    assert body.rest_vertices_m[:, 1].min() == pytest.approx(0.0, abs=1e-12)  # standing on y = 0
    assert 1.5 < body.height_m < 2.0
    # faces outward: the signed volume of the closed body mesh is positive
    v = body.rest_vertices_m[body.faces]
    assert np.einsum("ti,ti->t", v[:, 0], np.cross(v[:, 1], v[:, 2])).sum() / 6 > 0.03


def test_rig_names_and_weights(body):
    cmu = {"Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LowerBack", "Spine", "Spine1"}
    cmu |= {"Neck", "Neck1", "Head", "LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LThumb"}
    assert body.num_bones == 31 and cmu <= set(body.bone_names) and body.bone_names[0] == "Hips"
    assert all(p < k for k, p in enumerate(body.bone_parents)) and body.bone_parents[0] == -1
    assert body.weights.shape == (body.num_vertices, 31)
    np.testing.assert_allclose(body.weights.sum(axis=1), 1.0, atol=1e-12)
    assert (body.weights > 0).sum(axis=1).max() <= 8 and body.weights.min() >= 0
    # the file as stored: up to 8 bones per vertex, summing to 1 within 1e-4 on every vertex
    raw = json.loads((H.anny_data_dir() / "rigs/standard/weights.cmu_mb.json").read_text())["weights"]
    count, total = np.zeros(19158), np.zeros(19158)
    for entries in raw.values():
        e = np.asarray(entries)
        np.add.at(count, e[:, 0].astype(int), 1)
        np.add.at(total, e[:, 0].astype(int), e[:, 1])
    assert count.max() == 8 and count.min() >= 1
    np.testing.assert_allclose(total, 1.0, atol=1e-4)


def test_joint_cubes_vs_default_position(body):
    off = body.default_offset_m
    assert off.shape == (31, 2)
    assert 0.02 < np.median(off) < 0.05 and off.max() < 0.07  # "about 3 cm off"


def test_rest_is_a_t_pose(body):
    for side, sign in (("Left", 1.0), ("Right", -1.0)):
        for bone in ("Arm", "ForeArm"):
            k = body.bone(side + bone)
            d = body.rest_tails_m[k] - body.rest_heads_m[k]
            d /= np.linalg.norm(d)
            assert np.degrees(np.arccos(sign * d[0])) < 3.0, (side + bone, d)  # along +-X: horizontal
            a = body.apose_tails_m[k] - body.apose_heads_m[k]
            assert np.degrees(np.arcsin(-a[1] / np.linalg.norm(a))) > 20  # the stored A-pose points down
        thigh = body.rest_tails_m[body.bone(side + "UpLeg")] - body.rest_heads_m[body.bone(side + "UpLeg")]
        assert np.degrees(np.arccos(-thigh[1] / np.linalg.norm(thigh))) < 3.0  # legs vertical
    joints = body.rest_canonical_joints()
    assert joints[12, 0] > 0 > joints[15, 0]  # left side at +X: facing +Z
    assert joints[7, 2] > joints[6, 2]  # toes in front of the ankles


def test_lbs_of_rest_transforms_is_the_rest_mesh(body):
    out = body.skin(body.rest_transforms(2))
    assert out.shape == (2, body.num_vertices, 3)
    np.testing.assert_allclose(out, np.broadcast_to(body.rest_vertices_m, out.shape), rtol=0, atol=1e-12)
    eye = np.broadcast_to(np.eye(3), (1, 31, 3, 3))
    np.testing.assert_allclose(body.skin(eye, body.rest_heads_m[None])[0], body.rest_vertices_m, atol=1e-12)


def test_lbs_rigid_motion(body):
    """One rotation and translation for every bone moves the whole mesh rigidly."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_rotvec([0.3, -1.2, 0.5]).as_matrix()
    t = np.array([0.5, 0.1, -2.0])
    m = np.broadcast_to(np.eye(4), (1, 31, 4, 4)).copy()
    m[..., :3, :3], m[..., :3, 3] = r, t
    np.testing.assert_allclose(body.skin(m)[0], body.rest_vertices_m @ r.T + t, atol=1e-12)


def test_vertex_colors(body):
    for name in H.ALBEDO_SETS:
        rgb = body.vertex_colors(name)
        assert rgb.shape == (body.num_vertices, 3) and rgb.dtype == np.float32
        assert 0 <= rgb.min() and rgb.max() <= 1
    regions = {r: np.flatnonzero(body.region == i) for i, r in enumerate(H.REGIONS)}
    assert all(len(v) > 50 for v in regions.values())
    y = body.rest_vertices_m[:, 1]
    assert y[regions["shoes"]].max() < 0.2 < y[regions["trousers"]].mean() < y[regions["shirt"]].mean()
    assert y[regions["eyes"]].min() > 1.4
    with pytest.raises(KeyError, match="lacks region"):
        body.vertex_colors({"skin": (0.5, 0.4, 0.3)})


@pytest.fixture(scope="module")
def deepmimic_walk():
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    return read_deepmimic(clip_paths()["walk"])


def test_deepmimic_walk_retargeted_by_directions(body, deepmimic_walk):
    verts, joints = body.pose_from_motion(deepmimic_walk)
    n = deepmimic_walk.num_frames
    assert verts.shape == (n, body.num_vertices, 3) and joints.shape == (n, 18, 3)
    clip = to_canonical(deepmimic_walk).positions_m
    err = _bone_angles_deg(joints, clip)
    exact = [k for k in range(17) if k not in _COLLARS + _TOES]
    assert err[:, exact].max() < 0.1, err[:, exact].max()  # limbs, spine, neck, head, hips
    assert err[:, _TOES].max() < 15  # the rest foot slopes differ (flat stays flat)
    assert err[:, _COLLARS].max() < 25  # neck -> shoulder: the rest anatomy differs, shoulders rigid
    lowest = verts[..., 1].min(axis=1)
    assert np.all(np.abs(lowest) < 0.04), (lowest.min(), lowest.max())  # feet touch the floor
    assert np.all((np.ptp(verts[..., 1], axis=1) > 1.5) & (np.ptp(verts[..., 1], axis=1) < 2.0))
    # the pelvis follows the clip's (scaled about the clip's mean pelvis by the leg-length ratio)
    assert np.linalg.norm(np.diff(joints[:, 0], axis=0), axis=1).max() < 0.1
    # the mesh's joints are the ground truth: the skinned thigh surrounds the hip -> knee bone
    thigh = verts[:, body.weights[:, body.bone("LeftUpLeg")] > 0.9].mean(axis=1)
    assert np.linalg.norm(thigh - 0.5 * (joints[:, 4] + joints[:, 5]), axis=1).max() < 0.08


def test_same_time_same_pose(body, deepmimic_walk):
    """Placement uses the whole clip: a time gives one pose whichever frames are asked for."""
    times = deepmimic_walk.times_s
    _, all_joints = body.pose_from_motion(deepmimic_walk)
    v, j = body.pose_from_motion(deepmimic_walk, times[[5, 17]])
    np.testing.assert_allclose(j, all_joints[[5, 17]], atol=1e-9)
    v_mid, _ = body.pose_from_motion(deepmimic_walk, [0.5 * (times[5] + times[6])])
    assert v_mid.shape == (1, body.num_vertices, 3)


def test_rotations_method_rejects_a_non_cmu_clip(body, deepmimic_walk):
    with pytest.raises(ValueError, match="not a CMU skeleton"):
        body.pose_bones(deepmimic_walk, method="rotations")
    with pytest.raises(ValueError, match="unknown retargeting method"):
        body.pose_bones(deepmimic_walk, method="ik")


def test_cmu_clip_drives_it_by_bone_name(body, cmu_dir):
    from bench.motion.bvh import read_bvh

    motion = read_bvh(cmu_dir / "131_01.bvh")
    times = motion.times_s[::20]
    pose = body.pose_bones(motion, times)  # auto: a CMU tree with rotations -> by bone name
    verts = body.skin(pose.rotations, pose.heads_m)
    joints = body.canonical_joints(pose)
    by_name, _ = body.pose_from_motion(motion, times, method="rotations")
    np.testing.assert_allclose(by_name, verts)
    err = _bone_angles_deg(joints, positions_at(to_canonical(motion), times))
    assert err[:, _LIMBS].max() < 0.1, err[:, _LIMBS].max()  # shins, feet-to-ankle, forearms, wrists
    assert err[:, [_BONE["spine"], _BONE["neck"], _BONE["head"]]].max() < 10
    assert err[:, [_BONE["left_hip"], _BONE["right_hip"]]].max() < 5
    lowest = verts[..., 1].min(axis=1)
    assert np.all(np.abs(lowest) < 0.05), (lowest.min(), lowest.max())
    assert 1.5 < np.median(np.ptp(verts[..., 1], axis=1)) < 2.0  # standing (131_01 crouches at 3 s)
    # twist comes from the clip: the by-name pose differs from the direction-retargeted one
    by_dirs, _ = body.pose_from_motion(motion, times, method="directions")
    assert np.abs(by_dirs - verts).max() > 0.01
