"""Foot-slide: how much the predicted feet move while the ground-truth feet are planted
(``foot_slide``, ``foot_slide_abs``, ``foot_slide_per_frame``).

Definitions: docs/metrics.md#foot-slide.
"""

from __future__ import annotations

import numpy as np

from .bands import smooth_runs
from .base import MM, Workspace, register
from .position import _norm

HORIZONTAL = [0, 2]  # x and z: Y is up


def foot_indices(ws: Workspace) -> np.ndarray:
    """int[K]: joint index of each contact column."""
    idx = [ws.joint_index(name) for name in ws.ctx.foot_joints]
    if None in idx:
        missing = [n for n, i in zip(ws.ctx.foot_joints, idx) if i is None]
        raise ValueError(f"foot joints {missing} are not in the joint set")
    return np.asarray(idx, dtype=np.int64)


def _slide_speeds(ws: Workspace, relative: bool) -> tuple[float, int]:
    """(sum of horizontal speeds over foot-joint contact frames in valid runs, m/s; their count).

    relative: speed of pred - gt (True) or of pred (False). Both are computed together: the
    runs' frames of [2 (relative, absolute), 2 (x, z), K] channels, time last, are smoothed in
    one batched low-pass (`smooth_runs`), then differentiated as ``np.gradient`` does per run
    (central differences, one-sided at each run's ends) in one vectorised pass."""

    def fn():
        from .temporal import delayed_truth, lag_frames

        feet = foot_indices(ws)
        s = ws.settings
        tau, _ = lag_frames(ws, feet)
        tau = float(tau) if np.isfinite(tau) else 0.0
        contacts = _delayed_contacts(ws.ctx.contacts, int(round(tau)))
        runs = [(a, b) for a, b in ws.runs() if b - a >= 2 and contacts[a:b].any()]
        if not runs:
            return {True: (0.0, 0), False: (0.0, 0)}
        frames = np.concatenate([np.arange(a, b) for a, b in runs])  # [N]
        lengths = np.array([b - a for a, b in runs])
        gt_c, pred_c = ws.valid_components()  # [3, J, n]
        if tau != 0.0:
            gt_c = delayed_truth(ws, tau)
        at = np.searchsorted(ws.valid_frames(), frames)  # the runs' frames in the valid numbering
        both = np.empty((2, len(HORIZONTAL), len(feet), len(frames)))  # [2 (relative, absolute), 2 (x, z), K, N]
        rows = np.ix_(HORIZONTAL, feet)
        if len(at) == gt_c.shape[2]:  # every valid frame is in a run: no frame gather
            np.subtract(pred_c[rows], gt_c[rows], out=both[0])
            both[1] = pred_c[rows]
        else:
            pred_h = pred_c[rows].take(at, axis=2)  # [2 (x, z), K, N]
            np.subtract(pred_h, gt_c[rows].take(at, axis=2), out=both[0])
            both[1] = pred_h
        sm = smooth_runs(both.reshape(-1, len(frames)), lengths, s.foot_slide_cutoff_hz, ws.fps, s.filter_order)
        grad = np.empty_like(sm)
        grad[:, 1:-1] = (sm[:, 2:] - sm[:, :-2]) / 2.0  # np.gradient's interior formula
        first = np.concatenate([[0], np.cumsum(lengths)[:-1]])
        last = first + lengths - 1
        grad[:, first] = sm[:, first + 1] - sm[:, first]  # one-sided at each run's ends
        grad[:, last] = sm[:, last] - sm[:, last - 1]
        grad = grad.reshape(both.shape)
        speed = np.sqrt(grad[:, 0] * grad[:, 0] + grad[:, 1] * grad[:, 1]) * ws.fps  # [2, K, N]
        contact = contacts[frames].T  # [K, N]
        totals = np.where(contact, speed, 0.0).sum(axis=(1, 2))
        count = int(contact.sum())
        return {True: (float(totals[0]), count), False: (float(totals[1]), count)}

    return ws.memo("slide_speeds", fn)[relative]


def _delayed_contacts(contacts: np.ndarray, shift: int) -> np.ndarray:
    """bool[F, K]: contacts[F, K] delayed by ``shift`` whole frames (c[t - shift]; none from before the clip)."""
    if shift == 0:
        return contacts
    out = np.zeros_like(contacts)
    if shift > 0:
        out[shift:] = contacts[:-shift]
    else:
        out[:shift] = contacts[-shift:]
    return out


@register(
    "foot_slide",
    "mm/s",
    family="contact",
    needs={"fps", "contacts"},
    groups=("all",),
    description="horizontal speed of the predicted ankles and toes relative to the ground truth's "
    "on ground-truth contact frames (low-passed at 2 Hz), the feet's delay removed, mm/s",
)
def foot_slide(ws: Workspace, joints: np.ndarray) -> float:
    total, count = _slide_speeds(ws, relative=True)
    return MM * total / count if count else float("nan")


@register(
    "foot_slide_abs",
    "mm/s",
    family="contact",
    needs={"fps", "contacts"},
    groups=("all",),
    description="absolute horizontal speed of the predicted ankles and toes on ground-truth contact "
    "frames (low-passed at 2 Hz), mm/s",
)
def foot_slide_abs(ws: Workspace, joints: np.ndarray) -> float:
    total, count = _slide_speeds(ws, relative=False)
    return MM * total / count if count else float("nan")


@register(
    "foot_slide_per_frame",
    "mm/frame",
    family="contact",
    needs={"contacts"},
    groups=("all",),
    description="mean horizontal displacement of the predicted ankles and toes between consecutive "
    "ground-truth contact frames, mm/frame",
)
def foot_slide_per_frame(ws: Workspace, joints: np.ndarray) -> float:
    feet = foot_indices(ws)
    contact = ws.ctx.contacts
    ok = ws.window_valid(2)[:, None] & contact[1:] & contact[:-1]  # [F-1, K]
    if not ok.any():
        return float("nan")
    step = np.diff(ws.pred[:, feet][:, :, HORIZONTAL], axis=0)  # [F-1, K, 2]
    return MM * float(_norm(step[ok]).mean())
