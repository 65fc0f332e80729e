"""The pinhole camera model with OpenCV's distortion, in numpy only: what `bench.camera.Camera`
computes, without its validation (which needs pydantic), so that a method's own environment
(`bench.env_task`) reads and projects the same cameras.

Conventions (docs/design.md): world Y-up metres; camera x right, y down, z forward; ``x_cam = R x_world + t``;
pixels ``u = fx x + s y + cx, v = fy y + cy`` on distorted normalised coordinates (k1, k2, p1, p2, k3).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated camera's model and geometry (OpenCV convention: `bench.camera`'s docstring), its
    fields unchecked: `bench.camera.Camera` is this model validated.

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

    def __eq__(self, other) -> bool:
        if not isinstance(other, CameraModel):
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
    ) -> CameraModel:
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

    def replaced(self, **changes) -> CameraModel:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)
