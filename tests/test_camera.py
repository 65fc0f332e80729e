"""bench.camera: projection, undistortion, rays, look-at, calibration files and their errors."""

import json
import tomllib

import numpy as np
import pytest
import tomli_w

from bench.calibration import (
    load_anipose_toml,
    load_calibration,
    load_calibration_json,
    rig_from_anipose_toml,
    rig_to_anipose_toml,
    rig_to_json,
    save_anipose_toml,
    save_calibration_json,
)
from bench.camera import CalibrationError, Camera, Rig, intrinsics_from_fov


def simple_camera(dist=(0, 0, 0, 0, 0)):
    K = np.array([[100.0, 0, 50], [0, 100.0, 40], [0, 0, 1]])
    return Camera("c", K, np.array(dist, float), np.eye(3), np.zeros(3), 101, 81)


def test_projection_matches_hand_computed_values():
    p = np.array([0.1, -0.2, 2.0])  # x = 0.05, y = -0.1 on the z = 1 plane
    np.testing.assert_allclose(simple_camera().project(p), [55.0, 30.0], atol=1e-12)
    # k1 = 0.1: r2 = 0.0125, radial = 1.00125
    np.testing.assert_allclose(simple_camera((0.1, 0, 0, 0, 0)).project(p), [55.00625, 29.98750], atol=1e-12)
    # p1 = 0.01: x_d += 2 p1 x y = -1e-4, y_d += p1 (r2 + 2 y^2) = 3.25e-4
    np.testing.assert_allclose(simple_camera((0, 0, 0.01, 0, 0)).project(p), [54.99, 30.0325], atol=1e-12)
    # vectorised over any leading shape
    pts = np.broadcast_to(p, (4, 3, 3))
    assert simple_camera().project(pts).shape == (4, 3, 2)


def test_points_behind_the_camera_are_nan():
    uv = simple_camera().project(np.array([[0, 0, -1.0], [0, 0, 0.0], [0, 0, 1.0]]))
    assert np.isnan(uv[:2]).all() and np.isfinite(uv[2]).all()


def test_look_at_and_centre():
    K = intrinsics_from_fov(60, 640, 480)
    cam = Camera.look_at("a", [0, 1, 5], [0, 1, 0], K, 640, 480)
    np.testing.assert_allclose(cam.center_m, [0, 1, 5], atol=1e-12)
    np.testing.assert_allclose(cam.project(np.array([0, 1, 0.0])), [319.5, 239.5], atol=1e-9)
    right, up = cam.project(np.array([[0.5, 1, 0], [0, 1.5, 0]]))  # looking down -z with y up, world +x is image right
    assert right[0] > 319.5 and up[1] < 239.5
    np.testing.assert_allclose(cam.R @ cam.R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(cam.R) > 0


def distorted_camera():
    K = intrinsics_from_fov(70, 640, 480)
    return Camera.look_at("d", [0.3, 1.4, 3.0], [0, 1, 0], K, 640, 480, dist=(-0.28, 0.09, 0.001, -0.0015, -0.01))


def test_project_undistort_round_trip_inside_the_image():
    cam = distorted_camera()
    pinhole = cam.replaced(dist=np.zeros(5))
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2, -0.5, -1], [2, 2.5, 1], size=(20000, 3))
    uv = cam.project(pts)
    inside = cam.in_image(uv)
    assert inside.sum() > 5000
    ideal = cam.undistort_points(uv[inside], output="pixels")
    assert np.abs(ideal - pinhole.project(pts[inside])).max() < 1e-6
    xy = cam.undistort_points(uv[inside])  # normalised coords
    pc = cam.world_to_camera(pts[inside])
    assert np.abs(xy - pc[:, :2] / pc[:, 2:]).max() < 1e-9


def test_pixel_rays_pass_through_the_points():
    cam = distorted_camera()
    pts = np.random.default_rng(1).uniform([-1, 0, -0.5], [1, 2, 0.5], size=(500, 3))
    origins, dirs = cam.pixel_rays(cam.project(pts))
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, atol=1e-12)
    dist = np.linalg.norm(np.cross(pts - origins, dirs), axis=-1)
    assert dist.max() < 1e-8
    assert (np.einsum("ij,ij->i", pts - origins, dirs) > 0).all()


