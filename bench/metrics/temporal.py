"""Temporal metrics: acceleration error, jitter (jerk and spectral), wobble, drift and pops.

Only windows of consecutive valid frames are used: a finite difference spanning a failed
frame is dropped, and the band filters run on each maximal valid run separately.
Error signal e[t, j] = pred[t, j] - gt[t, j] (m).
"""

from __future__ import annotations

import numpy as np

from .bands import run_band_powers
from .base import Workspace, group_mean, register
from .position import _norm3

MM = 1000.0


def _windowed_norm_sums(ws: Workspace, x: np.ndarray, order: int, diffed: int = 0) -> tuple[np.ndarray, int]:
    """(per-joint sums [J], window count) of ‖Δ^order x‖ over valid windows, m/frame^order.

    x: float[3, J, n - diffed] on the valid frames in component layout (``diffed`` orders of
    difference already taken); differences along the contiguous frame axis, of which those
    spanning a gap between valid runs are dropped (`Workspace.valid_windows`)."""
    ok = ws.valid_windows(order + 1)
    norms = _norm3(np.diff(x, n=order - diffed, axis=-1))[:, ok]  # [J, windows]
    return norms.sum(axis=1), norms.shape[1]


def _error_steps(ws: Workspace) -> np.ndarray:
    """float[3, J, n - 1]: e[k+1] - e[k] between consecutive valid frames (component layout), m."""
    return ws.memo("error_steps", lambda: np.diff(ws.valid_error_components(), axis=-1))


def _windowed_norms(ws: Workspace, key: str, order: int, use_error: bool) -> tuple[np.ndarray, np.ndarray]:
    """Memoised (per-joint sums [J], window count) of ‖Δ^order x‖ over valid windows, m/frame^order.

    x is the error e (use_error) or pred; pred's and gt's differences are also cached for
    metrics that compare them."""
    def fn():
        if use_error:  # Δ^order e = Δ^(order-1) of the cached first difference (np.diff is iterated)
            return _windowed_norm_sums(ws, _error_steps(ws), order, diffed=1)
        return _windowed_norm_sums(ws, ws.valid_components()[1], order)
    return ws.memo(key, fn)


@register("accel_error_per_frame", "mm/frame²", family="temporal", needs={"fps"},
          description="mean ‖Δ²pred - Δ²gt‖ (x[t-1] - 2x[t] + x[t+1]) at the evaluation frame rate, mm/frame²")
def accel_error_per_frame(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "accel_error", 2, use_error=True)
    return MM * group_mean(sums, n, joints)


@register("accel_error", "m/s²", family="temporal", needs={"fps"},
          description="mean ‖Δ²pred - Δ²gt‖ · fps², m/s²")
def accel_error(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "accel_error", 2, use_error=True)
    return ws.fps ** 2 * group_mean(sums, n, joints)


@register("jerk", "m/s³", family="temporal", needs={"fps"},
          description="jerk-based jitter of the prediction: mean ‖x[t+3] - 3x[t+2] + 3x[t+1] - x[t]‖ · fps³, m/s³")
def jerk(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "jerk_pred", 3, use_error=False)
    return ws.fps ** 3 * group_mean(sums, n, joints)


@register("jerk_excess", "m/s³", family="temporal", needs={"fps"},
          description="jerk of the prediction minus the ground truth's jerk on the same windows, m/s³")
def jerk_excess(ws: Workspace, joints: np.ndarray) -> float:
    def gt_jerk():
        return _windowed_norm_sums(ws, ws.valid_components()[0], 3)
    pred_sums, n = _windowed_norms(ws, "jerk_pred", 3, use_error=False)
    gt_sums, _ = ws.memo("jerk_gt", gt_jerk)
    return ws.fps ** 3 * (group_mean(pred_sums, n, joints) - group_mean(gt_sums, n, joints))


# --- spectral bands --------------------------------------------------------------------------

def band_power_sums(ws: Workspace) -> tuple[np.ndarray, int]:
    """Memoised (float[4, J] drift/wobble/jitter/total error power per joint summed over every
    valid run, m²; the number of frames in those runs).

    Same as `band_powers` per run, summed: `run_band_powers` filters all joints and axes of all
    runs together ([3 * J, n] time-last channels), then the xyz channels of each joint are summed."""
    def fn():
        s = ws.settings
        runs = ws.runs()
        j = ws.gt.shape[1]
        if not runs:
            return np.zeros((4, j)), 0
        err = ws.valid_error_components()  # [3, J, n]: the runs' frames, concatenated in order
        n = err.shape[2]
        powers = run_band_powers(err.reshape(3 * j, n), runs, ws.fps, s.drift_cutoff_hz, s.jitter_cutoff_hz,
                                 s.filter_order)  # [4, 3 * J], channel axis * J + joint
        return powers.reshape(4, 3, j).sum(axis=1), n
    return ws.memo("band_powers", fn)


