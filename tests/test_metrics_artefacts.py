"""The artefact metrics as the seed means them: added vs removed band motion (jitter, wobble,
damping), pops as impossible one-frame moves, and failed frames that count."""

import warnings

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from bench.metrics import REGISTRY, MetricContext, MetricSettings, band_signals, evaluate
from bench.metrics.bands import band_power_share
from bench.metrics.base import Workspace, hold_failed_frames
from bench.metrics.temporal import follow_split
from test_metrics import IX, J, score, value  # noqa: F401 - shared helpers


def still_pose(frames):
    rng = np.random.default_rng(7)
    pose = rng.normal(0.0, 0.3, (J, 3)) + [0.0, 1.0, 0.0]
    return np.repeat(pose[None], frames, axis=0)


def lowpass(x, cutoff_hz, fps):
    """The seed's over-filtering: 2nd-order Butterworth, zero phase (scipy filtfilt)."""
    b, a = butter(2, cutoff_hz, btype="low", fs=fps)
    return filtfilt(b, a, x, axis=0)


def kick():
    from bench.motion import to_canonical
    from bench.motion.catalog import find_clip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return to_canonical(find_clip("kick").load())


def tone_clip(fps=60.0, seconds=4.0, hz=15.0, amplitude=0.02):
    """A still pose whose right wrist shakes at `hz` along x (the jitter band at 15 Hz)."""
    n = int(fps * seconds)
    gt = still_pose(n)
    gt[:, IX("right_wrist"), 0] += amplitude * np.sin(2 * np.pi * hz * np.arange(n) / fps)
    return gt


BANDS = ["jitter_rms", "wobble_rms", "damping", "damping_mid", "jitter_error_rms"]


# --- added vs removed -------------------------------------------------------------------------


@pytest.mark.parametrize("gain", [0.0, 0.25, 0.6, 1.0])
def test_a_uniform_loss_of_the_high_band_is_damping_not_jitter(gain):
    """pred keeps a share G of the truth's 15 Hz shake: damping = 100 (1 - G) %, nothing added."""
    gt = tone_clip()
    pred = still_pose(gt.shape[0]) + gain * (gt - still_pose(gt.shape[0]))
    scores = evaluate(gt, pred, MetricContext(fps=60.0), BANDS)
    assert value(scores, "damping") == pytest.approx(100.0 * (1.0 - gain), abs=1e-4)
    assert value(scores, "jitter_rms") == pytest.approx(0.0, abs=1e-6)
    assert value(scores, "wobble_rms") == pytest.approx(0.0, abs=1e-6)
    if gain < 1:  # the error is all in the jitter band, but none of it was added
        assert value(scores, "jitter_error_rms") > 1.0


def test_amplifying_the_truths_high_band_is_added_motion():
    """pred = 1.5 x the truth's shake: the extra half is added (jitter), nothing is lost.
    RMS per joint-frame of 0.5 x a 20 mm tone on one of 18 joints: 0.5 · 20/√2 /√18 mm."""
    gt = tone_clip()
    still = still_pose(gt.shape[0])
    pred = still + 1.5 * (gt - still)
    scores = evaluate(gt, pred, MetricContext(fps=60.0), BANDS)
    assert value(scores, "damping") == 0.0
    g_high = band_signals(gt - still, 60.0)[2]  # the truth's own band signal (edges included)
    expected = 0.5 * 1000 * np.sqrt((g_high**2).sum() / (gt.shape[0] * J))
    assert value(scores, "jitter_rms") == pytest.approx(expected, rel=1e-6)
    assert expected == pytest.approx(0.5 * 20 / np.sqrt(2) / np.sqrt(J), rel=0.01)


def test_noise_on_a_still_truth_is_all_added():
    """The truth does not move: the prediction's band signal is all added, exactly the band-passed
    error, and there is nothing to lose (damping 0)."""
    rng = np.random.default_rng(0)
    gt = still_pose(600)
    pred = gt + rng.normal(0.0, 0.004, gt.shape)
    scores = evaluate(gt, pred, MetricContext(fps=60.0), BANDS + ["wobble_error_rms"])
    _, mid, high = band_signals(pred - gt, 60.0)
    assert value(scores, "jitter_rms") == pytest.approx(1000 * np.sqrt((high**2).sum() / (600 * J)), rel=1e-9)
    assert value(scores, "wobble_rms") == pytest.approx(1000 * np.sqrt((mid**2).sum() / (600 * J)), rel=1e-9)
    assert value(scores, "damping") == 0.0 and value(scores, "damping_mid") == 0.0
    # and inside the bands, the added RMS is the error-band RMS (band energy ≈ band power)
    assert value(scores, "jitter_rms") == pytest.approx(value(scores, "jitter_error_rms"), rel=0.03)


