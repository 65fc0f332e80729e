"""`mediapipe-world`: MediaPipe Pose's 3D world landmarks, placed in the world by PnP (a video method).

A monocular, end-to-end video method (``needs_frames``; one camera): MediaPipe Pose (BlazePose
full, the 0.10.21 wheel's ``model_complexity=1``, video-mode tracker) on the task's frames gives,
per frame, 33 landmarks in the image and the same 33 as *world landmarks*; these are mapped to the
canonical 18 joints and placed in the task's world by the calibration.

It runs in its own environment, ``mediapipe`` (`MEDIAPIPE_ENV`: mediapipe==0.10.21 ``--no-deps``
plus the Makefile's ``MP_DEPS`` pins and OpenEXR to read the task's frames; built at set-up by
``make method-envs``, `bench.environments`), in the sealed runner's light worker: this module
imports only numpy and `bench.plugins` at the top (both load in that environment), mediapipe and
OpenCV inside `reconstruct`.

Conventions:

- **MediaPipe's world landmarks**: metres, origin at the mid-point of the hips, axes as the
  image's (x to the image's right, y down the image, z away from the camera: the OpenCV camera
  frame's orientation and handedness, rotated with the person's torso as MediaPipe estimates it),
  scale MediaPipe's own idea of an average body. Image landmarks: normalised to the image, turned
  into pixels with centres at integer coordinates (``x_px = x_norm * W - 0.5``, as
  `bench.observe.mediapipe_worker`).
- **The 33 onto the canonical 18**: the table of `bench.observe.pose_detector` (mid-hips pelvis,
  spine at 0.40 of mid-hips to mid-shoulders, mid-shoulders neck, head from the ears on, the rest
  one landmark each), applied to the 2D and the 3D landmarks alike (`to_canonical`; a test checks
  it against `bench.observe.pose_detector.landmarks_to_canonical`). L/R are the performer's own.
- **Scale**: the world landmarks are scaled by one factor per clip, the median over bones of the
  task's bone length (``Task.bone_lengths_m``; else the initial pose's, else the skeleton's rest
  offsets', `bench.plugins.task_bone_lengths_m`) over MediaPipe's median length of that bone.
- **Placement**: per frame, ``cv2.solvePnP`` (EPnP, then iterative refinement from the previous
  frame's solution) of the scaled canonical world landmarks against the method's own canonical 2D
  landmarks, with the task's intrinsics and distortion (camera 0 of ``Task.rig``), over the joints
  whose visibility is at least ``min_visibility`` (at least 6, else the frame is given up: a NaN
  row). That gives each frame's points in the camera frame, ``x_cam = R_pnp x_mp + t_pnp``.
- **Depth from the initial pose**: with ``Task.initial_pose_m``, one factor ``k`` = the initial
  pelvis's depth in the camera over frame 0's PnP pelvis depth scales every frame's ``t_pnp``
  (the body slides along its viewing ray: its image stays put, only the depth changes).
- **World**: ``x_world = R^T (x_cam - t)`` with the task camera's ``R, t`` (``x_cam = R x_world + t``).
"""

from __future__ import annotations

import numpy as np

from bench.environments import Environment
from bench.plugins import Prediction, Reconstructor, Requirements, task_bone_lengths_m

#: The Makefile's ``mediapipe`` target's pins (MP_DEPS; a test checks they agree) plus OpenEXR, which
#: reads the task's frames (the project's own version, whose wheels run on numpy 1.26 as on 2).
MEDIAPIPE_ENV = Environment(
    "mediapipe",
    no_deps=("mediapipe==0.10.21",),
    requirements=(
        "numpy==1.26.4",
        "protobuf==4.25.9",
        "absl-py",
        "attrs",
        "flatbuffers",
        "opencv-python-headless==4.11.0.86",
        "matplotlib",
        "OpenEXR==3.3.5",
    ),
    check="import cv2, OpenEXR, numpy, mediapipe as mp; mp.solutions.pose.Pose(model_complexity=1).close()",
)

