"""Hand-computed cases for every metric, NaN handling, the band identity, pops and foot-slide units."""

import argparse
import warnings
from dataclasses import dataclass

import numpy as np
import pytest
from scipy.signal import sosfiltfilt

from bench.metrics import REGISTRY, MetricContext, MetricSettings, band_powers, evaluate
from bench.metrics.bands import frames_needed, lowpass_sos, zero_phase_lowpass
from bench.motion.canonical import CANONICAL_JOINTS, FOOT_JOINTS, JOINT_GROUPS
from bench.motion.series import filtfilt_padlen, true_runs

J = len(CANONICAL_JOINTS)
IX = CANONICAL_JOINTS.index


def value(scores, metric, group="all"):
    hits = [s for s in scores if s.metric == metric and s.group == group]
    assert len(hits) == 1, f"{metric}/{group}: {hits}"
    return hits[0].value


def score(metric, gt, pred, context, group="all"):
    return REGISTRY[metric](gt, pred, context, group).value


def still_pose(frames=10):
    """float[F, 18, 3]: a fixed, non-degenerate canonical pose held for `frames` frames."""
    rng = np.random.default_rng(7)
    pose = rng.normal(0.0, 0.3, (J, 3)) + [0.0, 1.0, 0.0]
    return np.repeat(pose[None], frames, axis=0)


@dataclass(frozen=True)
class Pinhole:
    """Test camera: OpenCV world→camera x_cam = R x + t, focal f px, principal point (cx, cy)."""

    R: np.ndarray
    t: np.ndarray
    f: float = 500.0
    cx: float = 320.0
    cy: float = 240.0

    def project(self, points):
        cam = points @ self.R.T + self.t
        return self.f * cam[..., :2] / cam[..., 2:3] + [self.cx, self.cy]


@dataclass(frozen=True)
class Obs:
    uv_px: np.ndarray
    d_px: np.ndarray
    confidence: np.ndarray


# --- position -------------------------------------------------------------------------------


def test_mpjpe_world_and_groups():
    gt = still_pose()
    pred = gt.copy()
    pred[:, IX("left_wrist"), 0] += 0.036  # 36 mm on one arm joint
    ctx = MetricContext()
    scores = evaluate(gt, pred, ctx, ["mpjpe"])
    assert value(scores, "mpjpe") == pytest.approx(36.0 / J)
    assert value(scores, "mpjpe", "arms") == pytest.approx(36.0 / len(JOINT_GROUPS["arms"]))
    assert value(scores, "mpjpe", "legs") == pytest.approx(0.0)
    assert {s.group for s in scores} == {"all", "torso", "legs", "arms"}


def test_root_alignment_removes_translation_but_not_pose_error():
    gt = still_pose()
    pred = gt + [0.5, -0.2, 0.1]
    ctx = MetricContext()
    assert score("mpjpe", gt, pred, ctx) == pytest.approx(np.linalg.norm([0.5, -0.2, 0.1]) * 1000)
    assert score("mpjpe_root", gt, pred, ctx) == pytest.approx(0.0, abs=1e-9)
    pred[:, IX("head"), 1] += 0.09
    assert score("mpjpe_root", gt, pred, ctx) == pytest.approx(90.0 / J)
    # moving one hip moves the root (mid-hips) by half of it for every joint
    pred = gt.copy()
    pred[:, IX("left_hip"), 0] += 0.02
    err = np.full(J, 10.0)
    err[IX("left_hip")] = 10.0  # the hip itself is 20 mm off, minus the 10 mm root shift
    assert score("mpjpe_root", gt, pred, ctx) == pytest.approx(err.mean())


def test_pa_mpjpe_removes_similarity_transform():
    gt = still_pose()
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # 90 degrees about z
    pred = 1.7 * gt @ rot.T + [3.0, 0.0, -2.0]
    assert score("pa_mpjpe", gt, pred, MetricContext()) == pytest.approx(0.0, abs=1e-9)
    assert score("mpjpe", gt, pred, MetricContext()) > 100.0


def test_pa_mpjpe_reflection_case():
    """A labelled octahedron and its mirror image (x -> -x) cannot be matched by a rotation.

    Centred covariance of gt: diag(1/3, 4/3, 3); of the mirror pair: diag(-1/3, 4/3, 3).
    Without the fix Procrustes would return the mirror and an error of 0. With it, the
    weakest direction (x) is flipped back: R = I, s = (4/3 + 3 - 1/3) / (14/3) = 6/7, and
    the per-joint errors are 13/7, 13/7, 2/7, 2/7, 3/7, 3/7 m: mean 6/7 m."""
    gt = np.array([[[1, 0, 0], [-1, 0, 0], [0, 2, 0], [0, -2, 0], [0, 0, 3], [0, 0, -3]]], dtype=float)
    pred = gt * [-1.0, 1.0, 1.0]
    ctx = MetricContext(joint_names=tuple("abcdef"))
    assert score("pa_mpjpe", gt, pred, ctx) == pytest.approx(6000.0 / 7.0)


