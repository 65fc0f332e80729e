"""Lens distortion for rendered images: render a pinhole canvas, resample it through `bench.camera`.

The renderers are pinhole cameras. For a camera with Brown–Conrady distortion we render an
undistorted *canvas* (same R, t and focal lengths/skew; a shifted principal point and a larger
size) that covers where every pixel of the real image looks, then resample it: for each output
pixel centre (u, v) (integers, DESIGN.md), ``camera.undistort_points`` gives the ideal
normalised coords (x, y), ``K_pin (x, y, 1)`` the canvas pixel, and the canvas is sampled there
(bilinear for radiance, nearest for depth and part ids). A scene point X then lands at
``camera.project(X)`` — the same model the observers and metrics use.
"""

from __future__ import annotations

import numpy as np

from .errors import RenderError

#: Border of canvas pixels beyond the outermost undistorted pixel centre (so bilinear has neighbours).
CANVAS_MARGIN_PX = 1
#: A canvas larger than this many times the image in either direction means the distortion is not
#: invertible over the image (e.g. a strong k1 folding back near the corners).
MAX_CANVAS_SCALE = 4.0


def _pixel_centres(width: int, height: int) -> np.ndarray:
    """float64[H, W, 2] (u, v) of every pixel centre, px."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    return np.stack([u, v], axis=-1)


def pinhole_canvas(camera) -> tuple[np.ndarray, int, int]:
    """The undistorted pinhole image to render for ``camera``: (K_pin float[3, 3], width_pin, height_pin).

    K_pin has the camera's fx, fy and skew and a principal point shifted so that canvas pixel
    centres cover the undistorted position of every pixel centre of the real image, plus
    `CANVAS_MARGIN_PX`. With zero distortion it is the camera's own K and size. Raises
    `RenderError` when the distortion cannot be inverted over the image.
    """
    if not np.any(camera.dist != 0):
        return camera.K.copy(), camera.width_px, camera.height_px
    ideal = camera.undistort_points(_pixel_centres(camera.width_px, camera.height_px), output="pixels")
    check = camera.normalized_to_pixels(camera.distort_normalized(camera.pixels_to_normalized(ideal)))
    residual = np.abs(check - _pixel_centres(camera.width_px, camera.height_px))
    if not np.all(np.isfinite(ideal)) or np.nanmax(residual) > 1e-6:
        raise RenderError(
            None,
            f"camera {camera.name!r}.dist",
            f"lens distortion {camera.dist.tolist()} cannot be inverted over the image",
        )
    lo = np.floor(ideal.reshape(-1, 2).min(axis=0)) - CANVAS_MARGIN_PX
    hi = np.ceil(ideal.reshape(-1, 2).max(axis=0)) + CANVAS_MARGIN_PX
    width_pin, height_pin = int(hi[0] - lo[0]) + 1, int(hi[1] - lo[1]) + 1
    if width_pin > MAX_CANVAS_SCALE * camera.width_px or height_pin > MAX_CANVAS_SCALE * camera.height_px:
        raise RenderError(
            None,
            f"camera {camera.name!r}.dist",
            f"lens distortion {camera.dist.tolist()} needs a {width_pin}x{height_pin} px canvas "
            f"for a {camera.width_px}x{camera.height_px} px image (more than {MAX_CANVAS_SCALE:g}x)",
        )
    K_pin = camera.K.copy()
    K_pin[0, 2] -= lo[0]
    K_pin[1, 2] -= lo[1]
    return K_pin, width_pin, height_pin


def canvas_coordinates(camera, K_pin: np.ndarray) -> np.ndarray:
    """float64[H, W, 2]: for every output pixel centre, the canvas pixel (u_pin, v_pin) it samples.

    Depends only on the camera and K_pin: compute it once per camera and pass it to
    `distort_image` for every frame and channel.
    """
    xy = camera.undistort_points(_pixel_centres(camera.width_px, camera.height_px), output="normalized")
    K_pin = np.asarray(K_pin, dtype=np.float64)
    u = K_pin[0, 0] * xy[..., 0] + K_pin[0, 1] * xy[..., 1] + K_pin[0, 2]
    v = K_pin[1, 1] * xy[..., 1] + K_pin[1, 2]
    return np.stack([u, v], axis=-1)


def distort_image(
    image: np.ndarray, camera, K_pin: np.ndarray, interpolation: str = "bilinear", canvas_uv: np.ndarray | None = None
) -> np.ndarray:
    """Resample a pinhole canvas render into the camera's distorted image.

    image: [Hp, Wp, C] or [Hp, Wp] canvas (rendered with K_pin, the size `pinhole_canvas` gave).
    interpolation: ``"bilinear"`` (radiance) or ``"nearest"`` (depth, part ids: no mixed values).
    canvas_uv: optional precomputed `canvas_coordinates(camera, K_pin)`.
    Returns [H, W, C] or [H, W] (camera.height_px, camera.width_px) with image's dtype for
    "nearest", float32 (float64 for float64 input) for "bilinear". Samples outside the canvas
    take the nearest edge pixel (a correct canvas never needs that).
    """
    if interpolation not in ("bilinear", "nearest"):
        raise ValueError(f"interpolation must be 'bilinear' or 'nearest', got {interpolation!r}")
    img = np.asarray(image)
    if img.ndim not in (2, 3):
        raise ValueError(f"image must be [Hp, Wp] or [Hp, Wp, C], got shape {img.shape}")
    hp, wp = img.shape[:2]
    uv = canvas_coordinates(camera, K_pin) if canvas_uv is None else canvas_uv
    u, v = uv[..., 0], uv[..., 1]
    if interpolation == "nearest":
        iu = np.clip(np.floor(u + 0.5).astype(np.int64), 0, wp - 1)
        iv = np.clip(np.floor(v + 0.5).astype(np.int64), 0, hp - 1)
        return img[iv, iu]
    work = img.astype(np.float64 if img.dtype == np.float64 else np.float32, copy=False)
    u0, v0 = np.floor(u), np.floor(v)
    fu, fv = (u - u0).astype(work.dtype), (v - v0).astype(work.dtype)
    u0 = u0.astype(np.int64)
    v0 = v0.astype(np.int64)
    x0, x1 = np.clip(u0, 0, wp - 1), np.clip(u0 + 1, 0, wp - 1)
    y0, y1 = np.clip(v0, 0, hp - 1), np.clip(v0 + 1, 0, hp - 1)
    if work.ndim == 3:
        fu, fv = fu[..., None], fv[..., None]
    top = work[y0, x0] * (1 - fu) + work[y0, x1] * fu
    bottom = work[y1, x0] * (1 - fu) + work[y1, x1] * fu
    return top * (1 - fv) + bottom * fv
