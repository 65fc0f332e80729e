"""Interop: our files read by independent implementations give the same numbers.

- aniposelib loads our anipose TOML (`bench.calibration.save_calibration`): its projection equals
  `Camera.project` (1e-9 px) and its triangulation of our observations equals the `dlt`
  reconstructor (1e-6 mm), with lens distortion and in metres or millimetres;
- bvhio reads our BVH export (`bench.motion.bvh.write_bvh`): world joint and End Site
  positions equal the motion's (1e-3 mm; bvhio computes in float32, ~0.5 µm here);
- OpenImageIO reads our EXR (`bench.render.exr.write_exr`): channels and header bit-exact.

These packages are dev dependencies (pyproject ``dev``). A missing one fails the test
loudly with the install command: never a silent skip.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest

from bench.calibration import save_calibration
from bench.camera import Camera, Rig, intrinsics_from_fov
from bench.motion import to_canonical
from bench.motion.bvh import read_bvh, write_bvh
from bench.motion.deepmimic import clip_paths, read_deepmimic
from test_reconstructors import make_rig, make_task, observe

DIST = (-0.12, 0.03, 0.001, -0.0005, 0.002)  # k1 k2 p1 p2 k3 on the first camera


def need(module: str, package: str):
    """Import ``module`` or fail (not skip) naming the dev dependency to install."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        pytest.fail(f"interop check needs {package!r} (a dev dependency: pip install {package}): {exc}")


@pytest.fixture(scope="module")
def kick():
    return to_canonical(read_deepmimic(clip_paths()["kick"]))


# ---- aniposelib ------------------------------------------------------------------------------


#: aniposelib runs in its own process: it imports JAX, which is multithreaded, and a pytest process
#: that later forks (process pools, sealed workers) could deadlock with it loaded.
ANIPOSE_SCRIPT = """
import sys
import numpy as np
from aniposelib.cameras import CameraGroup

group = CameraGroup.load(sys.argv[1])
data = np.load(sys.argv[2])
out = {"names": np.array([c.get_name() for c in group.cameras])}
if "X" in data:
    out["projected"] = group.project(data["X"])
if "pts" in data:
    out["triangulated"] = group.triangulate(data["pts"], undistort=True, progress=False)
np.savez(sys.argv[3], **out)
"""


