"""The marker detector: sub-pixel centroids, identities by hue, missing markers, Observations."""

import numpy as np
import pytest

from bench.body import MARKER_HUES_DEG, marker_colors
from bench.observe.markers import (
    MarkerDetectorSettings,
    assign_blobs,
    detect_blobs,
    detect_dataset,
    hue_distance_deg,
    marker_hues_from_colors,
    marker_quality,
    rgb_to_hue_chroma,
)

HUES = marker_hues_from_colors(marker_colors(18))


def _disc_image(centres_px, radius_px=2.5, blur_px=(0.0, 0.0), size=(48, 64), supersample=8, markers=None):
    """float[H, W, 3]: grey floor with antialiased emissive discs (marker j at centres_px[j]),
    optionally smeared over blur_px (u, v) with accelerating motion (centre = mid-exposure)."""
    h, w = size
    markers = range(len(centres_px)) if markers is None else markers
    s = supersample
    v, u = (np.mgrid[0 : h * s, 0 : w * s] + 0.5) / s - 0.5
    img = np.full((h * s, w * s, 3), 0.1)
    colours = 0.9 * marker_colors(18)
    times = np.linspace(-0.5, 0.5, 9)
    for j in markers:
        cover = np.zeros((h * s, w * s))
        for t in times:  # position at time t: c + b t + b t^2 (not symmetric: blur shifts the centroid)
            cu, cv = centres_px[j] + np.asarray(blur_px) * (t + t * t - 1 / 12)
            cover += ((u - cu) ** 2 + (v - cv) ** 2 <= radius_px**2) / len(times)
        img = img * (1 - cover[..., None]) + cover[..., None] * colours[j]
    return img.reshape(h, s, w, s, 3).mean(axis=(1, 3))


def test_hue_matches_colorsys_and_marker_table():
    assert np.allclose(HUES, MARKER_HUES_DEG, atol=1e-9)
    hue, chroma = rgb_to_hue_chroma(np.array([[0.9, 0.3, 0.0], [0.5, 0.5, 0.5]]) + 0.05)
    assert hue[0] == pytest.approx(20.0) and chroma[0] == pytest.approx(0.9) and chroma[1] == 0