def make_rig():
    K = intrinsics_from_fov(55, 1280, 1024)
    a = Camera.look_at(
        "a",
        [3.1, 1.7, 0.2],
        [0, 1, 0],
        K,
        1280,
        1024,
        dist=(-0.1, 0.01, 1e-4, -2e-4, 0.001),
        fps=100.0,
        exposure_s=0.002,
        readout_s=0.0,
    )
    b = Camera.look_at(
        "b",
        [-0.7, 2.6, -2.9],
        [0.1, 0.9, 0.05],
        K * [[1.01], [0.99], [1]],
        1280,
        1024,
        fps=100.0,
        exposure_s=0.002,
        readout_s=0.01,
    )
    return Rig((a, b), {"rig": "test", "note": "x"})


def test_json_round_trip_is_exact(tmp_path):
    rig = make_rig()
    path = save_calibration_json(rig, tmp_path / "calib.json")
    back = load_calibration_json(path)
    assert back == rig
    for c0, c1 in zip(rig, back):
        for k in ("K", "dist", "R", "t"):
            assert np.array_equal(getattr(c0, k), getattr(c1, k))
    assert [p.name for p in tmp_path.iterdir()] == ["calib.json"]  # atomic: no temp file left
    assert load_calibration(path) == rig


def test_anipose_toml_round_trip_is_exact_and_in_aniposelib_layout(tmp_path):
    rig = make_rig()
    path = save_anipose_toml(rig, tmp_path / "calib.toml")
    assert load_anipose_toml(path) == rig
    assert path.read_text() == rig_to_anipose_toml(load_anipose_toml(path))  # file -> rig -> file identical
    doc = tomllib.loads(path.read_text())
    assert list(doc) == ["cam_0", "cam_1", "metadata"]
    cam0 = doc["cam_0"]
    for key in ("name", "size", "matrix", "distortions", "rotation", "translation"):
        assert key in cam0
    assert cam0["size"] == [1280, 1024] and len(cam0["rotation"]) == 3 and len(cam0["distortions"]) == 5


PLAIN_ANIPOSE = """
[cam_0]
name = "A"
size = [ 640, 480,]
matrix = [ [ 500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ -0.1, 0.01, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 0.0, 0.0,]
translation = [ 100.0, -50.0, 2000.0,]

[cam_1]
name = "B"
size = [ 640, 480,]
matrix = [ [ 500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]
distortions = [ 0.0, 0.0, 0.0, 0.0,]
rotation = [ 0.0, 1.5707963267948966, 0.0,]
translation = [ 0.0, 0.0, 2000.0,]

[metadata]
adjusted = false
"""


def test_reads_a_plain_aniposelib_file_in_mm(tmp_path):
    path = tmp_path / "calibration.toml"
    path.write_text(PLAIN_ANIPOSE)
    rig = load_anipose_toml(path, length_unit_m=0.001, fps=30.0)  # aniposelib stores no frame rate
    assert rig.names == ("A", "B")
    np.testing.assert_allclose(rig["A"].t, [0.1, -0.05, 2.0])
    np.testing.assert_allclose(rig["B"].R, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-12)
    assert rig["B"].dist.shape == (5,) and rig.metadata == {"adjusted": False}


def test_cameras_are_read_in_numeric_order(tmp_path):
    rig = Rig(tuple(simple_camera().replaced(name=f"n{i}") for i in range(12)))
    assert rig_from_anipose_toml(rig_to_anipose_toml(rig)).names == rig.names  # cam_10 after cam_9


def _json_camera_file(tmp_path, mutate):
    doc = json.loads(rig_to_json(make_rig()))
    mutate(doc["cameras"][1])
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(doc))
    return path


@pytest.mark.parametrize(
    "field, mutate, words",
    [
        ("K", lambda c: c.pop("K"), "missing"),
        ("t", lambda c: c.__setitem__("t", [0.0, float("nan"), 1.0]), "non-finite"),
        ("R", lambda c: c.__setitem__("R", [[1, 0, 0], [0, 1, 0.1], [0, 0, 1]]), "orthonormal"),
        ("K", lambda c: c["K"][0].__setitem__(0, -800.0), "focal length"),
        ("width_px", lambda c: c.__setitem__("width_px", 0), "image size"),
        ("height_px", lambda c: c.__setitem__("height_px", 0), "image size"),
        ("fps", lambda c: c.__setitem__("fps", 1e7), "1 to 10,000 fps"),
        ("focal", lambda c: c.__setitem__("focal", 800.0), "unknown key"),  # was silently ignored
        ("exposure", lambda c: c.__setitem__("exposure", 0.01), "did you mean 'exposure_s'"),
    ],
)
def test_bad_json_calibration_names_file_and_field(tmp_path, field, mutate, words):
    path = _json_camera_file(tmp_path, mutate)
    with pytest.raises(CalibrationError) as exc:
        load_calibration_json(path)
    msg = str(exc.value)
    assert "bad.json" in msg and f"cameras[1].{field}" in msg and words in msg
    assert exc.value.field == f"cameras[1].{field}"


