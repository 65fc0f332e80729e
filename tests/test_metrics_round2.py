"""Artefact metrics, round 2 (issue 26): latency apart from damping, pops at any frame rate, bands
that need enough time, damping of noise near zero, and the truth's own one-frame glitches."""

import warnings

import numpy as np
import pytest

from bench.metrics import MetricContext, evaluate
from bench.metrics.base import Workspace
from bench.metrics.temporal import delay_runs, lag_frames
from bench.motion import resample, to_canonical
from bench.motion.canonical import CANONICAL_JOINTS
from bench.motion.catalog import find_clip
from bench.motion.glitches import excluded_frames, glitch_frames, glitch_report
from test_metrics import IX, still_pose


def clip(name: str, fps: float):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return to_canonical(resample(find_clip(name).load(), fps))


def scores(gt, pred, fps, metrics):
    return {s.metric: s for s in evaluate(gt, pred, MetricContext(fps=fps), metrics) if s.group == "all"}


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_a_one_frame_delay_is_latency_not_damping(fps):
    g = clip("spin", fps).positions_m
    late = np.concatenate([g[:1], g[:-1]])
    sc = scores(g, late, fps, ["lag_ms", "damping", "jitter_rms", "wobble_rms", "pops_per_min"])
    assert sc["lag_ms"].value == pytest.approx(1000.0 / fps, rel=0.25)
    assert sc["damping"].value < 5.0 and sc["pops_per_min"].value == 0.0
    # and nothing else: the held first frame has no delayed truth to compare with (not jitter); at 30 fps
    # the spin's truth has a glitch (frame 65), which the late copy repeats a frame after it
    bound = 0.5 if fps == 30.0 else 0.01
    assert sc["jitter_rms"].value < bound and sc["wobble_rms"].value < bound
    early = np.concatenate([g[1:], g[-1:]])  # signed: a prediction ahead of the truth is negative
    assert scores(g, early, fps, ["lag_ms"])["lag_ms"].value == pytest.approx(-1000.0 / fps, rel=0.25)


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_a_late_foot_plants_late_and_does_not_slide(fps):
    motion = clip("walk", fps)
    g = motion.positions_m
    ctx = MetricContext.for_motion(motion)
    late = np.concatenate([g[:1], g[:-1]])
    slide = {s.metric: s.value for s in evaluate(g, late, ctx, ["foot_slide"]) if s.group == "all"}["foot_slide"]
    assert slide < 0.01  # mm/s: the feet's delay removed (without it, 67 mm/s at 30 fps)
    sliding = late.copy()  # a real slide still counts
    sliding[:, IX("left_ankle"), 0] += 0.3 * np.arange(len(g)) / fps
    moved = {s.metric: s.value for s in evaluate(g, sliding, ctx, ["foot_slide"]) if s.group == "all"}["foot_slide"]
    assert moved > 50.0


def test_a_sub_frame_delay_is_found_to_a_fraction_of_a_frame():
    g = clip("spin", 60.0).positions_m
    x = np.ascontiguousarray(g.transpose(2, 1, 0)).reshape(-1, g.shape[0])
    late = delay_runs(x, np.array([g.shape[0]]), 0.5).reshape(3, g.shape[1], -1).transpose(2, 1, 0)
    tau, _ = lag_frames(Workspace(g, late, MetricContext(fps=60.0)), np.arange(g.shape[1]))
    assert tau == pytest.approx(0.5, abs=0.1)


def test_no_lag_without_motion_and_a_reason():
    gt = still_pose(120)
    s = scores(gt, gt + 0.01, 60.0, ["lag_ms"])["lag_ms"]
    assert np.isnan(s.value) and "does not move" in s.detail["reason"]


@pytest.mark.parametrize("fps", [30.0, 60.0, 120.0])
def test_a_5_cm_pop_pops_and_5_mm_noise_does_not_at_any_frame_rate(fps):
    g = clip("walk", fps).positions_m
    pred = g.copy()
    frame = g.shape[0] // 2
    pred[frame, IX("left_wrist")] += [0.03, 0.04, 0.0]  # 5 cm for one frame
    sc = scores(g, pred, fps, ["pops_per_min", "pop_max_jump"])
    assert sc["pops_per_min"].value > 0 and sc["pop_max_jump"].detail["frame"] == frame
    still = still_pose(int(60 * fps))  # a minute of noise: at most one pop
    noisy = still + np.random.default_rng(1).normal(0.0, 0.005, still.shape)
    assert scores(still, noisy, fps, ["pops_per_min"])["pops_per_min"].value <= 1.0


def test_a_band_needs_two_periods_of_its_lowest_edge():
    """A 24-frame window (the quick preset's) cannot tell a slow ramp from wobble: no wobble value, a reason."""
    g = clip("kick", 30.0).positions_m[:24]
    ramp = g + np.linspace(0.0, 0.05, 24)[:, None, None] * np.array([1.0, 0.0, 0.0])
    sc = scores(g, ramp, 30.0, ["wobble_rms", "drift_rms", "jitter_rms", "error_rms"])
    assert np.isnan(sc["wobble_rms"].value) and np.isnan(sc["drift_rms"].value)
    assert "2.00 s" in sc["wobble_rms"].detail["reason"] and sc["wobble_rms"].detail["longest_run_s"] == 0.8
    assert np.isfinite(sc["jitter_rms"].value) and np.isfinite(sc["error_rms"].value)  # 24 > 22 frames
    short = scores(g[:21], ramp[:21], 30.0, ["jitter_rms"])["jitter_rms"]  # inside the filter's edge padding
    assert np.isnan(short.value)


