"""bench.observe.oracle and bench.seeding: eq. 1 boxes, noise, dropout, self-occlusion, calibration error."""

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.body import bone_radii_m, occluded_by_capsules, segment_segment_distance
from bench.camera import Camera, Rig, intrinsics_from_fov
from bench.config import load_rig
from bench.motion import CANONICAL_JOINTS, CANONICAL_PARENTS, Skeleton, to_canonical
from bench.motion.deepmimic import clip_paths, read_deepmimic
from bench.observe import Observations, OracleConfig, observe_oracle, observe_positions
from bench.observe.oracle import grid_offsets_px
from bench.rigs import frame_rig
from bench.seeding import derive_seed


@pytest.fixture(scope="module")
def walk():
    return to_canonical(read_deepmimic(clip_paths()["walk"]))


@pytest.fixture(scope="module")
def walk_front(walk):
    return frame_rig(load_rig("stereo"), walk)


def test_derive_seed_is_stable_across_processes_and_keyed():
    here = derive_seed(7, "walk", "cam_0", "noise")
    code = "from bench.seeding import derive_seed; print(derive_seed(7, 'walk', 'cam_0', 'noise'))"
    other = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        env={"PYTHONHASHSEED": "123", "PATH": ""},
        cwd=str(__import__("pathlib").Path(__file__).parents[1]),
    )
    assert int(other.stdout) == here
    assert (
        len(
            {
                here,
                derive_seed(8, "walk", "cam_0", "noise"),
                derive_seed(7, "walk", "cam_1", "noise"),
                derive_seed(7, "walk", "cam_0", "dropout"),
                derive_seed(7, "wal", "kcam_0", "noise"),
            }
        )
        == 5
    )


def test_zero_box_without_noise_reproduces_the_projections_exactly(walk, walk_front):
    res = observe_oracle(walk, walk_front, OracleConfig(box_px=0.0, occlusion="off"))
    obs = res.observations
    assert obs.uv_px.shape == (res.gt_positions_m.shape[0], 2, 18, 2)
    assert obs.visible.all()
    assert np.array_equal(obs.uv_px, res.gt_uv_px)
    assert np.array_equal(obs.d_px, np.zeros_like(obs.d_px))
    # and the ground truth is the projection of the mid-exposure pose through the true cameras
    np.testing.assert_array_equal(res.gt_uv_px[:, 0], walk_front[0].project(res.gt_positions_m))


@pytest.mark.parametrize("box", [1.0, 2.0, 1e-6])
def test_reported_point_is_the_centre_of_the_box_containing_the_projection(walk, walk_front, box):
    res = observe_oracle(walk, walk_front, OracleConfig(box_px=box, occlusion="off"))
    obs = res.observations
    err = np.abs(obs.uv_px - res.gt_uv_px)
    assert err.max() <= box / 2 + 1e-9  # seed eq. 1 with d = box / 2
    assert np.all(obs.d_px == box / 2)
    # the reports lie on one grid per camera, shifted by that camera's seeded offset
    offsets = grid_offsets_px(res.config, 0, walk.name, walk_front.names)
    assert np.all(np.abs(offsets) <= box / 2) and np.any(offsets != 0)
    on_grid = (obs.uv_px - offsets[None, :, None, :]) / box
    np.testing.assert_allclose(on_grid, np.round(on_grid), atol=1e-6)
    aligned = observe_oracle(walk, walk_front, OracleConfig(box_px=box, occlusion="off", box_placement="aligned"))
    np.testing.assert_allclose(aligned.observations.uv_px / box, np.round(aligned.observations.uv_px / box), atol=1e-6)
    if box == 1.0:  # 1 px boxes, aligned: pixel centres at integers
        assert np.array_equal(aligned.observations.uv_px, np.round(aligned.observations.uv_px))


def test_replicates_differ_in_the_box_placement_only_by_less_than_a_box(walk, walk_front):
    """Two seeds without noise: the same projections, reported on grids shifted by a sub-box offset."""
    cfg = OracleConfig(box_px=1.0, occlusion="off")
    a, b = (observe_oracle(walk, walk_front, cfg, seed=s) for s in (0, 1))
    assert not np.array_equal(a.observations.uv_px, b.observations.uv_px)
    assert np.abs(a.observations.uv_px - b.observations.uv_px).max() <= 1.0 + 1e-9
    assert np.array_equal(observe_oracle(walk, walk_front, cfg, seed=1).observations.uv_px, b.observations.uv_px)


