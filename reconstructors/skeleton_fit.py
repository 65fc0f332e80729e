"""`skeleton-fit`: multi-view least squares over joint positions with bone-length residuals.

Unknowns: X[F, J, 3] world joint positions (m), all frames at once (the problem
is block-diagonal over frames, which the sparse Jacobian pattern tells scipy).
Residuals, solved with ``scipy.optimize.least_squares`` (trust-region
reflective, ``soft_l1`` robust loss, finite-difference Jacobian grouped by
``jac_sparsity``, so a Jacobian costs ~7 residual evaluations whatever F is):

- reprojection, px, per observed (frame, camera, joint) and image axis:
  ``(project(X) - uv_obs) * confidence / sigma`` with ``sigma = max(d_px, 0.5)``
  px (the box half-width; the floor keeps exact observations, d = 0, finite);
- bone length, ``(|X_child - X_parent| - l_b) / bone_sigma_m`` with
  ``bone_sigma_m = 1e-3`` m (stiffer weights make the sparse trust-region solve
  crawl; see the final step);
- a weak anchor ``(X - X_init) / 0.1 m`` on joints seen by fewer than 2 cameras in
  that frame (their position along the ray / about the parent is otherwise free).

Last, bones are made exact (to ~1e-9 m) by a Gauss-Newton projection onto the
bone-length manifold, batched over frames: the minimum-norm joint correction
``dX = -G^T (G G^T)^-1 r`` (G the bone-residual Jacobian), 3 steps. The fit
already holds bones to about a millimetre, so this moves joints by well under a
pixel's worth.

Initialisation: `dlt` per joint; joints it cannot triangulate take the same
joint's nearest triangulated frame, or (never triangulated) the parent's
position. A frame in which fewer than half the joints have 2 views is given up
(NaN row). ``soft_l1`` with ``f_scale = 3`` keeps a few outlying observations
from dragging a joint; the bone residuals are far inside its quadratic zone at
the solution.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

from bench.plugins import Prediction, Reconstructor, Requirements, Task

from .dlt import check_joint_order, normalized_observations, projection_matrices, triangulate


def _fill_initial(X: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """float[F, J, 3]: X with NaN joints filled from the nearest frame that has the joint,
    else from the parent (+1 cm down, so bones are never of zero length)."""
    X = X.copy()
    F, J, _ = X.shape
    frames = np.arange(F)
    for j in range(J):
        ok = np.all(np.isfinite(X[:, j]), axis=-1)
        if ok.any() and not ok.all():
            good = np.flatnonzero(ok)
            nearest = good[np.clip(np.searchsorted(good, frames), 0, len(good) - 1)]
            left = good[np.clip(np.searchsorted(good, frames) - 1, 0, len(good) - 1)]
            pick = np.where(np.abs(left - frames) < np.abs(nearest - frames), left, nearest)
            X[~ok, j] = X[pick[~ok], j]
        elif not ok.any():
            X[:, j] = X[:, parents[j]] + np.array([0.0, -0.01, 0.0]) if j > 0 else 0.0
    return X


def project_bone_lengths(X: np.ndarray, bones: np.ndarray, lengths_m: np.ndarray, steps: int = 3) -> np.ndarray:
    """float[F, J, 3] -> the nearby pose with exact bone lengths (min-norm Gauss-Newton steps,
    batched over frames). bones int[B, 2] (parent, child), lengths_m float[B]."""
    X = X.copy()
    F, J, _ = X.shape
    B = len(bones)
    rows = np.arange(B)
    for _ in range(steps):
        D = X[:, bones[:, 1]] - X[:, bones[:, 0]]  # [F, B, 3]
        ln = np.linalg.norm(D, axis=-1)
        e = D / ln[..., None]
        G = np.zeros((F, B, J, 3))
        G[:, rows, bones[:, 1]] = e
        G[:, rows, bones[:, 0]] = -e
        G = G.reshape(F, B, 3 * J)
        y = np.linalg.solve(G @ G.transpose(0, 2, 1), (ln - lengths_m)[..., None])
        X -= (G.transpose(0, 2, 1) @ y).reshape(F, J, 3)
    return X


class SkeletonFit(Reconstructor):
    """Bundle-adjustment-style joint fit with near-hard bone lengths (module docstring)."""

    name = "skeleton-fit"
    version = "1"
    requirements = Requirements(min_cameras=2, supports_missing=True)

    def __init__(
        self,
        bone_sigma_m: float = 1e-3,
        min_sigma_px: float = 0.5,
        anchor_sigma_m: float = 0.1,
        loss: str = "soft_l1",
        f_scale: float = 3.0,
        max_nfev: int = 50,
    ):
        self.bone_sigma_m = bone_sigma_m
        self.min_sigma_px = min_sigma_px
        self.anchor_sigma_m = anchor_sigma_m
        self.loss = loss
        self.f_scale = f_scale
        self.max_nfev = max_nfev

    def reconstruct(self, task: Task) -> Prediction:
        check_joint_order(task)
        obs = task.observations
        uv = np.asarray(obs.uv_px, dtype=np.float64)
        F, C, J, _ = uv.shape
        bones = task.skeleton.bones
        lengths = np.asarray(task.bone_lengths_m, dtype=np.float64)
        X_dlt = triangulate(normalized_observations(task), projection_matrices(task.rig))
        seen = np.all(np.isfinite(uv), axis=-1)  # [F, C, J]
        n_views = seen.sum(axis=1)  # [F, J]
        keep = (n_views >= 2).sum(axis=1) * 2 >= J  # frames we answer
        out = np.full((F, J, 3), np.nan)
        if not keep.any():
            return Prediction(out, {"frames_given_up": F, "nfev": 0})
        fidx = np.flatnonzero(keep)
        Fk = len(fidx)
        X0 = _fill_initial(X_dlt[fidx], task.skeleton.parents)
        uv_k, seen_k = uv[fidx], seen[fidx]
        sigma = np.maximum(np.asarray(obs.d_px, dtype=np.float64)[fidx], self.min_sigma_px)
        conf = np.asarray(obs.confidence, dtype=np.float64)[fidx]
        w = np.where(seen_k, np.nan_to_num(conf) / sigma, 0.0)  # [Fk, C, J]
        uv_obs = np.where(seen_k[..., None], uv_k, 0.0)
        anchored = n_views[fidx] < 2  # [Fk, J]
        a_f, a_j = np.nonzero(anchored)
        cams = list(task.rig)

        # residual layout: [reproj (Fk, C, J, 2) | bones (Fk, B) | anchors (A, 3)]
        def residuals(x: np.ndarray) -> np.ndarray:
            X = x.reshape(Fk, J, 3)
            proj = np.stack([cam.project(X) for cam in cams], axis=1)  # [Fk, C, J, 2]
            r_img = np.where(seen_k[..., None], np.nan_to_num(proj - uv_obs, nan=1e6), 0.0) * w[..., None]
            r_bone = (np.linalg.norm(X[:, bones[:, 1]] - X[:, bones[:, 0]], axis=-1) - lengths) / self.bone_sigma_m
            r_anchor = (X[a_f, a_j] - X0[a_f, a_j]) / self.anchor_sigma_m
            return np.concatenate([r_img.ravel(), r_bone.ravel(), r_anchor.ravel()])

        # sparsity: which unknowns (frame, joint, xyz) each residual depends on
        var = np.arange(Fk * J * 3).reshape(Fk, J, 3)
        rows, cols = [], []
        n_img = Fk * C * J * 2
        r_img_idx = np.arange(n_img).reshape(Fk, C, J, 2)
        rows.append(np.repeat(r_img_idx[..., None], 3, axis=-1).ravel())
        cols.append(np.broadcast_to(var[:, None, :, None, :], (Fk, C, J, 2, 3)).ravel())
        r_bone_idx = n_img + np.arange(Fk * len(bones)).reshape(Fk, len(bones))
        for end in (0, 1):
            rows.append(np.repeat(r_bone_idx[..., None], 3, axis=-1).ravel())
            cols.append(var[:, bones[:, end]].ravel())
        n_bone = Fk * len(bones)
        r_anchor_idx = n_img + n_bone + np.arange(3 * len(a_f))
        rows.append(r_anchor_idx)
        cols.append(var[a_f, a_j].ravel())
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        pattern = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_img + n_bone + 3 * len(a_f), Fk * J * 3))

        sol = least_squares(
            residuals,
            X0.ravel(),
            jac_sparsity=pattern.tocsr(),
            method="trf",
            loss=self.loss,
            f_scale=self.f_scale,
            x_scale=1e-3,
            max_nfev=self.max_nfev,
            tr_solver="lsmr",
        )
        X = project_bone_lengths(sol.x.reshape(Fk, J, 3), bones, lengths)
        out[fidx] = X
        bone_err = np.abs(np.linalg.norm(X[:, bones[:, 1]] - X[:, bones[:, 0]], axis=-1) - lengths)
        return Prediction(
            out,
            {
                "frames_given_up": int((~keep).sum()),
                "nfev": int(sol.nfev),
                "status": int(sol.status),
                "max_bone_violation_m": float(bone_err.max()),
            },
        )
