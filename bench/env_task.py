"""The task folder read in a method's own environment (`bench.environments`): numpy and the standard
library only.

A method that runs in its own environment (``Requirements.environment``) gets its `Task` from
`read_task_light`, which reads the same task folder `bench.sealed.write_task` writes (format 2,
documented in `bench.sealed`) without scipy, pydantic or any later stage of mocapbench, so the
method's interpreter needs only numpy (and OpenEXR, to read frames). The `Task` is
`bench.plugins.Task`, with two light stand-ins for its heavier fields:

- ``observations``: `LightObservations`, the fields of `bench.observe.Observations` (uv_px, d_px,
  confidence, occluded, times_s, camera_names, joint_names, noise_px), arrays as stored;
- ``rig``: a tuple of `LightCamera` (name, K, dist, R, t, width_px, height_px, fps, exposure_s,
  readout_s: the calibration file's fields, OpenCV convention, ``x_cam = R x_world + t``, m) with
  `LightCamera.project` (pinhole plus Brown-Conrady, as `bench.camera`);
- ``skeleton`` is `bench.motion.core.Skeleton` and ``frames`` `bench.task_frames.TaskFrames`
  (numpy only; reading a frame imports OpenEXR).

Every file is read as the full reader reads it (``allow_pickle=False``, JSON documents), and a
malformed one raises: the task folder is the runner's, the method is the one that may be hostile.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

READ_FORMATS = (1, 2)


@dataclass(frozen=True)
class LightObservations:
    """`bench.observe.Observations`' fields (its docstring), without its validation code."""

    uv_px: np.ndarray
    d_px: np.ndarray
    confidence: np.ndarray
    occluded: np.ndarray
    times_s: np.ndarray
    camera_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    noise_px: float = 0.0


@dataclass(frozen=True, eq=False)
class LightCamera:
    """A calibrated camera of ``calibration.json`` (`bench.camera.Camera`'s fields and convention)."""

    name: str
    K: np.ndarray
    dist: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width_px: int
    height_px: int
    fps: float = 30.0
    exposure_s: float = 1.0 / 60.0
    readout_s: float = 0.0

    def project(self, points_m: np.ndarray) -> np.ndarray:
        """float[..., 2] pixels of world points float[..., 3] (NaN behind the camera)."""
        x = np.asarray(points_m, dtype=np.float64) @ self.R.T + self.t
        z = np.where(x[..., 2] > 0, x[..., 2], np.nan)
        a, b = x[..., 0] / z, x[..., 1] / z
        k1, k2, p1, p2, k3 = self.dist
        r2 = a * a + b * b
        radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
        xd = a * radial + 2 * p1 * a * b + p2 * (r2 + 2 * a * a)
        yd = b * radial + p1 * (r2 + 2 * b * b) + 2 * p2 * a * b
        fx, s, cx, fy, cy = self.K[0, 0], self.K[0, 1], self.K[0, 2], self.K[1, 1], self.K[1, 2]
        return np.stack([fx * xd + s * yd + cx, fy * yd + cy], axis=-1)


def _matrix(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ValueError(f"{where}: expected finite {shape}, got {arr.shape}")
    return arr


def read_calibration(path: Path) -> tuple[LightCamera, ...]:
    """The cameras of a mocapbench calibration JSON (`bench.camera`'s format)."""
    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != "mocapbench.calibration":
        raise ValueError(f"{path}: not a mocapbench calibration file")
    cams = []
    for k, c in enumerate(doc["cameras"]):
        where = f"{path}: cameras[{k}]"
        cams.append(
            LightCamera(
                name=str(c["name"]),
                K=_matrix(c["K"], (3, 3), f"{where}.K"),
                dist=_matrix(c.get("dist", [0.0] * 5), (5,), f"{where}.dist"),
                R=_matrix(c["R"], (3, 3), f"{where}.R"),
                t=_matrix(c["t"], (3,), f"{where}.t"),
                width_px=int(c["width_px"]),
                height_px=int(c["height_px"]),
                fps=float(c.get("fps", 30.0)),
                exposure_s=float(c.get("exposure_s", 1.0 / 60.0)),
                readout_s=float(c.get("readout_s", 0.0)),
            )
        )
    return tuple(cams)


def read_task_light(folder: Path):
    """The `bench.plugins.Task` of a task folder, read with numpy and the standard library (module
    docstring); ValueError naming the file on a malformed one."""
    from .motion.core import Skeleton
    from .plugins import Task
    from .task_frames import read_task_frames

    folder = Path(folder)
    doc = json.loads((folder / "task.json").read_text())
    if not isinstance(doc, dict) or doc.get("format") not in READ_FORMATS:
        raise ValueError(f"{folder / 'task.json'}: not a task folder of format {READ_FORMATS}")
    with np.load(folder / "observations.npz", allow_pickle=False) as z:
        obs = LightObservations(
            uv_px=np.asarray(z["uv_px"], dtype=np.float64),
            d_px=np.asarray(z["d_px"], dtype=np.float64),
            confidence=np.asarray(z["confidence"], dtype=np.float64),
            occluded=np.asarray(z["occluded"], dtype=bool),
            times_s=np.asarray(z["times_s"], dtype=np.float64),
            camera_names=tuple(str(s) for s in z["camera_names"]),
            joint_names=tuple(str(s) for s in z["joint_names"]),
            noise_px=float(z["noise_px"]),
        )
    initial = None
    if (folder / "initial_pose.npz").exists():
        with np.load(folder / "initial_pose.npz", allow_pickle=False) as z:
            initial = np.asarray(z["initial_pose_m"], dtype=np.float64)
    sk = doc["skeleton"]
    return Task(
        observations=obs,
        rig=read_calibration(folder / "calibration.json"),
        skeleton=Skeleton(tuple(sk["joint_names"]), np.asarray(sk["parents"]), np.asarray(sk["offsets_m"])),
        bone_lengths_m=np.asarray(doc["bone_lengths_m"], dtype=np.float64),
        fps=float(doc["fps"]),
        seed=int(doc["seed"]),
        initial_pose_m=initial,
        task_id=str(doc.get("task_id", "")),
        frames=read_task_frames(folder),
    )
