"""The shipped baselines on small synthetic and real (DeepMimic kick) tasks."""

from dataclasses import dataclass

import numpy as np
import pytest

from bench.camera import Camera, Rig, intrinsics_from_fov
from bench.motion import to_canonical
from bench.motion.deepmimic import clip_paths, read_deepmimic
from bench.plugins import Prediction, Reconstructor, Task, get_method


@dataclass(frozen=True)
class Obs:
    """Observations as `bench.observe.Observations` holds them (methods only read these fields)."""

    uv_px: np.ndarray
    d_px: np.ndarray
    confidence: np.ndarray


@pytest.fixture(scope="module")
def kick():
    return to_canonical(read_deepmimic(clip_paths()["kick"]))


def make_rig(gt, views=("side", "front", "diag"), dist=(0.0, 0.0, 0.0, 0.0, 0.0)) -> Rig:
    """Cameras 4 m from the mean pelvis: side (along the hips), front (facing the performer), diagonal."""
    P = gt.positions_m
    centre = np.array([P[:, 0, 0].mean(), 1.0, P[:, 0, 2].mean()])
    lat = P[0, 4] - P[0, 8]
    lat[1] = 0
    lat /= np.linalg.norm(lat)
    face = np.cross(lat, [0.0, 1.0, 0.0])
    axes = {"side": lat, "front": face, "diag": (lat - face + np.array([0, 0.5, 0])) / 1.5}
    K = intrinsics_from_fov(50.0, 640, 480)
    return Rig(
        tuple(
            Camera.look_at(v, centre + 4.0 * axes[v], centre, K, 640, 480, dist=dist if i == 0 else (0.0,) * 5)
            for i, v in enumerate(views)
        )
    )


def observe(rig, X, d_px=0.0, noise_px=0.0, quantise=False, seed=0) -> Obs:
    uv = np.stack([cam.project(X) for cam in rig], axis=1)  # [F, C, J, 2]
    if noise_px:
        uv = uv + np.random.default_rng(seed).normal(0.0, noise_px, uv.shape)
    if quantise:
        uv = np.round(uv)
    return Obs(uv, np.full(uv.shape[:3], float(d_px)), np.ones(uv.shape[:3]))


def make_task(gt, rig, obs, frames=slice(None), initial=True) -> Task:
    P = gt.positions_m[frames]
    return Task(
        observations=obs,
        rig=rig,
        skeleton=gt.skeleton,
        bone_lengths_m=gt.bone_lengths_m()[0],
        fps=gt.fps,
        seed=0,
        initial_pose_m=P[0].copy() if initial else None,
        task_id="test",
    )


def mpjpe(X, Y):
    return float(np.linalg.norm(X - Y, axis=-1).mean())


# ------------------------------------------------------------------------------------- dlt


@pytest.mark.parametrize("solver", ["inverse", "svd"])
def test_dlt_exact_with_distortion(kick, solver):
    from reconstructors.dlt import DLT

    rig = make_rig(kick, dist=(-0.2, 0.05, 0.001, -0.001, 0.0))
    P = kick.positions_m
    pred = DLT(solver).reconstruct(make_task(kick, rig, observe(rig, P)))
    assert pred.positions_m.shape == P.shape
    assert np.abs(pred.positions_m - P).max() < 1e-6


