"""The marker detector: `Observations` from the rendered RGB frames (the tracker, not the oracle).

Every joint carries an emissive, fully saturated marker whose hue identifies it
(`bench.body.markers.marker_colors`: HSV hues 20 degrees apart). The detector sees only the
RGB channels of ``frames/<cam>/<frame>.exr``; the part-id channel is ground truth and is read
only by `marker_quality`.

Per image (float[H, W, 3] linear sensor values, pixel centres at integer coordinates, so a
pixel at row r, column c has (u, v) = (c, r)):

1. **Colour.** ``chroma = max(R, G, B) - min(R, G, B)`` and the HSV hue (degrees). Adding
   grey to a colour changes neither, so a pixel half covered by a marker over the grey floor
   or body keeps the marker's hue and about half its chroma: chroma is the pixel's
   *marker coverage* (the grey body and floor have chroma near 0, a marker ``0.9 x gain``).
2. **Blobs.** Core pixels: ``chroma >= min_chroma``; each takes the nearest marker hue
   (its *hue class*). Per hue class, `scipy.ndimage.label` (8-connected) on the core pixels
   dilated by ``merge_radius_px`` (fragments of one colour up to ``2 merge_radius_px`` apart,
   e.g. a marker cut by a thin limb, are one blob), restricted back to the core pixels.
3. **Support.** Antialiased and blurred edge pixels join the nearest blob (Euclidean distance
   transform) when within ``support_radius_px`` of it, with ``chroma >= edge_chroma`` and a
   hue within ``edge_hue_tolerance_deg`` of the blob's class.
3b. **Rejection.** ``full``: the image's chroma of a fully covered pixel (median of the blobs'
   peak chroma). A blob needs one *pure* pixel: chroma >= ``pure_coverage x full`` and not on a
   seam (a pixel with high-chroma neighbours more than ``mix_hue_deg`` away in hue on both sides
   of its own: two markers' antialiased mixture, which can take a third marker's hue). Slivers
   of coverage and light spilled on the body have no pure pixel: such a marker is missing.
4. **Centroid.** Weight per pixel ``w = max(chroma - floor, 0)`` (floor: the image's median
   chroma, the grey scene's own tint); sub-pixel centroid ``u = sum(w u) / W``,
   ``W = sum(w)``, second moments ``M_uu = sum(w (u - u_bar)^2)`` etc., all with
   `scipy.ndimage.sum_labels` over every blob at once.
4b. **Disc fit** (``circle_fit``). A marker is a disc whose radius is ``scale x r_j`` (``r_j``
   the known marker radius, `marker_radii_m`; ``scale`` per image: robust over the blobs).
   Coverage ``alpha = (chroma - floor) / (full - floor)`` over the blob and a ``fit_ring_px``
   ring is fitted by a box-filtered disc (Gauss-Newton, all blobs at once, radius under a
   prior): coverage the disc cannot explain weighs fully, a pixel the disc covers but that
   shows no marker only ``occlusion_weight`` (it may be hidden by the body or another marker),
   so a partly covered disc's free arc sets its centre. Blobs under ``fit_min_radius_px`` or
   whose fit fails keep the centroid; a fitted blob's shape term in ``d`` is
   ``shape_fraction x radius x hidden fraction`` instead of ``extent_fraction r_rms``.
5. **Uncertainty.** The centroid's standard error from the per-pixel noise and the blob's
   extent: ``sigma_u^2 = sum(sigma_i^2 (u_i - u_bar)^2) / W^2`` (same for v), with
   ``sigma_i`` the image's chroma noise (robust: ``1.4826 MAD`` of horizontal neighbour
   differences / sqrt 2), estimated separately on blob-core pixels and on the background.
   The half-width is::

       d = sqrt(d_floor_px^2 + (k_sigma max(sigma_u, sigma_v))^2 + (extent_fraction r_rms)^2)

   with ``r_rms = sqrt((M_uu + M_vv) / W)`` the blob's RMS radius: the floor is the
   discretisation/rendering error of a sharp blob, the second term the noise, the third the
   shape error a partly hidden or blurred marker makes (its visible part's centroid is not
   its centre) — proportional to the blob's size.
6. **Identity.** Candidates of a blob: the markers whose hue lies within
   ``hue_tolerance_deg`` of the blob's (weighted circular mean) hue. Blobs and markers are
   matched by `scipy.optimize.linear_sum_assignment` with cost
   ``(dhue / hue_tolerance)^2 + (distance to the marker's last position / (track_scale_px
   (1 + frames since)))^2`` (the position term only where the marker was seen before in that
   camera) plus a small preference for heavy blobs, so colour collisions (two blobs claiming
   one marker, hues near a boundary) are resolved by the previous frames. A marker with no
   candidate blob is missing (NaN), never guessed.

``confidence = (1 - (dhue / hue_tolerance)^2) * W / (W + confidence_half_weight)``.
``occluded`` is True where a marker is not reported (the detector cannot tell hidden from
out of view); ``noise_px`` is 0 (the boxes are the detector's own, see ``d``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage
from scipy.optimize import linear_sum_assignment

from ..config import MarkerDetectorSettings
from .oracle import Observations

_INFEASIBLE = 1e6


@dataclass(frozen=True, eq=False)
class Blobs:
    """The marker blobs of one image (B blobs; px unless stated).

    uv_px: float[B, 2] intensity-weighted centroids (u = column, v = row).
    d_px: float[B] uncertainty half-width (module docstring, step 5).
    sigma_px: float[B] centroid standard error from the noise alone, max over the two axes.
    hue_deg: float[B] weighted circular mean hue; weight: float[B] total chroma weight W;
    area_px: int[B] pixels in the blob (core + support).
    """

    uv_px: np.ndarray
    d_px: np.ndarray
    sigma_px: np.ndarray
    hue_deg: np.ndarray
    weight: np.ndarray
    area_px: np.ndarray

    def __len__(self) -> int:
        return int(self.uv_px.shape[0])


# ---- colour ----------------------------------------------------------------------------------


def rgb_to_hue_chroma(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """HSV hue (degrees in [0, 360)) and chroma ``max - min`` of float[..., 3] linear RGB.

    Hue is 0 where chroma is 0. Same hue as `colorsys.rgb_to_hsv` (times 360).
    """
    rgb = np.asarray(rgb, dtype=np.float64)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    top = rgb.max(axis=-1)
    chroma = top - rgb.min(axis=-1)
    safe = np.where(chroma > 0, chroma, 1.0)
    sector = np.select(
        [top == r, top == g], [((g - b) / safe) % 6.0, (b - r) / safe + 2.0], default=(r - g) / safe + 4.0
    )
    hue = np.where(chroma > 0, 60.0 * sector, 0.0) % 360.0
    return hue, chroma


def hue_distance_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Circular distance between hues, degrees in [0, 180] (broadcast)."""
    diff = np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) % 360.0
    return np.minimum(diff, 360.0 - diff)