def _aniposelib(rig, path, arrays: dict, **kwargs) -> dict:
    """aniposelib's answers (in a subprocess) for our calibration of `rig` saved to `path`."""
    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("aniposelib") is None:
        pytest.fail("interop check needs 'aniposelib' (a dev dependency: pip install aniposelib)")
    save_calibration(rig, path, **kwargs)
    inputs, outputs = path.with_suffix(".in.npz"), path.with_suffix(".out.npz")
    np.savez(inputs, **arrays)
    done = subprocess.run(
        [sys.executable, "-c", ANIPOSE_SCRIPT, str(path), str(inputs), str(outputs)], capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr[-3000:]
    with np.load(outputs) as z:
        result = {k: z[k] for k in z.files}
    assert list(result["names"]) == list(rig.names)
    return result


@pytest.mark.slow  # importing aniposelib (OpenCV, numba, jax) takes 5-10 s
@pytest.mark.parametrize("unit_m", [1.0, 0.001])
def test_aniposelib_projects_like_camera_project(kick, tmp_path, unit_m):
    rig = make_rig(kick, dist=DIST)
    X = kick.positions_m.reshape(-1, 3)
    theirs = _aniposelib(rig, tmp_path / "rig.toml", {"X": X / unit_m}, length_unit_m=unit_m)["projected"]
    # [C, N, 2], px; their lengths in the file's unit
    ours = np.stack([cam.project(X) for cam in rig])
    assert theirs.shape == ours.shape and np.all(np.isfinite(ours))
    assert np.abs(theirs - ours).max() < 1e-9


@pytest.mark.slow  # aniposelib's first triangulation compiles its numba kernels (~4 s)
@pytest.mark.parametrize(("unit_m", "noise_px"), [(1.0, 0.5), (0.001, 0.0)])
def test_aniposelib_triangulates_like_dlt(kick, tmp_path, unit_m, noise_px):
    """Noisy pixels in metres: the same least-squares problem, the same answer. In millimetres
    only exact pixels: the DLT minimises an algebraic error that is not unit-invariant (the
    rows of [R | t] weigh differently when t is 1000x larger), so with noise a mm and an m
    calibration give different, equally valid points (~15 µm apart at 0.5 px here)."""
    from reconstructors.dlt import DLT

    rig = make_rig(kick, dist=DIST)
    obs = observe(rig, kick.positions_m, noise_px=noise_px, seed=1)
    ours = DLT().reconstruct(make_task(kick, rig, obs)).positions_m  # [F, J, 3] m
    F, C, J, _ = obs.uv_px.shape
    pts = obs.uv_px.transpose(1, 0, 2, 3).reshape(C, F * J, 2)
    answer = _aniposelib(rig, tmp_path / "rig.toml", {"pts": pts}, length_unit_m=unit_m)
    theirs = answer["triangulated"].reshape(F, J, 3) * unit_m
    assert np.all(np.isfinite(ours))
    if noise_px:
        assert np.abs(ours - kick.positions_m).max() > 1e-3  # the noise moved the points: not a trivial match
    assert np.abs(theirs - ours).max() * 1e3 < 1e-6  # mm


# ---- bvhio -----------------------------------------------------------------------------------


def bvhio_positions(path) -> tuple[list[str], np.ndarray]:
    """(names, float[F, N, 3] m): world positions of every joint and End Site as bvhio reads
    the file. Joints: ``PositionWorld`` of its hierarchy after ``loadPose(frame)``. End Sites
    (bvhio keeps one per joint, ``BvhJoint.EndSite``, in the BVH joint's own axes): through the
    joint's world transform, undoing the rest rotation bvhio gives the joint (``getRotation``).
    End Sites are named ``<joint>_End`` as `read_bvh` names them."""
    bvhio = need("bvhio", "bvhio")
    glm = need("pyglm.glm", "bvhio")
    raw = {j.Name: j for j, _, _ in bvhio.readAsBvh(str(path)).Root.layout()}
    root = bvhio.readAsHierarchy(str(path))
    joints = [j for j, _, _ in root.layout()]
    tips = [j for j in joints if not raw[j.Name].Children]
    tip_local = [glm.inverse(raw[j.Name].getRotation()) * raw[j.Name].EndSite for j in tips]
    frames = len(raw[root.Name].Keyframes)
    out = np.empty((frames, len(joints) + len(tips), 3))
    for f in range(frames):
        root.loadPose(f)
        pts = [j.PositionWorld for j in joints] + [j.pointToWorld(p) for j, p in zip(tips, tip_local)]
        out[f] = [tuple(p) for p in pts]
    return [j.Name for j in joints] + [f"{j.Name}_End" for j in tips], out


def exported_names(motion) -> list[str]:
    """The motion's joint names as the export reads back: a leaf is an End Site, ``<parent>_End``."""
    sk = motion.skeleton
    leaves = set(range(sk.num_joints)) - set(sk.parents.tolist())
    return [
        f"{sk.joint_names[sk.parents[j]]}_End" if j in leaves and not n.endswith("_End") else n
        for j, n in enumerate(sk.joint_names)
    ]


def _check_bvhio(motion, tmp_path):
    path = write_bvh(motion, tmp_path / f"{motion.name}.bvh")
    names, theirs = bvhio_positions(path)
    assert theirs.shape[0] == motion.num_frames
    idx = [names.index(n) for n in exported_names(motion)]  # every joint, tips included
    assert len(names) == motion.skeleton.num_joints
    err_mm = np.abs(theirs[:, idx] - motion.positions_m).max() * 1e3
    assert err_mm < 1e-3, err_mm
    back = read_bvh(path)  # and our reader of the same file
    err_mm = np.abs(theirs[:, [names.index(n) for n in back.skeleton.joint_names]] - back.positions_m).max() * 1e3
    assert err_mm < 1e-3, err_mm


def test_bvhio_reads_our_deepmimic_export(tmp_path):
    # DeepMimic: head top, wrists and toes are leaves, exported as End Sites
    for clip in ("spinkick", "walk"):
        _check_bvhio(read_deepmimic(clip_paths()[clip]), tmp_path)


@pytest.mark.slow  # ~1100 frames x 38 joints through bvhio's per-joint Python objects
def test_bvhio_reads_our_cmu_export(tmp_path, cmu_dir):
    _check_bvhio(read_bvh(cmu_dir / "131_03.bvh"), tmp_path)


# ---- OpenImageIO -----------------------------------------------------------------------------


def test_openimageio_reads_our_exr_bit_exactly(tmp_path):
    from bench.render.exr import write_exr

    oiio = need("OpenImageIO", "OpenImageIO")
    rng = np.random.default_rng(0)
    H, W = 7, 5
    rgb = rng.uniform(-3.0, 3.0, (H, W, 3)).astype(np.float32)
    rgb[0, 0] = [0.0, -0.0, 65504.0]
    depth = rng.uniform(0.1, 30.0, (H, W)).astype(np.float32)
    depth[1, 1] = np.inf
    ids = rng.integers(0, 2**32, (H, W), dtype=np.uint64)
    ids[0, :2] = [0, 2**32 - 1]
    K = np.array([[686.2422145630587, 0.0, 319.5 + 1e-9], [0.0, 686.2422145630587, 239.5], [0.0, 0.0, 1.0]])
    time_s = 17 / 30 + 1 / 120  # mid-exposure: not a float32 value
    path = write_exr(tmp_path / "f.exr", rgb, depth, ids, K=K, frame=17, time_s=time_s, camera="side")

    inp = oiio.ImageInput.open(str(path))
    assert inp, oiio.geterror()
    try:
        spec = inp.spec()
        names = list(spec.channelnames)
        assert sorted(names) == ["B", "G", "R", "Z", "id"] and (spec.width, spec.height) == (W, H)
        formats = dict(zip(names, (str(f) for f in spec.channelformats)))
        assert formats == {"R": "half", "G": "half", "B": "half", "Z": "float", "id": "uint"}

        def channel(name, fmt):
            i = names.index(name)
            return np.asarray(inp.read_image(0, 0, i, i + 1, fmt)).reshape(H, W)

        half = rgb.astype(np.float16)
        for c, name in enumerate("RGB"):
            assert np.array_equal(channel(name, "half").view(np.uint16), half[..., c].view(np.uint16))
        assert np.array_equal(channel("Z", "float").view(np.uint32), depth.view(np.uint32))
        got_ids = channel("id", oiio.UINT32)
        assert got_ids.dtype == np.uint32 and np.array_equal(got_ids, ids.astype(np.uint32))

        attrs = {a.name: (str(a.type), a.value) for a in spec.extra_attribs}
        assert attrs["K"][0] == "matrix33d" and np.array_equal(np.array(attrs["K"][1]), K.ravel())
        assert attrs["frame"] == ("int", 17)
        assert attrs["time_s"][0] == "double" and attrs["time_s"][1] == time_s  # float64, bit for bit
        assert attrs["camera"] == ("string", "side")
        assert attrs["compression"] == ("string", "zip")
    finally:
        inp.close()


@pytest.mark.slow  # importing aniposelib (OpenCV, numba, jax) takes 5-10 s
def test_aniposelib_keeps_the_order_of_twelve_cameras(tmp_path):
    """aniposelib orders cameras by their table's name as text: the keys are padded (cam_00 ..)."""
    K = intrinsics_from_fov(60, 320, 240)
    cams = [
        Camera.look_at(f"c{i}", [3 * np.sin(i / 2), 1.5, 3 * np.cos(i / 2)], [0, 1, 0], K, 320, 240) for i in range(12)
    ]
    rig = Rig(tuple(cams))
    X = np.array([[0.0, 1.0, 0.0], [0.2, 1.3, -0.1]])
    projected = _aniposelib(rig, tmp_path / "ring12.toml", {"X": X})["projected"]  # checks the names' order
    np.testing.assert_allclose(projected, rig.project(X), atol=1e-6)