def test_dlt_missing_views(kick):

    rig = make_rig(kick)
    P = kick.positions_m[:10]
    obs = observe(rig, P)
    obs.uv_px[:, 0, :6] = np.nan  # 2 views left for joints 0-5: still exact
    obs.uv_px[3, 1:, 7] = np.nan  # frame 3, joint 7: 1 view -> it holds its frame-2 position
    obs.uv_px[:, 1:, 9] = np.nan  # joint 9 never has 2 views -> every frame given up
    pred = get_method("dlt").reconstruct(make_task(kick, rig, obs, slice(0, 10)))
    assert np.all(np.isnan(pred.positions_m)) and pred.info["frames_given_up"] == 10
    obs = observe(rig, P)
    obs.uv_px[:, 0, :6] = np.nan
    obs.uv_px[3, 1:, 7] = np.nan
    pred = get_method("dlt").reconstruct(make_task(kick, rig, obs, slice(0, 10)))
    X = pred.positions_m
    np.testing.assert_allclose(X[3, 7], X[2, 7])
    assert np.abs(np.delete(X[3], 7, axis=0) - np.delete(P[3], 7, axis=0)).max() < 1e-6
    ok = np.arange(10) != 3
    assert np.abs(X[ok] - P[ok]).max() < 1e-6
    assert pred.info["joints_triangulated"][3] == kick.skeleton.num_joints - 1 and pred.info["joints_held"][3] == 1


# ------------------------------------------------------------------------------------- skeleton-fit


def test_skeleton_fit_bones_and_beats_dlt(kick):
    rig = make_rig(kick)
    P = kick.positions_m[:20]
    task = make_task(kick, rig, observe(rig, P, d_px=1.0, noise_px=1.0), slice(0, 20))
    fit = get_method("skeleton-fit").reconstruct(task).positions_m
    dlt = get_method("dlt").reconstruct(task).positions_m
    bones = kick.skeleton.bones
    lengths = np.linalg.norm(fit[:, bones[:, 1]] - fit[:, bones[:, 0]], axis=-1)
    assert np.abs(lengths - task.bone_lengths_m).max() < 1e-4
    assert mpjpe(fit, P) < 0.95 * mpjpe(dlt, P)


# ------------------------------------------------------------------------------------- seed-constraint


def _check_feasible(task, X, box_tol_px=1e-3, bone_tol_m=1e-4):
    """Every returned frame: each observed joint inside its box in every camera, every bone length."""
    ok = np.all(np.isfinite(X), axis=(1, 2))
    uv, d = task.observations.uv_px, task.observations.d_px
    for c, cam in enumerate(task.rig):
        proj = cam.project(X[ok])
        seen = np.all(np.isfinite(uv[ok, c]), axis=-1)
        excess = np.max(np.abs(proj - uv[ok, c]), axis=-1) - d[ok, c]
        assert np.all(np.nan_to_num(excess[seen], nan=np.inf) <= box_tol_px)
    bones = task.skeleton.bones
    lengths = np.linalg.norm(X[ok][:, bones[:, 1]] - X[ok][:, bones[:, 0]], axis=-1)
    assert np.abs(lengths - task.bone_lengths_m).max() <= bone_tol_m
    return ok


@pytest.mark.parametrize("name", ["seed-constraint-p0", "seed-constraint-p1", "seed-constraint-limits"])
def test_seed_constraint_feasible_monocular(kick, name):
    rig = make_rig(kick, views=("side",))
    P = kick.positions_m[:25]
    task = make_task(kick, rig, observe(rig, P, d_px=0.5, quantise=True), slice(0, 25))
    pred = get_method(name).reconstruct(task)
    ok = _check_feasible(task, pred.positions_m)
    assert ok.sum() >= 20  # gives up on few frames
    assert np.array_equal(pred.positions_m[0], P[0])
    assert np.all(pred.info["max_box_violation_px"][ok] <= 1e-3)
    assert np.all(pred.info["max_bone_violation_m"][ok] <= 1e-4)


def test_seed_constraint_missing_and_multiview(kick):
    rig = make_rig(kick, views=("side", "front"))
    P = kick.positions_m[:15]
    obs = observe(rig, P, d_px=0.5, quantise=True)
    obs.uv_px[5:9, :, 13] = np.nan  # left elbow unseen for 4 frames
    obs.uv_px[:, 1, 6] = np.nan  # the front camera never sees the left ankle
    task = make_task(kick, rig, obs, slice(0, 15))
    pred = get_method("seed-constraint-p0").reconstruct(task)
    ok = _check_feasible(task, pred.positions_m)
    assert ok.sum() >= 12
    # two views pin depth: close to the truth (the monocular case is not)
    assert mpjpe(pred.positions_m[ok], P[ok]) < 0.02