def test_single_gain_model_by_hand():
    """follow_taps = 0 is the plain split pred_b = α gt_b + r_b: check it against a hand least squares."""
    rng = np.random.default_rng(1)
    n, fps = 400, 60.0
    t = np.arange(n) / fps
    gt = still_pose(n)
    gt[:, :, 1] += 0.03 * np.sin(2 * np.pi * 9.0 * t)[:, None] * rng.uniform(0.5, 1.5, J)
    pred = gt + rng.normal(0.0, 0.002, gt.shape)
    pred[:, :, 1] -= 0.012 * np.sin(2 * np.pi * 9.0 * t)[:, None]  # a partial loss of the shake
    ctx = MetricContext(fps=fps, settings=MetricSettings(follow_taps=0))
    g = band_signals(gt, fps)[2]
    p = band_signals(pred, fps)[2]
    alpha = np.einsum("nji,nji->j", p, g) / np.einsum("nji,nji->j", g, g)
    r = p - alpha[None, :, None] * g
    gnorm = np.sqrt(np.einsum("nji,nji->j", g, g))
    added = np.einsum("nji,nji->j", r, r) + (np.maximum(alpha - 1, 0) * gnorm) ** 2
    removed = (np.maximum(1 - alpha, 0) * gnorm) ** 2
    # the chance loss: the residual's power per degree of freedom of the band (3 n x its power share, less α)
    chance = np.einsum("nji,nji->j", r, r) / (3 * n * band_power_share("high", fps, 1.0, 6.0, 6) - 1)
    assert (alpha < 1).all() and (alpha > 0).all()
    scores = evaluate(gt, pred, ctx, BANDS)
    assert value(scores, "jitter_rms") == pytest.approx(1000 * np.sqrt(added.sum() / (n * J)), rel=1e-6)
    expected = 100 * np.sqrt((removed.sum() - chance.sum()) / (gnorm**2).sum())
    assert value(scores, "damping") == pytest.approx(expected, rel=1e-6)


def _explicit_split(g, e, taps, spacing):
    """follow_split's six sums for one run, by an explicit least squares: regressors u_0 = g,
    u_k[t] = ĝ[t - k spacing] + ĝ[t + k spacing] (ĝ: g odd-reflected past both ends), per joint."""
    m = g.shape[-1]
    pad = taps * spacing
    ext = (
        np.concatenate([2 * g[..., :1] - g[..., pad:0:-1], g, 2 * g[..., -1:] - g[..., -2 : -pad - 2 : -1]], axis=-1)
        if pad
        else g
    )
    out = []
    for j in range(g.shape[1]):
        cols = [g[:, j]]
        for k in range(1, taps + 1):
            d = k * spacing
            cols.append(ext[:, j, pad - d : pad - d + m] + ext[:, j, pad + d : pad + d + m])
        u = np.stack([c.ravel() for c in cols], axis=1)  # [3 m, K + 1]
        p = (g[:, j] + e[:, j]).ravel()  # the prediction's band signal
        alpha, *_ = np.linalg.lstsq(u, p, rcond=None)
        q = u @ alpha
        r = p - q
        gn, qn = np.linalg.norm(g[:, j]), np.linalg.norm(q)
        out.append(
            [
                gn**2,
                np.sum(e[:, j] ** 2),
                r @ r,
                np.sum((q - g[:, j].ravel()) ** 2),
                r @ r + max(qn - gn, 0.0) ** 2,
                max(gn - qn, 0.0) ** 2,
            ]
        )
    return np.array(out).T  # [6, J]


