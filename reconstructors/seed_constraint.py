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
below uses the true projection). With hinge limits (below) the depth forks of the knees
and elbows are then chosen discretely.

It stops when bones are within ``bone_tol_m / 2`` and the box half-spaces within
half the pixel tolerance (converted to metres at the predictor's depth), then
checks feasibility with the real projection: a frame is returned only if every
bone is within ``bone_tol_m`` (1e-4 m) and every box within ``box_tol_px``
(1e-3 px); otherwise it is a NaN row (the solution is still used as the next
frame's predictor, so tracking goes on).

Hinge model (``seed-constraint-limits``): the knee (hip-knee-ankle) and the elbow
(shoulder-elbow-wrist), upper bone u, lower bone w, are hinges that flex to one side only:

- bend side ``w . n >= 0`` with ``n = unit(s x u)``, s the hinge's reference axis. For knees
  s is the body's lateral axis (right hip -> left hip of the current solution): the shank
  only flexes backwards (no hyperextension). The elbow's axis twists with the upper arm, so
  its s is the previous frame's axis ``unit(u x w)`` (kept from an older frame while the arm
  is nearly straight, bend < ``straight_deg`` = 15°): the elbow keeps flexing to the same side;
- bend angle ``angle(u, w) <= max_bend_deg`` (150°).

The limits are enforced by a *discrete fork choice* (the seed: "a knee joint motion can be
constrained to allow only a physically plausible range of motion"), monocular only: after the
projection has converged, for each limb the middle joint (knee/elbow) is put on its viewing
ray (the box centre's) at bone length from the upper joint — 2 depth forks — and the lower
joint (ankle/wrist) on its ray at bone length from that — 2 forks; of the 4 combinations the
ones within the limits are kept (else the least violating one) and the closest to the
predictor wins; toes follow the ankle on the fork nearest their old offset. If that changes
the limb, the pose is projected again (plain steps) and replaces the solution only if it
passes the feasibility check below, so every returned frame meets the same tolerances as
p0/p1. With 2+ cameras the forks do not exist and the choice is skipped.

Optionally (``hinge_iters`` > 0, default 0) the limits are also applied as projections after
each of the first ``hinge_iters`` solver steps (lower bone pulled into the hinge plane, within
``hinge_plane_deg``, and to the allowed side), followed by up to ``max_iter`` plain steps.
The predictor is ``x[t-1] + velocity_gain (x[t-1] - x[t-2])``; ``velocity_gain`` defaults
to the predictor order (0 for ``-limits``: p0).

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


def box_violation_px(task: Task, X: np.ndarray, frames=slice(None)) -> np.ndarray:
    """float[F, J]: max over cameras of ``max(|du|, |dv|) - d`` clipped at 0, px, true projection
    (NaN projections, i.e. points behind a camera that sees them, count as infinite).
    X float[F, J, 3] holds the task's frames `frames` (index or slice into the task's frames)."""
    obs = task.observations
    uv = np.asarray(obs.uv_px, dtype=np.float64)[frames]
    d = np.asarray(obs.d_px, dtype=np.float64)[frames]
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

    def __init__(
        self,
        predictor: int = 0,
        hinge_limits: bool = False,
        max_iter: int = 100,
        bone_tol_m: float = 1e-4,
        box_tol_px: float = 1e-3,
        hinge_iters: int = 0,
        hinge_plane_deg: float = 35.0,
        straight_deg: float = 15.0,
        velocity_gain: float | None = None,
        fork_choice: bool = True,
        max_bend_deg: float = 150.0,
    ):
        if predictor not in (0, 1):
            raise ValueError(f"predictor must be 0 or 1, got {predictor!r}")
        self.predictor = predictor
        # predictor x[t-1] + g (x[t-1] - x[t-2]): g = 0 is p0, g = 1 is p1
        self.velocity_gain = float(predictor if velocity_gain is None else velocity_gain)
        self.hinge_limits = hinge_limits
        self.max_iter = int(max_iter)
        self.bone_tol_m = float(bone_tol_m)
        self.box_tol_px = float(box_tol_px)
        self.hinge_iters = int(hinge_iters)
        self.sin_plane = float(np.sin(np.radians(hinge_plane_deg)))
        self.sin_straight = float(np.sin(np.radians(straight_deg)))
        self.fork_choice = bool(fork_choice)
        self.cos_max_bend = float(np.cos(np.radians(max_bend_deg)))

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
    def _ray_sphere(o: np.ndarray, r: np.ndarray, p: np.ndarray, l: float) -> np.ndarray:
        """float[2, 3]: the two points o + s r (r unit) at distance l from p (m): the near and the
        far depth fork; where the ray misses the sphere both are its closest point to p."""
        b = r @ (p - o)
        disc = np.sqrt(max(b * b - (p - o) @ (p - o) + l * l, 0.0))
        return o + np.array([[b - disc], [b + disc]]) * r

    def _hinge_violation(self, u, w, side):
        """Hinge-limit violation (dimensionless, 0 = satisfied) of upper bone u and lower bone w
        float[3] (m): ``max(0, -w_hat . n)`` with n = unit(side x u) (bend to the allowed side)
        plus ``max(0, cos(max bend) - cos(bend))`` (no bend beyond max_bend_deg)."""
        n = np.cross(side, u)
        n /= max(np.linalg.norm(n), 1e-300)
        wl = np.linalg.norm(w)
        cos_bend = (u @ w) / (np.linalg.norm(u) * wl)
        return max(0.0, -(w @ n) / wl) + max(0.0, self.cos_max_bend - cos_bend)

    def _choose_forks(self, X, pred, rays, origin, chains, leaves, is_knee, axes, lat_pair, bone_len):
        """Discrete depth-fork choice for each hinge limb of the monocular solution X float[J, 3].

        For each chain (upper a, middle b, lower c): the middle joint lies on its viewing ray at
        bone length from a (2 forks), the lower joint on its ray at bone length from the chosen
        middle joint (2 forks): of the 4 combinations, the ones within the hinge limits
        (`_hinge_violation` <= 1e-3) are kept (if none is, the least violating) and the one closest
        to the predictor `pred` float[J, 3] wins; leaves below c (toes) follow c on the fork nearest
        their current offset. Returns the new pose (to be re-projected) or None if nothing changed.
        rays float[J, 3]: unit viewing rays (NaN unseen); origin float[3]: the camera centre (m).
        """
        Y = X.copy()
        changed = False
        lat = None
        if lat_pair is not None:
            lat = X[lat_pair[0]] - X[lat_pair[1]]
            lat = lat / np.linalg.norm(lat)
        for h, (a, b, c) in enumerate(chains):
            if not np.all(np.isfinite(rays[[b, c] + leaves[h]])):
                continue
            side = lat if (is_knee[h] and lat is not None) else axes[h]
            if not np.any(side):
                continue
            best, best_key = None, None
            for kb in self._ray_sphere(origin, rays[b], Y[a], bone_len[(a, b)]):
                for kc in self._ray_sphere(origin, rays[c], kb, bone_len[(b, c)]):
                    v = self._hinge_violation(kb - Y[a], kc - kb, side)
                    cost = np.sum((kb - pred[b]) ** 2) + np.sum((kc - pred[c]) ** 2)
                    key = (v if v > 1e-3 else 0.0, cost)
                    if best_key is None or key < best_key:
                        best, best_key = (kb, kc), key
            v_now = self._hinge_violation(Y[b] - Y[a], Y[c] - Y[b], side)
            if (
                v_now <= 1e-3
                and best_key[0] == 0.0
                and (np.sum((best[0] - Y[b]) ** 2) + np.sum((best[1] - Y[c]) ** 2)) < 1e-4
            ):
                continue  # the solution is already on the chosen forks
            if best_key[0] >= (v_now if v_now > 1e-3 else 0.0) and v_now <= 1e-3:
                continue  # the solution satisfies the limits and nothing is better
            kb, kc = best
            for leaf in leaves[h]:
                target = kc + (Y[leaf] - Y[c])
                cands = self._ray_sphere(origin, rays[leaf], kc, bone_len[(c, leaf)])
                Y[leaf] = cands[np.argmin(np.sum((cands - target) ** 2, axis=1))]
            Y[b], Y[c] = kb, kc
            changed = True
        return Y if changed else None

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
        lat_pair = (
            (names.index("left_hip"), names.index("right_hip")) if {"left_hip", "right_hip"} <= set(names) else None
        )

        X0 = np.asarray(task.initial_pose_m, dtype=np.float64).copy()
        # hinge phase (hinges applied after each step) then up to max_iter plain polishing steps
        n_iter = self.max_iter + (self.hinge_iters if self.hinge_limits else 0)
        out = np.full((F, J, 3), np.nan)
        iters = np.zeros(F, dtype=np.int64)
        track = np.empty((F, J, 3))
        track[0] = X0
        axes = self._hinge_axes(X0, chains, np.zeros((len(chains), 3))) if len(chains) else None
        # discrete fork choice (monocular only: with 2+ views the depth of each joint is pinned)
        fork_ok = self.hinge_limits and self.fork_choice and len(task.rig) == 1 and len(chains) > 0
        bone_len = {(int(p_), int(c_)): float(l_) for (p_, c_), l_ in zip(bones, lengths)}
        leaves = [[int(c_) for p_, c_ in bones if p_ == ch[2]] for ch in chains]
        if fork_ok:
            cam = task.rig[0]
            q = normalized_observations(task)[:, 0]  # [F, J, 2]
            rays = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], axis=-1) @ cam.R  # R^T (x, y, 1)
            rays /= np.linalg.norm(rays, axis=-1, keepdims=True)  # [F, J, 3] unit viewing rays (NaN unseen)
            origin = np.asarray(cam.center_m, dtype=np.float64)

        def project(X, n_f, b_f, box_tol_m, n_iter, hinge_iters, axes):
            """Damped Gauss-Newton projection of X float[J, 3] onto frame f's constraints
            (hinges applied after each of the first `hinge_iters` steps); returns (X, iterations)."""
            it = 0
            lam = 1e-6  # Levenberg-Marquardt damping of the minimum-norm step (adaptive)
            r_bone, act_k, act_j, r_box = self._residuals(X, bones, lengths, n_f, b_f)
            merit = r_bone @ r_bone + r_box @ r_box
            while it < n_iter:
                it += 1
                if np.abs(r_bone).max() <= 0.5 * self.bone_tol_m and (r_box.size == 0 or r_box.max() <= box_tol_m):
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
                if axes is not None and it <= hinge_iters:
                    self._apply_hinges(X, chains, is_knee, axes, lat_pair)
                    r_bone, act_k, act_j, r_box = self._residuals(X, bones, lengths, n_f, b_f)
                    merit = r_bone @ r_bone + r_box @ r_box
            return X, it

        for f in range(1, F):
            if self.velocity_gain != 0.0 and f >= 2:
                X = track[f - 1] + self.velocity_gain * (track[f - 1] - track[f - 2])
            else:
                X = track[f - 1].copy()
            depth = np.min(np.linalg.norm(X[None] - centres[:, None], axis=-1))
            box_tol_m = 0.5 * self.box_tol_px * depth / f_max
            n_f, b_f = normals[f], offsets[f]
            X, it = project(X, n_f, b_f, box_tol_m, n_iter, self.hinge_iters, axes)
            if fork_ok:
                X_fork = self._choose_forks(
                    X, track[f - 1], rays[f], origin, chains, leaves, is_knee, axes, lat_pair, bone_len
                )
                if X_fork is not None:
                    X_fork, it2 = project(X_fork, n_f, b_f, box_tol_m, self.max_iter, 0, axes)
                    ok_new = (
                        box_violation_px(task, X_fork[None], frames=[f]).max() <= self.box_tol_px
                        and bone_violation_m(bones, lengths, X_fork).max() <= self.bone_tol_m
                    )
                    if ok_new:
                        X, it = X_fork, it + it2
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
            "max_box_violation_px": box_px,
            "max_bone_violation_m": bone_m,
            "iterations": iters,
            "feasible": feasible,
            "frames_given_up": int((~feasible).sum()),
            "box_tol_px": self.box_tol_px,
            "bone_tol_m": self.bone_tol_m,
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
