"""Re-sampling clips in time: rotation slerp where rotations exist.

Positions are never averaged across frames when local rotations are known:
each joint's local rotation is slerped (shortest arc) and translations are
interpolated linearly, then positions follow by forward kinematics, so bone
lengths stay exact at every sample.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from .core import ClipError, LocalPose, Motion


def _brackets(times_s: np.ndarray, new_times_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Left keyframe index and blend fraction in [0, 1] per query (clamped at the ends)."""
    if times_s.shape[0] == 1:
        return np.zeros(new_times_s.shape, dtype=np.int64), np.zeros(new_times_s.shape)
    idx = np.clip(np.searchsorted(times_s, new_times_s, side="right") - 1, 0, times_s.shape[0] - 2)
    frac = (new_times_s - times_s[idx]) / (times_s[idx + 1] - times_s[idx])
    return idx, np.clip(frac, 0.0, 1.0)


def slerp_quaternions(times_s: np.ndarray, quats: np.ndarray, new_times_s: np.ndarray) -> np.ndarray:
    """Slerp every joint's rotation track at new times.

    times_s: float[N] increasing key times (s); quats: float[N, J, 4] (x, y, z, w);
    new_times_s: float[M]. Returns float[M, J, 4]. Queries outside the key range
    hold the first or last key. Vectorised over queries and joints.
    """
    idx, frac = _brackets(times_s, new_times_s)
    m, j = len(new_times_s), quats.shape[1]
    if times_s.shape[0] == 1:
        return np.repeat(quats[:1], m, axis=0)
    from scipy.spatial.transform import Rotation  # here: a sealed method's worker imports this module

    r0 = Rotation.from_quat(quats[idx].reshape(-1, 4))
    r1 = Rotation.from_quat(quats[idx + 1].reshape(-1, 4))
    # The relative rotation's rotation vector has angle <= pi: the shortest arc.
    step = Rotation.from_rotvec((r0.inv() * r1).as_rotvec() * np.repeat(frac, j)[:, None])
    return (r0 * step).as_quat().reshape(m, j, 4)


def lerp(times_s: np.ndarray, values: np.ndarray, new_times_s: np.ndarray) -> np.ndarray:
    """Linear interpolation of float[N, ...] along axis 0 at new times (ends held)."""
    idx, frac = _brackets(times_s, new_times_s)
    if times_s.shape[0] == 1:
        return np.repeat(values[:1], len(new_times_s), axis=0)
    f = frac.reshape((-1,) + (1,) * (values.ndim - 1))
    return values[idx] * (1.0 - f) + values[idx + 1] * f


def sample_local(local: LocalPose, times_s: np.ndarray, new_times_s: np.ndarray) -> LocalPose:
    """Local transforms at new times: slerp rotations, lerp translations."""
    return LocalPose(
        rotations=slerp_quaternions(times_s, local.rotations, new_times_s),
        translations_m=lerp(times_s, local.translations_m, new_times_s),
    )


def positions_at(motion: Motion, times_s: np.ndarray) -> np.ndarray:
    """float[M, J, 3] world joint positions at arbitrary times (s), metres.

    Used for sub-frame (motion-blur, rolling-shutter) and mid-exposure samples.
    Falls back to linear position interpolation, with a warning, for motions
    without local rotations.
    """
    times_s = np.asarray(times_s, dtype=np.float64)
    if motion.local is None:
        warnings.warn(
            f"{motion.name}: no local rotations; interpolating positions linearly (bone lengths not preserved)",
            stacklevel=2,
        )
        return lerp(motion.times_s, motion.positions_m, times_s)
    return motion.positions_from_local(sample_local(motion.local, motion.times_s, times_s))


def frame_times_s(motion: Motion, fps: float, exposure_s: float) -> np.ndarray:
    """float[F] mid-exposure times of the video frames whose exposure lies inside the clip, s.

    Frame i is exposed over ``[i/fps, i/fps + exposure_s]`` (DESIGN.md); its ground truth is
    the pose at that time (`positions_at`).
    """
    n = int(np.floor((motion.duration_s - exposure_s) * fps + 1e-9)) + 1
    if n < 1:  # a user error: the clip (or its window) is too short for the rig, named by its file
        window = motion.source.get("window_s")
        span = f"window [{window[0]:g}, {window[1]:g}] s" if window else "clip"
        raise ClipError(
            motion.source.get("path"),
            None,
            f"clip {motion.name!r}: {span} lasts {motion.duration_s:.4g} s ({motion.num_frames} frames "
            f"at {motion.fps:g} fps), shorter than one {exposure_s:g} s exposure of the rig's cameras",
        )
    return np.arange(n) / fps + exposure_s / 2


def resample(motion: Motion, fps: float) -> Motion:
    """The motion at a new frame rate over the same time span (frames at ``i / fps``)."""
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps}")
    n = int(np.floor(motion.duration_s * fps + 1e-9)) + 1
    new_times = np.arange(n) / fps
    source = dict(motion.source, resampled_from_fps=motion.fps)
    if motion.local is None:
        return Motion(positions_at(motion, new_times), fps, motion.skeleton, None, source)
    local = sample_local(motion.local, motion.times_s, new_times)
    return replace(motion, positions_m=motion.positions_from_local(local), fps=float(fps), local=local, source=source)