def marker_hues_from_colors(marker_rgb: np.ndarray) -> np.ndarray:
    """float[J] hue (degrees) of each marker's colour float[J, 3] (as the detector measures it)."""
    return rgb_to_hue_chroma(np.asarray(marker_rgb, dtype=np.float64))[0]


def _robust_sigma(values: np.ndarray) -> float:
    """1.4826 x median absolute deviation (NaN for an empty input)."""
    if values.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(values - np.median(values))))


def _difference_noise(chroma: np.ndarray, region: np.ndarray) -> float:
    """Per-pixel noise of `chroma` float[H, W] from horizontal neighbour differences inside the
    bool[H, W] `region` (both pixels in it): robust sigma / sqrt(2); NaN if under 8 pairs."""
    pairs = region[:, 1:] & region[:, :-1]
    diffs = (chroma[:, 1:] - chroma[:, :-1])[pairs]
    return _robust_sigma(diffs) / np.sqrt(2.0) if diffs.size >= 8 else float("nan")


def _mixture_pixels(hue: np.ndarray, chroma: np.ndarray, min_chroma: float, mix_deg: float) -> np.ndarray:
    """bool[H, W]: pixels whose 8-neighbourhood holds high-chroma pixels (>= min_chroma) more than
    `mix_deg` (and at most 90 degrees) away in hue on *both* sides of the pixel's own hue: the
    antialiased seam between two markers, whose mixed colour can take a third marker's hue."""
    h, w = hue.shape
    hp = np.pad(hue, 1, mode="edge")
    cp = np.pad(chroma, 1)
    lower = np.zeros((h, w), dtype=bool)
    higher = np.zeros((h, w), dtype=bool)
    for dr in (-1, 0, 1):
        for dc in (-1, 0, 1):
            if dr == 0 and dc == 0:
                continue
            nh = hp[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w]
            strong = cp[1 + dr : 1 + dr + h, 1 + dc : 1 + dc + w] >= min_chroma
            delta = (nh - hue + 180.0) % 360.0 - 180.0
            near = strong & (np.abs(delta) > mix_deg) & (np.abs(delta) <= 90.0)
            lower |= near & (delta < 0)
            higher |= near & (delta > 0)
    return lower & higher


