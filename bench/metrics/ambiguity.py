"""Skeleton and ambiguity metrics: bone lengths, wrong forks, reprojection error, failures and coverage.

Definitions: docs/metrics.md#skeleton-and-ambiguity.
"""

from __future__ import annotations

import numpy as np

from .base import MM, Workspace, group_mean, register
from .position import _dot3, norm3


def bone_vectors_components(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[3, B, n]: child - parent per bone on valid frames, component layout, m."""

    def fn():
        gt, pred = ws.valid_components()  # [3, J, n]
        out = np.empty((2, 3, len(ws.ctx.bones), gt.shape[2]))
        for b, (parent, child) in enumerate(ws.ctx.bones.tolist()):  # a loop over bones, [3, n] each
            np.subtract(gt[:, child], gt[:, parent], out=out[0, :, b])
            np.subtract(pred[:, child], pred[:, parent], out=out[1, :, b])
        return out[0], out[1]

    return ws.memo("bone_vectors", fn)


def bone_lengths(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[n, B] bone lengths on valid frames, m (views of [B, n] arrays)."""

    def fn():
        gt, pred = bone_vectors_components(ws)
        return norm3(gt).T, norm3(pred).T

    return ws.memo("bone_lengths", fn)


@register(
    "bone_length_error", "mm", family="skeleton", description="mean |l_pred - l_gt| over bones and valid frames, mm"
)
def bone_length_error(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        gt, pred = bone_lengths(ws)
        return np.abs(pred - gt).sum(axis=0), gt.shape[0]

    sums, n = ws.memo("bone_length_error", fn)
    return MM * group_mean(sums, n, ws.bones_in(joints))


@register(
    "bone_length_spread",
    "mm",
    family="skeleton",
    description="standard deviation over time of each predicted bone length, mean over bones, mm",
)
def bone_length_spread(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        _, pred = bone_lengths(ws)
        return pred.std(axis=0) if pred.shape[0] else np.full(pred.shape[1], np.nan)

    spread = ws.memo("bone_length_spread", fn)
    bones = ws.bones_in(joints)
    return MM * float(spread[bones].mean()) if bones.size else float("nan")


@register(
    "wrong_fork_rate",
    "%",
    family="ambiguity",
    needs={"cameras"},
    description="share of (frame, bone, camera) whose depth direction is flipped against the truth "
    "and whose direction is off by more than 30 degrees, %",
)
def wrong_fork_rate(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        gt, pred = bone_vectors_components(ws)  # [3, B, n]
        gt_len, pred_len = bone_lengths(ws)  # [n, B] views of [B, n]
        dot = _dot3(gt, pred)  # [B, n]: gt[0] pred[0] + gt[1] pred[1] + gt[2] pred[2]
        cos = dot / np.maximum(gt_len.T * pred_len.T, 1e-12)
        far = cos < np.cos(np.radians(ws.settings.fork_angle_deg))  # angle above the threshold
        wrong = np.zeros(gt.shape[1])
        for cam in ws.ctx.cameras:  # a loop over cameras; z = the camera's depth axis in world coordinates
            z = np.asarray(cam.R, dtype=np.float64)[2]
            depth_gt = _dot3(gt, z, "a...,a->...")  # [B, n]: gt[0] z[0] + gt[1] z[1] + gt[2] z[2]
            depth_pred = _dot3(pred, z, "a...,a->...")
            wrong += np.count_nonzero((depth_gt * depth_pred < 0) & far, axis=1)
        return wrong, gt.shape[2] * len(ws.ctx.cameras)

    sums, n = ws.memo("wrong_forks", fn)
    return 100.0 * group_mean(sums, n, ws.bones_in(joints))


@register(
    "reprojection_error",
    "px",
    family="ambiguity",
    needs={"cameras", "observations"},
    description="mean image distance between the projected prediction and the observed 2D joints, px",
)
def reprojection_error(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        obs = np.asarray(ws.ctx.observations.uv_px, dtype=np.float64)
        cams = ws.ctx.cameras
        f, j = ws.gt.shape[:2]
        if obs.shape != (f, len(cams), j, 2):
            raise ValueError(f"observations uv_px {obs.shape} do not match [{f}, {len(cams)}, {j}, 2]")
        _, pred = ws.valid_components()
        pred = pred.transpose(2, 1, 0)  # [n, J, 3] view whose x, y, z planes are contiguous
        seen = obs[ws.valid]  # [n, C, J, 2]
        sums, counts = np.zeros(j), np.zeros(j)
        for c, cam in enumerate(cams):  # a loop over cameras
            d = np.asarray(cam.project(pred), dtype=np.float64) - seen[:, c]  # [n, J, 2]
            d *= d
            dist = np.add(d[..., 0], d[..., 1])  # [n, J], NaN where not seen (or not projectable)
            np.sqrt(dist, out=dist)
            ok = np.isfinite(dist)
            np.copyto(dist, 0.0, where=~ok)
            sums += dist.sum(axis=0)
            counts += np.count_nonzero(ok, axis=0)
        return sums, counts

    sums, counts = ws.memo("reprojection", fn)
    return group_mean(sums, counts, joints)


@register(
    "failure_rate",
    "%",
    family="ambiguity",
    groups=("all",),
    description="share of frames the method gave up on (NaN; scored holding the last answered pose), %",
)
def failure_rate(ws: Workspace, joints: np.ndarray) -> float:
    gt_ok = ws.gt_finite
    if not gt_ok.any():
        return float("nan")
    return 100.0 * float(np.mean(~ws.answered[gt_ok]))


@register(
    "coverage",
    "%",
    family="ambiguity",
    higher_is_better=True,
    groups=("all",),
    description="share of frames the method answered (every joint finite), of those with a finite truth, %",
)
def coverage(ws: Workspace, joints: np.ndarray) -> float:
    gt_ok = ws.gt_finite
    if not gt_ok.any():
        return float("nan")
    return 100.0 * float(np.mean(ws.answered[gt_ok]))
