"""Cameras, rigs, projection with Brown–Conrady distortion, and calibration files.

Conventions (DESIGN.md): OpenCV camera frame (x right, y down, z forward),
``x_cam = R @ x_world + t`` with t in metres, pixel centres at integer
coordinates (the image covers ``[-0.5, width - 0.5] x [-0.5, height - 0.5]``),
distortion ``(k1, k2, p1, p2, k3)`` exactly as ``cv2.projectPoints``::

    x, y = X/Z, Y/Z;  r2 = x^2 + y^2
    radial = 1 + k1 r2 + k2 r2^2 + k3 r2^3
    x_d = x radial + 2 p1 x y + p2 (r2 + 2 x^2)
    y_d = y radial + p1 (r2 + 2 y^2) + 2 p2 x y
    u = fx x_d + s y_d + cx;  v = fy y_d + cy          (K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]])

Calibration files
-----------------
Two formats, read and written exactly (``load(save(rig)) == rig`` bit for bit;
floats are written with Python's shortest round-tripping ``repr``).

**mocapbench JSON** (``*.json``)::

    {
      "format": "mocapbench.calibration",      # required, literally
      "version": 1,                             # required, integer
      "cameras": [                              # required, non-empty, ordered
        {
          "name": "cam_0",                      # str, unique within the file
          "width_px": 640, "height_px": 480,    # int > 0
          "K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]],   # px; fx, fy > 0
          "dist": [k1, k2, p1, p2, k3],         # OpenCV Brown–Conrady, 5 numbers
          "R": [[...], [...], [...]],           # world -> camera, orthonormal, det +1
          "t": [tx, ty, tz],                    # m, x_cam = R x_world + t
          "fps": 30.0,                          # > 0
          "exposure_s": 0.008,                  # >= 0, shutter open time
          "readout_s": 0.0                      # >= 0, rolling-shutter top-to-bottom time (0 = global)
        }
      ],
      "metadata": {}                            # optional, free-form JSON object
    }

**anipose / aniposelib TOML** (``*.toml``), the layout ``CameraGroup.dump`` writes
and ``CameraGroup.load`` reads: one table per camera, ``[cam_0]``, ``[cam_1]``, …
with ``name`` (str), ``size = [width, height]`` (px), ``matrix`` (3x3 K, px),
``distortions`` (k1 k2 p1 p2 k3; 4 values are accepted, k3 = 0), ``rotation``
(Rodrigues vector, rad, world -> camera) and ``translation`` (the calibration
board's length unit; anipose users often calibrate in mm: pass
``length_unit_m=0.001``), plus a ``[metadata]`` table. We add keys aniposelib
ignores: ``fps``, ``exposure_s``, ``readout_s`` and ``rotation_matrix`` (the exact
R, so our own round trip is exact; when present it must agree with ``rotation``
to 1e-9). ``fisheye = true`` cameras are rejected (a different lens model).
aniposelib's own files carry no frame rate: loading one needs ``fps=`` from the caller
(``load_calibration(path, fps=60.0)``; a camera without ``fps`` and no ``fps=`` raises
`CalibrationError` naming ``cam_N.fps``); ``exposure_s`` then defaults to half the frame
interval (a 180-degree shutter) and ``readout_s`` to 0 (global shutter).
Cameras are read in numeric order of N in ``cam_N``.

A bad file raises `CalibrationError` naming the file and the field, e.g.
``rig.json: cameras[1].K: focal length fx must be > 0, got -800.0``.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from .atomic import atomic_write_text
from .errors import InputError

JSON_FORMAT = "mocapbench.calibration"
JSON_VERSION = 1

#: Tolerance on ``R R^T = I`` (max abs entry) for a rotation to count as orthonormal.
ORTHONORMAL_TOL = 1e-6


class CalibrationError(InputError):
    """A calibration file or camera definition is invalid.

    ``path`` is the file (None for cameras built in code), ``field`` the key path
    (``cameras[1].K``, ``cam_0.size``) and ``cause`` what is wrong with it.
    """


def _as_array(value: Any, shape: tuple[int, ...], path, field_name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(path, field_name, f"expected numbers of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise CalibrationError(path, field_name, f"expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(path, field_name, f"non-finite number in {arr.tolist()}")
    return arr


def _check_rotation(R: np.ndarray, path, field_name: str) -> None:
    err = np.abs(R @ R.T - np.eye(3)).max()
    if err > ORTHONORMAL_TOL:
        raise CalibrationError(path, field_name, f"R is not orthonormal (max |R R^T - I| = {err:.3g})")
    if np.linalg.det(R) < 0:
        raise CalibrationError(path, field_name, "R has determinant -1 (a reflection, not a rotation)")


def _check_positive_number(value: Any, path, field_name: str, strict: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CalibrationError(path, field_name, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise CalibrationError(path, field_name, f"non-finite number {v}")
    if (strict and v <= 0) or (not strict and v < 0):
        raise CalibrationError(path, field_name, f"must be {'>' if strict else '>='} 0, got {v}")
    return v


def _check_fps(value: Any, path, field_name: str) -> float:
    fps = _check_positive_number(value, path, field_name)
    if not 1 <= fps <= 10_000:
        raise CalibrationError(path, field_name, f"frame rate must be 1 to 10,000 fps, got {fps:g}")
    return fps


def _check_size(value: Any, path, field_name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise CalibrationError(path, field_name, f"expected an integer pixel count, got {value!r}")
    if not math.isfinite(float(value)) or float(value) != int(value):
        raise CalibrationError(path, field_name, f"expected an integer pixel count, got {value!r}")
    if int(value) <= 0:
        raise CalibrationError(path, field_name, f"image size must be > 0 px, got {int(value)}")
    return int(value)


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
        validated = _validate_camera_fields(
            dict(
                name=self.name,
                K=self.K,
                dist=self.dist,
                R=self.R,
                t=self.t,
                width_px=self.width_px,
                height_px=self.height_px,
                fps=self.fps,
                exposure_s=self.exposure_s,
                readout_s=self.readout_s,
            ),
            path=None,
            prefix=f"camera {self.name!r}",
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


_JSON_KEYS = ("format", "version", "cameras", "metadata")
_JSON_CAMERA_KEYS = ("name", "K", "dist", "R", "t", "width_px", "height_px", "fps", "exposure_s", "readout_s")
_ANIPOSE_CAMERA_KEYS = (
    "name",
    "size",
    "matrix",
    "distortions",
    "rotation",
    "translation",
    "fisheye",
    "fps",
    "exposure_s",
    "readout_s",
    "rotation_matrix",
)


def _no_unknown_keys(raw: dict, known: Sequence[str], path, prefix: str | None) -> None:
    """CalibrationError naming the first key of `raw` that is not `known`, with a "did you mean"."""
    import difflib

    for key in raw:
        if key not in known:
            hint = difflib.get_close_matches(key, known, n=1)
            field_name = f"{prefix}.{key}" if prefix else key
            raise CalibrationError(
                path,
                field_name,
                f"unknown key; did you mean {hint[0]!r}?" if hint else f"unknown key (known: {', '.join(known)})",
            )


def _validate_camera_fields(raw: dict, path, prefix: str) -> dict:
    """Check and convert every Camera field; raise CalibrationError naming ``prefix.field``."""

    def f(key):
        return f"{prefix}.{key}"

    for key in ("name", "K", "dist", "R", "t", "width_px", "height_px", "fps", "exposure_s", "readout_s"):
        if key not in raw or raw[key] is None:
            raise CalibrationError(path, f(key), "missing")
    name = raw["name"]
    if not isinstance(name, str) or not name:
        raise CalibrationError(path, f("name"), f"expected a non-empty string, got {name!r}")
    K = _as_array(raw["K"], (3, 3), path, f("K"))
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError(path, f("K"), f"focal length must be > 0 px, got fx={K[0, 0]}, fy={K[1, 1]}")
    if not (K[1, 0] == 0 and K[2, 0] == 0 and K[2, 1] == 0 and K[2, 2] == 1):
        raise CalibrationError(path, f("K"), f"expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {K.tolist()}")
    dist = _as_array(raw["dist"], (5,), path, f("dist"))
    R = _as_array(raw["R"], (3, 3), path, f("R"))
    _check_rotation(R, path, f("R"))
    t = _as_array(raw["t"], (3,), path, f("t"))
    return dict(
        name=name,
        K=K,
        dist=dist,
        R=R,
        t=t,
        width_px=_check_size(raw["width_px"], path, f("width_px")),
        height_px=_check_size(raw["height_px"], path, f("height_px")),
        fps=_check_fps(raw["fps"], path, f("fps")),
        exposure_s=_check_positive_number(raw["exposure_s"], path, f("exposure_s"), strict=False),
        readout_s=_check_positive_number(raw["readout_s"], path, f("readout_s"), strict=False),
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


# ---- mocapbench JSON ----------------------------------------------------------------------------


def camera_to_dict(cam: Camera) -> dict:
    return {
        "name": cam.name,
        "width_px": cam.width_px,
        "height_px": cam.height_px,
        "K": cam.K.tolist(),
        "dist": cam.dist.tolist(),
        "R": cam.R.tolist(),
        "t": cam.t.tolist(),
        "fps": cam.fps,
        "exposure_s": cam.exposure_s,
        "readout_s": cam.readout_s,
    }


def rig_to_json(rig: Rig) -> str:
    """The rig as mocapbench calibration JSON text (schema in the module docstring)."""
    doc = {
        "format": JSON_FORMAT,
        "version": JSON_VERSION,
        "cameras": [camera_to_dict(c) for c in rig.cameras],
        "metadata": rig.metadata,
    }
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


def rig_from_json(text: str, path: str | Path | None = None) -> Rig:
    """Parse mocapbench calibration JSON; CalibrationError names the file and field."""
    try:
        doc = json.loads(text, parse_constant=lambda c: float(c))  # NaN/Infinity reach the finiteness checks
    except json.JSONDecodeError as exc:
        raise CalibrationError(path, "<file>", f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise CalibrationError(path, "<file>", "expected a JSON object at the top level")
    _no_unknown_keys(doc, _JSON_KEYS, path, None)
    if doc.get("format") != JSON_FORMAT:
        raise CalibrationError(path, "format", f"expected {JSON_FORMAT!r}, got {doc.get('format')!r}")
    if doc.get("version") != JSON_VERSION:
        raise CalibrationError(path, "version", f"unsupported version {doc.get('version')!r} (expected {JSON_VERSION})")
    cams_raw = doc.get("cameras")
    if not isinstance(cams_raw, list) or not cams_raw:
        raise CalibrationError(path, "cameras", "missing or empty (expected a list of cameras)")
    metadata = doc.get("metadata", {})
    if not isinstance(metadata, dict):
        raise CalibrationError(path, "metadata", "expected a JSON object")
    cams = []
    for i, raw in enumerate(cams_raw):
        if not isinstance(raw, dict):
            raise CalibrationError(path, f"cameras[{i}]", "expected an object")
        _no_unknown_keys(raw, _JSON_CAMERA_KEYS, path, f"cameras[{i}]")
        cams.append(_camera_from_validated(_validate_camera_fields(raw, path, f"cameras[{i}]")))
    return _rig_checked(cams, metadata, path, "cameras")


def _camera_from_validated(fields: dict) -> Camera:
    return Camera(**fields)


def _rig_checked(cams: list[Camera], metadata: dict, path, field_name: str) -> Rig:
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CalibrationError(path, field_name, f"duplicate camera names {dup}")
    return Rig(tuple(cams), dict(metadata))


def save_calibration_json(rig: Rig, path: str | Path) -> Path:
    return atomic_write_text(path, rig_to_json(rig))


def load_calibration_json(path: str | Path) -> Rig:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(path, "<file>", f"cannot read: {exc.strerror or exc}") from None
    return rig_from_json(text, path)


# ---- anipose TOML ----------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(key: str) -> str:
    return key if _BARE_KEY.match(key) else json.dumps(key, ensure_ascii=False)


def _toml_value(value: Any) -> str:
    """One TOML value; floats as shortest round-tripping repr (always with '.' or 'e')."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"cannot write non-finite float {v} to a calibration file")
        text = repr(v)
        return text if any(c in text for c in ".eE") else text + ".0"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a JSON string is a valid TOML basic string
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def dumps_toml(doc: dict) -> str:
    """Minimal deterministic TOML writer: top-level tables of scalars, arrays and sub-tables.

    Key order is the dict's order. Enough for calibration files and rig specs;
    not a general TOML serialiser (no arrays of tables, no datetimes).
    """
    lines: list[str] = []

    def table(prefix: str, tbl: dict):
        scalars = [(k, v) for k, v in tbl.items() if not isinstance(v, dict)]
        subs = [(k, v) for k, v in tbl.items() if isinstance(v, dict)]
        if prefix:
            if lines:
                lines.append("")
            lines.append(f"[{prefix}]")
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
        for k, v in subs:
            table(f"{prefix}.{_toml_key(k)}" if prefix else _toml_key(k), v)

    table("", doc)
    return "\n".join(lines) + "\n"