def test_n_mpjpe_removes_scale_only():
    gt = still_pose()
    root = gt[:, [IX("left_hip"), IX("right_hip")]].mean(axis=1, keepdims=True)
    pred = root + 2.0 * (gt - root)
    ctx = MetricContext()
    assert score("n_mpjpe", gt, pred, ctx) == pytest.approx(0.0, abs=1e-9)
    expected = np.linalg.norm(gt - root, axis=-1).mean() * 1000  # the root-relative pose, doubled
    assert score("mpjpe_root", gt, pred, ctx) == pytest.approx(expected)


def test_pck_and_auc_hand_computed():
    # three joints, no hips: the root is joint 0. Errors: 0, 100 mm, 200 mm.
    gt = np.zeros((4, 3, 3))
    gt[:, 1, 0], gt[:, 2, 1] = 1.0, 1.0
    pred = gt.copy()
    pred[:, 1, 2] += 0.1
    pred[:, 2, 2] += 0.2
    ctx = MetricContext(joint_names=("a", "b", "c"))
    assert score("pck3d_150", gt, pred, ctx) == pytest.approx(200.0 / 3)
    # thresholds 0, 5, ..., 150 mm: joint a passes all 31, joint b the 11 from 100 mm, joint c none
    assert score("auc_pck3d", gt, pred, ctx) == pytest.approx(100.0 * (31 + 11 + 0) / 93)


# --- skeleton and ambiguity ------------------------------------------------------------------


def test_bone_length_error_and_spread():
    gt = np.zeros((4, 2, 3))
    gt[:, 1, 1] = 0.5  # one 0.5 m bone
    pred = gt.copy()
    pred[:, 1, 1] = [0.51, 0.49, 0.53, 0.47]  # lengths off by 10, 10, 30, 30 mm
    ctx = MetricContext(joint_names=("root", "tip"), bones=[[0, 1]])
    assert score("bone_length_error", gt, pred, ctx) == pytest.approx(20.0)
    assert score("bone_length_spread", gt, pred, ctx) == pytest.approx(np.std([10, -10, 30, -30]))


def test_canonical_bones_belong_to_their_child_group():
    gt = still_pose()
    pred = gt.copy()
    pred[:, IX("left_toe"), 1] += 0.05  # only the ankle->toe bone changes length
    scores = evaluate(gt, pred, MetricContext(), ["bone_length_error"])
    assert value(scores, "bone_length_error", "arms") == pytest.approx(0.0)
    assert value(scores, "bone_length_error", "legs") > 0
    assert value(scores, "bone_length_error", "all") == pytest.approx(
        value(scores, "bone_length_error", "legs") * 8 / (J - 1)
    )


def _direction(deg_towards_z):
    a = np.radians(deg_towards_z)
    return np.array([0.0, np.cos(a), np.sin(a)])


def test_wrong_fork_rate():
    cam = Pinhole(np.eye(3), np.array([0.0, 0.0, 5.0]))  # looks along world +z: depth = z
    gt = np.zeros((2, 3, 3))
    gt[:, 1] = [0.0, 1.0, 0.0]
    gt[:, 2] = gt[:, 1] + 0.5 * _direction(25.0)  # bone 1->2 leans 25 degrees away from the camera
    pred = gt.copy()
    pred[0, 2] = pred[0, 1] + 0.5 * _direction(-25.0)  # frame 0: depth flipped, 50 degrees off
    pred[1, 2] = pred[1, 1] + 0.5 * _direction(-3.0)  # frame 1: depth flipped, only 28 degrees off
    pred[:, 1, 0] += 0.3  # bone 0->1 turns 17 degrees sideways: no depth flip, not a fork
    pred[:, 2, 0] += 0.3
    bones = [[0, 1], [1, 2]]
    ctx = MetricContext(joint_names=("a", "b", "c"), bones=bones, cameras=[cam])
    assert score("wrong_fork_rate", gt, pred, ctx) == pytest.approx(25.0)  # 1 of 2 frames x 2 bones
    strict = MetricContext(
        joint_names=("a", "b", "c"), bones=bones, cameras=[cam], settings=MetricSettings(fork_angle_deg=20.0)
    )
    assert score("wrong_fork_rate", gt, pred, strict) == pytest.approx(50.0)
    side = Pinhole(np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]), np.array([0.0, 0.0, 5.0]))
    both = MetricContext(joint_names=("a", "b", "c"), bones=bones, cameras=[cam, side])
    # a camera looking along x sees bone 1->2's depth (x) unchanged: half the (frame, bone, camera) rate
    assert score("wrong_fork_rate", gt, pred, both) == pytest.approx(12.5)


def test_reprojection_error_px_and_unseen_points():
    cam = Pinhole(np.eye(3), np.array([0.0, 0.0, 4.0]))
    gt = still_pose(3) * 0.2
    pred = gt + [0.02, 0.0, 0.0]  # 2 cm sideways
    uv = cam.project(gt)[:, None]  # [F, 1, J, 2]
    uv[0, 0, 3] = np.nan  # one unseen point
    obs = Obs(uv, np.ones(uv.shape[:3]), np.ones(uv.shape[:3]))
    ctx = MetricContext(cameras=[cam], observations=obs)
    depth = gt[..., 2] + 4.0
    expected = 500.0 * 0.02 / depth  # px per joint and frame
    mask = np.ones_like(expected, dtype=bool)
    mask[0, 3] = False
    assert score("reprojection_error", gt, pred, ctx) == pytest.approx(expected[mask].mean())