@pytest.fixture(scope="module")
def kick_monocular(kick):
    """The monocular kick (1-px boxes, oracle observer) from the side and from the front, as tasks,
    with the truth: {view: (task, gt float[F, J, 3])}."""
    from bench.observe.oracle import OracleConfig, observe_oracle
    from bench.plugins import task_from_observer

    c = kick.positions_m.reshape(-1, 3).mean(0)
    K = intrinsics_from_fov(50, 640, 480)
    out = {}
    for view, eye in (("side", c + [0, 0.2, 4.0]), ("front", c + [4.0, 0.2, 0])):
        rig = Rig((Camera.look_at("cam", eye, c, K, 640, 480, fps=30, exposure_s=1e-3),))
        res = observe_oracle(kick, rig, OracleConfig(box_px=1.0, occlusion="off"), seed=0)
        out[view] = (task_from_observer(res, kick, seed=0), res.gt_positions_m)
    return out


@pytest.mark.parametrize("view", ["side", "front"])
def test_seed_constraint_limits_fewer_wrong_forks(kick_monocular, view):
    """Hinge limits (discrete knee/elbow fork choice) beat both predictors on wrong forks and
    MPJPE on the monocular kick, from the side and from the front, and stay feasible."""
    from bench.metrics import MetricContext, evaluate

    task, gt = kick_monocular[view]
    ctx = MetricContext(fps=task.fps, bones=task.skeleton.bones, cameras=list(task.rig), observations=task.observations)
    score = {}
    for name in ("seed-constraint-p0", "seed-constraint-p1", "seed-constraint-limits"):
        X = get_method(name).reconstruct(task).positions_m
        if name == "seed-constraint-limits":
            ok = _check_feasible(task, X)
            assert ok.mean() >= 0.9
        s = {
            x.metric: x.value
            for x in evaluate(gt, X, ctx, metrics=["wrong_fork_rate", "mpjpe", "failure_rate"])
            if x.group == "all"
        }
        score[name] = s
    lim = score["seed-constraint-limits"]
    for base in ("seed-constraint-p0", "seed-constraint-p1"):
        assert lim["wrong_fork_rate"] < score[base]["wrong_fork_rate"] - 2.0, (view, score)
        assert lim["mpjpe"] < score[base]["mpjpe"], (view, score)
        assert lim["failure_rate"] <= score[base]["failure_rate"] + 5.0, (view, score)


def test_seed_constraint_fork_choice_respects_knee_limit(kick_monocular):
    """Monocular frames bend the knees backwards (the hinge limit the fork choice enforces) far more
    often than the unconstrained solutions (a frame keeps a violating limb only where no fork
    combination fits the limits and the boxes)."""
    from reconstructors.seed_constraint import SeedConstraint

    names = list(kick_monocular["side"][0].skeleton.joint_names)
    lh, rh = names.index("left_hip"), names.index("right_hip")

    def knee_side(X):  # float[n, 2]: w_hat . unit(lat x u) per knee, n valid frames
        X = X[np.all(np.isfinite(X), axis=(1, 2))]
        lat = X[:, lh] - X[:, rh]
        lat /= np.linalg.norm(lat, axis=-1, keepdims=True)
        vals = []
        for side in ("left", "right"):
            a, b, c = (names.index(f"{side}_{j}") for j in ("hip", "knee", "ankle"))
            u, w = X[:, b] - X[:, a], X[:, c] - X[:, b]
            n = np.cross(lat, u)
            n /= np.linalg.norm(n, axis=-1, keepdims=True)
            vals.append(np.einsum("ni,ni->n", w, n) / np.linalg.norm(w, axis=-1))
        return np.stack(vals, axis=1)

    for view in ("side", "front"):
        task, gt = kick_monocular[view]
        assert knee_side(gt).min() > 0  # the model holds on the truth
        bad_lim = np.mean(knee_side(get_method("seed-constraint-limits").reconstruct(task).positions_m) < -1e-2)
        for predictor in (0, 1):
            bad = np.mean(knee_side(SeedConstraint(predictor=predictor).reconstruct(task).positions_m) < -1e-2)
            assert bad_lim < bad, (view, predictor, bad_lim, bad)
        assert bad_lim <= 0.1, (view, bad_lim)


