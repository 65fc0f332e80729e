"""bench.render parts A: scene/render settings, sensor model, EXR I/O, lens-distortion resampling."""

import json
import math

import numpy as np
import pytest

from bench.camera import Camera, intrinsics_from_fov
from bench.config import SCENES_DIR, ConfigError, SensorSettings, load_rig, load_scene, render_settings
from bench.errors import InputError
from bench.render.distortion import canvas_coordinates, distort_image, pinhole_canvas
from bench.render.errors import RenderError
from bench.render.exr import read_exr, write_exr
from bench.render.sensor import SensorModel

STUDIO = SCENES_DIR / "studio.toml"


def _camera(dist=(0.0, 0.0, 0.0, 0.0, 0.0), width=96, height=72, hfov=70.0):
    K = intrinsics_from_fov(hfov, width, height)
    return Camera.look_at("cam_t", [0.5, 1.5, 4.0], [0.0, 1.0, 0.0], K, width, height, dist=dist)


# ---- scene and render settings ----------------------------------------------------------------


def test_studio_scene_loads_with_presets_and_json_dicts():
    scene = load_scene("studio")
    assert scene.path == STUDIO and len(scene.lights) >= 1
    assert {"quick", "standard"} <= set(scene.presets)
    quick = render_settings(scene, "quick")
    assert (quick.spp, quick.subframes) == (4, 2)
    assert render_settings(scene, "standard").spp > quick.spp
    assert render_settings(scene, None).spp == scene.render.spp == 64
    tweaked = render_settings(scene, "quick", spp=16, motion_blur=False, backend="raster")
    assert (tweaked.spp, tweaked.motion_blur, tweaked.backend, tweaked.subframes) == (16, False, "raster", 2)
    json.dumps(scene.to_dict()), json.dumps(quick.to_dict())
    assert quick.to_dict()["spp"] == 4


