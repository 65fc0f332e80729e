"""An external method: back-project each joint along its ray to its initial depth.

Monocular: frame 0's pose (the task's initial pose) fixes each joint's depth in
the first camera; later frames keep that depth and follow the 2D observations.
A joint not seen keeps its last estimate.
"""

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements


class FixedDepth(Reconstructor):
    name = "example-fixed-depth"
    version = "1"
    requirements = Requirements(min_cameras=1, max_cameras=None, needs_initial_pose=True, supports_missing=True)

    def reconstruct(self, task):
        cam = task.rig[0]
        uv = task.observations.uv_px[:, 0]  # [F, J, 2]
        depth = cam.world_to_camera(task.initial_pose_m)[:, 2]  # [J] camera z, m
        origin, direction = cam.pixel_rays(np.nan_to_num(uv))  # world rays, unit directions
        along = direction @ cam.R.T  # ray directions in camera axes
        pos = origin + direction * (depth / along[..., 2])[..., None]
        seen = np.isfinite(uv[..., 0])
        # forward-fill unseen joints with their last estimate (initial pose before the first sighting)
        frames = np.arange(uv.shape[0])[:, None]
        last = np.maximum.accumulate(np.where(seen, frames, -1), axis=0)
        filled = pos[np.maximum(last, 0), np.arange(uv.shape[1])]
        filled[last < 0] = np.broadcast_to(task.initial_pose_m, filled.shape)[last < 0]
        return Prediction(positions_m=filled, info={"depth_m": depth.tolist()})
