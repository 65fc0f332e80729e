"""Skeleton and ambiguity metrics: bone lengths, wrong forks, reprojection error, failures.

The seed's point (section 4-5): a reconstruction can reproject perfectly and still put a
limb on the wrong side of its joint along the camera ray (a wrong "fork"). So the fork rate
is scored against the 3D truth and reprojection against the observations, side by side.
A bone belongs to the group of its child joint.
"""

from __future__ import annotations

import numpy as np

from .base import Workspace, group_mean, register
from .position import _norm

MM = 1000.0


def bone_vectors(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[n, B, 3]: child - parent per bone on valid frames, m."""
    def fn():
        gt, pred = ws.valid_positions()
        b = ws.ctx.bones
        return (gt.take(b[:, 1], axis=1) - gt.take(b[:, 0], axis=1),
                pred.take(b[:, 1], axis=1) - pred.take(b[:, 0], axis=1))
    return ws.memo("bone_vectors", fn)


def bone_lengths(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[n, B] bone lengths on valid frames, m."""
    def fn():
        gt, pred = bone_vectors(ws)
        return _norm(gt), _norm(pred)
    return ws.memo("bone_lengths", fn)


@register("bone_length_error", "mm", family="skeleton",
          description="mean |l_pred - l_gt| over bones and valid frames, mm")
def bone_length_error(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        gt, pred = bone_lengths(ws)
        return np.abs(pred - gt).sum(axis=0), gt.shape[0]
    sums, n = ws.memo("bone_length_error", fn)
    return MM * group_mean(sums, n, ws.bones_in(joints))


@register("bone_length_spread", "mm", family="skeleton",
          description="standard deviation over time of each predicted bone length, mean over bones, mm")
def bone_length_spread(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        _, pred = bone_lengths(ws)
        return pred.std(axis=0) if pred.shape[0] else np.full(pred.shape[1], np.nan)
    spread = ws.memo("bone_length_spread", fn)
    bones = ws.bones_in(joints)
    return MM * float(spread[bones].mean()) if bones.size else float("nan")


@register("wrong_fork_rate", "%", family="ambiguity", needs={"cameras"},
          description="share of (frame, bone, camera) whose depth direction is flipped against the truth "
                      "and whose direction is off by more than 30 degrees, %")
def wrong_fork_rate(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        gt, pred = bone_vectors(ws)
        gt_len, pred_len = bone_lengths(ws)
        cos = np.einsum("nbi,nbi->nb", gt, pred) / np.maximum(gt_len * pred_len, 1e-12)
        far = cos < np.cos(np.radians(ws.settings.fork_angle_deg))  # angle above the threshold
        # camera z (depth) axes in world coordinates, [3, C]: all cameras in one product
        axes = np.stack([np.asarray(cam.R, dtype=np.float64)[2] for cam in ws.ctx.cameras], axis=1)
        depth_gt = np.einsum("nbi,ic->nbc", gt, axes)  # [n, B, C] (c_einsum: no BLAS threads)
        depth_pred = np.einsum("nbi,ic->nbc", pred, axes)
        flipped = depth_gt * depth_pred < 0
        wrong = (flipped & far[:, :, None]).sum(axis=(0, 2)).astype(np.float64)
        return wrong, gt.shape[0] * len(ws.ctx.cameras)
    sums, n = ws.memo("wrong_forks", fn)
    return 100.0 * group_mean(sums, n, ws.bones_in(joints))


@register("reprojection_error", "px", family="ambiguity", needs={"cameras", "observations"},
          description="mean image distance between the projected prediction and the observed 2D joints, px")
def reprojection_error(ws: Workspace, joints: np.ndarray) -> float:
    def fn():
        obs = np.asarray(ws.ctx.observations.uv_px, dtype=np.float64)
        cams = ws.ctx.cameras
        f, j = ws.gt.shape[:2]
        if obs.shape != (f, len(cams), j, 2):
            raise ValueError(f"observations uv_px {obs.shape} do not match [{f}, {len(cams)}, {j}, 2]")
        _, pred = ws.valid_positions()
        seen = obs[ws.valid]  # [n, C, J, 2]
        sums, counts = np.zeros(j), np.zeros(j)
        for c, cam in enumerate(cams):  # a loop over cameras
            d = np.asarray(cam.project(pred)) - seen[:, c]
            dist = np.sqrt(np.einsum("nji,nji->nj", d, d))  # NaN where not seen
            ok = np.isfinite(dist)
            dist[~ok] = 0.0
            sums += dist.sum(axis=0)
            counts += ok.sum(axis=0)
        return sums, counts
    sums, counts = ws.memo("reprojection", fn)
    return group_mean(sums, counts, joints)


@register("failure_rate", "%", family="ambiguity", groups=("all",),
          description="share of frames the method gave up on (NaN), %")
def failure_rate(ws: Workspace, joints: np.ndarray) -> float:
    gt_ok = np.isfinite(ws.gt).all(axis=(1, 2))
    if not gt_ok.any():
        return float("nan")
    return 100.0 * float(np.mean(~ws.valid[gt_ok]))