def test_failed_frames_hold_the_last_answered_pose():
    """Failed frames are scored holding the last answered pose; mpjpe_answered is the raw number."""
    gt = still_pose(10)
    pred = gt.copy()
    pred[:, IX("head"), 0] += 0.01
    pred[[2, 7]] = np.nan
    pred[5, IX("head"), 0] += 5.0  # a bad frame that stays (not NaN)
    scores = evaluate(gt, pred, MetricContext(fps=30.0), ["failure_rate", "coverage", "mpjpe", "mpjpe_answered"])
    assert value(scores, "failure_rate") == pytest.approx(20.0)
    assert value(scores, "coverage") == pytest.approx(80.0)
    # frames 2 and 7 hold frames 1 and 6 (head 10 mm off): ten frames scored
    assert value(scores, "mpjpe") == pytest.approx((9 * 10.0 + 5010.0) / 10 / J)
    assert value(scores, "mpjpe_answered") == pytest.approx((7 * 10.0 + 5010.0) / 8 / J)
    pred[6] = np.nan  # now frame 6 holds the bad frame 5, and frame 7 holds it too
    assert score("mpjpe", gt, pred, MetricContext()) == pytest.approx((7 * 10.0 + 3 * 5010.0) / 10 / J)
    pred[:3] = np.nan  # frames before the first answer hold the first answered pose (frame 3)
    assert score("mpjpe", gt, pred, MetricContext()) == pytest.approx((7 * 10.0 + 3 * 5010.0) / 10 / J)


def test_a_partly_nan_frame_is_a_failed_frame():
    gt = still_pose(4)
    pred = gt + [0.02, 0.0, 0.0]
    pred[2, 3, 1] = np.nan  # one coordinate: the frame is not answered, the whole pose is held
    pred[1, 5] += [0.0, 0.03, 0.0]
    scores = evaluate(gt, pred, MetricContext(), ["coverage", "mpjpe"])
    assert value(scores, "coverage") == pytest.approx(75.0)
    frame1 = (20.0 * (J - 1) + np.hypot(20.0, 30.0)) / J  # mm: joint 5 is 20 mm x and 30 mm y off
    # frames 0 and 3 are 20 mm off, frame 1 and frame 2 (showing frame 1) frame1
    assert score("mpjpe", gt, pred, MetricContext()) == pytest.approx((2 * 20.0 + 2 * frame1) / 4)


def test_nothing_answered_scores_nan_everywhere():
    from bench.metrics.perf import workload

    gt, _, ctx = workload(300)
    pred = np.full_like(gt, np.nan)
    for s in evaluate(gt, pred, ctx):
        if s.metric == "coverage":
            assert s.value == 0.0
        elif s.metric == "failure_rate":
            assert s.value == 100.0
        else:
            assert np.isnan(s.value), s


def test_temporal_windows_do_not_span_frames_without_truth():
    gt = still_pose(12)
    pred = gt.copy()
    pred[6:, IX("head"), 0] += 0.5  # a 0.5 m step in the error...
    gt[5] = np.nan  # ...behind a frame without ground truth: not scored, windows do not span it
    scores = evaluate(gt, pred, MetricContext(fps=30.0), ["pops_per_min", "accel_error", "jitter_error_rms"])
    assert value(scores, "pops_per_min") == 0.0
    assert value(scores, "accel_error") == pytest.approx(0.0)
    jitter = [s for s in scores if s.metric == "jitter_error_rms" and s.group == "all"][0]
    assert np.isnan(jitter.value) and "needs a valid run" in jitter.detail["reason"]  # runs of 5 and 6 frames


def test_a_held_failed_frame_then_a_jump_is_a_pop():
    """The same step behind a *failed* frame: the frame holds the pose before it, and the jump to the
    next answer is on screen — a pop, as an animator would see it."""
    gt = still_pose(12)
    pred = gt.copy()
    pred[6:, IX("head"), 0] += 0.5
    pred[5] = np.nan
    ctx = MetricContext(fps=30.0)
    scores = evaluate(gt, pred, ctx, ["pops_per_min", "pop_max_jump"])
    assert value(scores, "pops_per_min") == pytest.approx(60.0 / (11 / 30.0))  # one pop in 11 frame steps
    worst = [s for s in scores if s.metric == "pop_max_jump" and s.group == "all"][0]
    assert worst.value == pytest.approx(500.0)
    assert worst.detail["between_frames"] == (5, 6) and worst.detail["joint"] == "head"


# --- acceleration and jerk ---------------------------------------------------------------------


def test_accel_error_units():
    fps = 50.0
    gt = still_pose(8)
    pred = gt.copy()
    pred[4, IX("head"), 1] += 0.01  # one 10 mm spike: second differences 10, -20, 10 mm around it
    ctx = MetricContext(fps=fps)
    windows = (8 - 2) * J
    per_frame = (10 + 20 + 10) / windows
    assert score("accel_error_per_frame", gt, pred, ctx) == pytest.approx(per_frame)
    assert score("accel_error", gt, pred, ctx) == pytest.approx(per_frame / 1000 * fps**2)