def _fit_discs(u, v, alpha, blob, c0, r0, r_prior, sigma_r, settings: MarkerDetectorSettings):
    """Occlusion-aware disc fit, all blobs at once (Gauss-Newton on per-blob 3x3 systems).

    u, v, alpha, blob: float[N] pixel coordinates, observed coverage in [0, 1], int[N] blob
    index; c0 float[B, 2], r0 float[B] start; r_prior, sigma_r float[B] the radius prior.
    Model coverage ``m = clip((R - |p - c|) / width + 1/2, 0, 1)`` (a box-filtered disc edge;
    width shrinks from 2.5 to 1 px over the iterations). Residual ``alpha - m``: coverage the
    disc does not explain (> 0) and small deficits (edge pixels) weigh 1; a large deficit (the
    disc covers a pixel that shows no marker: occluded, or the disc is too big) weighs
    ``occlusion_weight``, so a covered part of the marker barely pulls the fit while its free
    arc pins it. Returns (centre float[B, 2], radius float[B], information float[B, 2]: the
    diagonal of the centre's normal matrix, ~ how well each axis is constrained).
    """
    b_n = c0.shape[0]
    c = c0.astype(np.float64).copy()
    r = r0.astype(np.float64).copy()
    info = np.zeros((b_n, 2))
    for k in range(int(settings.fit_iterations)):
        width = max(1.0, 2.5 - 0.3 * k)
        du, dv = u - c[blob, 0], v - c[blob, 1]
        dist = np.maximum(np.hypot(du, dv), 1e-9)
        t = (r[blob] - dist) / width + 0.5
        m = np.clip(t, 0.0, 1.0)
        ramp = (t > 0.0) & (t < 1.0)
        res = alpha - m
        wt = np.where(res >= -0.5, 1.0, settings.occlusion_weight) * ramp
        j = np.stack([du / (dist * width), dv / (dist * width), np.full_like(du, 1.0 / width)], axis=-1)  # [N, 3]
        a = np.zeros((b_n, 3, 3))
        for p in range(3):
            for q in range(p, 3):
                a[:, p, q] = a[:, q, p] = np.bincount(blob, wt * j[:, p] * j[:, q], minlength=b_n)
        g = np.stack([np.bincount(blob, wt * j[:, p] * res, minlength=b_n) for p in range(3)], axis=-1)
        info = np.stack([a[:, 0, 0], a[:, 1, 1]], axis=-1)
        prior = 1.0 / sigma_r**2
        a[:, 2, 2] += prior
        g[:, 2] += prior * (r_prior - r)
        a[:, 0, 0] += 1e-3
        a[:, 1, 1] += 1e-3
        step = np.linalg.solve(a, g[..., None])[..., 0]
        norm = np.hypot(step[:, 0], step[:, 1])
        step[:, :2] *= np.minimum(1.0, 0.75 / np.maximum(norm, 1e-12))[:, None]
        c += step[:, :2]
        r = np.maximum(r + np.clip(step[:, 2], -0.75, 0.75), 0.3)
    return c, r, info


