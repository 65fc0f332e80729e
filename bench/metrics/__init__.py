"""Metrics: position, skeleton, temporal (accel, jerk, pops), bands (drift; jitter and wobble as
added motion, damping as removed motion; the error-band powers), contact (foot-slide) and
ambiguity (wrong forks, reprojection, failures, coverage), in one registry. Failed frames
hold the last answered pose and are scored like any other (`bench.metrics.base`).

``evaluate(gt, pred, context)`` is what the runner calls; ``REGISTRY`` holds every metric's
declaration (name, unit, higher-is-better, needs, groups). Importing this package
registers all metrics.
"""

# Import order is registry (and report) order: position, temporal (and bands), contact, then skeleton/ambiguity.
from . import position, temporal, contact, ambiguity  # noqa: F401, I001 - registration side effects
from .bands import band_powers, band_signals, zero_phase_lowpass
from .base import (
    REGISTRY,
    Metric,
    MetricContext,
    MetricSettings,
    Score,
    Workspace,
    evaluate,
    register,
    resolve_metrics,
    scores_table,
)

__all__ = [
    "REGISTRY",
    "Metric",
    "MetricContext",
    "MetricSettings",
    "Score",
    "Workspace",
    "band_powers",
    "band_signals",
    "evaluate",
    "register",
    "resolve_metrics",
    "run_selftest",
    "scores_table",
    "zero_phase_lowpass",
]


def run_selftest(*args, **kwargs):
    """See `bench.metrics.selftest.run_selftest` (imported lazily: it reads clips)."""
    from .selftest import run_selftest as run

    return run(*args, **kwargs)