def test_jerk_of_a_cubic_is_six_c():
    fps, c = 40.0, 0.3
    t = np.arange(20) / fps
    gt = still_pose(20)
    pred = gt.copy()
    pred[:, :, 0] += c * t[:, None] ** 3  # every joint: x = c t³, so x''' = 6c m/s³
    ctx = MetricContext(fps=fps)
    assert score("jerk", gt, pred, ctx) == pytest.approx(6 * c)
    assert score("jerk_excess", gt, pred, ctx) == pytest.approx(6 * c)  # the still truth has none
    assert score("jerk_excess", gt, gt, ctx) == pytest.approx(0.0)


# --- bands -------------------------------------------------------------------------------------


@pytest.mark.parametrize("n", [1, 2, 3, 5, 17, 40, 300, 2000])
def test_band_identity_on_random_signals(n):
    rng = np.random.default_rng(n)
    # white, random-walk (drift-heavy) and mixed signals
    signals = [
        rng.normal(size=(n, 4, 3)),
        np.cumsum(rng.normal(size=(n, 4, 3)), axis=0),
        rng.normal(size=(n, 4, 3)) + np.sin(np.arange(n) / 60 * 2 * np.pi * 1.0)[:, None, None],
    ]
    for sig in signals:
        p = band_powers(sig, 60.0)
        assert np.allclose(p[:3].sum(axis=0), p[3], rtol=1e-9, atol=1e-12)
        # no band takes a negative share (beyond filter edge effects well inside the 3 % tolerance)
        assert np.all(p[:3].sum(axis=1) >= -0.01 * p[3].sum())


def test_band_identity_through_evaluate_on_random_error():
    rng = np.random.default_rng(3)
    gt = still_pose(600)
    pred = gt + np.cumsum(rng.normal(0, 0.002, gt.shape), axis=0) + rng.normal(0, 0.005, gt.shape)
    pred[[100, 101, 350]] = np.nan
    names = ["drift_rms", "wobble_error_rms", "jitter_error_rms", "error_rms"]
    scores = evaluate(gt, pred, MetricContext(fps=60.0), names)
    for group in JOINT_GROUPS:
        d, w, j, e = (value(scores, m, group) for m in names)
        assert d**2 + w**2 + j**2 == pytest.approx(e**2, rel=0.03)
        assert min(d, w, j) > 0


@pytest.mark.parametrize("freq, band", [(0.25, 0), (3.0, 1), (15.0, 2)])
def test_a_tone_lands_in_its_band(freq, band):
    fps = 60.0
    t = np.arange(1200) / fps
    sig = np.zeros((1200, 1, 3))
    sig[:, 0, 0] = 0.01 * np.sin(2 * np.pi * freq * t)
    p = band_powers(sig, fps)[:, 0]
    assert p[band] / p[3] > 0.97
    # and equals the power of the band-passed signal (band RMS = RMS of the error in the band)
    assert p[band] == pytest.approx(p[3], rel=0.03)


def test_constant_error_is_pure_drift():
    sig = np.full((200, 2, 3), 0.05)
    p = band_powers(sig, 60.0)
    assert p[0] == pytest.approx(p[3], rel=1e-9)
    assert np.abs(p[1:3]).max() < 1e-9 * p[3].max()


def test_true_runs_are_the_maximal_runs_of_true():
    import itertools

    rng = np.random.default_rng(7)
    for mask in (np.zeros(0, bool), np.ones(5, bool), np.zeros(5, bool), rng.random(200) < 0.7):
        at, expected = 0, []
        for value, group in itertools.groupby(mask.tolist()):
            size = len(list(group))
            if value:
                expected.append((at, at + size))
            at += size
        starts, stops = true_runs(mask)
        assert list(zip(starts.tolist(), stops.tolist())) == expected


@pytest.mark.parametrize("order", [2, 4, 6])
def test_filtfilt_padlen_is_sosfiltfilts_default(order):
    x = np.random.default_rng(order).normal(size=(300, 3))
    sos = lowpass_sos(6.0, 60.0, order)
    assert np.array_equal(sosfiltfilt(sos, x, axis=0), sosfiltfilt(sos, x, axis=0, padlen=filtfilt_padlen(sos)))
    assert not np.array_equal(sosfiltfilt(sos, x, axis=0), sosfiltfilt(sos, x, axis=0, padlen=filtfilt_padlen(sos) - 1))


@pytest.mark.parametrize("n", [3, 8, 29, 30, 100])
def test_lowpass_matches_sosfiltfilt(n):
    x = np.random.default_rng(n).normal(size=(n, 6))
    sos = lowpass_sos(6.0, 60.0, 6)
    expected = sosfiltfilt(sos, x, axis=0, padlen=min(filtfilt_padlen(sos), n - 1))
    assert np.allclose(zero_phase_lowpass(x, 6.0, 60.0, 6, short_runs="filter"), expected, atol=1e-12)
    banded = zero_phase_lowpass(x, 6.0, 60.0, 6)
    if n >= frames_needed(6.0, 60.0, 6):  # two periods of 6 Hz at 60 fps, beyond the 21-frame edge padding
        assert np.allclose(banded, expected, atol=1e-12)
    else:  # too short to resolve 6 Hz: the mean is all that is surely below it
        assert np.allclose(banded, x.mean(axis=0))


