"""`seed-constraint-*`: the seed's constraint-based reconstruction (Gleicher & Ferrier, §4–5).

Per frame, find joint positions X[J, 3] (world, m) that satisfy

- the bone lengths, ``|X_child - X_parent| = l_b`` (equalities), and
- every observed joint's image box (eq. 1), ``|u(X) - u_obs| <= d`` and
  ``|v(X) - v_obs| <= d`` with d = ``observations.d_px`` — in every camera that
  sees the joint (more cameras, more constraints),

chosen close to a predictor: ``p0`` the previous frame's solution, ``p1``
constant velocity ``2 x[t-1] - x[t-2]``. Frame 0 is the known initial pose.

Solver: damped Gauss-Newton projection (Goldenthal et al.'s fast projection with a
Levenberg-Marquardt damping), warm-started at the predictor, so it lands on the feasible
pose the predictor flows to (the exact nearest point is not unique on this non-convex
set). One iteration linearises the bone residuals (17 rows) and every currently violated
box half-space (rows of C, float[B + V, 3J]) and takes the minimum-norm step
``dX = -C^T (C C^T + lam I)^-1 r``; lam grows until the merit
``||r_bone||^2 + ||max(s, 0)||^2`` (m^2) decreases and shrinks after each accepted step
(with 2+ cameras the rows are nearly dependent and an undamped step diverges). Boxes:
an image box seen from camera c is a pyramid with apex at the camera centre = 4
half-spaces through the centre; with lens distortion the box edges are straightened by
the distortion's Jacobian at the box centre (exact without distortion; the final check
below uses the true projection). With hinge limits (below) the hinges are applied after
each of the first ``hinge_iters`` steps.

It stops when bones are within ``bone_tol_m / 2`` and the box half-spaces within
half the pixel tolerance (converted to metres at the predictor's depth), then
checks feasibility with the real projection: a frame is returned only if every
bone is within ``bone_tol_m`` (1e-4 m) and every box within ``box_tol_px``
(1e-3 px); otherwise it is a NaN row (the solution is still used as the next
frame's predictor, so tracking goes on).

Hinge model (``seed-constraint-limits``): for each knee (hip-knee-ankle) and
elbow (shoulder-elbow-wrist) with upper bone u and lower bone w:

- in-plane: the lower bone stays within ``hinge_plane_deg`` (35°) of the hinge
  plane, ``|w_hat . a| <= sin 35°``, where the hinge axis a is the previous
  frame's ``u x w`` (kept from an older frame while the limb is nearly straight,
  bend < 15°), re-orthogonalised against the current u;
- bend side: ``w . (a x u_hat) >= 0``. For knees a is the body's lateral axis
  (right hip -> left hip of the current iterate): the knee bends only backwards.
  For elbows (whose hinge axis twists with the upper arm) a is the previous-frame
  axis: the elbow keeps bending to the same side as in the previous frame.

Hinge corrections move the lower joint (ankle/wrist); they act during the first
``hinge_iters`` iterations to steer the solver onto the right fork, after which
the plain projections polish to feasibility (so the returned frames meet the
same tolerances as p0/p1).

Info per frame: ``max_box_violation_px``, ``max_bone_violation_m``,
``iterations``, ``feasible`` (bool); plus tolerances and counts.
"""

from __future__ import annotations

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements, Task

from .dlt import check_joint_order, normalized_observations