def _full_chroma(chroma: np.ndarray, labels: np.ndarray, count: int, settings: MarkerDetectorSettings) -> float:
    """The image's chroma of a pixel fully covered by a marker: the median over blobs of each
    blob's largest chroma (most markers show at least one whole pixel)."""
    peaks = ndimage.maximum(chroma, labels, np.arange(1, count + 1))
    return max(float(np.median(peaks)), settings.min_chroma)


# ---- one image ---------------------------------------------------------------------------------


def detect_blobs(
    rgb: np.ndarray,
    marker_hues_deg: np.ndarray,
    settings: MarkerDetectorSettings = MarkerDetectorSettings(),
    marker_radii: np.ndarray | None = None,
) -> Blobs:
    """The marker blobs of one image (module docstring, steps 1–5).

    rgb: float[H, W, 3] linear sensor values. marker_hues_deg: float[J] hue of each marker,
    degrees (the hue classes). marker_radii: float[J] each marker's radius in any unit (only
    the ratios matter: the image's scale is estimated from the blobs; default all equal).
    Vectorised over pixels; loops only over the J hue classes.
    """
    hue, chroma = rgb_to_hue_chroma(rgb)
    hues = np.asarray(marker_hues_deg, dtype=np.float64)
    core = chroma >= settings.min_chroma
    hue_class = np.argmin(hue_distance_deg(hue[..., None], hues), axis=-1)  # [H, W]

    # step 2: connected components per hue class, fragments merged across small gaps
    labels = np.zeros(chroma.shape, dtype=np.int32)
    blob_class: list[np.ndarray] = []
    structure = np.ones((3, 3), dtype=bool)
    count = 0
    for k in np.unique(hue_class[core]):
        mask = core & (hue_class == k)
        grown = (
            ndimage.binary_dilation(mask, structure, iterations=settings.merge_radius_px)
            if settings.merge_radius_px > 0
            else mask
        )
        lab, n = ndimage.label(grown, structure)
        labels[mask] = lab[mask] + count
        blob_class.append(np.full(n, k))
        count += n
    if count:
        areas = ndimage.sum_labels(np.ones_like(chroma), labels, np.arange(1, count + 1))
        keep = areas >= max(settings.min_area_px, 1)
        relabel = np.concatenate([[0], np.where(keep, np.cumsum(keep), 0)]).astype(np.int32)
        labels = relabel[labels]
        blob_class = np.concatenate(blob_class)[keep]
        count = int(keep.sum())
    if count:  # step 3b: a blob needs a pure pixel (near-full coverage, not a two-marker seam)
        full = _full_chroma(chroma, labels, count, settings)
        mixed = _mixture_pixels(hue, chroma, settings.min_chroma, settings.mix_hue_deg)
        pure = (labels > 0) & (chroma >= settings.pure_coverage * full) & ~mixed
        keep = ndimage.sum_labels(pure, labels, np.arange(1, count + 1)) >= 1
        relabel = np.concatenate([[0], np.where(keep, np.cumsum(keep), 0)]).astype(np.int32)
        labels = relabel[labels]
        blob_class = blob_class[keep]
        count = int(keep.sum())
    if count == 0:
        empty = np.zeros((0,))
        return Blobs(np.zeros((0, 2)), empty, empty, empty, empty, np.zeros((0,), dtype=np.int64))

    # step 3: edge pixels join the nearest blob core
    dist, (near_r, near_c) = ndimage.distance_transform_edt(labels == 0, return_indices=True)
    nearest = labels[near_r, near_c]
    class_hue = np.concatenate([[0.0], hues[blob_class]])
    joins = (
        (dist <= settings.support_radius_px)
        & (chroma >= settings.edge_chroma)
        & (hue_distance_deg(hue, class_hue[nearest]) <= settings.edge_hue_tolerance_deg)
    )
    support = np.where((labels > 0) | joins, nearest, 0)

    # step 4: weighted centroids and second moments, all blobs at once
    floor = float(np.median(chroma))
    w = np.where(support > 0, np.maximum(chroma - floor, 0.0), 0.0)
    rows, cols = np.indices(chroma.shape, dtype=np.float64)
    index = np.arange(1, count + 1)

    def sums(x):
        return ndimage.sum_labels(x, support, index)

    weight = np.maximum(sums(w), 1e-12)
    u_bar, v_bar = sums(w * cols) / weight, sums(w * rows) / weight
    du, dv = cols - np.concatenate([[0.0], u_bar])[support], rows - np.concatenate([[0.0], v_bar])[support]
    m_uu, m_vv = sums(w * du**2), sums(w * dv**2)
    rad = np.deg2rad(hue)
    hue_bar = np.rad2deg(np.arctan2(sums(w * np.sin(rad)), sums(w * np.cos(rad)))) % 360.0

    # step 5: noise per pixel (blob cores and background apart), centroid standard error, d
    sigma_bg = _difference_noise(chroma, support == 0)
    sigma_core = _difference_noise(chroma, labels > 0)
    sigma_bg = 0.0 if not np.isfinite(sigma_bg) else sigma_bg
    sigma_core = sigma_bg if not np.isfinite(sigma_core) else max(sigma_core, sigma_bg)
    var_pixel = np.where(labels > 0, sigma_core**2, sigma_bg**2)
    var_u, var_v = sums(var_pixel * du**2) / weight**2, sums(var_pixel * dv**2) / weight**2
    sigma = np.sqrt(np.maximum(var_u, var_v))
    r_rms = np.sqrt((m_uu + m_vv) / weight)
    d = np.sqrt(settings.d_floor_px**2 + (settings.k_sigma * sigma) ** 2 + (settings.extent_fraction * r_rms) ** 2)
    area = ndimage.sum_labels(np.ones_like(chroma), support, index).astype(np.int64)
    uv = np.stack([u_bar, v_bar], axis=-1)
    if settings.circle_fit:  # step 4b: the disc through the blob's free arc
        radii = np.ones(len(hues)) if marker_radii is None else np.asarray(marker_radii, dtype=np.float64)
        full = _full_chroma(chroma, labels, count, settings)
        alpha_all = np.clip((chroma - floor) / max(full - floor, 1e-6), 0.0, 1.0)
        ring = (support == 0) & (labels == 0) & (dist <= settings.fit_ring_px)
        owner = np.where(support > 0, support, np.where(ring, nearest, 0))
        pr, pc = np.nonzero(owner)
        blob = owner[pr, pc] - 1
        alpha = np.where(support[pr, pc] > 0, alpha_all[pr, pc], 0.0)
        covered = np.maximum(np.bincount(blob, alpha, minlength=count), 1e-9)
        r_area = np.sqrt(covered / np.pi)
        rel = radii[blob_class]
        big = r_area >= settings.fit_min_radius_px
        scale = np.percentile((r_area / rel)[big], 75) if big.any() else np.median(r_area / rel)
        c, r, _ = _fit_discs(
            pc.astype(float),
            pr.astype(float),
            alpha,
            blob,
            uv,
            np.maximum(r_area, scale * rel),
            scale * rel,
            0.3 * scale * rel + 0.3,
            settings,
        )
        good = (r >= settings.fit_min_radius_px) & (r <= 3 * scale * rel)
        if good.any():
            scale = np.median((r / rel)[good])
        r_prior = scale * rel
        sigma_r = settings.radius_prior_fraction * r_prior + settings.radius_prior_px
        c, r, info = _fit_discs(pc.astype(float), pr.astype(float), alpha, blob, c, r_prior, r_prior, sigma_r, settings)
        n_px = np.bincount(blob, minlength=count)
        ok = (
            np.all(np.isfinite(c), axis=1)
            & (r_prior >= settings.fit_min_radius_px)
            & (n_px >= 5)
            & (np.hypot(*(c - uv).T) <= r_prior + 1.0)
        )
        hidden = np.clip(1.0 - covered / (np.pi * r**2), 0.0, 1.0)
        shape = np.where(ok, settings.shape_fraction * r_prior * hidden, settings.extent_fraction * r_rms)
        uv = np.where(ok[:, None], c, uv)
        d = np.sqrt(settings.d_floor_px**2 + (settings.k_sigma * sigma) ** 2 + shape**2)
    return Blobs(uv_px=uv, d_px=d, sigma_px=sigma, hue_deg=hue_bar, weight=weight, area_px=area)