#: BlazePose landmark indices the canonical joints come from (`bench.observe.pose_detector`'s table).
_DIRECT = {
    "left_hip": 23,
    "left_knee": 25,
    "left_ankle": 27,
    "left_toe": 31,
    "right_hip": 24,
    "right_knee": 26,
    "right_ankle": 28,
    "right_toe": 32,
    "left_shoulder": 11,
    "left_elbow": 13,
    "left_wrist": 15,
    "right_shoulder": 12,
    "right_elbow": 14,
    "right_wrist": 16,
}
_NOSE, _L_EAR, _R_EAR, _L_SHOULDER, _R_SHOULDER, _L_HIP, _R_HIP = 0, 7, 8, 11, 12, 23, 24
SPINE_FRACTION = 0.40
HEAD_EXTENSION = 0.7


def to_canonical(points: np.ndarray, visibility: np.ndarray, joint_names) -> tuple[np.ndarray, np.ndarray]:
    """Landmarks float[..., 33, D] (any D: 2D pixels or 3D metres) with visibility float[..., 33] ->
    (float[..., J, D], float[..., J]) for the joints `joint_names` (the canonical 18, any order)."""
    p, v = np.asarray(points, dtype=np.float64), np.asarray(visibility, dtype=np.float64)

    def mid(a: int, b: int):
        return 0.5 * (p[..., a, :] + p[..., b, :]), np.minimum(v[..., a], v[..., b])

    hips, hips_v = mid(_L_HIP, _R_HIP)
    shoulders, shoulders_v = mid(_L_SHOULDER, _R_SHOULDER)
    ears, ears_v = mid(_L_EAR, _R_EAR)
    derived = {
        "pelvis": (hips, hips_v),
        "neck": (shoulders, shoulders_v),
        "spine": (hips + SPINE_FRACTION * (shoulders - hips), np.minimum(hips_v, shoulders_v)),
        "head": (
            ears + HEAD_EXTENSION * (ears - shoulders),
            np.minimum(np.minimum(ears_v, v[..., _NOSE]), shoulders_v),
        ),
    }
    out_p = np.full(p.shape[:-2] + (len(joint_names), p.shape[-1]), np.nan)
    out_v = np.full(p.shape[:-2] + (len(joint_names),), np.nan)
    for k, name in enumerate(joint_names):
        if name in _DIRECT:
            out_p[..., k, :], out_v[..., k] = p[..., _DIRECT[name], :], v[..., _DIRECT[name]]
        elif name in derived:
            out_p[..., k, :], out_v[..., k] = derived[name]
        else:
            raise ValueError(f"joint {name!r} is not one of the canonical joints MediaPipe's landmarks give")
    return out_p, out_v


