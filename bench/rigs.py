"""Auto-framing: rigs placed around a clip (the rig and preset files are parsed in `bench.config`).

Auto-framing
------------
The clip's extent is its bounding sphere over *all* frames: centre = middle of
the axis-aligned box of every joint position, radius = the largest distance of
any joint from it. Every camera looks at that centre, so the sphere (radius x
``margin``) is centred in the image; with ``distance_m = "auto"`` the camera is
placed at the smallest distance where the sphere fits the narrower of the
horizontal and vertical half-FOVs, i.e. 3D distance ``r margin / sin(half_fov)``.
The performer's facing is the mean horizontal direction of ``(left_hip -
right_hip) x up`` over the clip (the first frame's, where the mean cancels out,
as in a spin). After placement every joint of every frame is projected;
if any leaves the image (e.g. a fixed ``distance_m`` too small) `FramingError`
names the rig file, the clip, the camera and the worst frame.
"""

from __future__ import annotations

import math

import numpy as np

from .camera import Camera, Rig
from .config import RigSpec
from .errors import InputError
from .motion.core import Motion


class FramingError(InputError):
    """A rig cannot keep the performer inside the image for the whole clip."""


# ---- auto-framing ---------------------------------------------------------------------------

UP = np.array([0.0, 1.0, 0.0])


def clip_extent(positions_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Bounding sphere of float[N, J, 3] joints over the whole clip: (centre float[3] m, radius m)."""
    p = positions_m.reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] == 0:
        raise FramingError(None, None, "the clip has no finite joint positions")
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    return centre, float(np.linalg.norm(p - centre, axis=1).max())


def clip_facing(motion: Motion) -> np.ndarray:
    """float[3] unit horizontal facing direction of the performer (see the module docstring).

    Skeletons without left_hip/right_hip face +z.
    """
    try:
        lh, rh = motion.skeleton.index("left_hip"), motion.skeleton.index("right_hip")
    except KeyError:
        return np.array([0.0, 0.0, 1.0])
    left = motion.positions_m[:, lh] - motion.positions_m[:, rh]
    fwd = np.cross(left, UP)  # facing +z with y up puts the left hip at +x: (+x) x (+y) = +z
    fwd[:, 1] = 0.0
    norms = np.linalg.norm(fwd, axis=1, keepdims=True)
    unit = np.divide(fwd, norms, out=np.zeros_like(fwd), where=norms > 1e-9)
    mean = unit.mean(axis=0)
    if np.linalg.norm(mean) < 0.25:  # directions cancel (a spin): use the first frame's
        mean = unit[0] if np.linalg.norm(unit[0]) > 0 else np.array([0.0, 0.0, 1.0])
    return mean / np.linalg.norm(mean)


def frame_rig(spec: RigSpec, motion: Motion) -> Rig:
    """Place the rig's cameras around ``motion`` so every joint stays in every image.

    Returns a `Rig` whose metadata names the rig, its file and the clip. Raises
    `FramingError` naming the rig file, the clip and the camera when a joint leaves the image.
    """
    centre, radius = clip_extent(motion.positions_m)
    facing = clip_facing(motion)
    left = np.cross(UP, facing)
    cams = []
    for cs in spec.cameras:
        az = math.radians(cs.azimuth_deg)
        direction = math.cos(az) * facing + math.sin(az) * left
        dy = cs.height_m - centre[1]
        if cs.distance_m is None:
            d3 = radius * cs.margin / math.sin(cs.half_fov_min_rad)
            # keep a horizontal offset so the view never looks straight down the up axis
            horizontal = math.sqrt(max(d3 * d3 - dy * dy, (0.1 * d3) ** 2))
        else:
            horizontal = cs.distance_m
        eye = centre + horizontal * direction
        eye[1] = cs.height_m
        cam = Camera.look_at(
            cs.name,
            eye,
            centre,
            cs.K,
            cs.width_px,
            cs.height_px,
            dist=cs.dist,
            fps=cs.fps,
            exposure_s=cs.exposure_s,
            readout_s=cs.readout_s,
        )
        _check_framing(cam, motion, spec)
        cams.append(cam)
    meta = {
        "rig": spec.name,
        "rig_file": str(spec.path),
        "clip": motion.name,
        "clip_centre_m": centre.tolist(),
        "clip_radius_m": radius,
        "facing": facing.tolist(),
    }
    return Rig(tuple(cams), meta)


def _check_framing(cam: Camera, motion: Motion, spec: RigSpec) -> None:
    pos = motion.positions_m
    depth = cam.world_to_camera(pos)[..., 2]
    uv = cam.project(pos)
    finite = np.all(np.isfinite(pos), axis=-1)
    bad = finite & ~(cam.in_image(uv) & (depth > 0))
    if not bad.any():
        return
    frames = np.flatnonzero(bad.any(axis=1))
    f = int(frames[0])
    j = int(np.flatnonzero(bad[f])[0])
    where = "behind the camera" if depth[f, j] <= 0 else f"at ({uv[f, j, 0]:.1f}, {uv[f, j, 1]:.1f}) px"
    raise FramingError(
        spec.path,
        f"cameras.{cam.name}",
        f"rig {spec.name!r} cannot frame clip {motion.name!r}: camera {cam.name!r} "
        f"({cam.width_px}x{cam.height_px} px) loses the performer in {len(frames)} of {motion.num_frames} frames "
        f"(first: frame {f}, joint {motion.skeleton.joint_names[j]!r} {where}); "
        f'use distance_m = "auto", a larger distance_m or a wider hfov_deg',
    )
