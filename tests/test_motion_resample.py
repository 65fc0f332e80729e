import numpy as np
import pytest

from bench.motion import Motion, positions_at, resample, to_canonical
from bench.motion.bvh import read_bvh
from bench.motion.contacts import foot_contacts, hysteresis_labels
from bench.motion.deepmimic import clip_paths, read_deepmimic
from bench.motion.resample import slerp_quaternions


def test_cmu_120_to_30_to_120_is_within_a_millimetre(cmu_dir):
    motion = read_bvh(cmu_dir / "131_01.bvh")
    there = resample(motion, 30)
    back = resample(there, 120)
    assert there.fps == 30 and back.fps == 120
    # frames common to both rates: every 4th 120-fps frame sits on the 30-fps grid
    np.testing.assert_allclose(there.positions_m, motion.positions_m[::4][: there.num_frames], atol=1e-9)
    n = min(back.num_frames, motion.num_frames)
    err = np.linalg.norm(back.positions_m[:n] - motion.positions_m[:n], axis=-1)
    assert err[::4].max() < 1e-3
    # and the in-between frames, re-created by slerp, stay close for a walk
    assert np.median(err) < 5e-3


def test_deepmimic_upsampling_keeps_bones_rigid(walk):
    up = to_canonical(resample(walk, 120))
    assert up.num_frames == 4 * (walk.num_frames - 1) + 1
    assert np.ptp(up.bone_lengths_m(), axis=0).max() < 1e-6


def test_slerp_takes_the_shortest_arc_and_hits_the_midpoint():
    from scipy.spatial.transform import Rotation

    q0 = Rotation.from_euler("y", 170, degrees=True).as_quat()
    q1 = Rotation.from_euler("y", -170, degrees=True).as_quat()
    q1 = -q1  # the same rotation, other hemisphere
    mid = slerp_quaternions(np.array([0.0, 1.0]), np.stack([q0, q1])[:, None], np.array([0.5]))
    # through 180 degrees, not back through 0
    assert (Rotation.from_quat(mid[0, 0]).inv() * Rotation.from_euler("y", 180, degrees=True)).magnitude() < 1e-9


def test_sub_frame_positions_interpolate_between_frames(walk):
    t = np.array([0.0, 0.5 / walk.fps, 1.0 / walk.fps])
    pos = positions_at(walk, t)
    np.testing.assert_allclose(pos[0], walk.positions_m[0])
    np.testing.assert_allclose(pos[2], walk.positions_m[1])
    root = walk.skeleton.index("root")
    np.testing.assert_allclose(pos[1, root], walk.positions_m[:2, root].mean(axis=0))


def test_positions_only_motion_falls_back_with_a_warning(walk):
    canon = to_canonical(walk)
    bare = Motion(canon.positions_m, canon.fps, canon.skeleton, source={"name": "bare"})
    with pytest.warns(UserWarning, match="interpolating positions linearly"):
        half = resample(bare, 60)
    np.testing.assert_allclose(half.positions_m[::2], canon.positions_m)


def test_canonical_motion_still_resamples_by_slerp(walk, recwarn):
    canon = to_canonical(walk)
    up = resample(canon, 120)
    assert not [w for w in recwarn if "linearly" in str(w.message)]
    np.testing.assert_allclose(up.positions_m, to_canonical(resample(walk, 120)).positions_m, atol=1e-12)
    assert np.ptp(up.bone_lengths_m(), axis=0).max() < 1e-6  # linear interpolation would shorten bones


def test_contacts_do_not_depend_on_frame_rate():
    kick = read_deepmimic(clip_paths()["kick"])
    base = foot_contacts(kick)
    fast = foot_contacts(resample(kick, 120))
    # the same contact share (within a frame or two) and the same labels on common frames
    np.testing.assert_allclose(fast.fraction(), base.fraction(), atol=0.05)
    agree = (fast.feet[::4][: kick.num_frames] == base.feet).mean()
    assert agree > 0.9


def test_floor_is_estimated_not_assumed(walk):
    lifted = Motion(walk.positions_m + [0, 0.37, 0], walk.fps, walk.skeleton, None, walk.source)
    assert foot_contacts(lifted).floor_y_m == pytest.approx(foot_contacts(walk).floor_y_m + 0.37)
    np.testing.assert_array_equal(foot_contacts(lifted).contact, foot_contacts(walk).contact)


def test_hysteresis_holds_state_between_thresholds():
    on = np.array([0, 1, 0, 0, 0, 0, 1, 0], bool)[:, None]
    off = np.array([0, 0, 0, 1, 0, 0, 0, 0], bool)[:, None]
    np.testing.assert_array_equal(hysteresis_labels(on, off)[:, 0], [0, 1, 1, 0, 0, 0, 1, 1])