def _srgb_u8(rgb: np.ndarray) -> np.ndarray:
    """uint8 sRGB of linear radiance, as the render previews and the mediapipe observer make it."""
    x = np.clip(np.nan_to_num(np.asarray(rgb, dtype=np.float64), nan=0.0), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(255 * srgb).astype(np.uint8)


def detect(frames, camera: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """MediaPipe Pose on one camera's frames in order: (image landmarks float[F, 33, 3] (x px, y px,
    visibility), world landmarks float[F, 33, 4] (x, y, z m, visibility)); NaN where nobody was found."""
    try:
        import mediapipe as mp
    except ImportError:
        raise RuntimeError(
            "mediapipe-world runs in its own environment 'mediapipe' (a sealed run: `mocapbench run`, "
            "`check-plugin`, `solve-tasks`; built by `make method-envs`), not in this interpreter"
        ) from None

    n, w, h = frames.num_frames, frames.width_px, frames.height_px
    image = np.full((n, 33, 3), np.nan)
    world = np.full((n, 33, 4), np.nan)
    pose = mp.solutions.pose.Pose(
        static_image_mode=False,
        model_complexity=1,
        smooth_landmarks=True,
        enable_segmentation=False,
        min_detection_confidence=0.5,
        min_tracking_confidence=0.5,
    )
    try:
        for f in range(n):
            result = pose.process(_srgb_u8(frames.read(camera, f)))
            if result.pose_landmarks is None or result.pose_world_landmarks is None:
                continue
            image[f] = [(m.x * w - 0.5, m.y * h - 0.5, m.visibility) for m in result.pose_landmarks.landmark]
            world[f] = [(m.x, m.y, m.z, m.visibility) for m in result.pose_world_landmarks.landmark]
    finally:
        pose.close()
    return image, world


def place(
    uv: np.ndarray,
    vis: np.ndarray,
    body: np.ndarray,
    camera,
    min_visibility: float = 0.5,
    initial_pose_m: np.ndarray | None = None,
    pelvis: int = 0,
) -> np.ndarray:
    """World positions float[F, J, 3] of body-frame points `body` float[F, J, 3] (m, scaled) whose
    image is `uv` float[F, J, 2] (px, visibility `vis` float[F, J]) in `camera` (K, dist, R, t):
    per-frame PnP, then the initial pose's depth factor (module docstring). NaN rows where fewer than
    6 joints are visible or PnP fails."""
    import cv2

    n = uv.shape[0]
    K, dist = np.asarray(camera.K, dtype=np.float64), np.asarray(camera.dist, dtype=np.float64)
    cam_points = np.full(body.shape, np.nan)
    translations = np.full((n, 3), np.nan)
    guess = None
    for f in range(n):
        ok = np.isfinite(vis[f]) & (vis[f] >= min_visibility)
        ok &= np.isfinite(uv[f]).all(axis=-1) & np.isfinite(body[f]).all(axis=-1)
        if ok.sum() < 6:
            continue
        obj, img = body[f][ok].reshape(-1, 1, 3), uv[f][ok].reshape(-1, 1, 2)
        if guess is None:
            good, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_EPNP)
            if not good:
                continue
        else:
            rvec, tvec = guess[0].copy(), guess[1].copy()
        good, rvec, tvec = cv2.solvePnP(obj, img, K, dist, rvec, tvec, useExtrinsicGuess=True)
        if not good or not np.isfinite(tvec).all() or tvec[2, 0] <= 0:
            guess = None
            continue
        guess = (rvec, tvec)
        rot, _ = cv2.Rodrigues(rvec)
        translations[f] = tvec[:, 0]
        cam_points[f] = body[f] @ rot.T
    answered = np.flatnonzero(np.isfinite(translations[:, 2]))
    if initial_pose_m is not None and answered.size and answered[0] == 0:
        init_cam = np.asarray(initial_pose_m, dtype=np.float64)[pelvis] @ camera.R.T + camera.t
        depth0 = cam_points[0, pelvis, 2] + translations[0, 2]
        if np.isfinite(init_cam[2]) and init_cam[2] > 0 and depth0 > 0:
            translations *= init_cam[2] / depth0
    cam_points += translations[:, None, :]
    return (cam_points - camera.t) @ camera.R  # x_world = R^T (x_cam - t)


class MediaPipeWorld(Reconstructor):
    """MediaPipe Pose's world landmarks placed by PnP (module docstring). ``min_visibility``: a
    joint under it is left out of the PnP."""

    name = "mediapipe-world"
    version = "1"
    requirements = Requirements(
        min_cameras=1,
        max_cameras=1,
        needs_frames=True,
        supports_missing=True,
        environment=MEDIAPIPE_ENV,
        bodies=("human", "human+markers"),  # MediaPipe sees a person, not the marker detector's grey capsules
    )

    def __init__(self, min_visibility: float = 0.5):
        self.min_visibility = float(min_visibility)

    def reconstruct(self, task) -> Prediction:
        if task.frames is None:
            raise ValueError("mediapipe-world needs the task's frames (a rendered cell)")
        names = tuple(task.skeleton.joint_names)
        image, world = detect(task.frames, 0)
        uv, vis = to_canonical(image[..., :2], image[..., 2], names)
        body, _ = to_canonical(world[..., :3], world[..., 3], names)
        bones = np.asarray(task.skeleton.bones)
        mp_lengths = np.nanmedian(np.linalg.norm(body[:, bones[:, 1]] - body[:, bones[:, 0]], axis=-1), axis=0)
        reference = task_bone_lengths_m(task)
        ratio = reference / mp_lengths if reference is not None else np.full(len(bones), np.nan)
        ratio = ratio[np.isfinite(ratio) & (ratio > 0)]
        scale = float(np.median(ratio)) if ratio.size else 1.0
        pelvis = names.index("pelvis")
        positions = place(uv, vis, scale * body, task.rig[0], self.min_visibility, task.initial_pose_m, pelvis)
        positions[~np.isfinite(positions).all(axis=(1, 2))] = np.nan
        answered = int(np.isfinite(positions[:, 0, 0]).sum())
        return Prediction(positions, info={"scale": scale, "answered_frames": answered})