@pytest.mark.parametrize("taps, spacing", [(0, 1), (2, 1), (4, 1), (4, 4)])
def test_band_split_against_an_explicit_least_squares(taps, spacing):
    """follow_split's Gram-matrix path = the split computed by hand (lstsq on explicit regressors), and
    ‖e_b‖² = ‖r_b‖² + ‖q_b - gt_b‖²; added² + removed² <= ‖e_b‖² (the rest is reshaped)."""
    rng = np.random.default_rng(2)
    m = 300
    t = np.arange(m) / 60.0
    g = rng.normal(size=(3, 4, m)).cumsum(axis=-1) * 1e-3 + 0.02 * np.sin(2 * np.pi * 9 * t)
    e = rng.normal(size=g.shape) * 1e-3 - 0.4 * g + 0.1 * np.roll(g, 2, axis=-1)  # lost, shifted, added
    got = follow_split(g, e, np.array([m]), taps, spacing, share=0.5)
    np.testing.assert_allclose(got[:6], _explicit_split(g, e, taps, spacing), rtol=1e-7, atol=1e-15)
    truth, energy, resid, shape, added, removed, chance = got
    np.testing.assert_allclose(chance, resid / (3 * m * 0.5 - taps - 1), rtol=1e-12)  # per degree of freedom
    np.testing.assert_allclose(resid + shape, energy, rtol=1e-12)
    assert np.all(added + removed <= energy * (1 + 1e-9)) and np.all(removed > 0)


def test_band_split_sums_over_runs():
    rng = np.random.default_rng(5)
    lengths = np.array([3, 17, 40, 250])
    g = rng.normal(size=(3, 2, lengths.sum())).cumsum(axis=-1) * 1e-3
    e = rng.normal(size=g.shape) * 1e-3 + 0.3 * g
    got = follow_split(g, e, lengths, 4, 2)[:6]
    expected, off = np.zeros((6, 2)), 0
    for m in lengths:  # runs too short for the kernel (under 4 K Δ frames) use fewer taps
        expected += _explicit_split(g[..., off : off + m], e[..., off : off + m], min(4, m // 8), 2)
        off += m
    np.testing.assert_allclose(got, expected, rtol=1e-7, atol=1e-15)


def test_split_is_independent_of_how_the_world_is_turned():
    """One kernel for the three axes: rotating truth and prediction together changes nothing."""
    motion = kick()
    gt = motion.positions_m
    pred = lowpass(gt, 6.0, motion.fps) + np.random.default_rng(3).normal(0.0, 0.003, gt.shape)
    c, s = np.cos(0.7), np.sin(0.7)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]) @ np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])
    ctx = MetricContext(fps=motion.fps)
    before = evaluate(gt, pred, ctx, BANDS)
    after = evaluate(gt @ rot.T, pred @ rot.T, ctx, BANDS)
    np.testing.assert_allclose([x.value for x in after], [x.value for x in before], rtol=1e-7, atol=1e-9)


def test_over_filtering_is_damping_and_noise_is_jitter_on_the_kick():
    """The seed's karate kick: low-passing it removes its crispness (damping, growing as the cut-off
    falls) and adds almost nothing (jitter at most 10 % of 5 mm white noise's); noise adds, removes ~0."""
    motion = kick()
    gt, fps = motion.positions_m, motion.fps
    ctx = MetricContext.for_motion(motion)
    noise = {
        s.metric: s.value
        for s in evaluate(gt, gt + np.random.default_rng(0).normal(0, 0.005, gt.shape), ctx, BANDS + ["pops_per_min"])
        if s.group == "all"
    }
    assert noise["damping"] < 5.0 and noise["jitter_rms"] > 5.0
    damping = []
    for cutoff in (10.0, 6.0, 3.0):
        got = {
            s.metric: s.value
            for s in evaluate(gt, lowpass(gt, cutoff, fps), ctx, BANDS + ["pops_per_min"])
            if s.group == "all"
        }
        assert got["pops_per_min"] == 0.0
        assert got["jitter_rms"] <= 0.1 * noise["jitter_rms"], (cutoff, got)
        damping.append(got["damping"])
    assert 0 < damping[0] < damping[1] < damping[2] <= 100.0


# --- pops -------------------------------------------------------------------------------------


def fast_truth(fps=30.0, seconds=3.0, speed_m_s=4.0):
    """A still pose whose left ankle swings along x at up to `speed_m_s` (4 m/s: 13 cm a frame at 30 fps)."""
    n = int(fps * seconds)
    t = np.arange(n) / fps
    gt = still_pose(n)
    hz = 1.5
    gt[:, IX("left_ankle"), 0] += speed_m_s / (2 * np.pi * hz) * np.sin(2 * np.pi * hz * t)
    return gt, t


