"""Observers: what a perfect (or imperfect) tracker reports for each joint in each camera."""

from .oracle import (
    Observations,
    ObserverResult,
    OracleConfig,
    observe_oracle,
    observe_positions,
    perturb_rig,
)

__all__ = [
    "Observations",
    "ObserverResult",
    "OracleConfig",
    "observe_oracle",
    "observe_positions",
    "perturb_rig",
]

from .markers import MarkerDetectorSettings, detect_blobs, detect_dataset, marker_quality  # noqa: E402

__all__ += ["MarkerDetectorSettings", "detect_blobs", "detect_dataset", "marker_quality"]

from .base import FrameSource, MarkerObserver, NoSettings, Observer, OracleObserver, TruthSource  # noqa: E402
from .registry import ENTRY_POINT_GROUP, ObserverLoadError, available_observers, get_observer  # noqa: E402

__all__ += [
    "ENTRY_POINT_GROUP",
    "FrameSource",
    "MarkerObserver",
    "NoSettings",
    "ObserverLoadError",
    "Observer",
    "OracleObserver",
    "TruthSource",
    "available_observers",
    "get_observer",
]