def test_cutoff_above_nyquist_leaves_band_empty():
    sig = np.random.default_rng(0).normal(size=(50, 1, 3))
    p = band_powers(sig, 10.0, 1.0, 6.0)  # 6 Hz >= Nyquist (5 Hz): no jitter band at 10 fps
    assert p[2].sum() == pytest.approx(0.0, abs=1e-12)
    assert p[:3].sum() == pytest.approx(p[3].sum())


# --- pops ---------------------------------------------------------------------------------------


def _pop_clip(fps, pop_frame_time_s=1.0, smooth_speed_m_s=1.0):
    """2 s of a still pose; error = a smooth 2 Hz sway of the given peak speed on every joint
    plus a one-frame 0.2 m pop of the left elbow at pop_frame_time_s."""
    n = int(round(2.0 * fps)) + 1
    t = np.arange(n) / fps
    gt = still_pose(n)
    pred = gt.copy()
    amp = smooth_speed_m_s / (2 * np.pi * 2.0)
    pred[:, :, 0] += amp * np.sin(2 * np.pi * 2.0 * t)[:, None]
    k = int(round(pop_frame_time_s * fps))
    pred[k, IX("left_elbow")] += [0.0, 0.2, 0.0]
    return gt, pred, k


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_pops_per_minute_independent_of_fps(fps):
    gt, pred, k = _pop_clip(fps)
    ctx = MetricContext(fps=fps)
    scores = evaluate(gt, pred, ctx, ["pops_per_min", "pop_max_jump"])
    assert value(scores, "pops_per_min") == pytest.approx(30.0)  # one pop in 2 s
    worst = [s for s in scores if s.metric == "pop_max_jump" and s.group == "all"][0]
    assert worst.detail["frame"] == k and worst.detail["joint"] == "left_elbow"
    assert value(scores, "pops_per_min", "legs") == 0.0
    # the smooth sway (1 m/s) alone never pops, at any frame rate
    gt, pred, _ = _pop_clip(fps)
    pred[k] = gt[k] + (pred[k - 1] - gt[k - 1] + pred[k + 1] - gt[k + 1]) / 2
    assert score("pops_per_min", gt, pred, ctx) == 0.0


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_pop_threshold_is_a_size(fps):
    gt, pred, _ = _pop_clip(fps, smooth_speed_m_s=3.0)  # a fast sway of the error (10 cm a frame at 30 fps)...
    assert score("pops_per_min", gt, pred, MetricContext(fps=fps)) == pytest.approx(30.0)  # ...is smooth
    ctx = MetricContext(fps=fps, settings=MetricSettings(pop_min_jump_m=0.25))
    assert score("pops_per_min", gt, pred, ctx) == 0.0  # the 0.2 m pop is under 0.25 m, at any frame rate


def test_pop_max_jump_value_and_step_frame():
    gt = still_pose(20)
    pred = gt.copy()
    pred[12:, IX("right_knee"), 2] += 0.25  # a step: the error jumps at frame 12 and stays
    s = REGISTRY["pop_max_jump"](gt, pred, MetricContext(fps=30.0))
    assert s.value == pytest.approx(250.0)
    assert s.detail["frame"] == 12 and s.detail["joint"] == "right_knee"


# --- foot-slide ---------------------------------------------------------------------------------


@pytest.mark.parametrize("fps", [30.0, 60.0])
def test_foot_slide_units(fps):
    n = int(2 * fps)
    t = np.arange(n) / fps
    gt = still_pose(n)
    pred = gt.copy()
    ankle = IX("left_ankle")
    pred[:, ankle, 0] += 0.2 * t  # slides 0.2 m/s along x...
    pred[:, ankle, 1] += 0.5 * t  # ...and rises 0.5 m/s: vertical motion is not slide
    contacts = np.zeros((n, 4), dtype=bool)
    contacts[:, FOOT_JOINTS.index("left_ankle")] = True
    contacts[:, FOOT_JOINTS.index("right_toe")] = True  # a planted, still toe
    ctx = MetricContext(fps=fps, contacts=contacts)
    # mean over the two contact joints: (200 + 0) / 2 mm/s, and per frame 200 / fps / 2 mm/frame
    # (1 %: the low-pass's edge transient on a ramp)
    assert score("foot_slide", gt, pred, ctx) == pytest.approx(100.0, rel=0.01)
    assert score("foot_slide_abs", gt, pred, ctx) == pytest.approx(100.0, rel=0.01)
    assert score("foot_slide_per_frame", gt, pred, ctx) == pytest.approx(100.0 / fps, rel=1e-9)
    # motion outside contact frames is not slide
    contacts[:, FOOT_JOINTS.index("left_ankle")] = False
    ctx = MetricContext(fps=fps, contacts=contacts)
    assert score("foot_slide", gt, pred, ctx) == pytest.approx(0.0, abs=1e-9)


