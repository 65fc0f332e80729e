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
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from .errors import InputError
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
class Camera:
    """A calibrated camera (OpenCV convention, see the module docstring).

    K: float[3, 3] intrinsics, px. dist: float[5] (k1, k2, p1, p2, k3).
    R: float[3, 3] world -> camera rotation. t: float[3] world -> camera translation, m.
    width_px, height_px: image size. fps: frame rate. exposure_s: shutter open
    time per frame. readout_s: rolling-shutter readout time (first to last row), 0 = global shutter.
    """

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

    def __post_init__(self):
        validated = validate_camera_fields(
            {f.name: getattr(self, f.name) for f in fields(self)}, path=None, prefix=f"camera {self.name!r}"
        )
        for key, value in validated.items():
            object.__setattr__(self, key, value)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (
            self.name == other.name
            and self.width_px == other.width_px
            and self.height_px == other.height_px
            and self.fps == other.fps
            and self.exposure_s == other.exposure_s
            and self.readout_s == other.readout_s
            and all(np.array_equal(getattr(self, k), getattr(other, k)) for k in ("K", "dist", "R", "t"))
        )

    __hash__ = None  # mutable arrays inside

    # ---- geometry -------------------------------------------------------------------------

    @property
    def center_m(self) -> np.ndarray:
        """float[3]: camera centre in world coordinates, m (``-R^T t``)."""
        return -self.R.T @ self.t

    @property
    def focal_px(self) -> tuple[float, float]:
        return float(self.K[0, 0]), float(self.K[1, 1])

    @property
    def image_size(self) -> tuple[int, int]:
        """(width_px, height_px)."""
        return self.width_px, self.height_px

    def world_to_camera(self, points_world_m: np.ndarray) -> np.ndarray:
        """float[..., 3] world points (m) -> camera-frame points (m)."""
        p = np.asarray(points_world_m, dtype=np.float64)
        return p @ self.R.T + self.t

    def camera_to_world(self, points_cam_m: np.ndarray) -> np.ndarray:
        """float[..., 3] camera-frame points (m) -> world points (m)."""
        p = np.asarray(points_cam_m, dtype=np.float64)
        return (p - self.t) @ self.R

    def distort_normalized(self, xy: np.ndarray) -> np.ndarray:
        """float[..., 2] ideal normalised coords (X/Z, Y/Z) -> distorted normalised coords."""
        k1, k2, p1, p2, k3 = self.dist
        x, y = xy[..., 0], xy[..., 1]
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        return np.stack([xd, yd], axis=-1)

    def normalized_to_pixels(self, xy_d: np.ndarray) -> np.ndarray:
        """float[..., 2] (distorted) normalised coords -> px via K."""
        K = self.K
        u = K[0, 0] * xy_d[..., 0] + K[0, 1] * xy_d[..., 1] + K[0, 2]
        v = K[1, 1] * xy_d[..., 1] + K[1, 2]
        return np.stack([u, v], axis=-1)

    def pixels_to_normalized(self, uv_px: np.ndarray) -> np.ndarray:
        """float[..., 2] px -> (distorted) normalised coords via K^-1."""
        K = self.K
        uv = np.asarray(uv_px, dtype=np.float64)
        y = (uv[..., 1] - K[1, 2]) / K[1, 1]
        x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        return np.stack([x, y], axis=-1)

    def project(self, points_world_m: np.ndarray) -> np.ndarray:
        """float[..., 3] world points (m) -> float[..., 2] pixel coords (px), with distortion.

        Points on or behind the camera plane (camera-frame Z <= 0) give NaN.
        Points outside the image are projected all the same (see `in_image`).
        """
        pc = self.world_to_camera(points_world_m)
        z = pc[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[..., :2] / np.where(z > 0, z, np.nan)[..., None]
        return self.normalized_to_pixels(self.distort_normalized(xy))

    def in_image(self, uv_px: np.ndarray) -> np.ndarray:
        """bool[...]: pixel coords inside the image ``[-0.5, W-0.5] x [-0.5, H-0.5]`` (NaN -> False)."""
        uv = np.asarray(uv_px, dtype=np.float64)
        u, v = uv[..., 0], uv[..., 1]
        with np.errstate(invalid="ignore"):
            return (u >= -0.5) & (u <= self.width_px - 0.5) & (v >= -0.5) & (v <= self.height_px - 0.5)

    def undistort_points(
        self, uv_px: np.ndarray, output: str = "normalized", max_iter: int = 30, tol: float = 1e-15
    ) -> np.ndarray:
        """Remove lens distortion from pixel coords, by Newton's method on the distortion model.

        uv_px: float[..., 2] observed (distorted) pixel coords.
        output: ``"normalized"`` (default) returns ideal normalised coords ``(X/Z, Y/Z)``
            on the z = 1 plane; ``"pixels"`` returns ideal pinhole pixel coords ``K (x, y, 1)``.
        Newton (with the analytic 2x2 Jacobian) converges quadratically and, unlike
        OpenCV's fixed-point iteration, also for strong distortion inside the image;
        ``project -> undistort`` round trips to < 1e-9 px there. NaN in, NaN out.
        """
        target = self.pixels_to_normalized(uv_px)
        xy = target.copy()
        k1, k2, p1, p2, k3 = self.dist
        if np.any(self.dist != 0):
            for _ in range(max_iter):
                x, y = xy[..., 0], xy[..., 1]
                r2 = x * x + y * y
                radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
                dradial = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)  # d radial / d r2
                res = self.distort_normalized(xy) - target
                # Jacobian of (x_d, y_d) w.r.t. (x, y)
                j11 = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
                j12 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
                j21 = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
                j22 = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
                det = j11 * j22 - j12 * j21
                dx = (j22 * res[..., 0] - j12 * res[..., 1]) / det
                dy = (-j21 * res[..., 0] + j11 * res[..., 1]) / det
                xy = xy - np.stack([dx, dy], axis=-1)
                step = np.nanmax(np.abs(np.stack([dx, dy]))) if np.any(np.isfinite(dx)) else 0.0
                if step < tol:
                    break
        if output == "normalized":
            return xy
        if output == "pixels":
            return self.normalized_to_pixels(xy)
        raise ValueError(f"output must be 'normalized' or 'pixels', got {output!r}")

    def pixel_rays(self, uv_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Viewing rays of pixel coords (distortion removed).

        uv_px: float[..., 2]. Returns (origins float[..., 3] = the camera centre, m;
        directions float[..., 3], unit, world frame, pointing into the scene).
        """
        xy = self.undistort_points(uv_px, output="normalized")
        d_cam = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        d_world = d_cam @ self.R  # R^T d for each row
        d_world /= np.linalg.norm(d_world, axis=-1, keepdims=True)
        origins = np.broadcast_to(self.center_m, d_world.shape).copy()
        return origins, d_world

    # ---- constructors ---------------------------------------------------------------------

    @classmethod
    def look_at(
        cls,
        name: str,
        eye_m: Sequence[float],
        target_m: Sequence[float],
        K: np.ndarray,
        width_px: int,
        height_px: int,
        up: Sequence[float] = (0.0, 1.0, 0.0),
        dist: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0),
        fps: float = 30.0,
        exposure_s: float = 1.0 / 60.0,
        readout_s: float = 0.0,
    ) -> Camera:
        """A camera at ``eye_m`` looking at ``target_m`` (world, m) with image-up along ``up``.

        The optical axis (camera +z) points from eye to target; camera +x is
        ``forward x up`` (image right), camera +y is ``forward x right`` (image down).
        """
        eye = np.asarray(eye_m, dtype=np.float64)
        forward = np.asarray(target_m, dtype=np.float64) - eye
        norm = np.linalg.norm(forward)
        if norm == 0:
            raise ValueError(f"look_at: eye and target coincide at {eye.tolist()}")
        forward /= norm
        right = np.cross(forward, np.asarray(up, dtype=np.float64))
        if np.linalg.norm(right) < 1e-9:
            raise ValueError("look_at: the viewing direction is parallel to `up`")
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        R = np.stack([right, down, forward])
        return cls(
            name=name,
            K=np.asarray(K, dtype=np.float64),
            dist=np.asarray(dist, dtype=np.float64),
            R=R,
            t=-R @ eye,
            width_px=width_px,
            height_px=height_px,
            fps=fps,
            exposure_s=exposure_s,
            readout_s=readout_s,
        )

    def replaced(self, **changes) -> Camera:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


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