# ------------------------------------------------------------------------------------- lowpass


class _Signal(Reconstructor):
    """Returns a fixed trajectory (ignores the task): a test double for the wrapper."""

    name = "signal"

    def __init__(self, X):
        self.X = X

    def reconstruct(self, task):
        return Prediction(self.X.copy(), {"inner": True})


def test_lowpass_removes_high_keeps_low(kick):
    from reconstructors.lowpass import Lowpass

    fps, F = 60.0, 240
    t = np.arange(F) / fps
    low, high = np.sin(2 * np.pi * 1.0 * t), 0.3 * np.sin(2 * np.pi * 12.0 * t)
    X = np.zeros((F, 2, 3))
    X[..., 0] = (low + high)[:, None]
    X[100] = np.nan  # a given-up frame splits the runs
    task = Task(observations=None, rig=None, skeleton=kick.skeleton, bone_lengths_m=np.zeros(1), fps=fps, seed=0)
    method = Lowpass(_Signal(X), 4)
    assert method.label == "lowpass(signal,4Hz)"
    Y = method.reconstruct(task).positions_m
    assert np.all(np.isnan(Y[100])) and np.all(np.isfinite(np.delete(Y, 100, axis=0)))
    inner = np.r_[30:70, 140:200]  # away from run ends (filtfilt edge transients)
    resid = Y[inner, 0, 0] - low[inner]
    assert np.abs(resid).max() < 0.01  # the 12 Hz part (0.3) is gone, the 1 Hz part kept
    assert np.abs(Y[inner, 0, 0] - X[inner, 0, 0]).max() > 0.25  # it really filtered


def test_lowpass_spec_wraps_registry_method():
    method = get_method("lowpass(dlt, 6)")
    assert method.label == "lowpass(dlt,6Hz)"
    assert method.requirements.min_cameras == 2


# ------------------------------------------------------------------------------------- taylor


def _planar_task(kick, tilt_m=0.0):
    """A pose flattened onto the plane z_cam = 5 m of a camera looking along -z (world),
    optionally with the right-leg chain pushed tilt_m towards the camera."""
    cam = Camera.look_at("c", (0.0, 1.0, 5.0), (0.0, 1.0, 0.0), intrinsics_from_fov(40.0, 640, 480), 640, 480)
    X = kick.positions_m[:3].copy()
    X[..., 2] = 0.0
    X[:, 9:12, 2] += tilt_m  # knee, ankle, toe of the right leg
    bones = kick.skeleton.bones
    lengths = np.linalg.norm(X[0, bones[:, 1]] - X[0, bones[:, 0]], axis=-1)
    # keep lengths constant across frames: rebuild frames 1-2 from frame 0 shifted sideways
    X[1] = X[0] + [0.02, 0.0, 0.0]
    X[2] = X[0] + [0.04, 0.0, 0.0]
    rig = Rig((cam,))
    obs = observe(rig, X)
    task = Task(
        observations=obs,
        rig=rig,
        skeleton=kick.skeleton,
        bone_lengths_m=lengths,
        fps=30.0,
        seed=0,
        initial_pose_m=X[0].copy(),
    )
    return task, X


def test_taylor_fronto_parallel_exact(kick):
    task, X = _planar_task(kick)
    pred = get_method("taylor").reconstruct(task).positions_m
    assert np.abs(pred - X).max() < 1e-6