def test_a_smooth_lag_behind_a_fast_truth_is_not_a_pop():
    gt, _ = fast_truth()
    lagged = np.concatenate([np.repeat(gt[:1], 3, axis=0), gt[:-3]])  # 100 ms behind, error up to 0.4 m
    ctx = MetricContext(fps=30.0)
    assert score("pops_per_min", gt, lagged, ctx) == 0.0
    assert score("pops_per_min", gt, lowpass(gt, 2.0, 30.0), ctx) == 0.0
    old_style = np.linalg.norm(np.diff(lagged - gt, axis=0), axis=-1).max()  # the error does jump a lot
    assert old_style > 2.0 / 30.0
    motion = kick()  # the real kick, one and two frames late: its fastest steps come later, no pop
    for lag in (1, 2):
        late = np.concatenate([np.repeat(motion.positions_m[:1], lag, axis=0), motion.positions_m[:-lag]])
        assert score("pops_per_min", motion.positions_m, late, MetricContext(fps=motion.fps)) == 0.0


def test_a_step_a_spike_and_a_fork_flip_pop():
    gt, _ = fast_truth()
    ctx = MetricContext(fps=30.0)
    minutes = (gt.shape[0] - 1) / 30.0 / 60.0
    step = gt.copy()
    step[40:, IX("right_knee"), 2] += 0.15  # 0.15 m in one frame = 4.5 m/s
    assert score("pops_per_min", gt, step, ctx) == pytest.approx(1 / minutes)
    spike = gt.copy()
    # across the path of the fast-moving ankle (0.13 m a frame at frame 50): out and back, one event
    spike[50, IX("left_ankle")] += [0.0, 0.25, 0.0]
    assert np.linalg.norm(gt[51, IX("left_ankle")] - gt[50, IX("left_ankle")]) > 0.13
    scores = evaluate(gt, spike, ctx, ["pops_per_min", "pop_max_jump"])
    assert value(scores, "pops_per_min") == pytest.approx(1 / minutes)
    worst = [s for s in scores if s.metric == "pop_max_jump" and s.group == "all"][0]
    assert worst.detail["frame"] == 50 and worst.detail["joint"] == "left_ankle"
    assert worst.value == pytest.approx(250.0)
    smaller = gt.copy()  # a 2 cm spike is under the 3 cm a pop must jump, however fast the joint moves
    smaller[50, IX("left_ankle")] += [0.0, 0.02, 0.0]
    assert score("pops_per_min", gt, smaller, ctx) == 0.0
    # a fork flip: the forearm's depth mirrors about the elbow for frames 30-59, then flips back
    flip = gt.copy()
    elbow, wrist = IX("left_elbow"), IX("left_wrist")
    bone = gt[30:60, wrist] - gt[30:60, elbow]
    flip[30:60, wrist] = gt[30:60, elbow] + bone * [1.0, 1.0, -1.0]
    assert abs(bone[0, 2]) > 0.05  # a real depth flip, large in one frame
    assert score("pops_per_min", gt, flip, ctx) == pytest.approx(2 / minutes)


def test_a_pop_is_a_jump_of_the_error_and_of_the_prediction():
    """Hand case at 30 fps: the prediction's head jumps 0.10 m in one frame. The truth jumping 0.08 m
    there too leaves an error jump of 0.02 m: no pop; 0.05 m leaves 0.05 m: a pop. The truth jumping
    0.10 m under a still prediction makes the same error jump, but the prediction did not move: no pop."""
    n = 20
    ctx = MetricContext(fps=30.0)
    for truth_step, pred_step, pops in ((0.08, 0.10, False), (0.05, 0.10, True), (0.10, 0.0, False)):
        gt = still_pose(n)
        gt[10:, IX("head"), 0] += truth_step
        pred = still_pose(n)
        pred[10:, IX("head"), 0] += pred_step
        assert (score("pops_per_min", gt, pred, ctx) > 0) == pops, (truth_step, pred_step)


def test_a_pop_at_the_start_of_a_run_is_found():
    gt = still_pose(30)
    pred = gt.copy()
    pred[1:, IX("head"), 1] += 0.3  # a step on the very first frame step
    s = REGISTRY["pop_max_jump"](gt, pred, MetricContext(fps=30.0))
    assert s.value == pytest.approx(300.0) and s.detail["between_frames"] == (0, 1)


def test_no_pop_means_a_zero_largest_pop():
    gt, _ = fast_truth()
    s = REGISTRY["pop_max_jump"](gt, gt, MetricContext(fps=30.0))
    assert s.value == 0.0 and s.detail == {}


# --- failures count -----------------------------------------------------------------------------


def test_hold_failed_frames():
    pred = np.arange(6, dtype=float)[:, None, None] * np.ones((6, 2, 3))
    answered = np.array([False, True, False, False, True, False])
    held = hold_failed_frames(pred, answered)
    np.testing.assert_array_equal(held[:, 0, 0], [1, 1, 1, 1, 4, 4])
    assert hold_failed_frames(pred, np.ones(6, bool)) is pred