def rig_to_anipose_toml(rig: Rig, length_unit_m: float = 1.0) -> str:
    """The rig in aniposelib's ``CameraGroup.dump`` layout (translation in units of ``length_unit_m``)."""
    doc: dict = {}
    for i, cam in enumerate(rig.cameras):
        doc[f"cam_{i}"] = {
            "name": cam.name,
            "size": [cam.width_px, cam.height_px],
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": Rotation.from_matrix(cam.R).as_rotvec().tolist(),
            "translation": (cam.t / length_unit_m).tolist(),
            "fps": cam.fps,
            "exposure_s": cam.exposure_s,
            "readout_s": cam.readout_s,
            "rotation_matrix": cam.R.tolist(),
        }
    doc["metadata"] = dict(rig.metadata)
    return dumps_toml(doc)


def rig_from_anipose_toml(
    text: str,
    path: str | Path | None = None,
    length_unit_m: float = 1.0,
    fps: float | None = None,
    exposure_s: float | None = None,
    readout_s: float = 0.0,
) -> Rig:
    """Parse an aniposelib calibration TOML.

    Translations are multiplied by ``length_unit_m`` (1.0: file in metres; 0.001: mm).
    ``fps``, ``exposure_s``, ``readout_s`` are used for cameras whose section lacks them
    (aniposelib's ``CameraGroup.dump`` writes none of them). There is no default frame rate:
    a camera without ``fps`` in the file and no ``fps`` given raises `CalibrationError`
    naming ``cam_N.fps``. ``exposure_s`` defaults to half the frame interval (180-degree shutter).
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(path, "<file>", f"not valid TOML: {exc}") from None
    sections = []
    for key, value in doc.items():
        m = re.fullmatch(r"cam_(\d+)", key)
        if m and isinstance(value, dict):
            sections.append((int(m.group(1)), key, value))
        elif key != "metadata":
            raise CalibrationError(path, key, "unexpected top-level key (expected [cam_N] tables and [metadata])")
    if not sections:
        raise CalibrationError(path, "cam_0", "missing (no [cam_N] tables in the file)")
    metadata = doc.get("metadata", {})
    if not isinstance(metadata, dict):
        raise CalibrationError(path, "metadata", "expected a table")
    cams = []
    for _, key, sec in sorted(sections):
        _no_unknown_keys(sec, _ANIPOSE_CAMERA_KEYS, path, key)
        for req in ("name", "size", "matrix", "distortions", "rotation", "translation"):
            if req not in sec:
                raise CalibrationError(path, f"{key}.{req}", "missing")
        if sec.get("fisheye", False):
            raise CalibrationError(path, f"{key}.fisheye", "fisheye cameras are not supported (Brown–Conrady only)")
        size = sec["size"]
        if not isinstance(size, list) or len(size) != 2:
            raise CalibrationError(path, f"{key}.size", f"expected [width, height], got {size!r}")
        dl = sec["distortions"]
        if not isinstance(dl, list) or len(dl) not in (4, 5):
            raise CalibrationError(
                path, f"{key}.distortions", f"expected 4 or 5 numbers (k1 k2 p1 p2 [k3]), got {dl!r}"
            )
        dist = _as_array(dl, (len(dl),), path, f"{key}.distortions")
        if dist.shape == (4,):
            dist = np.append(dist, 0.0)
        rvec = _as_array(sec["rotation"], (3,), path, f"{key}.rotation")
        R = Rotation.from_rotvec(rvec).as_matrix()
        if "rotation_matrix" in sec:
            R_exact = _as_array(sec["rotation_matrix"], (3, 3), path, f"{key}.rotation_matrix")
            _check_rotation(R_exact, path, f"{key}.rotation_matrix")
            if np.abs(R_exact - R).max() > 1e-9:
                raise CalibrationError(
                    path, f"{key}.rotation_matrix", "disagrees with `rotation` (edit both, or remove rotation_matrix)"
                )
            R = R_exact
        t = _as_array(sec["translation"], (3,), path, f"{key}.translation") * length_unit_m
        cam_fps = sec.get("fps", fps)
        if cam_fps is None:
            raise CalibrationError(
                path,
                f"{key}.fps",
                "missing: aniposelib does not store the frame rate; pass fps (and exposure_s, default half the "
                "frame interval) when loading, e.g. load_calibration(path, fps=30.0, exposure_s=1/60)",
            )
        cam_fps = _check_fps(cam_fps, path, f"{key}.fps")
        cam_exposure = sec.get("exposure_s", 0.5 / cam_fps if exposure_s is None else exposure_s)
        raw = dict(
            name=sec["name"],
            K=sec["matrix"],
            dist=dist,
            R=R,
            t=t,
            width_px=size[0],
            height_px=size[1],
            fps=cam_fps,
            exposure_s=cam_exposure,
            readout_s=sec.get("readout_s", readout_s),
        )
        fields = _validate_camera_fields(raw, path, key)
        cams.append(_camera_from_validated(fields))
    return _rig_checked(cams, metadata, path, "name")


def save_anipose_toml(rig: Rig, path: str | Path, length_unit_m: float = 1.0) -> Path:
    return atomic_write_text(path, rig_to_anipose_toml(rig, length_unit_m))


def load_anipose_toml(path: str | Path, length_unit_m: float = 1.0, **defaults) -> Rig:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(path, "<file>", f"cannot read: {exc.strerror or exc}") from None
    return rig_from_anipose_toml(text, path, length_unit_m=length_unit_m, **defaults)


def load_calibration(path: str | Path, **kwargs) -> Rig:
    """Load ``*.json`` (mocapbench) or ``*.toml`` (anipose) by suffix; `kwargs` go to
    `load_anipose_toml` (``length_unit_m``; ``fps`` and ``exposure_s``, needed for a file
    aniposelib wrote, which stores no frame rate)."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        return load_calibration_json(path)
    if path.suffix.lower() == ".toml":
        return load_anipose_toml(path, **kwargs)
    raise CalibrationError(path, "<file>", "unknown calibration format (expected .json or .toml)")


def save_calibration(rig: Rig, path: str | Path, **kwargs) -> Path:
    """Write ``*.json`` (mocapbench) or ``*.toml`` (anipose) by suffix, atomically."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        return save_calibration_json(rig, path)
    if path.suffix.lower() == ".toml":
        return save_anipose_toml(rig, path, **kwargs)
    raise ValueError(f"{path}: unknown calibration format (expected .json or .toml)")