def test_taylor_depth_sign_from_initial_pose(kick):
    task, X = _planar_task(kick, tilt_m=0.15)  # the right shin leaves the plane: scaled orthography is approximate
    pred = get_method("taylor").reconstruct(task).positions_m
    cam = task.rig[0]
    dz_true = cam.world_to_camera(X)[:, 9, 2] - cam.world_to_camera(X)[:, 8, 2]
    dz_pred = cam.world_to_camera(pred)[:, 9, 2] - cam.world_to_camera(pred)[:, 8, 2]
    assert np.all(dz_true < 0)
    assert np.all(np.sign(dz_pred) == np.sign(dz_true))  # the knee is nearer the camera, as in frame 0
    # without the initial pose the fixed rule (child farther) takes the other fork
    no_init = Task(**{**task.__dict__, "initial_pose_m": None})
    pred = get_method("taylor").reconstruct(no_init).positions_m
    dz_rule = cam.world_to_camera(pred)[:, 9, 2] - cam.world_to_camera(pred)[:, 8, 2]
    assert np.all(dz_rule > 0)


# ---------------------------------------------------------------- the conformance problem, in canonical order


def _walk_task(num_cameras=2, source_order=False):
    """The conformance kit's walk problem (2 cameras 4 m away, 1-px oracle boxes, initial pose);
    ``source_order``: the observations' joints permuted (a task whose joint axis is not the skeleton's)."""
    from dataclasses import replace

    from bench.conformance import synthetic_problem
    from bench.plugins import task_from_observer

    result, motion = synthetic_problem(num_cameras, 0.0, 0)
    task = task_from_observer(result, motion, seed=0, with_initial_pose=True)
    if source_order:
        perm = np.roll(np.arange(task.num_joints), 3)
        obs = task.observations
        obs = replace(
            obs,
            uv_px=obs.uv_px[:, :, perm],
            d_px=obs.d_px[:, :, perm],
            confidence=obs.confidence[:, :, perm],
            occluded=obs.occluded[:, :, perm],
            joint_names=tuple(obs.joint_names[i] for i in perm),
        )
        task = replace(task, observations=obs)
    return task, result.gt_positions_m


@pytest.fixture(scope="module")
def walk2():
    return _walk_task(2)


@pytest.mark.parametrize(
    "method,max_failed,bound_mm",
    [
        ("seed-constraint-p0", 2, 40.0),
        ("seed-constraint-p1", 3, 40.0),
        ("seed-constraint-limits", 3, 40.0),
        ("skeleton-fit", 0, 30.0),
        ("dlt", 0, 30.0),
        ("taylor", 0, 400.0),
    ],
)
def test_walk_two_views(walk2, method, max_failed, bound_mm):
    """On 2 views with 1-px boxes the truth is feasible: the constraint solver must converge
    (the undamped Gauss-Newton step diverged: 37 of 38 frames failed), and every method must be
    near the truth."""
    task, gt = walk2
    pos = get_method(method).reconstruct(task).positions_m
    failed = int(np.isnan(pos).all(axis=(1, 2)).sum())
    assert failed <= max_failed
    assert 1000 * np.nanmean(np.linalg.norm(pos - gt, axis=-1)) < bound_mm


@pytest.mark.parametrize("method", ["seed-constraint-p0", "skeleton-fit", "taylor"])
def test_joint_order_mismatch_raises(method):
    """Observations in another joint order than the skeleton's pair bones with the wrong joints
    (303 mm / 3467 mm errors, infeasible frames): a skeleton-based method must refuse."""
    task, _ = _walk_task(2, source_order=True)
    with pytest.raises(ValueError, match="skeleton"):
        get_method(method).reconstruct(task)


# ---- mediapipe-world: a video method in its own environment (make method-envs) ----------------------


