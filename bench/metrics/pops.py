"""Pops: isolated one-frame jumps of the error (prediction - truth), counted per minute, and the
largest of them. Definition: docs/metrics.md (pops) and the comment below.
"""

from __future__ import annotations

import numpy as np

from bench.motion.series import true_runs

from .base import MM, Workspace, register
from .position import norm3
from .temporal import delay_source_runs, delayed_source, lag_frames

# --- pops ------------------------------------------------------------------------------------
#
# A pop (the seed: "a body part moves impossibly far in a single frame") is an isolated
# discontinuity of the error signal e = pred - gt: a frame step t -> t+1 of a joint where
#   - the error jumps: its step Δe[t] departs from the median (per axis) of the five steps of
#     the run nearest to t (`step_deviation`) by more than ``pop_min_jump_m`` (3 cm). The median
#     ignores up to two outlying steps, so a step of the error (one outlying step), a one-frame
#     spike or a fork flip and back (two) stand out, while a smooth error — however fast it grows,
#     as a lag behind a fast truth or an over-filtered kick — departs by nothing (per axis its
#     steps are locally monotone, and the median of five monotone steps is the middle one);
#   - that departure exceeds ``pop_spread_factor`` (6) times its own median over
#     ``pop_spread_window_s`` (0.5 s) of the run around t, the local robust spread of the error's
#     steps: a noisy prediction's steps (5 mm white noise: a departure of about 14 mm typical)
#     do not pop by chance, a 5 cm jump in a clean one does; and
#   - the prediction itself jumps: its own step departs from its neighbouring steps by
#     ``pop_min_jump_m`` more than the truth's step departs from the truth's. A smooth prediction
#     never pops, even where the truth jumps (mocap glitches, a clip's seam) and so the error
#     does, nor where it smooths over a truth's sudden change of speed (a toe-off at 30 fps).
# Sizes, not speeds: the count is the same at 30, 60 and 120 fps (a jump of 5 cm is a pop at any
# frame rate; white noise's steps do not grow with the frame rate).
# Consecutive popping steps of a group are one pop event.
# The error is taken after removing the group's delay (`lag_frames`): a late prediction keeps the
# truth's own sudden changes of speed, which are not pops.
# The truth's motion does not enter: a prediction that moves as the truth does has no error steps.


#: Frame steps in the local background of a pop test (the median ignores (width - 1) / 2 outliers).
POP_WINDOW = 5  # `_median5` takes exactly five


def _step_windows(ok: np.ndarray) -> np.ndarray:
    """int[P, POP_WINDOW]: for each of P frame steps, the POP_WINDOW steps centred on it, reflected
    (evenly, about the run's first and last step) into its run of ``ok`` steps and clipped to it
    (a run of one step repeats it; a step outside ``ok`` gets itself)."""
    p = ok.shape[0]
    steps = np.arange(p)
    starts, stops = true_runs(ok)
    if len(starts) == 0:
        return np.repeat(steps[:, None], POP_WINDOW, axis=1)
    run = np.clip(np.searchsorted(starts, steps, side="right") - 1, 0, len(starts) - 1)
    a, last = starts[run][:, None], (stops[run] - 1)[:, None]
    idx = steps[:, None] + np.arange(POP_WINDOW) - POP_WINDOW // 2
    idx = np.where(idx < a, 2 * a - idx, idx)
    idx = np.clip(np.where(idx > last, 2 * last - idx, idx), a, last)
    idx[~ok] = steps[~ok, None]
    return idx


def _median5(x: list[np.ndarray]) -> np.ndarray:
    """Elementwise median of five equal-shape arrays by a min/max network (no sort):
    median3(e, max(min(a, b), min(c, d)), min(max(a, b), max(c, d)))."""
    a, b, c, d, e = x
    lo = np.maximum(np.minimum(a, b), np.minimum(c, d))
    hi = np.minimum(np.maximum(a, b), np.maximum(c, d))
    return np.maximum(np.minimum(e, lo), np.minimum(np.maximum(e, lo), hi))