def band_mean_squares(ws: Workspace, joints: np.ndarray) -> np.ndarray:
    """float[4]: (drift², wobble², jitter², MSE) of the group, m² per joint-frame.

    Asserts the identity drift² + wobble² + jitter² = MSE within
    ``settings.band_identity_tolerance`` (it is exact by construction up to filter edge
    effects; a band power below zero would be clipped and break it)."""
    powers, frames = band_power_sums(ws)
    if frames == 0 or len(joints) == 0:
        return np.full(4, np.nan)
    ms = powers[:, joints].sum(axis=1) / (frames * len(joints))
    ms[:3] = np.maximum(ms[:3], 0.0)
    mismatch = abs(ms[:3].sum() - ms[3])
    assert mismatch <= ws.settings.band_identity_tolerance * ms[3] + 1e-18, (
        f"band identity broken: drift²+wobble²+jitter² = {ms[:3].sum():.6g} m² vs MSE {ms[3]:.6g} m²")
    return ms


@register("drift_rms", "mm", family="temporal", needs={"fps"},
          description="RMS of the error below the drift cut-off (1 Hz), mm")
def drift_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[0]))


@register("wobble_rms", "mm", family="temporal", needs={"fps"},
          description="RMS of the error in the wobble band (1-6 Hz), mm")
def wobble_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[1]))


@register("jitter_rms", "mm", family="temporal", needs={"fps"},
          description="RMS of the error above the jitter cut-off (6 Hz), zero-phase Butterworth, mm")
def jitter_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[2]))


@register("error_rms", "mm", family="temporal", needs={"fps"},
          description="RMS error over the valid runs (error_rms² = drift² + wobble² + jitter²), mm")
def error_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[3]))


# --- pops ------------------------------------------------------------------------------------

def error_jumps(ws: Workspace) -> np.ndarray:
    """float[F - 1, J]: ‖e[t+1] - e[t]‖ per consecutive valid frame pair (0 where a frame is invalid), m."""
    def fn():
        ok = ws.valid_windows(2)  # steps between valid frames that are consecutive frames
        jumps = np.zeros((max(ws.num_frames - 1, 0), ws.gt.shape[1]))
        jumps[ws.valid_frames()[:-1][ok]] = _norm3(_error_steps(ws)[:, :, ok]).T
        return jumps
    return ws.memo("error_jumps", fn)


@register("pops_per_min", "1/min", family="temporal", needs={"fps"},
          description="pop events per minute: error jumps above 2 m/s × frame time; "
                      "consecutive popping frames in the group count once")
def pops_per_min(ws: Workspace, joints: np.ndarray) -> float:
    jumps = error_jumps(ws)
    pairs = int(ws.window_valid(2).sum())
    if pairs == 0:
        return float("nan")
    over = ws.memo("pop_over", lambda: jumps > ws.settings.pop_threshold_m_s / ws.fps)  # bool[F - 1, J]
    popping = over[:, joints].any(axis=1)
    events = int(np.count_nonzero(popping[1:] & ~popping[:-1]) + (popping[:1].sum() if popping.size else 0))
    minutes = pairs / ws.fps / 60.0  # time spanned by the valid frame pairs
    return events / minutes


def _popped_frame(ws: Workspace, pair: int, joint: int) -> int:
    """The frame a jump between frames ``pair`` and ``pair + 1`` belongs to: the one of the two
    whose error stands out more from its valid neighbours (a one-frame spike is found at the
    spike, not at the frame after it); the later frame on a tie (a step)."""
    err = lambda t: ws.pred[t, joint] - ws.gt[t, joint]  # noqa: E731 - two scalar look-ups
    def deviation(t):
        nbrs = [err(k) for k in (t - 1, t + 1) if 0 <= k < ws.num_frames and ws.valid[k]]
        return float(np.linalg.norm(err(t) - np.mean(nbrs, axis=0))) if nbrs else 0.0
    before, after = deviation(pair), deviation(pair + 1)
    return pair if before > after * (1 + 1e-6) else pair + 1


@register("pop_max_jump", "mm", family="temporal", needs={"fps"},
          description="largest error jump between consecutive frames, mm (detail: frame and joint)")
def pop_max_jump(ws: Workspace, joints: np.ndarray):
    jumps = error_jumps(ws)
    if jumps.size == 0 or not ws.window_valid(2).any():
        return float("nan"), {}
    sub = jumps[:, joints]
    pair, col = np.unravel_index(int(np.argmax(sub)), sub.shape)
    joint = int(joints[col])
    frame = _popped_frame(ws, int(pair), joint)
    return MM * float(sub[pair, col]), {"frame": frame, "joint": ws.ctx.joint_names[joint],
                                        "time_s": frame / ws.fps, "between_frames": (int(pair), int(pair) + 1)}
