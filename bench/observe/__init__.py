"""Observers: what a perfect (or imperfect) tracker reports for each joint in each camera."""

from .oracle import (
    DEFAULT_CAPSULE_RADII_M, Observations, ObserverResult, OracleConfig, bone_radii_m, configs_from_preset,
    frame_times_s, observe_oracle, observe_positions, occluded_by_capsules, perturb_rig, segment_segment_distance,
)

__all__ = [
    "DEFAULT_CAPSULE_RADII_M", "Observations", "ObserverResult", "OracleConfig", "bone_radii_m",
    "configs_from_preset", "frame_times_s", "observe_oracle", "observe_positions", "occluded_by_capsules",
    "perturb_rig", "segment_segment_distance",
]

from .markers import MarkerSettings, detect_blobs, detect_dataset, marker_quality  # noqa: E402

__all__ += ["MarkerSettings", "detect_blobs", "detect_dataset", "marker_quality"]
