"""The oracle observer: the seed's eq. 1 observation model on ground-truth joints.

For every video frame, camera and joint the oracle projects the ground-truth
joint (at mid-exposure, DESIGN.md) through the *true* camera, optionally adds
Gaussian pixel noise, and reports the centre of the box of side ``box_px`` on a
grid of such boxes that contains it. Where that grid lies is ``box_placement``:
``"seeded"`` (the default) shifts it by a sub-box offset drawn per (seed, clip,
camera), uniform in ``[-box_px/2, box_px/2)`` on each axis — what a real camera
varies between two captures of one performance, since a pixel grid sits at no
particular place relative to the body; ``"aligned"`` centres the boxes on multiples
of ``box_px`` (with 1 px boxes, pixel centres at integer coordinates). Replicates
of a benchmark cell differ in this offset and in the noise draw. The
half-width ``d_px = box_px / 2`` is the seed's ``d``: without noise,
``|projection - reported| <= d`` on each axis, exactly eq. 1. ``box_px = 0``
reports the projection itself.

A joint is *not seen* (uv = NaN, confidence 0) when it is behind the camera,
outside the image, dropped out (probability ``dropout``), or self-occluded in
``occlusion = "missing"`` mode. In ``"flag"`` mode an occluded joint is still
reported, with ``occluded = True`` and confidence ``flagged_confidence``.

Self-occlusion: the body is one capsule per bone (`bench.body.capsules`: radii per
segment, ``capsule_radii_m`` overrides them). Joint j is occluded in a camera when the
sight line from the camera centre to j passes through a capsule of a bone that does not
contain j (`bench.body.capsules.occluded_by_capsules`).

Calibration error: the observations always come from the true cameras; the
``task_rig`` handed to a method is perturbed (focal length scaled by
``1 + focal_error_pct/100``, a rotation of ``rotation_error_deg`` about a random
axis through the camera centre, the centre moved ``translation_error_mm`` in a
random direction), seeded per camera.

Rolling shutter is not modelled here: every joint of a frame is sampled at the
frame's mid-exposure time (the renderer models it).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..body.capsules import bone_radii_m, occluded_by_capsules
from ..camera import Rig
from ..config import OracleConfig
from ..motion.core import Motion, Skeleton
from ..motion.resample import frame_times_s, positions_at
from ..observations import Observations
from ..seeding import rng_for


def level_label(config: OracleConfig) -> str:
    """A short name for an observer setting in result tables: ``box 1px, noise 0px`` (+ dropout/calibration)."""
    parts = [f"box {config.box_px:g}px", f"noise {config.noise_px:g}px"]
    if config.dropout:
        parts.append(f"dropout {100 * config.dropout:g}%")
    for name, unit in (("focal_error_pct", "%"), ("rotation_error_deg", "deg"), ("translation_error_mm", "mm")):
        if getattr(config, name):
            parts.append(f"{name.split('_')[0]} err {getattr(config, name):g}{unit}")
    return ", ".join(parts)


@dataclass(frozen=True, eq=False)
class ObserverResult:
    """The observer's output. Only ``observations`` and ``task_rig`` may reach a method;
    ``true_rig``, ``gt_positions_m`` and ``gt_uv_px`` are ground truth for the metrics.

    gt_positions_m: float[F, J, 3] joints at the observation times, m.
    gt_uv_px: float[F, C, J, 2] exact projections through the true rig (NaN behind a camera), px.
    """

    observations: Observations
    task_rig: Rig
    true_rig: Rig
    gt_positions_m: np.ndarray
    gt_uv_px: np.ndarray
    config: OracleConfig


# ---- calibration error ------------------------------------------------------------------------


def _random_unit(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def perturb_rig(rig: Rig, config: OracleConfig, seed: int, clip: str) -> Rig:
    """The rig a method is handed: each camera's calibration perturbed per ``config`` (seeded per camera)."""
    if config.focal_error_pct == 0 and config.rotation_error_deg == 0 and config.translation_error_mm == 0:
        return rig
    cams = []
    for cam in rig:
        rng = rng_for(seed, clip, cam.name, "calibration")
        axis, direction = _random_unit(rng), _random_unit(rng)
        K = cam.K.copy()
        K[0, 0] *= 1 + config.focal_error_pct / 100
        K[1, 1] *= 1 + config.focal_error_pct / 100
        dR = Rotation.from_rotvec(np.radians(config.rotation_error_deg) * axis).as_matrix()
        R = dR @ cam.R
        R = Rotation.from_matrix(R).as_matrix()  # re-orthonormalise
        centre = cam.center_m + direction * config.translation_error_mm / 1000
        cams.append(cam.replaced(K=K, R=R, t=-R @ centre))
    meta = dict(
        rig.metadata,
        calibration_error={
            "focal_pct": config.focal_error_pct,
            "rotation_deg": config.rotation_error_deg,
            "translation_mm": config.translation_error_mm,
        },
    )
    return Rig(tuple(cams), meta)


# ---- the observer -------------------------------------------------------------------------------


def _box_centre(uv_px: np.ndarray, box_px: float, offset_px: np.ndarray | float = 0.0) -> np.ndarray:
    """Centre of the box containing each point on a grid of boxes of side ``box_px`` centred on
    ``offset_px + k * box_px`` (offset float[..., 2] broadcast against uv_px float[..., 2])."""
    if box_px == 0:
        return uv_px.copy()
    return box_px * np.round((uv_px - offset_px) / box_px) + offset_px