def test_subpixel_centroids_and_identities():
    rng = np.random.default_rng(0)
    grid = np.stack([6 + 6.5 * (np.arange(18) % 9), 10 + 20 * (np.arange(18) // 9)], axis=1)
    centres = grid + rng.uniform(-0.5, 0.5, (18, 2))  # sub-pixel positions, discs 1 px apart
    blobs = detect_blobs(_disc_image(centres), HUES)
    which, _ = assign_blobs(blobs, HUES, np.full((18, 2), np.nan), np.ones(18))
    assert np.all(which >= 0)
    err = np.linalg.norm(blobs.uv_px[which] - centres, axis=1)
    assert np.median(err) <= 0.05 and err.max() <= 0.15
    assert np.all(blobs.d_px[which] >= MarkerDetectorSettings().d_floor_px)


def test_hidden_marker_is_missing_not_guessed():
    centres = np.stack([8 + 3 * np.arange(18), np.full(18, 24.0)], axis=1)
    shown = [j for j in range(18) if j not in (3, 11)]
    blobs = detect_blobs(_disc_image(centres, radius_px=1.2, markers=shown), HUES)
    which, _ = assign_blobs(blobs, HUES, centres, np.ones(18))
    assert which[3] == -1 and which[11] == -1
    assert np.all(which[shown] >= 0)


def test_colour_collision_resolved_by_previous_position():
    centres = np.array([[15.0, 20.0], [45.0, 20.0]])
    img = _disc_image(np.repeat(centres[:1], 18, 0), markers=[0])
    img2 = _disc_image(np.repeat(centres[1:], 18, 0), markers=[0])
    both = np.where(np.abs(img2 - 0.1).sum(-1, keepdims=True) > 1e-9, img2, img)  # two red blobs
    blobs = detect_blobs(both, HUES)
    assert len(blobs) == 2
    last = np.full((18, 2), np.nan)
    last[0] = [44.0, 21.0]
    which, _ = assign_blobs(blobs, HUES, last, np.ones(18))
    assert np.allclose(blobs.uv_px[which[0]], centres[1], atol=0.1)
    assert np.count_nonzero(which >= 0) == 1  # the other red blob is nobody's


def test_blur_error_grows_along_the_motion():
    centres = np.stack([8 + 3 * np.arange(18), np.full(18, 24.0)], axis=1)
    sharp = detect_blobs(_disc_image(centres, radius_px=1.2), HUES)
    blurred = detect_blobs(_disc_image(centres, radius_px=1.2, blur_px=(0.0, 6.0)), HUES)
    w_s, _ = assign_blobs(sharp, HUES, centres, np.ones(18))
    w_b, _ = assign_blobs(blurred, HUES, centres, np.ones(18))
    e_sharp, e_blur = np.abs(sharp.uv_px[w_s] - centres), np.abs(blurred.uv_px[w_b] - centres)
    assert np.median(e_blur[:, 1]) > 3 * max(np.median(e_blur[:, 0]), np.median(e_sharp[:, 1]), 0.02)
    assert np.median(blurred.d_px[w_b]) > np.median(sharp.d_px[w_s])  # the box widens with the streak


@pytest.fixture(scope="module")
def stereo_render(tmp_path_factory):
    pytest.importorskip("mitsuba")
    from bench.config import load_rig
    from bench.motion.catalog import find_clip
    from bench.render import RenderRequest, build_rendered_dataset

    ds, _ = build_rendered_dataset(
        find_clip("walk"),
        load_rig("stereo", overrides={"width_px": 160, "height_px": 120}),
        RenderRequest(preset="quick", overrides={"motion_blur": False, "rolling_shutter": False, "sensor": False}),
        tmp_path_factory.mktemp("markers"),
        progress=False,
    )
    return ds


@pytest.mark.slow
def test_rendered_detection_quality_and_dlt(stereo_render):
    from bench.plugins import get_method, make_task

    ds = stereo_render
    obs = detect_dataset(ds.path)
    assert obs.uv_px.shape == ds.uv_px.shape and obs.camera_names == tuple(ds.rig.names)
    q = marker_quality(obs, ds)
    # measured (disc fit, seam/dim-blob rejection): median 0.185 px, p95 0.64, miss 0.3 %,
    # render miss 3.1 %, render false reports 4.2 % (centroids before: 0.41, 2.18, 0, 0.7, 62.5)
    assert q["miss_pct"] <= 3.0 and q["swap_pct"] <= 3.0
    assert q["median_px"] <= 0.3 and q["p95_px"] <= 1.0
    assert q["render_miss_pct"] <= 6.0 and q["render_false_report_pct"] <= 15.0
    assert q["within_d_pct"] >= 90.0
    task = make_task(obs, ds.rig, ds.skeleton, ds.bone_lengths_m, ds.fps, seed=0)
    from reconstructors.dlt import normalized_observations, projection_matrices, triangulate

    get_method("dlt")  # registered; its reconstruct gives up a frame with any joint unseen, so
    # triangulate per joint: hidden hips are now (rightly) missing in one camera of most frames
    X = triangulate(normalized_observations(task), projection_matrices(task.rig), "inverse")
    ok = np.all(np.isfinite(X), axis=-1)
    err_mm = 1000 * np.linalg.norm(X - ds.positions_m, axis=-1)[ok]
    assert ok.mean() >= 0.85 and np.median(err_mm) < 60.0


def _cover(img, mask, grey=0.3):
    """Paint a grey occluder over bool[H, W] `mask` of float[H, W, 3] `img` (pixel coverage,
    antialiased by the caller's supersampling)."""
    return img * (1 - mask[..., None]) + grey * mask[..., None]


def test_partly_covered_marker_located_by_its_free_arc():
    rng = np.random.default_rng(1)
    centres = np.stack([8 + 12 * np.arange(6), np.full(6, 16.0)], axis=1) + rng.uniform(-0.5, 0.5, (6, 2))
    centres[5] = centres[4] + [4.5, 1.0]  # marker 5 in front of marker 4, hiding a third of it
    h, w, s = 32, 80, 8
    img = _disc_image(centres, radius_px=4.0, size=(h, w), supersample=s)
    v, u = (np.mgrid[0 : h * s, 0 : w * s] + 0.5) / s - 0.5
    bar = ((u < centres[0, 0] - 1.5) & (u > 0)) | ((v > centres[1, 1] + 1.2) & (np.abs(u - centres[1, 0]) < 6))
    img = _cover(img, bar.reshape(h, s, w, s).mean(axis=(1, 3)))  # grey body in front of markers 0 and 1
    which, _ = assign_blobs(fit := detect_blobs(img, HUES), HUES, np.full((18, 2), np.nan), np.ones(18))
    cen, _ = assign_blobs(
        plain := detect_blobs(img, HUES, MarkerDetectorSettings(circle_fit=False)),
        HUES,
        np.full((18, 2), np.nan),
        np.ones(18),
    )
    assert np.all(which[:6] >= 0) and np.all(cen[:6] >= 0)
    err_fit = np.linalg.norm(fit.uv_px[which[:6]] - centres, axis=1)
    err_cen = np.linalg.norm(plain.uv_px[cen[:6]] - centres, axis=1)
    covered = [0, 1, 4]
    assert np.all(err_cen[covered] > 0.8)  # a crescent's centroid is biased ...
    assert np.all(err_fit <= 0.5) and np.all(err_fit[covered] < 0.6 * err_cen[covered])  # ... the free arc less so
    assert np.all(err_fit[[2, 3, 5]] <= 0.05)  # whole discs (and the one in front) exact
    assert fit.d_px[which[covered]].min() > fit.d_px[which[[2, 3]]].max()  # and its box is wider


def test_seam_between_two_markers_is_not_a_third_marker():
    # markers 3 (hue 60) and 5 (hue 100) touch: their antialiased seam mixes to hue ~80, marker 4's
    a, mid, b = (int(np.argmin(hue_distance_deg(HUES, h))) for h in (60.0, 80.0, 100.0))
    centres = np.zeros((18, 2))
    centres[a], centres[b] = [20.3, 24.2], [27.9, 24.7]
    img = _disc_image(centres, radius_px=3.8, markers=[a, b])
    hue, chroma = rgb_to_hue_chroma(img)
    assert np.any((hue_distance_deg(hue, HUES[mid]) < 10) & (chroma > 0.2))  # the seam looks like `mid`
    blobs = detect_blobs(img, HUES)
    which, _ = assign_blobs(blobs, HUES, np.full((18, 2), np.nan), np.ones(18))
    assert which[a] >= 0 and which[b] >= 0 and which[mid] == -1
    assert len(blobs) == 2