def test_answering_only_the_given_first_frame_scores_far_worse_than_an_honest_method():
    """The initial pose is the truth at frame 0: answering it alone used to score MPJPE 0.00 mm.
    Held over the clip as an animation would show it, it is far worse than a noisy complete answer."""
    motion = kick()
    gt = motion.positions_m
    ctx = MetricContext.for_motion(motion)
    first_only = np.full_like(gt, np.nan)
    first_only[0] = gt[0]
    honest = gt + np.random.default_rng(0).normal(0.0, 0.02, gt.shape)  # 20 mm per axis, every frame
    cheat = {s.metric: s.value for s in evaluate(gt, first_only, ctx) if s.group == "all"}
    fair = {s.metric: s.value for s in evaluate(gt, honest, ctx) if s.group == "all"}
    assert cheat["mpjpe_answered"] == 0.0  # the raw number still says so, beside its coverage
    assert cheat["coverage"] == pytest.approx(100.0 / gt.shape[0])
    assert fair["coverage"] == 100.0 and fair["mpjpe_answered"] == fair["mpjpe"]
    assert cheat["mpjpe"] > 5 * fair["mpjpe"]
    assert cheat["mpjpe"] == pytest.approx(1000 * np.linalg.norm(gt - gt[:1], axis=-1).mean())
    assert cheat["pck3d_150"] < fair["pck3d_150"]
    assert cheat["damping"] == pytest.approx(100.0)  # a held pose loses all of the kick's motion


def test_coverage_counts_frames_with_a_truth():
    gt = still_pose(10)
    gt[[0, 9]] = np.nan  # no truth: not scored, not counted
    pred = still_pose(10)
    pred[[1, 5]] = np.nan
    scores = evaluate(gt, pred, MetricContext(), ["coverage", "failure_rate"])
    assert value(scores, "coverage") == pytest.approx(75.0)
    assert value(scores, "failure_rate") == pytest.approx(25.0)


def test_workspace_scores_held_frames_and_keeps_the_raw_prediction():
    gt = still_pose(5)
    pred = gt + 0.01
    pred[2] = np.nan
    ws = Workspace(gt, pred, MetricContext())
    assert ws.valid.all() and not ws.answered[2]
    np.testing.assert_array_equal(ws.pred[2], pred[1])
    assert np.isnan(ws.raw_pred[2]).all()


def test_new_metrics_are_declared_with_units():
    expected = {
        "damping": ("%", False),
        "damping_mid": ("%", False),
        "coverage": ("%", True),
        "mpjpe_answered": ("mm", False),
        "wobble_error_rms": ("mm", False),
        "jitter_error_rms": ("mm", False),
    }
    for name, (unit, higher) in expected.items():
        assert REGISTRY[name].unit == unit and REGISTRY[name].higher_is_better == higher, name


def test_smoothing_table_over_filtering_never_pops_and_damps_more_as_the_cut_off_falls():
    """`mocapbench metrics --smoothing`: the low-passed truth has 0 pops, jitter under 10 % of 5 mm
    noise's, damping that grows as the cut-off falls; noise barely damps."""
    from bench.metrics.selftest import smoothing_table
    from bench.motion.catalog import find_clip

    every = smoothing_table([find_clip("kick").load()])
    assert sorted(set(every["fps"])) == [30.0, 120.0]
    for fps in (30.0, 120.0):
        table = every[every["fps"] == fps].set_index("prediction")
        low = table.loc[["low-pass 10 Hz", "low-pass 6 Hz", "low-pass 3 Hz"]]
        assert (low["pops_per_min"] == 0).all()
        assert (low["jitter_vs_noise_pct"] <= 10.0).all()
        assert low["damping"].is_monotonic_increasing and low["damping"].iloc[0] > 0
        assert table.loc["noise 5 mm", "damping"] < 3.0  # chance correlation subtracted
        late = table.loc["1-frame delay"]  # latency, and nothing else
        assert late["lag_ms"] == pytest.approx(1000.0 / fps) and late["damping"] < 5.0 and late["pops_per_min"] == 0
        assert late["jitter_vs_noise_pct"] <= 10.0 and late["foot_slide"] < 1.0
        assert np.isnan(table.loc["0-5 cm ramp, 24 frames", "wobble_rms"])  # 24 frames cannot tell a ramp from wobble
        assert table.loc["truth glitches repaired", "pops_per_min"] == 0
