"""`dlt`: multi-view linear triangulation (Hartley & Zisserman's homogeneous DLT).

Each view c that sees joint j in frame f contributes two rows to a 4-column
system in the homogeneous point h = (X, 1) (world, m), written in the camera's
*undistorted normalised* coordinates (x, y) = (X_c/Z_c, Y_c/Z_c), P_c = [R | t]::

    x * P_c[2] - P_c[0]
    y * P_c[2] - P_c[1]

Rows of views that do not see the point are zero, so every (frame, joint) is
one [2C, 4] system and all of them are solved at once. The solution is the
right singular vector of the smallest singular value. Two solvers give it:

- ``"inverse"`` (default): the 4x4 normal matrix A^T A is formed directly as one
  matrix product of per-view coefficients (x^2 + y^2, -x, -y, 1) with per-camera
  outer products of the rows of P_c (`normal_matrices`; A itself is never built);
  its smallest eigenvector starts at the inhomogeneous least-squares point
  (h_3 = 1, a 3x3 solve) and takes two steps of inverse iteration, all by block
  elimination with the closed-form 3x3 inverse as plain vector arithmetic over the
  points. Inverse iteration converges at the rate sigma_min^2 / sigma_2^2 per step
  (~0 for exact data, tiny for pixel noise), so it agrees with the SVD to rounding;
  >= 1e6 points/s with 3 views;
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
    normalised coordinates (X_c/Z_c, Y_c/Z_c); NaN where not seen.

    A camera without distortion (``dist`` all zero) only needs K^-1 (no undistortion
    iteration is started for it)."""
    uv = np.asarray(task.observations.uv_px, dtype=np.float64)
    out = np.empty_like(uv)
    for c, cam in enumerate(task.rig):
        if np.any(np.asarray(cam.dist) != 0):
            out[:, c] = cam.undistort_points(uv[:, c], output="normalized")
        else:
            out[:, c] = cam.pixels_to_normalized(uv[:, c])
    return out


def projection_matrices(rig) -> np.ndarray:
    """float[C, 3, 4]: [R | t] per camera, world (m) -> camera frame (normalised projection)."""
    return np.stack([np.concatenate([cam.R, cam.t[:, None]], axis=1) for cam in rig])


def normal_matrices(xy_norm: np.ndarray, P: np.ndarray, w2: np.ndarray) -> np.ndarray:
    """float[16, F*J]: the DLT normal matrices A^T A, one row-major 4x4 per column (point
    index f * J + j; world m, homogeneous).

    xy_norm: float[F, C, J, 2] normalised coordinates (finite where w2 > 0).
    P: float[C, 3, 4]. w2: float[F, C, J] squared row weights (0 = view unused).
    One view's two rows r_x = x P2 - P0, r_y = y P2 - P1 add
    ``(x^2 + y^2) P2 P2^T - x (P2 P0^T + P0 P2^T) - y (P2 P1^T + P1 P2^T) + P0 P0^T + P1 P1^T``,
    so A^T A is one [16, 4C] x [4C, F*J] matrix product of per-camera outer products with
    per-view coefficients (the [N, 2C, 4] systems are never built). Entry-major layout:
    each of the 16 entries is a contiguous vector over the points.
    """
    F, C, J, _ = xy_norm.shape
    use = w2 > 0
    x = np.where(use, xy_norm[..., 0], 0.0).transpose(1, 0, 2)  # [C, F, J]
    y = np.where(use, xy_norm[..., 1], 0.0).transpose(1, 0, 2)
    w = w2.transpose(1, 0, 2)
    coef = np.empty((C, 4, F, J))
    coef[:, 0] = w * (x * x + y * y)
    coef[:, 1] = -w * x
    coef[:, 2] = -w * y
    coef[:, 3] = w
    P0, P1, P2 = P[:, 0], P[:, 1], P[:, 2]

    def outer(a, b):  # [C, 4, 4]
        return a[:, :, None] * b[:, None, :]

    basis = np.stack(
        [outer(P2, P2), outer(P2, P0) + outer(P0, P2), outer(P2, P1) + outer(P1, P2), outer(P0, P0) + outer(P1, P1)],
        axis=1,
    )  # [C, 4 coefficients, 4, 4]
    return basis.reshape(4 * C, 16).T @ coef.reshape(4 * C, F * J)


def _smallest_eigvec_points(M: np.ndarray, steps: int = 2) -> np.ndarray:
    """float[3, N]: X = h[:3] / h[3] for h the eigenvector of the smallest eigenvalue of each
    symmetric 4x4 M (float[16, N], row-major entries by column; world m).

    Start from the inhomogeneous least-squares point X0 = -A^-1 m (A the 3x3 block, m the
    last column), then ``steps`` inverse-iteration steps ``h <- (M + eps I)^-1 h`` done by
    block elimination with the closed-form 3x3 inverse (adjugate / det), all as vector
    arithmetic over N. h is kept as (X, 1), so the iteration never overflows even when
    M + eps I is nearly singular (exact data). Singular M (fewer than 2 views) gives
    non-finite X, silently.
    """
    eps = 1e-12 * (M[0] + M[5] + M[10] + M[15])
    a, b, c = M[0] + eps, M[1], M[2]
    d, e, f = M[5] + eps, M[6], M[10] + eps
    m0, m1, m2 = M[3], M[7], M[11]
    s = M[15] + eps
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        # adjugate of the symmetric [[a b c] [b d e] [c e f]], divided by the determinant
        i00, i01, i02 = d * f - e * e, c * e - b * f, b * e - c * d
        inv_det = 1.0 / (a * i00 + b * i01 + c * i02)
        i00 *= inv_det
        i01 *= inv_det
        i02 *= inv_det
        i11, i12, i22 = (a * f - c * c) * inv_det, (b * c - a * e) * inv_det, (a * d - b * b) * inv_det

        def solve3(v0, v1, v2):
            return (i00 * v0 + i01 * v1 + i02 * v2, i01 * v0 + i11 * v1 + i12 * v2, i02 * v0 + i12 * v1 + i22 * v2)

        z0, z1, z2 = solve3(m0, m1, m2)
        S = s - (m0 * z0 + m1 * z1 + m2 * z2)  # Schur complement of A in M + eps I
        X0, X1, X2 = -z0, -z1, -z2
        for _ in range(steps):
            y0, y1, y2 = solve3(X0, X1, X2)
            g = S / (1.0 - (m0 * y0 + m1 * y1 + m2 * y2))  # 1 / h_3 of the new iterate
            X0, X1, X2 = y0 * g - z0, y1 * g - z1, y2 * g - z2
    return np.stack([X0, X1, X2])