def _edit_scene(tmp_path, old, new):
    text = STUDIO.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    "old,new,field",
    [
        ("roughness = 0.6", "roughness = 0.6\nshininess = 2.0", "floor.shininess"),
        ("checker_square_m = 0.5", "checker_square_m = -0.5", "floor.checker_square_m"),
        ("size_m = [1.5, 1.5]", "size_m = [1.5, nan]", "lights[0].size_m[1]"),
        ("radius_factor = 1.3", "radius_factor = inf", "markers.radius_factor"),
        ("spp = 64", "spp = 0", "render.spp"),
        ('backend = "mitsuba"', 'backend = "vulkan"', "render.backend"),
        ("motion_blur = true", "motion_blur = 1", "render.motion_blur"),
        ("[render.quick]", "[render.quick]\nspf = 3", "render.quick.spf"),
        ("diffuse_rgb = [0.45, 0.42, 0.40]", "diffuse_rgb = [0.45, 0.42]", "body.diffuse_rgb"),
    ],
)
def test_bad_scene_files_name_the_file_and_field(tmp_path, old, new, field):
    path = _edit_scene(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        load_scene(path)
    assert isinstance(info.value, InputError)
    assert info.value.path == str(path) and info.value.field == field
    assert str(path) in str(info.value) and field in str(info.value)


def test_bad_render_overrides_and_presets():
    scene = load_scene()
    for kwargs, field in [
        ({"spp": -4}, "spp"),
        ({"aperture_radius_m": float("nan")}, "aperture_radius_m"),
        ({"spp": 2, "subframes": 3}, "subframes"),
        ({"backend": "opengl"}, "backend"),
        ({"defocus": True, "aperture_radius_m": 0.0}, "aperture_radius_m"),
    ]:
        with pytest.raises(ConfigError, match=field) as info:
            render_settings(scene, "quick", **kwargs)
        assert info.value.path == str(STUDIO)
    with pytest.raises(ConfigError, match="overrides.sppp"):
        render_settings(scene, "quick", sppp=4)
    with pytest.raises(ConfigError, match="no such render preset"):
        render_settings(scene, "huge")
    with pytest.raises(ConfigError, match="no such scene"):
        load_scene("no-such-scene")


# ---- the rig's [sensor] table ------------------------------------------------------------------


def test_rig_sensor_table_defaults_and_validation(tmp_path):
    assert load_rig("stereo").sensor == SensorSettings()
    src = (load_rig("stereo").path).read_text()
    good = tmp_path / "noisy.toml"
    good.write_text(src + "\n[sensor]\nread_noise_e = 7.5\nbits = 10\nvignetting = true\n")
    spec = load_rig(good)
    assert spec.sensor.read_noise_e == 7.5 and spec.sensor.bits == 10 and spec.sensor.vignetting
    model = SensorModel.from_rig(spec)
    assert (model.read_noise_e, model.bits, model.levels) == (7.5, 10, 1023)
    for extra, field in [
        ("gain = 2.0", "sensor.gain"),
        ("bits = 0", "sensor.bits"),
        ("bits = 17", "sensor.bits"),
        ("full_well_e = 0.0", "sensor.full_well_e"),
        ("read_noise_e = nan", "sensor.read_noise_e"),
        ("shot_noise = 1", "sensor.shot_noise"),
        ("vignetting_strength = 1.5", "sensor.vignetting_strength"),
    ]:
        bad = tmp_path / "bad_sensor.toml"
        bad.write_text(src + f"\n[sensor]\n{extra}\n")
        with pytest.raises(ConfigError) as info:
            load_rig(bad)
        assert info.value.field == field and str(bad) in str(info.value)
    with pytest.raises(ValueError, match="full_well_e"):  # a model built in code is validated too
        SensorModel(full_well_e=-1.0)


# ---- sensor model ------------------------------------------------------------------------------


def _flat(value, size=128):
    return np.full((size, size, 3), value, dtype=np.float32)


@pytest.mark.parametrize("signal", [0.02, 0.2, 0.7])
@pytest.mark.parametrize("full_well_e,read_noise_e", [(1000.0, 3.0), (200.0, 20.0), (20000.0, 50.0)])
def test_measured_noise_variance_matches_the_model_within_10_percent(signal, full_well_e, read_noise_e):
    model = SensorModel(full_well_e=full_well_e, read_noise_e=read_noise_e, quantization=False, exposure_gain=2.0)
    out = model.apply(_flat(signal / 2.0), np.random.default_rng(1))
    measured = float(out.astype(np.float64).var())
    predicted = model.variance(signal)
    assert predicted == pytest.approx(signal / full_well_e + (read_noise_e / full_well_e) ** 2)
    assert abs(measured - predicted) / predicted < 0.10
    assert abs(out.mean() - signal) < 5 * math.sqrt(predicted / out.size)


def test_each_sensor_stage_alone():
    rng = lambda: np.random.default_rng(5)  # noqa: E731
    img = _flat(0.25, 96)
    off = SensorModel.disabled()
    np.testing.assert_array_equal(off.apply(img, rng()), img)
    assert off.variance(0.25) == 0.0
    gain_only = SensorModel.disabled().__class__(**{**off.to_dict(), "exposure": True, "exposure_gain": 3.0})
    np.testing.assert_allclose(gain_only.apply(img, rng()), 0.75, rtol=1e-6)
    shot_only = SensorModel(**{**off.to_dict(), "shot_noise": True, "full_well_e": 500.0})
    out = shot_only.apply(img, rng())
    assert shot_only.variance(0.25) == pytest.approx(0.25 / 500.0)
    assert abs(out.var() / shot_only.variance(0.25) - 1) < 0.1
    assert np.allclose(out * 500.0, np.round(out * 500.0), atol=1e-3)  # whole electrons: Poisson, no read noise
    read_only = SensorModel(**{**off.to_dict(), "read_noise": True, "read_noise_e": 10.0, "full_well_e": 1000.0})
    out_dark = read_only.apply(_flat(0.0, 96), rng())
    assert read_only.variance(0.0) == pytest.approx(1e-4) and read_only.variance(0.9) == pytest.approx(1e-4)
    assert abs(out_dark.var() / 1e-4 - 1) < 0.1 and out_dark.min() < 0  # unclipped without quantisation
    quant_only = SensorModel(**{**off.to_dict(), "quantization": True, "bits": 4})
    assert quant_only.variance(0.5) == 0.0
    np.testing.assert_array_equal(quant_only.apply(img, rng()), np.float32(round(0.25 * 15) / 15))
    vig_only = SensorModel(**{**off.to_dict(), "vignetting": True})
    cam = _camera(width=96, height=96)
    assert not np.array_equal(vig_only.apply(img, rng(), camera=cam), img)
    with pytest.raises(ValueError, match="camera"):
        vig_only.apply(img, rng())


def test_sensor_is_deterministic_for_a_seed():
    model = SensorModel()
    a = model.apply(_flat(0.3, 32), np.random.default_rng(9))
    b = model.apply(_flat(0.3, 32), np.random.default_rng(9))
    c = model.apply(_flat(0.3, 32), np.random.default_rng(10))
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()


@pytest.mark.parametrize("bits", [1, 3, 8])
def test_quantisation_levels(bits):
    model = SensorModel(**{**SensorModel.disabled().to_dict(), "quantization": True, "bits": bits})
    ramp = np.linspace(-0.2, 1.2, 3 * 4096, dtype=np.float32).reshape(64, 64, 3)
    out = model.apply(ramp, np.random.default_rng(0))
    levels = np.unique(out)
    assert len(levels) == 2**bits
    np.testing.assert_allclose(levels, np.arange(2**bits) / (2**bits - 1), atol=1e-7)
    assert out.min() == 0.0 and out.max() == 1.0
    assert np.abs(out - np.clip(ramp, 0, 1)).max() <= 0.5 / (2**bits - 1) + 1e-6


def test_vignetting_falloff_is_cos4_of_the_off_axis_angle():
    cam = _camera(width=81, height=61, hfov=90.0)  # principal point (40, 30) at a pixel centre
    full = SensorModel(**{**SensorModel.disabled().to_dict(), "vignetting": True, "vignetting_strength": 1.0})
    half = SensorModel(**{**full.to_dict(), "vignetting_strength": 0.5})
    f_full, f_half = full.vignetting_factor(cam), half.vignetting_factor(cam)
    assert f_full[30, 40] == pytest.approx(1.0)
    fx = cam.K[0, 0]
    theta = math.atan(math.hypot(80 - 40, 0 - 30) / fx)
    assert f_full[0, 80] == pytest.approx(math.cos(theta) ** 4, rel=1e-5)
    np.testing.assert_allclose(f_half, 1 - 0.5 * (1 - f_full), rtol=1e-5)
    row = f_full[30, 40:]
    assert np.all(np.diff(row) < 0)  # falls off monotonically from the centre
    np.testing.assert_allclose(f_full, f_full[::-1, ::-1], rtol=1e-6)  # radially symmetric about the centre
    zero = SensorModel(**{**full.to_dict(), "vignetting_strength": 0.0})
    np.testing.assert_array_equal(zero.vignetting_factor(cam), 1.0)


# ---- EXR ---------------------------------------------------------------------------------------


def _frame_data(h=12, w=16, seed=0):
    rng = np.random.default_rng(seed)
    rgb = rng.random((h, w, 3)) * 8.0
    rgb[0, 0] = [0.0, 65504.0, 6.103515625e-05]  # half extremes: largest finite, smallest normal
    rgb[0, 1] = [5.960464477539063e-08, 1.0 / 3.0, 1e4]  # smallest subnormal, ...
    rgb = rgb.astype(np.float16).astype(np.float32)  # the values half can represent
    depth = rng.uniform(0.5, 20.0, (h, w)).astype(np.float32)
    depth[1, 1] = np.inf
    ids = rng.integers(0, 2**32, (h, w), dtype=np.uint64).astype(np.uint32)
    ids[2, 2] = 0
    return rgb, depth, ids


def test_exr_round_trip_is_exact(tmp_path):
    rgb, depth, ids = _frame_data()
    K = np.array([[123.456789012345, 0.1, 7.5], [0.0, 124.5, 5.25], [0.0, 0.0, 1.0]])
    path = write_exr(
        tmp_path / "frames" / "cam_0" / "000003.exr", rgb, depth, ids, K=K, frame=3, time_s=0.1 + 1e-12, camera="cam_0"
    )
    assert [p.name for p in path.parent.iterdir()] == ["000003.exr"]  # no temporary left behind
    frame = read_exr(path)
    assert frame.rgb.dtype == np.float32 and frame.depth_m.dtype == np.float32 and frame.part_id.dtype == np.uint32
    assert frame.rgb.tobytes() == rgb.tobytes()
    assert frame.depth_m.tobytes() == depth.tobytes()
    assert frame.part_id.tobytes() == ids.tobytes()
    np.testing.assert_array_equal(frame.header["K"], K)
    assert frame.header["frame"] == 3 and frame.header["time_s"] == 0.1 + 1e-12 and frame.header["camera"] == "cam_0"


def test_truncated_or_corrupt_exr_raises_render_error(tmp_path):
    rgb, depth, ids = _frame_data()
    good = write_exr(tmp_path / "good.exr", rgb, depth, ids, K=np.eye(3), frame=0, time_s=0.0, camera="c")
    data = good.read_bytes()
    for name, blob in [
        ("truncated.exr", data[: len(data) // 2]),
        ("tail.exr", data[:-16]),
        ("garbage.exr", b"not an exr at all"),
        ("empty.exr", b""),
    ]:
        bad = tmp_path / name
        bad.write_bytes(blob)
        with pytest.raises(RenderError) as info:
            read_exr(bad)
        assert info.value.path == str(bad) and str(bad) in str(info.value)
    with pytest.raises(RenderError, match="no such EXR"):
        read_exr(tmp_path / "missing.exr")


def test_failed_exr_write_leaves_nothing_under_the_final_name(tmp_path):
    rgb, depth, ids = _frame_data()
    with pytest.raises(ValueError):
        write_exr(tmp_path / "x.exr", rgb, depth[:-1], ids, K=np.eye(3), frame=0, time_s=0.0, camera="c")
    assert list(tmp_path.iterdir()) == []


# ---- lens distortion ---------------------------------------------------------------------------

STRONG = (-0.3, 0.1, 0.002, -0.0015, -0.02)


def _dot_centroid(camera, K_pin, w_pin, h_pin, point, sigma=1.0):
    p = camera.world_to_camera(point)
    uv_pin = (K_pin @ (p / p[2]))[:2]
    v, u = np.mgrid[0:h_pin, 0:w_pin]
    canvas = np.exp(-((u - uv_pin[0]) ** 2 + (v - uv_pin[1]) ** 2) / (2 * sigma**2))
    out = distort_image(canvas[..., None].repeat(3, axis=-1).astype(np.float32), camera, K_pin)
    assert out.shape == (camera.height_px, camera.width_px, 3)
    weight = out[..., 1].astype(np.float64)
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px]
    return np.array([(weight * u).sum(), (weight * v).sum()]) / weight.sum()


@pytest.mark.parametrize("point", [[0.0, 1.0, 0.0], [1.3, 2.0, 0.4], [-1.5, 0.2, -0.5], [1.2, 0.1, 0.8]])
def test_distorted_dot_lands_on_the_camera_projection(point):
    cam = _camera(dist=STRONG, width=160, height=120, hfov=60.0)
    K_pin, w_pin, h_pin = pinhole_canvas(cam)
    assert K_pin[0, 0] == cam.K[0, 0] and K_pin[1, 1] == cam.K[1, 1]
    assert w_pin > cam.width_px and h_pin > cam.height_px  # barrel distortion: the canvas sees more
    expected = cam.project(np.array(point))
    assert cam.in_image(expected)
    got = _dot_centroid(cam, K_pin, w_pin, h_pin, np.array(point))
    assert np.abs(got - expected).max() < 0.1, (got, expected)
    # and without the resampling the dot would be far off: the test can fail
    p = cam.world_to_camera(np.array(point))
    assert np.abs((cam.K @ (p / p[2]))[:2] - expected).max() > 0.5 or np.allclose(point, [0.0, 1.0, 0.0])


def test_canvas_covers_every_undistorted_pixel_with_a_margin():
    cam = _camera(dist=STRONG, width=160, height=120, hfov=60.0)
    K_pin, w_pin, h_pin = pinhole_canvas(cam)
    uv = canvas_coordinates(cam, K_pin)
    assert uv[..., 0].min() >= 1.0 - 1e-9 and uv[..., 1].min() >= 1.0 - 1e-9
    assert uv[..., 0].max() <= w_pin - 2 + 1e-9 and uv[..., 1].max() <= h_pin - 2 + 1e-9


def test_zero_distortion_is_the_identity():
    cam = _camera(width=40, height=30)
    K_pin, w_pin, h_pin = pinhole_canvas(cam)
    np.testing.assert_array_equal(K_pin, cam.K)
    assert (w_pin, h_pin) == (40, 30)
    img = np.random.default_rng(0).random((30, 40, 3)).astype(np.float32)
    np.testing.assert_allclose(distort_image(img, cam, K_pin), img, atol=1e-6)
    ids = np.random.default_rng(1).integers(0, 50, (30, 40)).astype(np.uint32)
    out = distort_image(ids, cam, K_pin, interpolation="nearest")
    assert out.dtype == np.uint32 and np.array_equal(out, ids)


def test_nearest_resampling_never_mixes_part_ids():
    cam = _camera(dist=STRONG, width=64, height=48, hfov=60.0)
    K_pin, w_pin, h_pin = pinhole_canvas(cam)
    ids = (np.arange(w_pin)[None, :] // 7 + 100 * (np.arange(h_pin)[:, None] // 5)).astype(np.uint32)
    out = distort_image(ids, cam, K_pin, interpolation="nearest")
    assert out.shape == (48, 64) and set(np.unique(out)) <= set(np.unique(ids))
    with pytest.raises(ValueError, match="interpolation"):
        distort_image(ids, cam, K_pin, interpolation="cubic")


def test_distortion_that_folds_over_inside_the_image_is_an_error():
    # with k1 = -0.3 the distorted radius peaks near r = 0.9: an 80 deg lens's corners lie beyond it
    cam = _camera(dist=STRONG, width=160, height=120, hfov=80.0)
    with pytest.raises(RenderError, match="cannot be inverted"):
        pinhole_canvas(cam)