def assign_blobs(
    blobs: Blobs,
    marker_hues_deg: np.ndarray,
    last_uv_px: np.ndarray,
    frames_since: np.ndarray,
    settings: MarkerDetectorSettings = MarkerDetectorSettings(),
) -> tuple[np.ndarray, np.ndarray]:
    """Which blob is which marker (module docstring, step 6).

    last_uv_px: float[J, 2] each marker's last reported position in this camera (NaN = never);
    frames_since: float[J] frames since then (>= 1). Returns (blob_of_marker int[J], -1 = missing;
    hue_error_deg float[J], NaN where missing).
    """
    hues = np.asarray(marker_hues_deg, dtype=np.float64)
    j_n = hues.shape[0]
    blob_of_marker = np.full(j_n, -1)
    hue_error = np.full(j_n, np.nan)
    if len(blobs) == 0:
        return blob_of_marker, hue_error
    dhue = hue_distance_deg(blobs.hue_deg[:, None], hues[None, :])  # [B, J]
    feasible = dhue <= settings.hue_tolerance_deg
    dist = np.linalg.norm(blobs.uv_px[:, None, :] - last_uv_px[None, :, :], axis=-1)  # [B, J], NaN = unknown
    scale = settings.track_scale_px * (1.0 + np.asarray(frames_since, dtype=np.float64))[None, :]
    position_cost = np.where(np.isfinite(dist), (dist / scale) ** 2, 0.0)
    heavy_preference = 0.1 * (1.0 - blobs.weight / blobs.weight.max())[:, None]
    cost = (dhue / settings.hue_tolerance_deg) ** 2 + position_cost + heavy_preference
    cost = np.where(feasible, cost, _INFEASIBLE)
    rows, cols = linear_sum_assignment(cost)
    ok = feasible[rows, cols]
    blob_of_marker[cols[ok]] = rows[ok]
    hue_error[cols[ok]] = dhue[rows[ok], cols[ok]]
    return blob_of_marker, hue_error