def grid_offsets_px(config: OracleConfig, seed: int, clip: str, camera_names) -> np.ndarray:
    """float[C, 2]: each camera's box-grid offset, px (zeros for ``box_placement = "aligned"``)."""
    if config.box_placement == "aligned" or config.box_px == 0:
        return np.zeros((len(camera_names), 2))
    return np.stack([config.box_px * (rng_for(seed, clip, name, "box-grid").random(2) - 0.5) for name in camera_names])


def observe_positions(
    positions_m: np.ndarray,
    times_s: np.ndarray,
    rig: Rig,
    skeleton: Skeleton,
    config: OracleConfig = OracleConfig(),
    seed: int = 0,
    clip: str = "clip",
) -> ObserverResult:
    """Oracle observations of given joint positions.

    positions_m: float[F, J, 3] ground-truth joints at the observation times (m);
    times_s: float[F]; rig: the true cameras; seed/clip: the random streams are
    ``(seed, clip, camera, stage)`` for stages "noise", "dropout" and "box-grid".
    """
    pos = np.asarray(positions_m, dtype=np.float64)
    f_n, j_n = pos.shape[:2]
    c_n = len(rig)
    gt_uv = rig.project(pos).transpose(1, 0, 2, 3)  # [F, C, J, 2]
    in_img = np.stack([cam.in_image(gt_uv[:, c]) for c, cam in enumerate(rig)], axis=1)
    noisy = gt_uv.copy()
    drop = np.zeros((f_n, c_n, j_n), dtype=bool)
    for c, cam in enumerate(rig):  # one seeded stream per camera (a loop over cameras, not frames)
        if config.noise_px > 0:
            noisy[:, c] += rng_for(seed, clip, cam.name, "noise").normal(scale=config.noise_px, size=(f_n, j_n, 2))
        if config.dropout > 0:
            drop[:, c] = rng_for(seed, clip, cam.name, "dropout").random((f_n, j_n)) < config.dropout
    offsets = grid_offsets_px(config, seed, clip, rig.names)  # [C, 2]
    uv = _box_centre(noisy, config.box_px, offsets[None, :, None, :])
    if config.occlusion != "off":
        radii = bone_radii_m(skeleton, config.capsule_radii_m)
        centres = np.stack([cam.center_m for cam in rig])
        occluded = occluded_by_capsules(centres, pos, skeleton, radii)
    else:
        occluded = np.zeros((f_n, c_n, j_n), dtype=bool)
    seen = in_img & ~drop
    if config.occlusion == "missing":
        seen &= ~occluded
    confidence = np.where(seen, np.where(occluded, config.flagged_confidence, 1.0), 0.0)
    uv[~seen] = np.nan
    d = np.where(seen, config.box_px / 2, np.nan)
    obs = Observations(
        uv_px=uv,
        d_px=d,
        confidence=confidence,
        occluded=occluded,
        times_s=times_s,
        camera_names=rig.names,
        joint_names=skeleton.joint_names,
        noise_px=config.noise_px,
    )
    return ObserverResult(
        observations=obs,
        task_rig=perturb_rig(rig, config, seed, clip),
        true_rig=rig,
        gt_positions_m=pos,
        gt_uv_px=gt_uv,
        config=config,
    )


def observe_oracle(motion: Motion, rig: Rig, config: OracleConfig = OracleConfig(), seed: int = 0) -> ObserverResult:
    """Oracle observations of a clip filmed by ``rig`` (cameras must share fps and exposure).

    Frames are the rig's video frames inside the clip; the ground truth of each is
    the pose at mid-exposure, interpolated from the clip (rotation slerp where it has rotations).
    """
    fps = {cam.fps for cam in rig}
    exposure = {cam.exposure_s for cam in rig}
    if len(fps) != 1 or len(exposure) != 1:
        raise ValueError(
            f"the rig's cameras must share fps and exposure (got fps {sorted(fps)}, exposure {sorted(exposure)} s)"
        )
    times = frame_times_s(motion, fps.pop(), exposure.pop())
    pos = positions_at(motion, times)
    return observe_positions(pos, times, rig, motion.skeleton, config, seed, motion.name)


def check_cached_observations(obs_path: Path, rig_path: Path, dataset) -> None:
    """Raise an `InputError` naming the file when cached observations (an `Observations` .npz and
    the rig a method is handed) do not read whole or do not fit `dataset` (a `bench.dataset.Dataset`:
    frames, cameras)."""
    from ..atomic import CorruptFileError
    from ..calibration import load_calibration_json

    obs = Observations.load_npz(obs_path)  # CorruptFileError naming it when truncated or unreadable
    rig = load_calibration_json(rig_path)
    if obs.num_frames != dataset.num_frames or obs.uv_px.shape[1] != len(dataset.rig) or len(rig) != len(dataset.rig):
        raise CorruptFileError(
            obs_path,
            None,
            f"{obs.num_frames} frames x {obs.uv_px.shape[1]} cameras (rig file: "
            f"{len(rig)}), the dataset has {dataset.num_frames} x {len(dataset.rig)}",
        )