def test_foot_slide_relative_to_a_moving_truth():
    fps, n = 60.0, 120
    t = np.arange(n) / fps
    gt = still_pose(n)
    gt[:, IX("left_toe"), 2] += 0.1 * t  # the true toe creeps 0.1 m/s while labelled in contact
    contacts = np.zeros((n, 4), dtype=bool)
    contacts[:, FOOT_JOINTS.index("left_toe")] = True
    ctx = MetricContext(fps=fps, contacts=contacts)
    assert score("foot_slide", gt, gt, ctx) == pytest.approx(0.0, abs=1e-9)
    assert score("foot_slide_abs", gt, gt, ctx) == pytest.approx(100.0, rel=0.01)


# --- registry and evaluate ----------------------------------------------------------------------


def test_registry_declarations():
    units = {m.unit for m in REGISTRY.values()}
    assert units <= {"mm", "mm/frame^2", "m/s^2", "m/s^3", "mm/s", "mm/frame", "deg", "px", "%", "1/min", "ms"}
    assert all(unit.isascii() for unit in units)  # the results table's units are ASCII (display: board.display_unit)
    assert REGISTRY["pck3d_150"].higher_is_better and not REGISTRY["mpjpe"].higher_is_better
    assert REGISTRY["foot_slide"].needs == {"fps", "contacts"}
    assert REGISTRY["reprojection_error"].needs == {"cameras", "observations"}


def test_evaluate_skips_unmet_needs_and_rejects_explicit_ones():
    gt = still_pose(20)
    scores = evaluate(gt, gt, MetricContext())
    names = {s.metric for s in scores}
    assert "mpjpe" in names and "foot_slide" not in names and "jitter_rms" not in names
    with pytest.raises(ValueError, match="contacts"):
        evaluate(gt, gt, MetricContext(fps=30.0), ["foot_slide"])
    with pytest.raises(ValueError, match="unknown metric"):
        evaluate(gt, gt, MetricContext(), ["nope"])
    with pytest.raises(ValueError, match=r"\[F, J, 3\]"):
        evaluate(gt, gt[:, :5], MetricContext())


def test_perfect_prediction_scores_zero_error():
    from bench.metrics.perf import workload

    gt, _, ctx = workload(300)
    for s in evaluate(gt, gt, ctx):
        if s.metric in ("pck3d_150", "auc_pck3d", "coverage"):
            assert s.value == pytest.approx(100.0)
        elif s.metric in ("jerk", "foot_slide_abs", "foot_slide_per_frame", "bone_length_spread", "reprojection_error"):
            assert s.value >= 0  # properties of the truth itself / of observation noise
        elif s.metric == "pop_max_jump":
            assert s.value == pytest.approx(0.0, abs=1e-6)
        else:
            assert s.value == pytest.approx(0.0, abs=1e-6), s


# --- selftest and CLI ---------------------------------------------------------------------------


def test_selftest_passes_on_the_default_clip():
    from bench.metrics.selftest import DOMINANCE, OWN_METRIC, run_selftest, selftest_result

    response, passed = run_selftest()
    assert passed
    assert list(response.index) == list(OWN_METRIC)
    assert OWN_METRIC["lowpass"] == "damping"
    result = selftest_result()
    assert result.dominance == DOMINANCE == 5.0
    assert "spin" in result.clip and "120 fps" in result.clip  # a shipped clip
    assert result.response.loc["lowpass", "pops_per_min"] == 0.0
    for artefact, row in result.normalised.iterrows():  # the normalised matrix, off the diagonal
        for metric, v in row.items():
            if metric != OWN_METRIC[artefact] and (artefact, metric) != ("lowpass", "foot_slide"):
                assert abs(v) <= 1 / DOMINANCE, (artefact, metric, v)
    assert result.normalised.loc["lowpass", "foot_slide"] > 0  # over-filtering causes foot-slide (seed)


def test_selftest_refuses_a_clip_too_short_for_the_bands():
    from bench.metrics.selftest import selftest_result

    with pytest.raises(ValueError, match="at least 2 s"):
        selftest_result(_walk120())  # 1.3 s: no resolved drift band


def test_selftest_passes_on_cmu_walking_with_the_same_threshold(cmu_dir):
    from bench.metrics.selftest import selftest_result
    from bench.motion import resample, to_canonical
    from bench.motion.bvh import read_bvh

    gt = to_canonical(resample(read_bvh(cmu_dir / "131_01.bvh"), 60.0))
    result = selftest_result(gt)
    assert result.passed, [text for text, ok in result.checks if not ok]
    assert result.dominance == 5.0


def test_selftest_fails_when_a_metric_is_blind(monkeypatch):
    """The selftest must notice a metric that stops responding to its artefact."""
    import bench.metrics.pops as pops
    from bench.metrics.base import REGISTRY as registry
    from bench.metrics.selftest import selftest_result

    blind = registry["pops_per_min"].__class__(
        **{**registry["pops_per_min"].__dict__, "compute": lambda ws, joints: 0.0}
    )
    monkeypatch.setitem(registry, "pops_per_min", blind)
    assert not selftest_result().passed
    assert pops.pops_per_min  # the real function is untouched


def test_selftest_fails_when_damping_is_blind(monkeypatch):
    from bench.metrics.base import REGISTRY as registry
    from bench.metrics.selftest import selftest_result

    blind = registry["damping"].__class__(**{**registry["damping"].__dict__, "compute": lambda ws, joints: 0.0})
    monkeypatch.setitem(registry, "damping", blind)
    failed = [text for text, ok in selftest_result().checks if not ok]
    assert failed and all("damping" in text for text in failed)


