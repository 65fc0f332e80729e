"""Degradation curves: one factor swept, everything else at the preset's reference setting.

The seed's §5 experiments vary one thing at a time and watch reconstruction degrade ("the
performance degrades gracefully as the bounds are enlarged"). A preset's ``[[sweeps]]``
(`bench.config.SweepTable`) names a factor and its values; the runner films the sweep's cells
once per value (rows with ``sweep`` = the sweep's name and ``sweep_value`` = the value in the
results table) and this module turns those rows into:

- **curves** (`curves`): per (sweep, track, observer, method, metric), the metric's mean over
  the runs at each value (clips x rigs x replicates) with its 95 % percentile-bootstrap
  interval (`bench.statistics.bootstrap_intervals`, the same as the summaries'); written as
  ``curves.parquet`` / ``curves.csv`` beside the results table;
- **summary figures** (`sweep_summary`), per method and sweep:
  - the *breaking point*: the smallest swept value at which the method's MPJPE exceeds
    ``BREAK_FACTOR`` (2) times its MPJPE at the reference value (NaN: it never does within the
    swept range);
  - the *slope* near the reference: the finite difference of MPJPE between the reference value
    and the next swept value above it (below it when the reference is the largest), in mm per
    unit of the factor.

  The reference value is the factor's value at the preset's reference setting (the first value
  of each ``[observer]`` list; the calibration error and dropout the observer table sets; the
  rig's own exposure; all of its cameras) when the sweep includes it, else the smallest swept
  value.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .config import SWEEP_FACTORS, SweepTable

#: Metrics a curve is drawn for (the leaderboard's position and artefact metrics).
CURVE_METRICS = ("mpjpe", "pa_mpjpe", "accel_error", "jitter_rms", "wobble_rms", "pops_per_min", "foot_slide")
#: A method breaks where its MPJPE exceeds this multiple of its reference MPJPE.
BREAK_FACTOR = 2.0

#: Columns of the curve table, in order.
_SWEEP_KEY = ["sweep", "factor", "factor_unit", "track", "observer", "method"]
CURVE_COLUMNS = [
    *_SWEEP_KEY,
    "metric",
    "factor_value",
    "value",
    "ci_low",
    "ci_high",
    "n_runs",
    "unit",
    "higher_is_better",
    "is_reference",
]
#: Columns of the sweep summary table, in order.
SUMMARY_COLUMNS = [
    *_SWEEP_KEY,
    "reference_value",
    "max_value",
    "reference_mpjpe_mm",
    "breaking_point",
    "slope_mm_per_unit",
]


def reference_value(sweep: SweepTable, at_reference: float | None) -> float:
    """The swept value at the preset's reference setting (``at_reference``: the factor's value
    there) when the sweep includes it, else the smallest swept value."""
    value = at_reference
    if value is not None and any(np.isclose(value, v) for v in sweep.values):
        return float(min(sweep.values, key=lambda v: abs(v - value)))
    return float(min(sweep.values))


def curves(df, sweeps: tuple[SweepTable, ...], references: dict[str, float], metrics=CURVE_METRICS):
    """The curve table (`CURVE_COLUMNS`) of a results table's sweep rows (``joint_group == "all"``,
    successful runs, finite values), one row per (sweep, track, observer, method, metric, value).
    ``references``: sweep name -> the factor's value at the preset's reference setting."""
    import pandas as pd

    from .statistics import key_means

    by_label = {s.label: s for s in sweeps}
    rows = df[
        (df["sweep"].isin(list(by_label)))
        & (df["status"] == "ok")
        & (df["joint_group"] == "all")
        & df["metric"].isin(list(metrics))
        & np.isfinite(df["value"].astype(float))
    ]
    if rows.empty:
        return pd.DataFrame(columns=CURVE_COLUMNS)
    out = key_means(rows, ["sweep", "track", "observer", "method", "metric", "sweep_value"])
    out = out.rename(columns={"sweep_value": "factor_value"})
    out["factor"] = out["sweep"].map(lambda name: by_label[name].factor)
    out["factor_unit"] = out["factor"].map(SWEEP_FACTORS)
    refs = {name: reference_value(s, references.get(name)) for name, s in by_label.items()}
    out["is_reference"] = np.isclose(out["factor_value"], out["sweep"].map(refs).astype(float))
    return out[CURVE_COLUMNS].reset_index(drop=True)


def sweep_summary(curve_table, sweeps: tuple[SweepTable, ...], references: dict[str, float]):
    """Per (sweep, track, observer, method): the reference MPJPE, the breaking point and the slope
    (`SUMMARY_COLUMNS`; see the module docstring)."""
    import pandas as pd

    by_label = {s.label: s for s in sweeps}
    mpjpe = curve_table[curve_table["metric"] == "mpjpe"]
    records = []
    for (name, track, observer, method), curve in mpjpe.groupby(["sweep", "track", "observer", "method"], sort=True):
        sweep = by_label[name]
        curve = curve.sort_values("factor_value")
        x, y = curve["factor_value"].to_numpy(float), curve["value"].to_numpy(float)
        ref = reference_value(sweep, references.get(name))
        at = np.flatnonzero(np.isclose(x, ref))
        ref_mm = float(y[at[0]]) if at.size else float("nan")
        broken = x[(y > BREAK_FACTOR * ref_mm)] if np.isfinite(ref_mm) else np.array([])
        slope = float("nan")
        if at.size:
            k = int(at[0])
            j = k + 1 if k + 1 < len(x) else k - 1
            if 0 <= j < len(x) and j != k:
                slope = float((y[j] - y[k]) / (x[j] - x[k]))
        records.append(
            {
                "sweep": name,
                "factor": sweep.factor,
                "factor_unit": sweep.unit,
                "track": track,
                "observer": observer,
                "method": method,
                "reference_value": ref,
                "max_value": float(max(sweep.values)),
                "reference_mpjpe_mm": ref_mm,
                "breaking_point": float(broken.min()) if broken.size else float("nan"),
                "slope_mm_per_unit": slope,
            }
        )
    return pd.DataFrame.from_records(records, columns=SUMMARY_COLUMNS)


def write_curves(curve_table, summary, run_dir: str | Path) -> list[Path]:
    """``curves.parquet`` / ``curves.csv`` and ``sweep_summary.csv`` into the run folder (atomic)."""
    run_dir = Path(run_dir)
    written = []
    for table, name in ((curve_table, "curves"), (summary, "sweep_summary")):
        for ext in ("parquet", "csv"):
            path = run_dir / f"{name}.{ext}"
            with atomic_path(path) as tmp:
                table.to_parquet(tmp, index=False) if ext == "parquet" else table.to_csv(tmp, index=False)
            written.append(path)
    return written
