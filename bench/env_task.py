"""The task folder read in a method's own environment (`bench.environments`): numpy and the standard
library only.

A method that runs in its own environment (``Requirements.environment``) gets its `Task` from
`read_task_light`, which reads the same task folder `bench.taskformat.write_task` writes (format 2,
docs/tasks.md) with `bench.taskformat.read_task` and readers of its own, without scipy, pydantic or
any later stage of mocapbench, so the
method's interpreter needs only numpy (and OpenEXR, to read frames). The `Task` is
`bench.plugins.Task`, with two light stand-ins for its heavier fields:

- ``observations``: `bench.observations.Observations` itself (numpy only);
- ``rig``: a tuple of `bench.pinhole.CameraModel`, the model `bench.camera.Camera` validates (name,
  K, dist, R, t, width_px, height_px, fps, exposure_s, readout_s; OpenCV convention,
  ``x_cam = R x_world + t``, m) with all its geometry (``project``, ``undistort_points``, ...);
- ``skeleton`` is `bench.motion.core.Skeleton` and ``frames`` `bench.task_frames.TaskFrames`
  (numpy only; reading a frame imports OpenEXR).

Every file is read as the full reader reads it (``allow_pickle=False``, JSON documents), and a
malformed one raises: the task folder is the runner's, the method is the one that may be hostile.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .observations import Observations
from .pinhole import CameraModel


def _matrix(value, shape: tuple[int, ...], where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape or not np.isfinite(arr).all():
        raise ValueError(f"{where}: expected finite {shape}, got {arr.shape}")
    return arr


def read_calibration(path: Path) -> tuple[CameraModel, ...]:
    """The cameras of a mocapbench calibration JSON (`bench.camera`'s format)."""
    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != "mocapbench.calibration":
        raise ValueError(f"{path}: not a mocapbench calibration file")
    cams = []
    for k, c in enumerate(doc["cameras"]):
        where = f"{path}: cameras[{k}]"
        cams.append(
            CameraModel(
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
    docstring): `bench.taskformat.read_task` with this module's readers."""
    from .taskformat import read_task

    return read_task(folder, Observations.load_npz, read_calibration)
