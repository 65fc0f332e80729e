"""Position metrics: MPJPE (world and root-aligned), PA-MPJPE, N-MPJPE, PCK3D and its AUC.

All on valid frames only; per-(frame, joint) errors are averaged over the frames and the
group's joints. Alignments (root, Procrustes, scale) are solved per frame on *all* joints,
then the group's joints are scored, so a group's number does not depend on which group
it is reported for. Root = mid-point of the two hips (the canonical pelvis) in both gt and
pred, so a method's own pelvis definition does not matter.
"""

from __future__ import annotations

import numpy as np

from .base import Workspace, group_mean, register

MM = 1000.0
TOL_MM = 1e-9  # threshold comparisons: errors this close to a threshold count as within it


def root_positions(ws: Workspace, positions: np.ndarray) -> np.ndarray:
    """float[n, 1, 3]: the root (mid-hips, or joint 0 if there are no hips) of positions[n, J, 3]."""
    hips = [ws.joint_index("left_hip"), ws.joint_index("right_hip")]
    idx = hips if None not in hips else [0]
    return positions[:, idx].mean(axis=1, keepdims=True)


def root_aligned(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """(gt, pred) float[n, J, 3] on valid frames, each relative to its own root (m)."""
    def fn():
        gt, pred = ws.valid_positions()
        return gt - root_positions(ws, gt), pred - root_positions(ws, pred)
    return ws.memo("root_aligned", fn)


def similarity_procrustes(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Per-frame similarity transform of ``source`` onto ``target`` (Umeyama), no reflections.

    source, target: float[n, J, 3]. Returns float[n, J, 3]: ``s R source + t`` with
    det(R) = +1 (the reflection fix: flip the weakest singular direction when the best
    orthogonal map would be a mirror), scale s > 0 and translation t minimising the
    squared distance to ``target``. Batched SVD over frames.
    """
    mu_s = source.mean(axis=1, keepdims=True)
    mu_t = target.mean(axis=1, keepdims=True)
    xs, xt = source - mu_s, target - mu_t
    cov = xt.transpose(0, 2, 1) @ xs  # [n, 3, 3] sum_j target_j source_j^T (matmul: ~7x einsum)
    u, d, vt = np.linalg.svd(cov)
    sign = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    sign[sign == 0] = 1.0
    d[:, -1] *= sign  # singular values come sorted, so the last is the weakest direction
    u[:, :, -1] *= sign[:, None]
    rot = u @ vt  # [n, 3, 3], det +1
    var_s = np.einsum("nji,nji->n", xs, xs)
    scale = np.divide(d.sum(axis=1), var_s, out=np.ones_like(var_s), where=var_s > 0)
    return scale[:, None, None] * (xs @ rot.transpose(0, 2, 1)) + mu_t  # [n, J, 3]: R applied per joint


def _per_joint(ws: Workspace, key: str, errors_fn):
    """Memoised per-joint sums of a per-(frame, joint) error [n, J] and the frame count n."""
    def fn():
        err = errors_fn()
        return err.sum(axis=0), err.shape[0]
    return ws.memo(key, fn)


def _mean_mm(ws: Workspace, key: str, errors_fn, joints: np.ndarray) -> float:
    sums, n = _per_joint(ws, key, errors_fn)
    return MM * group_mean(sums, n, joints)


@register("mpjpe", "mm", family="position",
          description="mean per-joint position error in world coordinates, mm")
def mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        gt, pred = ws.valid_positions()
        return np.linalg.norm(pred - gt, axis=-1)
    return _mean_mm(ws, "mpjpe", err, joints)


def root_errors(ws: Workspace) -> np.ndarray:
    """float[n, J]: root-aligned per-joint error on valid frames, metres."""
    def fn():
        gt, pred = root_aligned(ws)
        return np.linalg.norm(pred - gt, axis=-1)
    return ws.memo("root_errors", fn)


@register("mpjpe_root", "mm", family="position",
          description="MPJPE after aligning the roots (mid-hips) per frame, mm")
def mpjpe_root(ws: Workspace, joints: np.ndarray) -> float:
    return _mean_mm(ws, "mpjpe_root_sums", lambda: root_errors(ws), joints)


@register("pa_mpjpe", "mm", family="position",
          description="MPJPE after per-frame similarity Procrustes (rotation, scale, translation; no mirror), mm")
def pa_mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        gt, pred = ws.valid_positions()
        return np.linalg.norm(similarity_procrustes(pred, gt) - gt, axis=-1)
    return _mean_mm(ws, "pa_mpjpe", err, joints)


@register("n_mpjpe", "mm", family="position",
          description="MPJPE after root alignment and the per-frame least-squares scale, mm")
def n_mpjpe(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        gt, pred = root_aligned(ws)
        num = np.einsum("nji,nji->n", pred, gt)
        den = np.einsum("nji,nji->n", pred, pred)
        scale = np.divide(num, den, out=np.ones_like(num), where=den > 0)
        return np.linalg.norm(scale[:, None, None] * pred - gt, axis=-1)
    return _mean_mm(ws, "n_mpjpe", err, joints)


@register("pck3d_150", "%", family="position", higher_is_better=True,
          description="share of root-aligned joints within the PCK threshold (150 mm), %")
def pck3d(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        # tolerance: an exact match computed as pred - root - (gt - root) is ~1e-16 m, not 0
        return (root_errors(ws) * MM <= ws.settings.pck_threshold_mm + TOL_MM).astype(np.float64)
    sums, n = _per_joint(ws, "pck3d", err)
    return 100.0 * group_mean(sums, n, joints)


@register("auc_pck3d", "%", family="position", higher_is_better=True,
          description="area under the PCK3D curve over 0-150 mm (31 thresholds), %")
def auc_pck3d(ws: Workspace, joints: np.ndarray) -> float:
    def err():
        s = ws.settings
        thresholds = np.linspace(0.0, s.auc_max_mm, s.auc_steps)
        # mean over thresholds of [err <= thr] = share of thresholds at or above the error
        above = s.auc_steps - np.searchsorted(thresholds, root_errors(ws) * MM - TOL_MM, side="left")
        return above / s.auc_steps
    sums, n = _per_joint(ws, "auc_pck3d", err)
    return 100.0 * group_mean(sums, n, joints)