def test_mediapipe_world_maps_landmarks_as_the_observer_does():
    """The method's 33 -> 18 table is the mediapipe observer's (2D landmarks, the same joints)."""
    from bench.motion import CANONICAL_JOINTS
    from bench.observe.pose_detector import landmarks_to_canonical
    from reconstructors.mediapipe_world import to_canonical as mp_to_canonical

    rng = np.random.default_rng(3)
    lm = np.concatenate([rng.uniform(0, 160, (4, 33, 2)), rng.uniform(0.2, 1.0, (4, 33, 1))], axis=-1)
    uv, vis = landmarks_to_canonical(lm)
    uv2, vis2 = mp_to_canonical(lm[..., :2], lm[..., 2], CANONICAL_JOINTS)
    np.testing.assert_array_equal(uv2, uv)
    np.testing.assert_array_equal(vis2, vis)
    xyz, _ = mp_to_canonical(rng.normal(size=(4, 33, 3)), lm[..., 2], CANONICAL_JOINTS[::-1])  # any order, 3D
    assert xyz.shape == (4, 18, 3) and np.isfinite(xyz).all()


@pytest.mark.slow
def test_mediapipe_world_on_a_rendered_human(tmp_path):
    """Sealed, in the mediapipe environment, on 19 frames of the walk on the skinned human at 160x120
    (pyrender): every frame answered, MPJPE 126 mm measured (the bound leaves room for another CPU's
    floats and the tracker's), in metres (the unit check passes)."""
    from bench.environments import locate
    from bench.errors import InputError
    from bench.motion import CANONICAL_JOINTS
    from bench.observe import Observations
    from bench.plugins import make_task, values_problem
    from bench.sealed import Limits, SealedMethod
    from bench.task_frames import TaskFrames
    from human_frames import render_human_dataset
    from reconstructors.mediapipe_world import MEDIAPIPE_ENV

    try:
        locate(MEDIAPIPE_ENV)
    except InputError as exc:
        pytest.fail(f"the mediapipe environment is not built: {exc}")
    human = render_human_dataset(tmp_path / "human", 160, 120)
    skeleton = to_canonical(read_deepmimic(clip_paths()["walk"])).skeleton
    f, joints = human.joints_m.shape[0], tuple(CANONICAL_JOINTS)
    none = Observations(
        np.full((f, 1, 18, 2), np.nan),
        np.full((f, 1, 18), np.nan),
        np.zeros((f, 1, 18)),
        np.zeros((f, 1, 18), bool),
        human.times_s,
        (human.rig[0].name,),
        joints,
    )  # a video method reads the frames, not the observations
    bones = skeleton.bones
    lengths = np.median(np.linalg.norm(human.joints_m[:, bones[:, 1]] - human.joints_m[:, bones[:, 0]], axis=-1), 0)
    frames = TaskFrames.from_dataset(human.folder)
    task = make_task(none, human.rig, skeleton, lengths, human.rig[0].fps, 0, human.joints_m[0], frames=frames)
    method = SealedMethod("mediapipe-world", Limits(120.0, 4.0))
    try:
        result = method.run(task)
    finally:
        method.close()
    assert result.positions_m is not None, result.reason
    assert np.isfinite(result.positions_m).all()
    assert values_problem(result.positions_m, task) == ""
    mpjpe_mm = 1000 * np.linalg.norm(result.positions_m - human.joints_m, axis=-1).mean()
    assert mpjpe_mm < 200.0, mpjpe_mm


def test_mediapipe_world_in_the_runners_interpreter_says_where_it_runs():
    """The project's venv has no mediapipe (numpy 2): called in process, it names its environment."""
    from types import SimpleNamespace

    from reconstructors.mediapipe_world import detect

    with pytest.raises(RuntimeError, match="own environment 'mediapipe'.*make method-envs"):
        detect(SimpleNamespace(num_frames=1, width_px=4, height_px=4, read=lambda c, f: np.zeros((4, 4, 3))))