def box_halfspaces(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """The image boxes as half-spaces ``n . X <= b`` (world, unit normals, m).

    Returns normals float[F, 4C, J, 3] and offsets float[F, 4C, J]; a joint not
    seen by camera c has zero normals and zero offsets there (always satisfied).
    """
    obs = task.observations
    xy = normalized_observations(task)  # [F, C, J, 2] undistorted box centres
    d = np.asarray(obs.d_px, dtype=np.float64)
    F, C, J, _ = xy.shape
    normals = np.zeros((F, 4 * C, J, 3))
    offsets = np.zeros((F, 4 * C, J))
    for c, cam in enumerate(task.rig):
        seen = np.all(np.isfinite(xy[:, c]), axis=-1) & np.isfinite(d[:, c])
        q = np.where(seen[..., None], xy[:, c], 0.0)  # [F, J, 2]
        # A[F, J, 2, 2]: d(pixel)/d(undistorted normalised) at the box centre
        K2 = cam.K[:2, :2]
        if np.any(cam.dist != 0):
            eps = 1e-7
            jac = np.empty(q.shape + (2,))
            for k in range(2):
                step = np.zeros(2)
                step[k] = eps
                jac[..., k] = (cam.distort_normalized(q + step) - cam.distort_normalized(q - step)) / (2 * eps)
            A = np.einsum("ab,fjbc->fjac", K2, jac)
        else:
            A = np.broadcast_to(K2, (F, J, 2, 2))
        dz = np.where(seen, d[:, c], 0.0)
        for k in range(2):  # k = 0: u box edges, k = 1: v box edges
            a = A[..., k, :]  # [F, J, 2]
            aq = np.einsum("fji,fji->fj", a, q)
            # a.(xy_c - q z_c) <= d z_c  and  -a.(xy_c - q z_c) <= d z_c, in camera coordinates
            for sign, row in ((1.0, 4 * c + 2 * k), (-1.0, 4 * c + 2 * k + 1)):
                n_cam = np.concatenate([sign * a, (-sign * aq - dz)[..., None]], axis=-1)
                n_world = n_cam @ cam.R  # R^T n for each row
                norm = np.linalg.norm(n_world, axis=-1, keepdims=True)
                n_world = np.where(seen[..., None], n_world / np.where(norm > 0, norm, 1.0), 0.0)
                normals[:, row] = n_world
                offsets[:, row] = n_world @ cam.center_m
    return normals, offsets


def box_violation_px(task: Task, X: np.ndarray) -> np.ndarray:
    """float[F, J]: max over cameras of ``max(|du|, |dv|) - d`` clipped at 0, px, true projection
    (NaN projections, i.e. points behind a camera that sees them, count as infinite)."""
    obs = task.observations
    uv = np.asarray(obs.uv_px, dtype=np.float64)
    d = np.asarray(obs.d_px, dtype=np.float64)
    out = np.zeros(X.shape[:2])
    for c, cam in enumerate(task.rig):
        seen = np.all(np.isfinite(uv[:, c]), axis=-1)
        proj = cam.project(X)
        err = np.max(np.abs(proj - uv[:, c]), axis=-1) - d[:, c]
        err = np.where(np.isnan(err), np.inf, err)
        out = np.maximum(out, np.where(seen, np.maximum(err, 0.0), 0.0))
    return out


def bone_violation_m(bones: np.ndarray, lengths_m: np.ndarray, X: np.ndarray) -> np.ndarray:
    """float[..., B]: | |X_child - X_parent| - l |, m, for X float[..., J, 3]."""
    return np.abs(np.linalg.norm(X[..., bones[:, 1], :] - X[..., bones[:, 0], :], axis=-1) - lengths_m)


class SeedConstraint(Reconstructor):
    """The seed's per-frame constraint solver (module docstring); predictor 0 or 1, optional hinges."""

    name = "seed-constraint"
    version = "1"
    requirements = Requirements(min_cameras=1, needs_initial_pose=True, supports_missing=True)

    def __init__(self, predictor: int = 0, hinge_limits: bool = False, max_iter: int = 100,
                 bone_tol_m: float = 1e-4, box_tol_px: float = 1e-3, hinge_iters: int = 3,
                 hinge_plane_deg: float = 35.0, straight_deg: float = 15.0):
        if predictor not in (0, 1):
            raise ValueError(f"predictor must be 0 or 1, got {predictor!r}")
        self.predictor = predictor
        self.hinge_limits = hinge_limits
        self.max_iter = int(max_iter)
        self.bone_tol_m = float(bone_tol_m)
        self.box_tol_px = float(box_tol_px)
        self.hinge_iters = int(hinge_iters)
        self.sin_plane = float(np.sin(np.radians(hinge_plane_deg)))
        self.sin_straight = float(np.sin(np.radians(straight_deg)))

    # ---------------------------------------------------------------------------- hinges

    @staticmethod
    def _hinge_chains(skeleton) -> tuple[np.ndarray, np.ndarray]:
        """int[H, 3] (upper, middle, lower) joints of knees then elbows, and bool[H] is_knee."""
        names = skeleton.joint_names
        chains, knee = [], []
        for side in ("left", "right"):
            for (a, b, c), is_knee in ((("hip", "knee", "ankle"), True), (("shoulder", "elbow", "wrist"), False)):
                trio = [f"{side}_{a}", f"{side}_{b}", f"{side}_{c}"]
                if all(t in names for t in trio):
                    chains.append([names.index(t) for t in trio])
                    knee.append(is_knee)
        return np.array(chains, dtype=np.int64).reshape(-1, 3), np.array(knee, dtype=bool)

    def _hinge_axes(self, X: np.ndarray, chains: np.ndarray, old_axes: np.ndarray) -> np.ndarray:
        """float[H, 3]: hinge axes u x w (unit) of pose X; limbs bent less than `straight_deg`
        keep `old_axes` (the axis is undefined on a straight limb)."""
        u = X[chains[:, 1]] - X[chains[:, 0]]
        w = X[chains[:, 2]] - X[chains[:, 1]]
        cr = np.cross(u, w)
        s = np.linalg.norm(cr, axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        axes = cr / np.maximum(np.linalg.norm(cr, axis=1, keepdims=True), 1e-300)
        return np.where((s > self.sin_straight)[:, None], axes, old_axes)

    def _apply_hinges(self, X, chains, is_knee, axes, lat_pair):
        """Project each lower joint onto its hinge limits (in place)."""
        u = X[chains[:, 1]] - X[chains[:, 0]]
        u_hat = u / np.linalg.norm(u, axis=1, keepdims=True)
        w = X[chains[:, 2]] - X[chains[:, 1]]
        wl = np.linalg.norm(w, axis=1)
        a = axes - np.sum(axes * u_hat, axis=1, keepdims=True) * u_hat
        a /= np.maximum(np.linalg.norm(a, axis=1, keepdims=True), 1e-300)
        # in-plane: |w.a| <= sin(plane) |w|
        wa = np.sum(w * a, axis=1)
        excess = np.sign(wa) * np.maximum(np.abs(wa) - self.sin_plane * wl, 0.0)
        w = w - excess[:, None] * a
        # bend side: w . (side x u_hat) >= 0
        if lat_pair is not None:
            lat = X[lat_pair[0]] - X[lat_pair[1]]
            lat = lat / np.linalg.norm(lat)
            side = np.where(is_knee[:, None], lat[None, :], a)
        else:
            side = a
        n = np.cross(side, u_hat)
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        wn = np.sum(w * n, axis=1)
        w = w - np.minimum(wn, 0.0)[:, None] * n
        X[chains[:, 2]] = X[chains[:, 1]] + w

    @staticmethod
    def _residuals(X, bones, lengths, n_f, b_f):
        """Bone residuals float[B] (m), the violated half-spaces (k[V], j[V]) and their residuals
        float[V] (m, > 0) of pose X float[J, 3] against planes n_f float[K, J, 3], b_f float[K, J]."""
        D = X[bones[:, 1]] - X[bones[:, 0]]
        r_bone = np.sqrt(np.einsum("ij,ij->i", D, D)) - lengths
        s = np.einsum("kji,ji->kj", n_f, X) - b_f
        k, j = np.nonzero(s > 0.0)
        return r_bone, k, j, s[k, j]

    # ---------------------------------------------------------------------------- solve

    def reconstruct(self, task: Task) -> Prediction:
        check_joint_order(task)
        if task.initial_pose_m is None:
            raise ValueError(f"{self.label} needs the initial pose (task {task.task_id!r} has none)")
        skel = task.skeleton
        bones = skel.bones
        lengths = np.asarray(task.bone_lengths_m, dtype=np.float64)
        normals, offsets = box_halfspaces(task)
        F, K, J, _ = normals.shape
        # plane distance (m) that is half the pixel tolerance at this depth: box_tol/2 * z / f
        f_max = max(max(cam.focal_px) for cam in task.rig)
        centres = np.stack([cam.center_m for cam in task.rig])
        rows_b = np.arange(len(bones))

        chains, is_knee = self._hinge_chains(skel) if self.hinge_limits else (np.zeros((0, 3), int), None)
        names = skel.joint_names
        lat_pair = ((names.index("left_hip"), names.index("right_hip"))
                    if {"left_hip", "right_hip"} <= set(names) else None)

        X0 = np.asarray(task.initial_pose_m, dtype=np.float64).copy()
        out = np.full((F, J, 3), np.nan)
        iters = np.zeros(F, dtype=np.int64)
        track = np.empty((F, J, 3))
        track[0] = X0
        axes = self._hinge_axes(X0, chains, np.zeros((len(chains), 3))) if len(chains) else None
        for f in range(1, F):
            if self.predictor == 1 and f >= 2:
                X = 2.0 * track[f - 1] - track[f - 2]
            else:
                X = track[f - 1].copy()
            depth = np.min(np.linalg.norm(X[None] - centres[:, None], axis=-1))
            box_tol_m = 0.5 * self.box_tol_px * depth / f_max
            n_f, b_f = normals[f], offsets[f]
            it = 0
            lam = 1e-6  # Levenberg-Marquardt damping of the minimum-norm step (adaptive)
            r_bone, act_k, act_j, r_box = self._residuals(X, bones, lengths, n_f, b_f)
            merit = r_bone @ r_bone + r_box @ r_box
            while it < self.max_iter:
                it += 1
                if np.abs(r_bone).max() <= 0.5 * self.bone_tol_m and (r_box.size == 0 or
                                                                   r_box.max() <= box_tol_m):
                    break
                # Damped Gauss-Newton projection: the minimum-norm step ``-C^T (C C^T + lam I)^-1 r``
                # that zeroes the linearised bone residuals and puts every violated half-space on its
                # boundary (Goldenthal et al.'s fast projection). With two or more cameras the active
                # rows (17 bones + up to 4 box edges per joint and camera) are nearly dependent, so an
                # undamped step explodes; lam grows until the merit ||r_bone||^2 + ||max(s, 0)||^2
                # decreases and shrinks after each accepted step.
                nb, nv = len(bones), act_k.size
                D = X[bones[:, 1]] - X[bones[:, 0]]
                e = D / np.linalg.norm(D, axis=1, keepdims=True)
                C = np.zeros((nb + nv, J, 3))
                C[rows_b, bones[:, 1]] = e
                C[rows_b, bones[:, 0]] = -e
                C[nb + np.arange(nv), act_j] = n_f[act_k, act_j]
                C = C.reshape(nb + nv, 3 * J)
                M = C @ C.T
                r = np.concatenate([r_bone, r_box])
                diag = np.diag_indices_from(M)
                for _ in range(12):
                    Md = M.copy()
                    Md[diag] += lam
                    X_new = X - (np.linalg.solve(Md, r) @ C).reshape(J, 3)
                    rb_new, k_new, j_new, rx_new = self._residuals(X_new, bones, lengths, n_f, b_f)
                    m_new = rb_new @ rb_new + rx_new @ rx_new
                    if m_new < merit:
                        X, r_bone, act_k, act_j, r_box, merit = X_new, rb_new, k_new, j_new, rx_new, m_new
                        lam = max(lam / 3.0, 1e-12)
                        break
                    lam *= 10.0
                else:
                    break  # no descent: stalled (the frame fails the feasibility check)
                if axes is not None and it <= self.hinge_iters:
                    self._apply_hinges(X, chains, is_knee, axes, lat_pair)
                    r_bone, act_k, act_j, r_box = self._residuals(X, bones, lengths, n_f, b_f)
                    merit = r_bone @ r_bone + r_box @ r_box
            iters[f] = it
            track[f] = X
            if axes is not None:
                axes = self._hinge_axes(X, chains, axes)
        box_px = box_violation_px(task, track).max(axis=1)
        bone_m = bone_violation_m(bones, lengths, track).max(axis=1)
        feasible = (box_px <= self.box_tol_px) & (bone_m <= self.bone_tol_m)
        feasible[0] = True  # the given initial pose
        out[feasible] = track[feasible]
        info = {
            "max_box_violation_px": box_px, "max_bone_violation_m": bone_m, "iterations": iters,
            "feasible": feasible, "frames_given_up": int((~feasible).sum()),
            "box_tol_px": self.box_tol_px, "bone_tol_m": self.bone_tol_m,
        }
        return Prediction(out, info)


class SeedConstraintP0(SeedConstraint):
    """0th-order predictor: start each frame from the previous solution."""

    name = "seed-constraint-p0"

    def __init__(self, **kwargs):
        super().__init__(predictor=0, hinge_limits=False, **kwargs)


class SeedConstraintP1(SeedConstraint):
    """1st-order predictor: start each frame from 2 x[t-1] - x[t-2]."""

    name = "seed-constraint-p1"

    def __init__(self, **kwargs):
        super().__init__(predictor=1, hinge_limits=False, **kwargs)


class SeedConstraintLimits(SeedConstraint):
    """0th-order predictor plus knee/elbow hinge limits (module docstring)."""

    name = "seed-constraint-limits"

    def __init__(self, **kwargs):
        kwargs.setdefault("predictor", 0)
        super().__init__(hinge_limits=True, **kwargs)