def test_white_noise_damps_nothing():
    g = clip("spin", 30.0).positions_m
    rng = np.random.default_rng(0)
    values = [scores(g, g + rng.normal(0.0, 0.005, g.shape), 30.0, ["damping"])["damping"].value for _ in range(5)]
    assert np.mean(values) < 3.0
    from scipy.signal import butter, filtfilt

    b, a = butter(2, 6.0, fs=30.0)  # while a real loss still reads as one
    assert scores(g, filtfilt(b, a, g, axis=0), 30.0, ["damping"])["damping"].value > 50.0


def test_a_truth_glitch_is_found_and_repairing_it_costs_nothing():
    g = clip("spin", 120.0).positions_m
    glitchy = g.copy()
    glitchy[200, IX("right_knee")] += [0.0, 0.04, 0.0]  # the solver snaps the knee away for one frame
    assert glitch_frames(g).size == 0 and glitch_frames(glitchy).tolist() == [200]
    assert excluded_frames(glitchy).nonzero()[0].tolist() == [199, 200, 201]
    (entry,) = glitch_report(glitchy, 120.0, CANONICAL_JOINTS)
    assert (
        entry["frame"] == 200 and entry["joints"] == ["right_knee"] and entry["size_mm"] == pytest.approx(40, rel=0.15)
    )
    sc = scores(glitchy, g, 120.0, ["jitter_rms", "damping", "pops_per_min", "mpjpe"])
    assert sc["jitter_rms"].value < 0.01 and sc["damping"].value == 0.0 and sc["pops_per_min"].value == 0.0
    assert sc["mpjpe"].value > 0  # position metrics still score the frame


@pytest.mark.parametrize("fps", [30.0, 120.0])
def test_a_5_cm_pop_is_found_in_18_of_20_random_placements(fps):
    g = clip("walk", fps).positions_m
    rng = np.random.default_rng(7)
    found = 0
    for _ in range(20):
        frame, joint = int(rng.integers(2, g.shape[0] - 2)), int(rng.integers(g.shape[1]))
        direction = rng.normal(size=3)
        pred = g.copy()
        pred[frame, joint] += 0.05 * direction / np.linalg.norm(direction)
        worst = scores(g, pred, fps, ["pops_per_min", "pop_max_jump"])["pop_max_jump"]
        found += worst.detail.get("frame") == frame and worst.detail.get("joint") == CANONICAL_JOINTS[joint]
    assert found >= 18


def test_a_glitchy_truth_low_passed_scores_no_pops_little_jitter_and_growing_damping():
    from scipy.signal import butter, filtfilt

    g = clip("spin", 120.0).positions_m
    rng = np.random.default_rng(3)
    glitchy = g.copy()
    for frame in (60, 200, 340, 480):  # four 4 cm one-frame glitches, as held-out mocap has
        glitchy[frame, rng.integers(g.shape[1])] += [0.0, 0.04, 0.0]
    noise = scores(glitchy, glitchy + rng.normal(0.0, 0.005, g.shape), 120.0, ["jitter_rms"])["jitter_rms"].value
    damping = []
    for cutoff in (10.0, 6.0, 3.0):
        b, a = butter(2, cutoff, fs=120.0)
        sc = scores(glitchy, filtfilt(b, a, glitchy, axis=0), 120.0, ["pops_per_min", "jitter_rms", "damping"])
        assert sc["pops_per_min"].value == 0.0 and sc["jitter_rms"].value <= 0.1 * noise, cutoff
        damping.append(sc["damping"].value)
    assert damping[0] < damping[1] < damping[2]


def test_the_board_leaves_out_a_band_column_no_method_fills():
    """The quick preset's windows (under 2 s) give wobble no value anywhere: its column is left out,
    while a band column with a value (jitter) and the others stay."""
    from bench.board import leaderboard
    from bench.results import results_frame
    from bench.statistics import summarize
    from test_results import _rows

    rows = []
    for metric, value in (("mpjpe", 50.0), ("jitter_rms", 3.0), ("wobble_rms", float("nan"))):
        for method in ("a", "b"):
            rows += _rows(method, {"walk": [value, value], "kick": [value, value]}, metric=metric)
    board = leaderboard(summarize(results_frame(rows)), "monocular")
    assert "jitter_rms" in board.mean.columns and "wobble_rms" not in board.mean.columns
    assert "mpjpe" in board.mean.columns


def test_the_selftest_cases_pass_on_the_shipped_clips():
    """`mocapbench metrics --selftest`'s round-2 cases (delay, pop placements, noise, ramp, low-passes,
    truth glitches) on the kick and the walk at 30 and 120 fps, each against the issue's bound."""
    from bench.metrics.selftest import case_table

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table, checks = case_table()
    assert list(table["clip"]) == ["kick @ 30", "kick @ 120", "walk @ 30", "walk @ 120"]
    assert len(checks) == 4 * 6 + 2  # six bounds per clip and rate, glitch finding at 120 fps
    failed = [text for text, ok in checks if not ok]
    assert not failed, failed
