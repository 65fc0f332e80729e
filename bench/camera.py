"""The camera model: cameras, rigs, projection with Brown–Conrady distortion.

Conventions (DESIGN.md): OpenCV camera frame (x right, y down, z forward),
``x_cam = R @ x_world + t`` with t in metres, pixel centres at integer
coordinates (the image covers ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``),
distortion ``(k1, k2, p1, p2, k3)`` exactly as ``cv2.projectPoints``::

    x, y = X/Z, Y/Z;  r2 = x^2 + y^2
    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x_d + s y_d + cx;  v = fy y_d + cy          (K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]])

A camera is validated when it is made (in code or from a calibration file, `bench.calibration`):
a bad value raises `CalibrationError` naming the camera (or the file) and the field, e.g.
``rig.json: cameras[1].K: focal length must be > 0 px, got fx=-800.0, fy=800.0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .errors import InputError
from .pinhole import CameraModel
from .validation import Fps, ImagePx, Name, NonNegative, check

#: Tolerance on ``R R^T = I`` (max abs entry) for a rotation to count as orthonormal.
ORTHONORMAL_TOL = 1e-6


class CalibrationError(InputError):
    """A calibration file or camera definition is invalid.

    ``path`` is the file (None for cameras built in code), ``field`` the key path
    (``cameras[1].K``, ``cam_0.size``) and ``cause`` what is wrong with it.
    """


def checked_array(value: Any, shape: tuple[int, ...], path, field_name: str) -> np.ndarray:
    """`value` as a finite float64 array of `shape`; CalibrationError naming `field_name` otherwise."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(path, field_name, f"expected numbers of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise CalibrationError(path, field_name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(path, field_name, f"non-finite number in {arr.tolist()}")
    return arr


def check_rotation(R: np.ndarray, path, field_name: str) -> None:
    """CalibrationError unless `R` is a rotation: orthonormal (to `ORTHONORMAL_TOL`), determinant +1."""
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > ORTHONORMAL_TOL:
        raise CalibrationError(path, field_name, f"R is not orthonormal (max |R R^T - I| = {err:.3g})")
    if np.linalg.det(R) < 0:
        raise CalibrationError(path, field_name, "R has determinant -1 (a reflection, not a rotation)")


def checked_value(kind: Any, value: Any, path, field_name: str) -> Any:
    """A scalar validated as the value type `kind` (`bench.validation`: the ranges config and the
    command line use too); numpy scalars count as the Python number they hold."""
    if isinstance(value, np.generic):
        value = value.item()
    try:
        return check(kind, value)
    except ValueError as exc:
        raise CalibrationError(path, field_name, str(exc)) from None


@dataclass(frozen=True, eq=False)
class Camera(CameraModel):
    """A calibrated camera (OpenCV convention, see the module docstring): `CameraModel`'s fields and
    geometry, each field validated when it is made (a `CalibrationError` naming the camera and field)."""

    def __post_init__(self):
        validated = validate_camera_fields(
            {f.name: getattr(self, f.name) for f in fields(self)}, path=None, prefix=f"camera {self.name!r}"
        )
        for key, value in validated.items():
            object.__setattr__(self, key, value)


def intrinsics_from_fov(hfov_deg: float, width_px: int, height_px: int) -> np.ndarray:
    """float[3, 3] K for square pixels, a horizontal field of view (deg, edge to edge of the
    image, i.e. over ``width_px`` pixels) and the principal point at the image centre
    ``((W-1)/2, (H-1)/2)`` (pixel centres at integers)."""
    if not (0 < hfov_deg < 180):
        raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
    f = 0.5 * width_px / math.tan(math.radians(hfov_deg) / 2)
    return np.array([[f, 0.0, (width_px - 1) / 2], [0.0, f, (height_px - 1) / 2], [0.0, 0.0, 1.0]])


def validate_camera_fields(raw: dict, path, prefix: str) -> dict:
    """Check and convert every Camera field; raise CalibrationError naming ``prefix.field``."""

    def f(key):
        return f"{prefix}.{key}"

    for key in ("name", "K", "dist", "R", "t", "width_px", "height_px", "fps", "exposure_s", "readout_s"):
        if key not in raw or raw[key] is None:
            raise CalibrationError(path, f(key), "missing")
    name = checked_value(Name, raw["name"], path, f("name"))
    K = checked_array(raw["K"], (3, 3), path, f("K"))
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(path, f("K"), f"focal length must be > 0 px, got fx={K[0, 0]}, fy={K[1, 1]}")
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
        raise CalibrationError(path, f("K"), f"expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    dist = checked_array(raw["dist"], (5,), path, f("dist"))
    R = checked_array(raw["R"], (3, 3), path, f("R"))
    check_rotation(R, path, f("R"))
    t = checked_array(raw["t"], (3,), path, f("t"))
    return dict(
        name=name,
        K=K,
        dist=dist,
        R=R,
        t=t,
        width_px=checked_value(ImagePx, raw["width_px"], path, f("width_px")),
        height_px=checked_value(ImagePx, raw["height_px"], path, f("height_px")),
        fps=checked_value(Fps, raw["fps"], path, f("fps")),
        exposure_s=checked_value(NonNegative, raw["exposure_s"], path, f("exposure_s")),
        readout_s=checked_value(NonNegative, raw["readout_s"], path, f("readout_s")),
    )


@dataclass(frozen=True, eq=False)
class Rig:
    """Ordered, uniquely named cameras plus free-form metadata (written to calibration files)."""

    cameras: tuple[Camera, ...]
    metadata: dict = field(default_factory=dict)

    def __post_init__(self):
        cams = tuple(self.cameras)
        if not cams:
            raise ValueError("a rig needs at least one camera")
        names = [c.name for c in cams]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names are not unique: {names}")
        object.__setattr__(self, "cameras", cams)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Rig):
            return NotImplemented
        return self.cameras == other.cameras and self.metadata == other.metadata

    __hash__ = None

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self.cameras)

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self) -> Iterator[Camera]:
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(f"no camera {key!r} in rig ({', '.join(self.names)})")
        return self.cameras[key]

    def project(self, points_world_m: np.ndarray) -> np.ndarray:
        """float[..., 3] -> float[C, ..., 2] px, one slice per camera."""
        return np.stack([cam.project(points_world_m) for cam in self.cameras])