# ---- a dataset -------------------------------------------------------------------------------


def _frame_paths(folder: Path, camera: str) -> list[Path]:
    paths = sorted((folder / "frames" / camera).glob("*.exr"))
    if not paths:
        raise FileNotFoundError(f"{folder}: no frames/{camera}/*.exr (not a rendered dataset?)")
    return paths


def marker_radii_m() -> np.ndarray:
    """float[J] the canonical marker set's radii, m (`bench.body.BodyModel` of the canonical
    skeleton with the studio scene's radius factor): the marker sizes a studio knows."""
    from ..body import BodyModel
    from ..config import load_scene
    from ..motion.canonical import canonical_skeleton

    return BodyModel(canonical_skeleton(), marker_radius_factor=load_scene().markers.radius_factor).marker_radii_m


def detect_dataset(
    dataset_folder: str | Path, settings: MarkerDetectorSettings = MarkerDetectorSettings()
) -> Observations:
    """Observe every camera-frame of a rendered dataset with the marker detector.

    dataset_folder: a folder written by `bench.render.build_rendered_dataset`. Reads
    calibration.json (camera names, order) and the RGB of ``frames/<cam>/*.exr``; joint
    names and marker colours are those of the canonical skeleton. Returns `Observations`
    with uv_px[F, C, J, 2] (px, NaN = not seen), d_px[F, C, J] (px), confidence[F, C, J],
    times_s[F] (mid-exposure, from the EXR headers).
    """
    from ..body import marker_colors
    from ..calibration import load_calibration_json
    from ..motion import CANONICAL_JOINTS
    from ..render.exr import read_exr

    folder = Path(dataset_folder)
    rig = load_calibration_json(folder / "calibration.json")
    joint_names = tuple(CANONICAL_JOINTS)
    j_n = len(joint_names)
    hues = marker_hues_from_colors(marker_colors(j_n))
    radii = marker_radii_m()
    paths = [_frame_paths(folder, cam.name) for cam in rig]
    f_n = len(paths[0])
    if any(len(p) != f_n for p in paths):
        raise ValueError(f"{folder}: cameras have different frame counts {[len(p) for p in paths]}")
    c_n = len(paths)
    uv = np.full((f_n, c_n, j_n, 2), np.nan)
    d = np.full((f_n, c_n, j_n), np.nan)
    confidence = np.zeros((f_n, c_n, j_n))
    times = np.zeros(f_n)
    for c in range(c_n):
        last_uv = np.full((j_n, 2), np.nan)
        last_frame = np.full(j_n, -1.0)
        for f, path in enumerate(paths[c]):
            frame = read_exr(path)
            if c == 0:
                times[f] = float(np.ravel(frame.header["time_s"])[0])
            blobs = detect_blobs(frame.rgb, hues, settings, radii)
            blob_of_marker, hue_error = assign_blobs(blobs, hues, last_uv, np.maximum(f - last_frame, 1.0), settings)
            seen = blob_of_marker >= 0
            b = blob_of_marker[seen]
            uv[f, c, seen] = blobs.uv_px[b]
            d[f, c, seen] = blobs.d_px[b]
            hue_score = 1.0 - (hue_error[seen] / settings.hue_tolerance_deg) ** 2
            confidence[f, c, seen] = hue_score * blobs.weight[b] / (blobs.weight[b] + settings.confidence_half_weight)
            last_uv[seen] = blobs.uv_px[b]
            last_frame[seen] = f
    return Observations(
        uv_px=uv,
        d_px=d,
        confidence=np.clip(confidence, 0.0, 1.0),
        occluded=~np.isfinite(uv[..., 0]),
        times_s=times,
        camera_names=tuple(rig.names),
        joint_names=joint_names,
        noise_px=0.0,
    )