def test_noise_is_gaussian_and_deterministic(walk, walk_front):
    cfg = OracleConfig(box_px=0.0, noise_px=1.5, occlusion="off")
    a = observe_oracle(walk, walk_front, cfg, seed=3)
    b = observe_oracle(walk, walk_front, cfg, seed=3)
    c = observe_oracle(walk, walk_front, cfg, seed=4)
    assert np.array_equal(a.observations.uv_px, b.observations.uv_px)
    assert not np.array_equal(a.observations.uv_px, c.observations.uv_px)
    err = (a.observations.uv_px - a.gt_uv_px).ravel()
    assert abs(err.std() - 1.5) < 0.15 and abs(err.mean()) < 0.15
    assert a.observations.noise_px == 1.5


def test_dropout_hides_the_requested_fraction(walk, walk_front):
    obs = observe_oracle(walk, walk_front, OracleConfig(dropout=0.3, occlusion="off"), seed=1).observations
    frac = 1 - obs.visible.mean()
    assert 0.25 < frac < 0.35
    assert np.all(obs.confidence[~obs.visible] == 0) and np.all(np.isnan(obs.d_px[~obs.visible]))


def test_out_of_image_joints_are_not_seen(walk):
    K = intrinsics_from_fov(10, 64, 48)  # far too narrow: most of the body falls outside
    cam = Camera.look_at("narrow", [6, 1.0, 0], [0, 1.0, 0], K, 64, 48)
    res = observe_oracle(walk, Rig((cam,)), OracleConfig(occlusion="off"))
    inside = cam.in_image(res.gt_uv_px[:, 0])
    assert (~inside).any() and inside.any()
    assert np.array_equal(res.observations.visible[:, 0], inside)


def standing_pose():
    """A hand-made upright pose facing +z (left side at +x), metres."""
    p = {
        "pelvis": (0, 1.0, 0),
        "spine": (0, 1.25, 0),
        "neck": (0, 1.5, 0),
        "head": (0, 1.75, 0),
        "left_hip": (0.1, 0.95, 0),
        "left_knee": (0.1, 0.5, 0),
        "left_ankle": (0.1, 0.08, 0),
        "left_toe": (0.1, 0.0, 0.15),
        "right_hip": (-0.1, 0.95, 0),
        "right_knee": (-0.1, 0.5, 0),
        "right_ankle": (-0.1, 0.08, 0),
        "right_toe": (-0.1, 0.0, 0.15),
        "left_shoulder": (0.2, 1.45, 0),
        "left_elbow": (0.25, 1.15, 0),
        "left_wrist": (0.27, 0.9, 0),
        "right_shoulder": (-0.2, 1.45, 0),
        "right_elbow": (-0.25, 1.15, 0),
        "right_wrist": (-0.27, 0.9, 0),
    }
    pos = np.array([p[n] for n in CANONICAL_JOINTS], float)
    offsets = pos - np.where(CANONICAL_PARENTS[:, None] >= 0, pos[np.maximum(CANONICAL_PARENTS, 0)], 0)
    return pos, Skeleton(CANONICAL_JOINTS, CANONICAL_PARENTS, offsets)


def test_joint_behind_the_torso_is_occluded_in_a_side_view_and_visible_in_a_front_view():
    pos, skel = standing_pose()
    K = intrinsics_from_fov(50, 320, 240)
    front = Camera.look_at("front", [0, 1.2, 4], [0, 1.0, 0], K, 320, 240)
    side = Camera.look_at("side", [4, 1.2, 0], [0, 1.0, 0], K, 320, 240)  # at the performer's left
    rig = Rig((front, side))
    res = observe_positions(pos[None], np.zeros(1), rig, skel, OracleConfig(occlusion="missing"))
    obs = res.observations
    j = skel.index("right_shoulder")
    assert obs.visible[0, 0, j] and not obs.occluded[0, 0, j]  # front: visible
    assert obs.occluded[0, 1, j] and not obs.visible[0, 1, j]  # left side: behind the torso
    assert not obs.occluded[0, 1, skel.index("left_shoulder")]  # the near shoulder is not
    assert not obs.occluded[0, 0].any()  # nothing hides anything from the front
    flagged = observe_positions(pos[None], np.zeros(1), rig, skel, OracleConfig(occlusion="flag")).observations
    assert flagged.visible[0, 1, j] and flagged.occluded[0, 1, j] and flagged.confidence[0, 1, j] == 0.5
    off = observe_positions(pos[None], np.zeros(1), rig, skel, OracleConfig(occlusion="off")).observations
    assert off.visible.all() and not off.occluded.any()


