"""Metrics: position, skeleton, temporal, bands, contact and ambiguity families in one registry.

``evaluate(gt, pred, context)`` is what the runner calls; ``REGISTRY`` holds every metric's declaration.
Importing this package registers all metrics. Definitions: docs/metrics.md.
"""

# Import order is registry (and report) order: position, temporal (and bands), pops, contact, then
# skeleton/ambiguity.
from . import position, temporal, pops, contact, ambiguity  # noqa: F401, I001 - registration side effects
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