# ---- quality against the ground truth ----------------------------------------------------------


def rendered_marker_visibility(dataset, min_pixels: int = 1) -> np.ndarray:
    """bool[F, C, J]: the marker covers at least `min_pixels` pixels of the part-id channel
    (ground truth of the render, path-traced occlusion included). Reads every frame."""
    from ..body import BodyModel
    from ..render.exr import read_exr

    ids = BodyModel(dataset.skeleton, marker_radius_m=1.0).marker_part_ids.astype(np.int64)  # ids only
    folder = Path(dataset.path)
    out = np.zeros(dataset.visible.shape, dtype=bool)
    lookup = np.zeros(int(ids.max()) + 1, dtype=np.int64)
    lookup[ids] = np.arange(1, len(ids) + 1)
    for c, cam in enumerate(dataset.rig):
        for f, path in enumerate(_frame_paths(folder, cam.name)):
            part = read_exr(path).part_id.astype(np.int64)
            joint = np.where(part < len(lookup), lookup[np.minimum(part, len(lookup) - 1)], 0)
            counts = np.bincount(joint.ravel(), minlength=len(ids) + 1)[1:]
            out[f, c] = counts >= min_pixels
    return out


def _percent(numerator: np.ndarray, denominator: np.ndarray) -> float:
    n = int(np.count_nonzero(denominator))
    return float(100.0 * np.count_nonzero(numerator & denominator) / n) if n else float("nan")


