"""`taylor`: scaled-orthographic reconstruction from bone lengths (Taylor 2000), monocular.

Uses the first camera only. Observations are undistorted to normalised
coordinates q = (X_c/Z_c, Y_c/Z_c). Under scaled orthography q ~ s (X_c, Y_c),
so a bone of length l whose ends project dq apart has depth offset

    dZ = ±sqrt(l^2 - |dq|^2 / s^2),

real only if ``s >= |dq| / l`` for every bone. Per frame, s is the largest of
that lower bound and the initial pose's scale ``1 / mean Z_c`` (when the task
has an initial pose; without one the bound itself — Taylor's minimum-scale
choice, which makes the tightest bone fronto-parallel).

Depth signs, per bone: chosen for continuity — the sign of a constant-velocity
prediction ``2 dZ[t-1] - dZ[t-2]`` (the previous dZ at frame 1), so a bone may
pass through the fronto-parallel plane; frame 0 takes the initial pose's signs
when given, else the fixed rule "child farther from the camera" (+).

Camera-frame positions: (q / s, Z) with Z the sums of dZ along the tree from
the root, shifted so that the mean depth is 1 / s (scaled orthography's
reference depth); then back to world with the camera. A frame where the root or
any joint is not observed is a NaN row (the tree cannot be walked through it).
"""

from __future__ import annotations

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements, Task

from .dlt import check_joint_order, normalized_observations


class Taylor(Reconstructor):
    """Taylor (2000) scaled-orthographic reconstruction with continuity-chosen depth signs."""

    name = "taylor"
    version = "1"
    requirements = Requirements(min_cameras=1, supports_missing=True)

    def reconstruct(self, task: Task) -> Prediction:
        check_joint_order(task)
        cam = task.rig[0]
        q = normalized_observations(task)[:, 0]  # [F, J, 2] first camera
        F, J, _ = q.shape
        bones = task.skeleton.bones
        lengths = np.asarray(task.bone_lengths_m, dtype=np.float64)
        valid = np.all(np.isfinite(q), axis=(1, 2))
        dq = np.linalg.norm(q[:, bones[:, 1]] - q[:, bones[:, 0]], axis=-1)  # [F, B]
        s_min = np.max(dq / lengths, axis=1)  # [F]
        init_dz_sign = np.ones(len(bones))
        if task.initial_pose_m is not None:
            init_cam = cam.world_to_camera(np.asarray(task.initial_pose_m, dtype=np.float64))
            s = np.maximum(s_min, 1.0 / init_cam[:, 2].mean())
            dz0 = init_cam[bones[:, 1], 2] - init_cam[bones[:, 0], 2]
            init_dz_sign = np.where(dz0 < 0, -1.0, 1.0)
        else:
            s = s_min
        with np.errstate(invalid="ignore", divide="ignore"):
            dz_abs = np.sqrt(np.maximum(lengths**2 - (dq / s[:, None]) ** 2, 0.0))  # [F, B]
        # signs: sequential over frames (continuity), vectorised over bones
        dz = np.full_like(dz_abs, np.nan)
        prev, prev2 = None, None
        for f in np.flatnonzero(valid):
            if prev is None:
                sign = init_dz_sign
            else:
                pred = prev if prev2 is None else 2.0 * prev - prev2
                sign = np.where(pred < 0, -1.0, 1.0)
            dz[f] = sign * dz_abs[f]
            prev2, prev = prev, dz[f]
        # depth of every joint relative to the root (parents precede children), then mean depth 1/s
        Z = np.zeros((F, J))
        for b, (p, c) in enumerate(bones):
            Z[:, c] = Z[:, p] + dz[:, b]
        Z += (1.0 / s - Z.mean(axis=1))[:, None]
        Xc = np.concatenate([q / s[:, None, None], Z[..., None]], axis=-1)
        X = cam.camera_to_world(Xc)
        X[~valid] = np.nan
        return Prediction(X, {"scale": s, "frames_given_up": int((~valid).sum())})