def _walk120():
    from bench.motion import resample, to_canonical
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return to_canonical(resample(read_deepmimic(clip_paths()["walk"]), 120.0))


def test_cli_registers_metrics_subcommand(capsys):
    from bench.cli.metrics import register_cli

    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["metrics", "--list"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "foot_slide" in out and "mm/s" in out
    assert parser.parse_args(["metrics", "--selftest"]).selftest == []  # the shipped clips only
    assert parser.parse_args(["metrics", "--selftest", "a.bvh"]).selftest == ["a.bvh"]
    assert parser.parse_args(["metrics", "--list"]).selftest is None


def test_band_identity_on_a_real_clip(cmu_dir):
    from bench.motion import resample, to_canonical
    from bench.motion.bvh import read_bvh

    gt = to_canonical(resample(read_bvh(cmu_dir / "131_01.bvh"), 60.0))
    rng = np.random.default_rng(0)
    pred = gt.positions_m + np.cumsum(rng.normal(0, 0.001, gt.positions_m.shape), axis=0)
    pred += rng.normal(0, 0.004, pred.shape)
    pred[rng.random(gt.num_frames) < 0.02] = np.nan
    ctx = MetricContext.for_motion(gt)
    scores = evaluate(gt.positions_m, pred, ctx)
    d, w, j, e = (value(scores, m) for m in ("drift_rms", "wobble_error_rms", "jitter_error_rms", "error_rms"))
    assert d**2 + w**2 + j**2 == pytest.approx(e**2, rel=0.03)


def test_lowpass_runs_matches_per_run_lowpass():
    """The batched (zero-padded, per-column reversed) filter equals zero_phase_lowpass run by run."""
    from bench.metrics.bands import lowpass_runs, zero_phase_lowpass

    rng = np.random.default_rng(3)
    signal = rng.normal(size=(3000, 4, 3)).cumsum(axis=0)
    runs = [(0, 2), (5, 40), (40, 400), (410, 1200), (1200, 1203), (1210, 3000)]
    for cutoff, mode in ((1.0, "mean"), (6.0, "mean"), (2.0, "filter"), (40.0, "mean")):
        batched = lowpass_runs(signal, runs, cutoff, 60.0, 6, short_runs=mode)
        for (a, b), y in zip(runs, batched):
            ref = zero_phase_lowpass(signal[a:b], cutoff, 60.0, 6, short_runs=mode)
            np.testing.assert_allclose(y, ref, rtol=1e-12, atol=1e-12 * np.abs(ref).max())


def test_horn_procrustes_matches_svd_including_reflections():
    """The Horn-quaternion PA-MPJPE fit equals the SVD (Umeyama, reflection-fixed) one to 1e-9,
    on random point sets, mirrored ones (the reflection case) and near-collinear ones (SVD fallback)."""
    from bench.metrics.position import procrustes_errors, similarity_procrustes

    rng = np.random.default_rng(7)
    n, j = 3000, 18
    source = rng.normal(size=(n, j, 3))
    target = rng.normal(size=(n, j, 3))
    mirror = np.arange(n) % 3 == 0  # a noisy mirror image: the best orthogonal map is a reflection
    target[mirror] = source[mirror] * [-1.0, 1.0, 1.0] * 1.3 + rng.normal(scale=0.05, size=(mirror.sum(), j, 3))
    similar = np.arange(n) % 3 == 1  # a noisy similarity transform
    target[similar] = (
        0.7 * source[similar] @ np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]).T
        + 2.0
        + rng.normal(scale=0.01, size=(similar.sum(), j, 3))
    )
    source[-5:] = np.linspace(0, 1, j)[None, :, None] * [1.0, 2.0, 3.0]  # collinear: degenerate rotation
    reference = np.linalg.norm(similarity_procrustes(source, target) - target, axis=-1)
    np.testing.assert_allclose(procrustes_errors(source, target), reference, rtol=1e-9, atol=1e-12)


# --- the batched, time-last fast paths against their per-run references ------------------------


def _runs_with_gaps(lengths):
    """(start, stop) runs of the given lengths, one failed frame between neighbours."""
    runs, start = [], 0
    for m in lengths:
        runs.append((start, start + m))
        start += m + 1
    return runs


@pytest.mark.parametrize("fps", [60.0, 120.0, 10.0, 30.0])
def test_run_lowpasses_match_per_run_band_signals(fps):
    """All runs and both cut-offs batched = `band_signals` run by run (short runs take their mean;
    at 10 fps the 6 Hz cut-off is at Nyquist and leaves the jitter band empty)."""
    from bench.metrics.bands import band_signals, run_lowpasses

    rng = np.random.default_rng(11)
    lengths = [1, 2, 5, 21, 22, 29, 30, 31, 60, 179, 180, 181, 361, 400, 1000, 3]
    x = rng.normal(size=(6, sum(lengths))).cumsum(axis=1) * 1e-3 + 0.01  # [C, n], m
    low, below = run_lowpasses(x, _runs_with_gaps(lengths), fps, 1.0, 6.0, 6)
    off = 0
    for m in lengths:
        ref = band_signals(x[:, off : off + m].T, fps, 1.0, 6.0, 6)  # [m, C] each
        got = (low[:, off : off + m], (below - low)[:, off : off + m], (x - below)[:, off : off + m])
        for r, g in zip(ref, got):
            np.testing.assert_allclose(g.T, r, rtol=1e-12, atol=1e-14 * np.abs(x).max())
        off += m