def marker_quality(
    observations: Observations,
    dataset,
    swap_radius_px: float = 2.0,
    min_speed_px_per_frame: float = 0.5,
    pixel_visibility: bool = True,
) -> dict:
    """Quality figures of detector observations against a dataset's ground truth.

    observations: from `detect_dataset` (or any observer) on `dataset` (`bench.dataset.Dataset`).
    Returns a dict (units in the keys):

    - ``median_px``, ``p95_px``, ``rmse_px``: 2D error ``|uv - uv_gt|`` on markers visible
      (``dataset.visible``: in the image and not behind the body's capsules) and detected;
    - ``miss_pct``: visible markers not reported; ``false_report_pct``: hidden markers
      (in the image but ``~dataset.visible``) reported;
    - ``swap_pct``: detections whose nearest ground-truth projection (any joint, same frame
      and camera) is another joint's, within ``swap_radius_px``;
    - ``along_median_px`` / ``across_median_px`` (and ``..._rms_px``): the error's component
      along / across the image motion direction (central difference of the ground-truth
      projections over frames), on visible detections moving at least
      ``min_speed_px_per_frame``;
    - ``within_d_pct``: detections with ``|du|, |dv| <= d`` (are the boxes honest?);
    - with ``pixel_visibility``: ``render_miss_pct`` / ``render_false_report_pct`` against the
      render's own part-id visibility (a marker covering >= 1 pixel) instead of the capsules;
    - counts: ``visible``, ``detected``, ``hidden``.
    """
    uv = observations.uv_px
    gt = np.asarray(dataset.uv_px, dtype=np.float64)
    if uv.shape != gt.shape:
        raise ValueError(f"observations are {uv.shape}, the dataset's projections {gt.shape}")
    detected = np.isfinite(uv[..., 0])
    visible = np.asarray(dataset.visible, dtype=bool)
    in_image = np.stack([cam.in_image(gt[:, c]) for c, cam in enumerate(dataset.rig)], axis=1)
    hidden = in_image & ~visible
    scored = visible & detected
    err_vec = uv - gt
    err = np.linalg.norm(err_vec, axis=-1)
    e = err[scored]

    # identity swaps: nearest ground-truth projection among all joints of the same view
    pair = np.linalg.norm(uv[:, :, :, None, :] - gt[:, :, None, :, :], axis=-1)  # [F, C, J, J]
    pair = np.where(np.isfinite(pair), pair, np.inf)
    nearest = np.argmin(pair, axis=-1)
    nearest_dist = np.min(pair, axis=-1)
    swapped = detected & (nearest != np.arange(uv.shape[2])) & (nearest_dist <= swap_radius_px)

    # error along / across the image motion
    velocity = np.gradient(gt, axis=0) if gt.shape[0] > 1 else np.zeros_like(gt)
    speed = np.linalg.norm(velocity, axis=-1)
    moving = scored & (speed >= min_speed_px_per_frame)
    direction = velocity / np.where(speed > 0, speed, 1.0)[..., None]
    along = np.einsum("...i,...i->...", err_vec, direction)
    across = err_vec[..., 0] * -direction[..., 1] + err_vec[..., 1] * direction[..., 0]

    def stat(fn, x):
        return float(fn(x)) if x.size else float("nan")

    within = np.all(np.abs(err_vec) <= observations.d_px[..., None], axis=-1)
    out = {
        "median_px": stat(np.median, e),
        "p95_px": stat(lambda x: np.percentile(x, 95), e),
        "rmse_px": stat(lambda x: np.sqrt(np.mean(x**2)), e),
        "miss_pct": _percent(~detected, visible),
        "false_report_pct": _percent(detected, hidden),
        "swap_pct": _percent(swapped, detected),
        "along_median_px": stat(np.median, np.abs(along[moving])),
        "across_median_px": stat(np.median, np.abs(across[moving])),
        "along_rms_px": stat(lambda x: np.sqrt(np.mean(x**2)), along[moving]),
        "across_rms_px": stat(lambda x: np.sqrt(np.mean(x**2)), across[moving]),
        "within_d_pct": _percent(within, scored),
        "visible": int(visible.sum()),
        "detected": int(detected.sum()),
        "hidden": int(hidden.sum()),
    }
    if pixel_visibility:
        seen_in_render = rendered_marker_visibility(dataset)
        out["render_miss_pct"] = _percent(~detected, seen_in_render)
        out["render_false_report_pct"] = _percent(detected, ~seen_in_render)
    return out