MATRIX = "matrix = [ [ 500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]\n"  # as toml writes it


@pytest.mark.parametrize(
    "old, new, field, words",
    [
        (
            "matrix = [ [ 500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ -0.1",
            "distortions = [ -0.1",
            "cam_0.matrix",
            "missing",
        ),
        (
            "size = [ 640, 480,]\n" + MATRIX + "distortions = [ 0.0,",
            "size = [ 0, 480,]\n" + MATRIX + "distortions = [ 0.0,",
            "cam_1.width_px",
            "image size",
        ),
        (
            "translation = [ 100.0, -50.0, 2000.0,]",
            "translation = [ 100.0, nan, 2000.0,]",
            "cam_0.translation",
            "non-finite",
        ),
        (
            "[ [ 500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ -0.1",
            "[ [ -500.0, 0.0, 319.5,], [ 0.0, 500.0, 239.5,], [ 0.0, 0.0, 1.0,],]\ndistortions = [ -0.1",
            "cam_0.K",
            "focal length",
        ),
    ],
)
def test_bad_anipose_calibration_names_file_and_field(tmp_path, old, new, field, words):
    assert old in PLAIN_ANIPOSE
    path = tmp_path / "bad.toml"
    path.write_text(PLAIN_ANIPOSE.replace(old, new, 1))
    with pytest.raises(CalibrationError) as exc:
        load_anipose_toml(path, fps=30.0)
    assert "bad.toml" in str(exc.value) and field in str(exc.value) and words in str(exc.value)


def test_non_orthonormal_rotation_matrix_in_toml_is_rejected(tmp_path):
    doc = tomllib.loads(rig_to_anipose_toml(make_rig()))
    doc["cam_0"]["rotation_matrix"][0][0] = 2.0
    path = tmp_path / "r.toml"
    path.write_text(tomli_w.dumps(doc))
    with pytest.raises(CalibrationError, match=r"r\.toml: cam_0\.rotation_matrix: R is not orthonormal"):
        load_anipose_toml(path)


def test_camera_constructor_validates():
    with pytest.raises(CalibrationError, match="focal length"):
        simple_camera().replaced(K=np.diag([-1.0, 1.0, 1.0]))
    with pytest.raises(CalibrationError, match="image size"):
        simple_camera().replaced(width_px=0)


def ring_rig(count: int) -> Rig:
    """`count` cameras on a circle around the origin, named so that text order is not camera order."""
    K = intrinsics_from_fov(60, 320, 240)
    cams = []
    for i in range(count):
        angle = 2 * np.pi * i / count
        eye = [3 * np.sin(angle), 1.5, 3 * np.cos(angle)]
        cams.append(Camera.look_at(f"c{i}", eye, [0, 1, 0], K, 320, 240, fps=30.0, exposure_s=0.01))
    return Rig(tuple(cams))


def test_anipose_keys_are_padded_from_ten_cameras_and_the_order_survives(tmp_path):
    from bench.calibration import anipose_keys

    assert anipose_keys(3) == ["cam_0", "cam_1", "cam_2"]
    assert anipose_keys(12)[:3] == ["cam_00", "cam_01", "cam_02"] and anipose_keys(12)[-1] == "cam_11"
    rig = ring_rig(12)
    path = save_anipose_toml(rig, tmp_path / "ring12.toml")
    doc = tomllib.loads(path.read_text())
    assert [k for k in doc if k != "metadata"] == anipose_keys(12)
    assert sorted(k for k in doc if k != "metadata") == anipose_keys(12)  # text order is camera order
    assert load_anipose_toml(path) == rig
    # a file written before the keys were padded (cam_0 .. cam_11) is read in numeric order still
    old = {f"cam_{i}": doc[key] for i, key in enumerate(anipose_keys(12))} | {"metadata": {}}
    (tmp_path / "old.toml").write_text(tomli_w.dumps(old))
    assert load_anipose_toml(tmp_path / "old.toml").names == rig.names