def _local_median(d: np.ndarray, ok: np.ndarray, width: int, at: np.ndarray) -> np.ndarray:
    """float[K]: for each of the K True entries of at[J, P], the median of d[J, P] over the ``width``
    steps centred on it within its run of ``ok`` steps (the window slid inside the run at its
    ends, or the whole run when shorter)."""
    joint, step = np.nonzero(at)
    if step.size == 0:
        return np.zeros(0)
    starts, stops = true_runs(ok)
    run = np.clip(np.searchsorted(starts, step, side="right") - 1, 0, len(starts) - 1)
    a, b = starts[run], stops[run]
    w = np.minimum(width, b - a)  # [K]
    first = np.clip(step - width // 2, a, b - w)
    idx = first[:, None] + np.arange(width)  # [K, width], past each window's own width masked
    inside = np.arange(width)[None, :] < w[:, None]
    values = np.sort(np.where(inside, d[joint[:, None], np.minimum(idx, d.shape[1] - 1)], np.inf), axis=1)
    rows = np.arange(step.size)
    return 0.5 * (values[rows, (w - 1) // 2] + values[rows, w // 2])  # the window's own middle (+inf sort last)


def step_deviation(x: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """float[J, P]: how far each frame step of x[3, J, P + 1] (time last, m) departs from its
    neighbours' steps: ‖Δx[t] - median5(Δx)[t]‖, the median per axis over the five steps of its run
    of ``ok`` steps nearest to t (`_step_windows`), m; 0 off ``ok``. A steady or steadily
    accelerating motion (monotone steps per axis) departs by nothing, however fast; a jump of x
    by J in one frame (a step, or a spike and back) by about J."""
    steps = np.diff(x, axis=-1)  # [3, J, P]
    windows = _step_windows(ok).T  # [5, P]
    centre = np.stack([_median5([steps[a].take(col, axis=1) for col in windows]) for a in range(3)])
    return np.where(ok, norm3(steps - centre), 0.0)


def pop_steps(ws: Workspace, joints: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Memoised (excess, jumps), float[F - 1, J] each, m, per frame step t -> t+1 and joint, the
    error taken after removing the delay of the group of ``joints`` (default all; `lag_frames`):

    excess = the smaller of (the error's `step_deviation` minus the larger of ``pop_min_jump_m`` and
    ``pop_spread_factor`` x its local median) and (the prediction's own `step_deviation` minus the
    truth's, minus ``pop_min_jump_m``): a pop where > 0 (module notes), -inf where the step is not between two
    valid frames; jumps = the error jump ‖Δe‖ (0 there)."""
    every = np.arange(ws.gt.shape[1])
    tau, _ = lag_frames(ws, every if joints is None else np.asarray(joints))
    tau = 0.0 if not np.isfinite(tau) else float(tau)

    def fn():
        s = ws.settings
        f, j = ws.num_frames, ws.gt.shape[1]
        excess = np.full((max(f - 1, 0), j), -np.inf)
        jumps = np.zeros((max(f - 1, 0), j))
        # on the source's frames (for the temporal view: the whole truth, glitches repaired), so that
        # the frames the view leaves out do not cut the neighbourhoods short; counted where it scores
        frames, gt_c, pred_c = delayed_source(ws, tau)
        ok = frames[1:] - frames[:-1] == 1 if len(frames) > 1 else np.zeros(0, dtype=bool)
        ok = ok & ws.valid[frames[:-1]] & ws.valid[np.minimum(frames[:-1] + 1, f - 1)]
        if tau != 0.0 and len(frames) > 1:  # frames whose delayed truth lies past their run's ends: not compared
            runs, lengths = delay_source_runs(ws)
            start = np.repeat([a for a, _ in runs], lengths)
            pos = np.arange(len(frames)) - start
            edge = int(np.ceil(abs(tau)))
            outside = pos < edge if tau > 0 else pos > np.repeat(lengths, lengths) - 1 - edge
            ok &= ~outside[:-1] & ~outside[1:]
        if ok.any():
            near_ok = frames[1:] - frames[:-1] == 1  # the neighbourhoods: every step of the source's runs
            err = pred_c - gt_c
            d = np.where(near_ok, norm3(np.diff(err, axis=-1)), 0.0)  # [J, m - 1] ‖Δe‖
            dev = step_deviation(err, near_ok)  # the error's jump beyond its neighbouring steps
            # the prediction itself jumps, by more than the truth does there
            own = step_deviation(pred_c, near_ok) - step_deviation(gt_c, near_ok) - s.pop_min_jump_m
            width = max(POP_WINDOW, int(round(s.pop_spread_window_s * ws.fps)) | 1)
            bar = np.full_like(dev, s.pop_min_jump_m)
            hot = (dev > s.pop_min_jump_m) & (own > 0)  # the few steps the local spread can still decide
            bar[hot] = np.maximum(s.pop_min_jump_m, s.pop_spread_factor * _local_median(dev, near_ok, width, hot))
            at = frames[:-1][ok]
            excess[at] = np.minimum(dev - bar, own)[:, ok].T
            jumps[at] = d[:, ok].T
        return excess, jumps

    return ws.memo(f"pop_steps{tau!r}", fn)


def popping(ws: Workspace, joints: np.ndarray | None = None) -> np.ndarray:
    """bool[F - 1, J]: the frame steps that pop, per joint (the delay of ``joints``' group removed)."""
    return pop_steps(ws, joints)[0] > 0.0


@register(
    "pops_per_min",
    "1/min",
    family="temporal",
    needs={"fps"},
    description="pop events per minute: an error jump ‖Δe‖ in one frame that stands out from the "
    "steps around it by 3 cm and by 6x their local median departure, and the prediction itself jumps; "
    "consecutive popping frames count once",
)
def pops_per_min(ws: Workspace, joints: np.ndarray) -> float:
    pairs = int(ws.window_valid(2).sum())
    if pairs == 0:
        return float("nan")
    pops = popping(ws, joints)[:, joints].any(axis=1)
    events = int(np.count_nonzero(pops[1:] & ~pops[:-1]) + (pops[:1].sum() if pops.size else 0))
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


@register(
    "pop_max_jump",
    "mm",
    family="temporal",
    needs={"fps"},
    description="largest pop: the error jump ‖Δe‖ of the largest popping frame step, mm (0 without a pop; "
    "detail: frame and joint)",
)
def pop_max_jump(ws: Workspace, joints: np.ndarray):
    if not ws.window_valid(2).any():
        return float("nan"), {}
    excess, jumps = pop_steps(ws, joints)
    sub = np.where(excess[:, joints] > 0.0, jumps[:, joints], -1.0)
    if not (sub >= 0).any():
        return 0.0, {}
    pair, col = np.unravel_index(int(np.argmax(sub)), sub.shape)
    joint = int(joints[col])
    frame = _popped_frame(ws, int(pair), joint)
    return MM * float(sub[pair, col]), {
        "frame": frame,
        "joint": ws.ctx.joint_names[joint],
        "time_s": frame / ws.fps,
        "between_frames": (int(pair), int(pair) + 1),
    }