def test_real_clip_far_shoulder_hidden_from_the_side_only(walk):
    obs_side = observe_oracle(walk, frame_rig(load_rig("mono-side"), walk), OracleConfig(occlusion="flag")).observations
    obs_front = observe_oracle(
        walk, frame_rig(load_rig("mono-front"), walk), OracleConfig(occlusion="flag")
    ).observations
    j = walk.skeleton.index("right_shoulder")  # mono-side stands at the performer's left
    assert obs_side.occluded[:, 0, j].mean() > 0.9
    assert not obs_front.occluded[:, 0, j].any()


def test_vectorised_occlusion_matches_a_sampled_brute_force():
    pos, skel = standing_pose()
    rng = np.random.default_rng(5)
    frames = pos[None] + rng.normal(scale=0.05, size=(6, 18, 3))
    centres = rng.normal(size=(5, 3)) * 3 + [0, 1, 0]
    radii = bone_radii_m(skel)
    got = occluded_by_capsules(centres, frames, skel, radii, max_elements=10_000)  # forces several chunks
    s = np.linspace(0, 1, 400)
    bones = skel.bones
    for f in range(6):
        for c in range(5):
            for j in range(18):
                pts = centres[c] + s[:, None] * (frames[f, j] - centres[c])
                hit = False
                for b, (pa, ch) in enumerate(bones):
                    if j in (pa, ch):
                        continue
                    a_, b_ = frames[f, pa], frames[f, ch]
                    if segment_segment_distance(frames[f, j], frames[f, j], a_, b_) < radii[b]:
                        continue  # the joint lies inside this capsule
                    if (segment_segment_distance(pts, pts, a_, b_) < radii[b] - 1e-3).any():
                        hit = True
                if hit:
                    assert got[f, c, j]


def test_calibration_error_perturbs_only_the_task_rig(walk, walk_front):
    cfg = OracleConfig(focal_error_pct=2.0, rotation_error_deg=0.5, translation_error_mm=10.0, occlusion="off")
    res = observe_oracle(walk, walk_front, cfg, seed=9)
    clean = observe_oracle(walk, walk_front, OracleConfig(occlusion="off"), seed=9)
    assert np.array_equal(res.observations.uv_px, clean.observations.uv_px)  # observer uses the true cameras
    assert res.true_rig is walk_front
    for true, task in zip(walk_front, res.task_rig):
        np.testing.assert_allclose(task.K[0, 0] / true.K[0, 0], 1.02)
        np.testing.assert_allclose(task.K[1, 1] / true.K[1, 1], 1.02)
        angle = np.degrees(Rotation.from_matrix(task.R @ true.R.T).magnitude())
        np.testing.assert_allclose(angle, 0.5, atol=1e-9)
        np.testing.assert_allclose(np.linalg.norm(task.center_m - true.center_m) * 1000, 10.0, atol=1e-9)
    again = observe_oracle(walk, walk_front, cfg, seed=9)
    assert all(a == b for a, b in zip(again.task_rig, res.task_rig))


def test_observations_contract_and_npz_round_trip(tmp_path, walk, walk_front):
    obs = observe_oracle(walk, walk_front, OracleConfig(dropout=0.1, occlusion="flag")).observations
    assert obs.camera_names == walk_front.names and obs.joint_names == CANONICAL_JOINTS
    np.testing.assert_allclose(np.diff(obs.times_s), 1 / walk_front[0].fps)
    np.testing.assert_allclose(obs.times_s[0], walk_front[0].exposure_s / 2)
    back = Observations.load_npz(obs.save_npz(tmp_path / "obs.npz"))
    for k in ("uv_px", "d_px", "confidence", "occluded", "times_s"):
        assert np.array_equal(getattr(back, k), getattr(obs, k), equal_nan=(k != "occluded"))
    assert back.camera_names == obs.camera_names and back.joint_names == obs.joint_names
    with pytest.raises(ValueError):
        Observations(
            obs.uv_px, obs.d_px[:, :1], obs.confidence, obs.occluded, obs.times_s, obs.camera_names, obs.joint_names
        )


def test_bad_config_is_rejected():
    for bad in ({"box_px": -1}, {"dropout": 1.5}, {"occlusion": "hide"}, {"capsule_radii_m": {"tail": 0.1}}):
        with pytest.raises(ValueError):
            OracleConfig(**bad)
    with pytest.raises(ValueError, match="observer.nosie_px: unknown key; did you mean .noise_px"):
        OracleConfig.from_dict({"nosie_px": 1.0})
