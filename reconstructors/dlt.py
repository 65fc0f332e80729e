"""`dlt`: multi-view linear triangulation (Hartley & Zisserman's homogeneous DLT).

Each view c that sees joint j in frame f contributes two rows to a 4-column
system in the homogeneous point h = (X, 1) (world, m), written in the camera's
*undistorted normalised* coordinates (x, y) = (X_c/Z_c, Y_c/Z_c), P_c = [R | t]::

    x * P_c[2] - P_c[0]
    y * P_c[2] - P_c[1]

Rows of views that do not see the point are zero, so every (frame, joint) is
one [2C, 4] system and all of them are solved at once. The solution is the
right singular vector of the smallest singular value. Two solvers give it:

- ``"inverse"`` (default): two steps of inverse iteration on the 4x4 normal
  matrix A^T A (batched ``np.linalg.solve``), which converges to that singular
  vector at the rate sigma_min^2 / sigma_2^2 per step (~0 for exact data, tiny
  for pixel noise) and is ~5x faster than LAPACK's per-matrix SVD;
- ``"svd"``: batched ``np.linalg.svd`` on the stacked [F*J, 2C, 4] systems.

A (frame, joint) seen by fewer than 2 views is NaN in `triangulate`; a frame
with any such joint becomes a NaN row of the Prediction (the contract: a frame
is given up as a whole), and ``info["joints_triangulated"]`` keeps the count
per frame so partial frames are visible.
"""

from __future__ import annotations

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements, Task


def normalized_observations(task: Task) -> np.ndarray:
    """float[F, C, J, 2]: observations with lens distortion removed, in each camera's
    normalised coordinates (X_c/Z_c, Y_c/Z_c); NaN where not seen."""
    uv = np.asarray(task.observations.uv_px, dtype=np.float64)
    out = np.empty_like(uv)
    for c, cam in enumerate(task.rig):
        out[:, c] = cam.undistort_points(uv[:, c], output="normalized")
    return out


def projection_matrices(rig) -> np.ndarray:
    """float[C, 3, 4]: [R | t] per camera, world (m) -> camera frame (normalised projection)."""
    return np.stack([np.concatenate([cam.R, cam.t[:, None]], axis=1) for cam in rig])


def triangulate(xy_norm: np.ndarray, P: np.ndarray, solver: str = "inverse",
                weights: np.ndarray | None = None) -> np.ndarray:
    """Linear triangulation of every point from every view that sees it.

    xy_norm: float[F, C, J, 2] undistorted normalised coordinates, NaN = not seen.
    P: float[C, 3, 4] normalised projection matrices [R | t].
    weights: optional float[F, C, J] row weights (e.g. confidence); 0 drops a view.
    Returns float[F, J, 3] world points (m); NaN where fewer than 2 views see the point.
    """
    F, C, J, _ = xy_norm.shape
    seen = np.all(np.isfinite(xy_norm), axis=-1)  # [F, C, J]
    if weights is not None:
        seen &= np.asarray(weights) > 0
    xy = np.where(seen[..., None], xy_norm, 0.0)
    w = seen.astype(np.float64) if weights is None else np.where(seen, weights, 0.0)
    # rows [F, C, J, 2, 4]; missing views give zero rows (they add nothing to A^T A)
    rows = xy[..., None] * P[None, :, None, 2:3, :] - P[None, :, None, 0:2, :]
    rows *= w[..., None, None]
    A = rows.transpose(0, 2, 1, 3, 4).reshape(F * J, 2 * C, 4)
    # only points seen by >= 2 views have a solution; the rest never reach the solver
    ok = (seen.sum(axis=1) >= 2).reshape(F * J)
    A = A[ok]
    if solver == "svd":
        h = np.linalg.svd(A, full_matrices=False)[2][:, -1, :]
    elif solver == "inverse":
        M = np.einsum("nki,nkj->nij", A, A)
        # a tiny relative shift keeps M invertible at an exact solution (noise-free data);
        # it leaves the eigenvectors unchanged and barely slows the convergence
        shift = 1e-12 * np.trace(M, axis1=1, axis2=2)
        M[:, np.arange(4), np.arange(4)] += shift[:, None]
        h = np.ones((A.shape[0], 4, 1))
        for _ in range(2):
            h = np.linalg.solve(M, h)
            h /= np.linalg.norm(h, axis=1, keepdims=True)
        h = h[..., 0]
    else:
        raise ValueError(f"solver must be 'inverse' or 'svd', got {solver!r}")
    X = np.full((F * J, 3), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):  # a point at infinity (h_3 = 0) stays non-finite
        X[ok] = h[:, :3] / h[:, 3:4]
    return X.reshape(F, J, 3)


class DLT(Reconstructor):
    """Multi-view linear triangulation, every frame and joint at once (see module docstring)."""

    name = "dlt"
    version = "1"
    requirements = Requirements(min_cameras=2, supports_missing=True)

    def __init__(self, solver: str = "inverse"):
        if solver not in ("inverse", "svd"):
            raise ValueError(f"solver must be 'inverse' or 'svd', got {solver!r}")
        self.solver = solver

    @property
    def label(self) -> str:
        return self.name if self.solver == "inverse" else f"{self.name}(svd)"

    def reconstruct(self, task: Task) -> Prediction:
        X = triangulate(normalized_observations(task), projection_matrices(task.rig), self.solver)
        per_joint_ok = np.all(np.isfinite(X), axis=-1)  # [F, J]
        X[~per_joint_ok.all(axis=1)] = np.nan
        return Prediction(X, {"joints_triangulated": per_joint_ok.sum(axis=1),
                              "frames_given_up": int((~per_joint_ok.all(axis=1)).sum())})


def check_joint_order(task: Task) -> None:
    """Raise ValueError unless the observations' joints (axis J of ``uv_px``) are the skeleton's
    joints in the same order: a method that uses bones or bone lengths would otherwise pair the
    wrong joints and return a confident but wrong pose."""
    obs_names = tuple(getattr(task.observations, "joint_names", ()) or ())
    if obs_names and obs_names != tuple(task.skeleton.joint_names):
        raise ValueError(f"task {task.task_id!r}: observation joints {obs_names} are not the skeleton's "
                         f"joints {tuple(task.skeleton.joint_names)} (different order or names)")