def triangulate(
    xy_norm: np.ndarray, P: np.ndarray, solver: str = "inverse", weights: np.ndarray | None = None
) -> np.ndarray:
    """Linear triangulation of every point from every view that sees it.

    xy_norm: float[F, C, J, 2] undistorted normalised coordinates, NaN = not seen.
    P: float[C, 3, 4] normalised projection matrices [R | t].
    weights: optional float[F, C, J] row weights (e.g. confidence); 0 drops a view.
    Returns float[F, J, 3] world points (m); NaN where fewer than 2 views see the point.
    """
    F, C, J, _ = xy_norm.shape
    seen = np.isfinite(xy_norm[..., 0]) & np.isfinite(xy_norm[..., 1])  # [F, C, J]
    if weights is not None:
        seen &= np.asarray(weights) > 0
    w = seen.astype(np.float64) if weights is None else np.where(seen, weights, 0.0)
    # only points seen by >= 2 views have a solution
    ok = (seen.sum(axis=1) >= 2).reshape(F * J)
    if solver == "svd":
        X = np.full((F * J, 3), np.nan)
        xy = np.where(seen[..., None], xy_norm, 0.0)
        # rows [F, C, J, 2, 4]; missing views give zero rows
        rows = xy[..., None] * P[None, :, None, 2:3, :] - P[None, :, None, 0:2, :]
        rows *= w[..., None, None]
        A = rows.transpose(0, 2, 1, 3, 4).reshape(F * J, 2 * C, 4)[ok]
        h = np.linalg.svd(A, full_matrices=False)[2][:, -1, :]
        with np.errstate(divide="ignore", invalid="ignore"):  # a point at infinity (h_3 = 0) stays non-finite
            X[ok] = h[:, :3] / h[:, 3:4]
    elif solver == "inverse":
        X = _smallest_eigvec_points(normal_matrices(xy_norm, P, w * w)).T  # [F*J, 3]
        X[~ok] = np.nan  # the rest were solved on a singular M and are dropped
    else:
        raise ValueError(f"solver must be 'inverse' or 'svd', got {solver!r}")
    return X.reshape(F, J, 3)


def hold_nearest(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Fill each joint's missing frames with its previous finite position (else the next).

    X: float[F, J, 3] with NaN joints. Returns (filled X, bool[F, J] filled). A joint that is
    never finite stays NaN. Vectorised: index of the last / next finite frame per joint.
    """
    ok = np.all(np.isfinite(X), axis=-1)  # [F, J]
    f = np.arange(X.shape[0])[:, None]
    last = np.maximum.accumulate(np.where(ok, f, -1), axis=0)
    nxt = np.minimum.accumulate(np.where(ok, f, X.shape[0])[::-1], axis=0)[::-1]
    src = np.where(last >= 0, last, nxt)  # [F, J]
    has = src < X.shape[0]
    out = np.full_like(X, np.nan)
    j = np.broadcast_to(np.arange(X.shape[1]), src.shape)
    out[has] = X[src[has], j[has]]
    return out, ~ok & has


class DLT(Reconstructor):
    """Multi-view linear triangulation, every frame and joint at once (see module docstring).

    A joint seen by fewer than two views in a frame holds its nearest triangulated position in
    time (the previous one, else the next); a frame is given up (NaN row) only when some joint
    is never triangulated at all.
    """

    name = "dlt"
    version = "2"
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
        X, held = hold_nearest(X)
        given_up = ~np.all(np.isfinite(X), axis=(1, 2))
        X[given_up] = np.nan
        return Prediction(
            X,
            {
                "joints_triangulated": per_joint_ok.sum(axis=1),
                "joints_held": held.sum(axis=1),
                "frames_given_up": int(given_up.sum()),
            },
        )


def check_joint_order(task: Task) -> None:
    """Raise ValueError unless the observations' joints (axis J of ``uv_px``) are the skeleton's
    joints in the same order: a method that uses bones or bone lengths would otherwise pair the
    wrong joints and return a confident but wrong pose."""
    obs_names = tuple(getattr(task.observations, "joint_names", ()) or ())
    if obs_names and obs_names != tuple(task.skeleton.joint_names):
        raise ValueError(
            f"task {task.task_id!r}: observation joints {obs_names} are not the skeleton's "
            f"joints {tuple(task.skeleton.joint_names)} (different order or names)"
        )