def test_smooth_runs_equals_lowpass_runs_bitwise():
    """The time-last batched smoothing (foot-slide) reproduces lowpass_runs(short_runs="filter") exactly."""
    from bench.metrics.bands import lowpass_runs, smooth_runs

    rng = np.random.default_rng(5)
    lengths = [1, 2, 3, 4, 10, 21, 22, 23, 50, 51, 300, 2, 700]
    x = rng.normal(size=(5, sum(lengths))).cumsum(axis=1)  # [C, n]
    got = smooth_runs(x, np.array(lengths), 2.0, 60.0, 6)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    ref = lowpass_runs(x.T, [(o, o + m) for o, m in zip(offsets, lengths)], 2.0, 60.0, 6, short_runs="filter")
    np.testing.assert_array_equal(got, np.concatenate(ref).T)


def test_count_below_equals_searchsorted():
    """The AUC's threshold count is np.searchsorted(side="left"), also at and next to every threshold."""
    from bench.metrics.position import count_below

    rng = np.random.default_rng(2)
    for steps, top in ((31, 150.0), (2, 1.0), (7, 0.3), (101, 149.99)):
        thr = np.linspace(0.0, top, steps)
        v = np.concatenate(
            [
                rng.uniform(-10.0, 1.5 * top, 10000),
                thr,
                np.nextafter(thr, np.inf),
                np.nextafter(thr, -np.inf),
                [-1e300, 1e300, 0.0, -0.0],
            ]
        )
        np.testing.assert_array_equal(count_below(thr, v), np.searchsorted(thr, v, side="left"))


def test_valid_windows_are_the_valid_frame_windows():
    """Windows counted on the valid frames alone are exactly the all-valid windows of the clip."""
    from bench.metrics.base import Workspace

    rng = np.random.default_rng(4)
    gt = rng.normal(size=(400, J, 3))
    pred = gt + rng.normal(scale=0.01, size=gt.shape)
    pred[rng.random(400) < 0.1] = np.nan  # failed frames: held, scored
    gt[rng.random(400) < 0.1] = np.nan  # frames without truth: the gaps between valid runs
    ws = Workspace(gt, pred, MetricContext(fps=60.0))
    frames = ws.valid_frames()
    for width in (2, 3, 4):
        full = ws.window_valid(width)  # [F - width + 1], window start frames
        np.testing.assert_array_equal(frames[: len(frames) - width + 1][ws.valid_windows(width)], np.flatnonzero(full))
    np.testing.assert_array_equal(ws.valid, np.isfinite(gt).all(axis=(1, 2)))  # failed frames are scored
    held = pred.copy()
    for f in range(1, 400):  # the hold policy, frame by frame
        if np.isnan(held[f]).any():
            held[f] = held[f - 1]
    held[: np.flatnonzero(~np.isnan(pred).any(axis=(1, 2)))[0]] = pred[~np.isnan(pred).any(axis=(1, 2))][0]
    np.testing.assert_array_equal(ws.pred, held)
    jumps = np.linalg.norm(np.diff(held - gt, axis=0), axis=-1)  # the error jumps, by their definition
    jumps[~ws.window_valid(2)] = 0.0
    from bench.metrics.pops import pop_steps

    no_delay = np.arange(0)  # an empty group: no delay removed
    np.testing.assert_allclose(pop_steps(ws, no_delay)[1], jumps, rtol=1e-14, atol=0)


def test_threaded_evaluate_gives_the_same_scores_as_one_thread(monkeypatch):
    """Families run concurrently by default; the scores (values, details, order) are the same bytes."""
    from bench.metrics.perf import workload

    gt, pred, ctx = workload(frames=1500, seed=3)
    one = evaluate(gt, pred, ctx, threads=1)
    for threads in (2, 4):
        many = evaluate(gt, pred, ctx, threads=threads)
        assert [(s.metric, s.group, s.unit) for s in many] == [(s.metric, s.group, s.unit) for s in one]
        np.testing.assert_array_equal([s.value for s in many], [s.value for s in one])
        assert [s.detail for s in many] == [s.detail for s in one]
    monkeypatch.setenv("MOCAPBENCH_METRIC_THREADS", "zero")
    with pytest.raises(ValueError, match="MOCAPBENCH_METRIC_THREADS"):
        evaluate(gt, pred, ctx)


def test_memo_computes_once_when_threads_race():
    """Several threads asking for one shared quantity: one computes it, the others wait for it."""
    import threading
    import time as _time

    from bench.metrics.base import Workspace

    ws = Workspace(np.zeros((5, J, 3)), np.zeros((5, J, 3)), MetricContext(fps=60.0))
    calls = []

    def slow():
        calls.append(1)
        _time.sleep(0.05)
        return len(calls)

    results = []
    threads = [threading.Thread(target=lambda: results.append(ws.memo("shared", slow))) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert calls == [1] and results == [1] * 6
