"""Results: a run's tidy table, its summaries with confidence intervals, ranks and boards as data.

The results table has one row per method run x metric x joint group (columns `RESULT_COLUMNS`,
documented in the README's "Results table"). A *condition* is the observer and its settings
(`CONDITION_COLUMNS`: an oracle level of the preset, or a frame observer by name); a *cell* is one
(clip_name, rig, cameras) of a condition (`CELL_COLUMNS`); its *replicates* are the runs that
differ only in the seed (the oracle's noise draw and box placement, the renderer's sample seed
and sensor noise, the method's seed). One run's number is one draw, and design factors are not
noise, so every summary is per (track, condition, method, metric, joint group) of the main matrix
(``sweep == ""``), `summarize`:

- ``value``: the mean over the key's cells of each cell's mean over its successful replicates;
- ``ci_low`` / ``ci_high``: its 95 % percentile-bootstrap interval over the cells (a cluster
  bootstrap on the cell means, `scipy.stats.bootstrap`, `BOOTSTRAP_RESAMPLES` resamples from a
  fixed seed, so the same table gives the same interval): how the method would do on other clips
  and rigs like these. None (NaN) with fewer than `MIN_CELLS` cells: too few for an interval;
- ``within_sd``: the replicate spread, pooled over cells: sqrt(mean over cells of the
  replicate variance);
- ``replicate_sd``: the median over cells of the replicate standard deviation — the
  leaderboard's *stability* column for MPJPE (mm): how sure we are on these clips, how far a
  method's answer moves when only the noise draw or a sub-pixel placement changes;
- ``rank_best`` / ``rank_worst``: from the paired comparisons (`pairwise`, `pairwise_ranks`):
  every pair of methods on their common cells, per-cell differences, a sign-flip test over the
  cells, Holm-corrected over the family's pairs; a method ranks above another when that test
  says it is better. Methods it cannot tell apart share a range. A method that answers fewer
  than `MIN_COVERAGE_PCT` % of the frames ranks after every method that answers more.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .errors import InputError
from .plugins import MIN_COVERAGE_PCT

#: Version of the results table's columns (and of run.json's jobs), written into run.json and the
#: parquet file's metadata: bump it when a column is added, renamed or changes meaning. A reader
#: accepts this version only; an older run folder is an InputError saying to re-run it.
#: 1: clip, level (a text label), group, detector rows among the method rows, units with ² / ³.
#: 2: clip_name, joint_group, the observer's numeric settings, sweep / sweep_value, ASCII units,
#: detector quality in its own table (detector.parquet).
SCHEMA_VERSION = 2
#: Parquet metadata key holding `SCHEMA_VERSION`.
SCHEMA_METADATA_KEY = b"mocapbench.schema_version"
#: The observer's settings, one float column each (NaN where a setting does not apply: the
#: marker detector has no box size, noise or dropout). Units in the names.
SETTING_COLUMNS = ["box_px", "noise_px", "dropout", "focal_error_pct", "rotation_error_deg", "translation_error_mm"]
#: A sweep's name ("" for the main matrix) and the swept setting's value there (NaN for the main matrix).
SWEEP_COLUMNS = ["sweep", "sweep_value"]
#: Columns of the results table, in order (README "Results table" documents each).
RESULT_COLUMNS = [
    "track",
    "clip_name",
    "rig",
    "cameras",
    "observer",
    *SETTING_COLUMNS,
    *SWEEP_COLUMNS,
    "method",
    "version",
    "seed",
    "metric",
    "joint_group",
    "value",
    "unit",
    "higher_is_better",
    "status",
    "reason",
    "detail",
]
#: What identifies one method run (a cell and a replicate seed) and one cell.
RUN_KEYS = ["track", "clip_name", "rig", "cameras", "observer", *SETTING_COLUMNS, *SWEEP_COLUMNS, "method", "seed"]
CELL_KEYS = [k for k in RUN_KEYS if k != "seed"]
SORT_KEYS = [*RUN_KEYS, "metric", "joint_group"]
#: A condition: the observer and its settings (an oracle level of the preset, or a frame observer,
#: which names the performer it films). Summaries, boards, pairwise comparisons and gate keys are
#: per condition: a design factor is never averaged as if it were noise.
CONDITION_COLUMNS = ["observer", *SETTING_COLUMNS]
#: What tells the cells of one condition apart: the unit the intervals resample.
CELL_COLUMNS = ["clip_name", "rig", "cameras"]
#: A summary key: one value per (track, condition, method, metric, joint group).
SUMMARY_KEYS = ["track", *CONDITION_COLUMNS, "method", "metric", "joint_group"]
TRACKS = ("monocular", "multi-view")
#: The metric boards rank by (group "all"); lower is better.
PRIMARY_METRIC = "mpjpe"
CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 20261218

#: Columns of the compact leaderboard: (metric, short header with unit).
COMPACT_COLUMNS = (
    ("mpjpe", "MPJPE mm"),
    ("pa_mpjpe", "PA-MPJPE mm"),
    ("accel_error", "accel m/s²"),
    ("jitter_rms", "jitter mm"),
    ("wobble_rms", "wobble mm"),
    ("damping", "damping %"),
    ("pops_per_min", "pops /min"),
    ("foot_slide", "foot-slide mm/s"),
    ("wrong_fork_rate", "forks %"),
    ("reprojection_error", "reproj px"),
    ("coverage", "coverage %"),
    ("runs_failed", "failed %"),
)
#: One line per board column: what it measures, with its unit (the report prints them under the boards).
COLUMN_NOTES = {
    "mpjpe": "mean per-joint position error in world coordinates, mm; a frame the method gave up on holds its last "
    "answered pose and is scored",
    "pa_mpjpe": "MPJPE after a per-frame similarity Procrustes alignment, mm",
    "accel_error": "mean |Δ²pred - Δ²truth| x fps², m/s²",
    "jitter_rms": "jitter: RMS of the high-band (> 6 Hz) motion the prediction adds beyond following the truth, mm",
    "wobble_rms": "wobble: RMS of the mid-band (1-6 Hz) motion the prediction adds beyond following the truth, mm",
    "damping": "damping (the seed's over-filtering): share of the truth's high-band motion the prediction lost, %",
    "pops_per_min": "pops: isolated one-frame jumps of the error (prediction - truth) over 3 cm and 6x the local "
    "spread of its steps, where the prediction itself jumps, per minute",
    "foot_slide": "horizontal speed of the predicted foot while the true foot is planted, mm/s",
    "wrong_fork_rate": "bones whose depth order relative to the camera is the wrong fork of the seed's ambiguity, %",
    "reprojection_error": "distance between the prediction's projection and the observations, px",
    "coverage": "frames the method answered, %",
    "runs_failed": "method runs that crashed, timed out or returned malformed output, %",
}
STABILITY_HEADER = "stability mm"

#: Units as the data holds them (ASCII) -> as the boards print them. A unit not listed prints as is.
DISPLAY_UNITS = {"m/s^2": "m/s²", "m/s^3": "m/s³", "mm/frame^2": "mm/frame²"}


def display_unit(unit: str) -> str:
    """The printed form of a unit of the data: ``m/s^2`` -> ``m/s²`` (`DISPLAY_UNITS`)."""
    return DISPLAY_UNITS.get(unit, unit)


#: The detector quality figures of the detector table (``detector.parquet``, one row per frame
#: observer x rendered (clip, rig) x replicate x figure): metric -> (key of the observer's
#: `quality` dict, unit); a figure the observer does not give has no row. The marker detector's
#: misses and false reports are counted against the rendered images' own part ids (what the
#: camera saw); a markerless detector's against the truth's visibility (in the image, not behind
#: the body). ``detection_median_error`` has one more row per joint (``joint_group`` = the joint:
#: ``median_px_<joint>``) where the observer gives it.
MARKER_QUALITY = {
    "detection_median_error": ("median_px", "px"),
    "detection_p95_error": ("p95_px", "px"),
    "detection_miss_rate": ("render_miss_pct", "%"),
    "detection_false_reports": ("render_false_report_pct", "%"),
    "detection_identity_swaps": ("swap_pct", "%"),
    "detection_error_along_motion": ("along_median_px", "px"),
    "detection_error_across_motion": ("across_median_px", "px"),
    "detection_limb_median_error": ("limb_median_px", "px"),  # knees, ankles, elbows, wrists
    "detection_left_right_swaps": ("left_right_swap_pct", "%"),  # nearer the other side's joint
    "detection_person_rate": ("detection_rate_pct", "%"),  # camera-frames with a person found
}
#: Columns of the detector table, in order.
DETECTOR_COLUMNS = [
    "clip_name",
    "rig",
    "cameras",
    "observer",
    "version",
    "seed",
    *SWEEP_COLUMNS,
    "metric",
    "joint_group",
    "value",
    "unit",
]


def main_matrix(df):
    """The rows of the preset's main matrix (``sweep == ""``): what boards, summaries and the gate read."""
    return df[df["sweep"] == ""] if "sweep" in df.columns else df


def observer_label(row) -> str:
    """A display name of a row's observer settings, built from its numeric columns:
    ``box 1px, noise 0px`` (+ dropout and calibration errors where set); ``detector`` for the
    marker detector (no box size). `row`: a mapping or a namedtuple-like with the columns."""

    def get(name):
        value = getattr(row, name, None) if hasattr(row, "_fields") else row.get(name)  # namedtuple, mapping, Series
        return float(value) if value is not None else float("nan")

    box, noise = get("box_px"), get("noise_px")
    if not np.isfinite(box):
        return "detector"
    parts = [f"box {box:g}px", f"noise {noise:g}px"]
    dropout = get("dropout")
    if np.isfinite(dropout) and dropout:
        parts.append(f"dropout {100 * dropout:g}%")
    for name, unit in (("focal_error_pct", "%"), ("rotation_error_deg", "deg"), ("translation_error_mm", "mm")):
        value = get(name)
        if np.isfinite(value) and value:
            parts.append(f"{name.split('_')[0]} err {value:g}{unit}")
    return ", ".join(parts)


def settings_of(oracle=None) -> dict[str, float]:
    """The settings columns of an oracle observer (`bench.config.OracleConfig`), or of the marker
    detector (None: no box size, noise or dropout; the method is handed the true calibration)."""
    if oracle is None:
        return {
            "box_px": float("nan"),
            "noise_px": float("nan"),
            "dropout": float("nan"),
            "focal_error_pct": 0.0,
            "rotation_error_deg": 0.0,
            "translation_error_mm": 0.0,
        }
    return {c: float(getattr(oracle, c)) for c in SETTING_COLUMNS}


# --------------------------------------------------------------------------- the table on disk


def results_frame(rows: list[dict]):
    """Rows as the sorted results DataFrame (the table written to results.parquet / .csv). A row
    without the sweep columns is the main matrix's (sweep "", sweep_value NaN)."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    df["sweep"] = df["sweep"].fillna("").astype(object)
    df["seed"] = df["seed"].astype("int64")
    for col in ("value", *SETTING_COLUMNS, "sweep_value"):
        df[col] = df[col].astype("float64")
    df["higher_is_better"] = df["higher_is_better"].astype(bool)
    return df.sort_values(SORT_KEYS, kind="stable").reset_index(drop=True)


def detector_frame(rows: list[dict]):
    """Detector quality rows as the sorted detector DataFrame (detector.parquet / .csv)."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=DETECTOR_COLUMNS)
    df["sweep"] = df["sweep"].fillna("").astype(object)
    df["seed"] = df["seed"].astype("int64")
    df["value"] = df["value"].astype("float64")
    df["sweep_value"] = df["sweep_value"].astype("float64")
    keys = ["clip_name", "rig", "cameras", "observer", *SWEEP_COLUMNS, "seed", "metric", "joint_group"]
    return df.sort_values(keys, kind="stable").reset_index(drop=True)


def _write_table(df, run_dir: Path, name: str) -> None:
    """NAME.parquet (with `SCHEMA_VERSION` in its metadata) and NAME.csv, atomically."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = {**(table.schema.metadata or {}), SCHEMA_METADATA_KEY: str(SCHEMA_VERSION).encode()}
    with atomic_path(run_dir / f"{name}.parquet") as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp)
    with atomic_path(run_dir / f"{name}.csv") as tmp:
        df.to_csv(tmp, index=False)


def write_results(df, run_dir: Path) -> None:
    """results.parquet and results.csv, atomically."""
    _write_table(df, run_dir, "results")


def write_detector(df, run_dir: Path) -> None:
    """detector.parquet and detector.csv (the marker detector's quality), atomically."""
    _write_table(df, run_dir, "detector")


def read_detector(run_dir: str | Path):
    """The detector table of a run folder (``detector.parquet``, else ``detector.csv``): an empty
    table when the run rendered nothing (no file). InputError naming the file otherwise."""
    import pandas as pd

    path = Path(run_dir) / "detector.parquet"
    if not path.exists() and path.with_suffix(".csv").exists():
        path = path.with_suffix(".csv")
    if not path.exists():
        return detector_frame([])
    try:
        if path.suffix == ".csv":
            df = pd.read_csv(path, keep_default_na=False, na_values=["", "nan", "NaN"])
            df["sweep"] = df["sweep"].fillna("").astype(str) if "sweep" in df.columns else ""
        else:
            _check_parquet_version(path)
            df = pd.read_parquet(path)
    except InputError:
        raise
    except Exception as exc:  # unreadable, truncated or foreign
        raise InputError(path, None, f"unreadable detector table ({type(exc).__name__})") from None
    missing = [c for c in DETECTOR_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(
            path, missing[0], f"missing column; a detector table has columns {', '.join(DETECTOR_COLUMNS)}"
        )
    return df


def _older_mocapbench(path: Path, version: int | str) -> InputError:
    """The error for a table or run.json written by an older mocapbench: re-run, or read with that version."""
    written_by = "an older version"
    try:  # the run.json beside it names the mocapbench version that wrote the folder
        import json

        doc = json.loads((path.parent / "run.json").read_text())
        written_by = doc["versions"]["mocapbench"]
    except Exception:
        pass
    return InputError(
        path,
        None,
        f"written by an older mocapbench (results schema {version}, this version reads {SCHEMA_VERSION}): "
        f"re-run it, or read it with mocapbench {written_by}",
    )


def _check_parquet_version(path: Path) -> None:
    """InputError when a parquet table's metadata names another `SCHEMA_VERSION`."""
    import pyarrow.parquet as pq

    meta = pq.read_schema(path).metadata or {}
    version = meta.get(SCHEMA_METADATA_KEY)
    if version is not None and version != str(SCHEMA_VERSION).encode():
        text = version.decode(errors="replace")
        if text.isdigit() and int(text) > SCHEMA_VERSION:
            raise InputError(
                path,
                None,
                f"written by a newer mocapbench (results schema {text}, this version reads {SCHEMA_VERSION})",
            )
        raise _older_mocapbench(path, text)


#: Joint groups of the summary table and the gate.
SUMMARY_GROUPS = ("all", "torso", "legs", "arms")


def write_summary(df, run_dir: Path):
    """summary.csv / summary.parquet (`summarize` over every joint group: per condition, the mean
    over cells, its interval over cells, the replicate spread and the ranks) and pairwise.csv /
    pairwise.parquet (`pairwise`: every pair of methods on their common cells), atomically.
    Returns the summary."""
    cells = cell_means(df, SUMMARY_GROUPS)
    pairs = pairwise(df, SUMMARY_GROUPS, cells=cells)
    summary = summarize(df, SUMMARY_GROUPS, pairs=pairs, cells=cells)
    for name, table in (("summary", summary), ("pairwise", pairs)):
        with atomic_path(run_dir / f"{name}.parquet") as tmp:
            table.to_parquet(tmp, index=False)
        with atomic_path(run_dir / f"{name}.csv") as tmp:
            table.to_csv(tmp, index=False)
    return summary


#: What each column of the results table holds: "str", "int", "float" (NaN allowed) or "bool".
COLUMN_KINDS = {
    **{c: "str" for c in RESULT_COLUMNS},
    **{c: "float" for c in (*SETTING_COLUMNS, "sweep_value")},
    "seed": "int",
    "value": "float",
    "higher_is_better": "bool",
}
#: The values the categorical columns take.
COLUMN_VALUES = {"status": ("ok", "failed"), "track": TRACKS}
#: Text columns that may be empty (a failure's detail, an ok row's reason, the main matrix's sweep).
_MAY_BE_EMPTY = ("reason", "detail", "unit", "version", "sweep")


def read_results(run_dir: str | Path):
    """The results table of a run folder (``results.parquet``, else ``results.csv``) or of one
    such file, schema-checked: every column of `RESULT_COLUMNS` present with its kind
    (`COLUMN_KINDS`) and the categorical columns within `COLUMN_VALUES`. InputError naming the
    file, the column and the cause otherwise (an unreadable, truncated or foreign file too)."""
    import pandas as pd

    path = Path(run_dir)
    if path.is_dir():
        path = path / "results.parquet"
        if not path.exists() and (path.with_suffix(".csv")).exists():
            path = path.with_suffix(".csv")
    if not path.exists():
        raise InputError(path, None, f"no results table (is {run_dir} a run folder written by `mocapbench run`?)")
    try:
        if path.suffix == ".csv":
            df = pd.read_csv(path, dtype=str, keep_default_na=False)
        else:
            df = pd.read_parquet(path)
    except (OSError, ValueError, ImportError) as exc:  # ArrowInvalid, ParserError, UnicodeDecodeError are ValueErrors
        cause = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(path, None, f"unreadable results table ({type(exc).__name__}: {cause})") from None
    except Exception as exc:  # pyarrow's own errors that are not ValueErrors (ArrowException)
        if type(exc).__module__.startswith("pyarrow"):
            raise InputError(path, None, f"unreadable results table ({type(exc).__name__}: {exc})") from None
        raise
    if path.suffix != ".csv":
        _check_parquet_version(path)
    return _checked_table(df, path)


def _checked_table(df, path: Path):
    """`df` with the results table's columns and kinds, or InputError(path, column, cause)."""
    import pandas as pd

    if "clip_name" not in df.columns and {"clip", "level", "group"} & set(df.columns):
        raise _older_mocapbench(path, 1)  # schema 1: clip, level, group
    missing = [c for c in RESULT_COLUMNS if c not in df.columns]
    if missing:
        more = f" (also missing: {', '.join(missing[1:])})" if len(missing) > 1 else ""
        raise InputError(
            path, missing[0], f"missing column{more}; a results table has columns {', '.join(RESULT_COLUMNS)}"
        )
    csv = path.suffix == ".csv"
    row_of = (lambda k: "the cell") if csv else (lambda k: f"row {k}")  # a CSV error names its line
    out = {}
    for col, kind in COLUMN_KINDS.items():
        series = df[col]
        if kind == "str":
            bad = ~np.array(series.map(lambda v: isinstance(v, str)), dtype=bool)
            if col not in _MAY_BE_EMPTY:
                bad |= np.array(series.map(lambda v: v == "" if isinstance(v, str) else False), dtype=bool)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise InputError(
                    path, col, f"expected text, {row_of(k)} holds {series.iloc[k]!r}", line=k + 2 if csv else None
                )
            out[col] = series.astype(object)
            continue
        if csv:  # CSV cells are text: parse them
            if kind == "bool":
                text = series.str.strip()
                parsed = text.map({"True": True, "False": False, "true": True, "false": False})
                bad = np.array(parsed.isna(), dtype=bool)
            else:
                parsed = pd.to_numeric(series.str.strip(), errors="coerce")
                is_nan_text = (
                    series.str.strip().str.lower().isin(["nan", "", "inf", "-inf"]) if kind == "float" else False
                )
                bad = np.array(parsed.isna() & ~is_nan_text, dtype=bool)
                if kind == "int":
                    bad |= np.array(parsed.notna() & (parsed != np.round(parsed)), dtype=bool)
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise InputError(
                    path, col, f"expected {_KIND_WORDS[kind]}, {row_of(k)} holds {series.iloc[k]!r}", line=k + 2
                )
            series = parsed
        elif not _kind_fits(series, kind):
            raise InputError(
                path,
                col,
                f"expected {_KIND_WORDS[kind]}, the column holds {series.dtype} (e.g. {series.iloc[0]!r})"
                if len(series)
                else f"expected {_KIND_WORDS[kind]}, the column holds {series.dtype}",
            )
        out[col] = series.astype({"int": "int64", "float": "float64", "bool": bool}[kind])
    for col, allowed in COLUMN_VALUES.items():
        bad = ~np.array(pd.Series(out[col]).isin(allowed), dtype=bool)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise InputError(
                path,
                col,
                f"unknown value {out[col].iloc[k]!r}{'' if csv else f' ({row_of(k)})'}; expected one of "
                f"{', '.join(allowed)}",
                line=k + 2 if csv else None,
            )
    extra = [c for c in df.columns if c not in COLUMN_KINDS]
    table = pd.DataFrame(out, columns=RESULT_COLUMNS)
    for col in extra:  # columns a later version may add ride along
        table[col] = df[col]
    return table.reset_index(drop=True)


_KIND_WORDS = {"int": "whole numbers", "float": "numbers", "bool": "True or False", "str": "text"}


def _kind_fits(series, kind: str) -> bool:
    """Whether a parquet column's dtype holds `kind` without loss."""
    from pandas.api import types

    if kind == "bool":
        return types.is_bool_dtype(series.dtype)
    if kind == "int":
        return types.is_integer_dtype(series.dtype) and not types.is_bool_dtype(series.dtype)
    return (types.is_float_dtype(series.dtype) or types.is_integer_dtype(series.dtype)) and not types.is_bool_dtype(
        series.dtype
    )


# --------------------------------------------------------------------------- summaries


def run_values(df, groups: tuple[str, ...] = ("all",)):
    """One row per run x metric x joint group of the main matrix (``sweep == ""``): the
    successful runs' finite values, plus a ``runs_failed`` row per run (100 % for a failed run,
    0 % otherwise, unit %)."""
    import pandas as pd

    df = main_matrix(df)
    cols = RUN_KEYS + ["metric", "joint_group", "value", "unit", "higher_is_better"]
    ok = df[(df["status"] == "ok") & df["joint_group"].isin(groups) & np.isfinite(df["value"])][cols]
    runs = df.drop_duplicates(RUN_KEYS)
    failed = runs[RUN_KEYS].assign(
        metric="runs_failed",
        joint_group="all",
        value=np.where(runs["status"] == "failed", 100.0, 0.0),
        unit="%",
        higher_is_better=False,
    )
    return pd.concat([ok, failed[cols]], ignore_index=True)


def bootstrap_intervals(
    samples: list[np.ndarray], confidence: float = CONFIDENCE, resamples: int = BOOTSTRAP_RESAMPLES
) -> tuple[np.ndarray, np.ndarray]:
    """(low, high) float[K]: the percentile-bootstrap interval of the mean of each sample.

    Samples of one size are bootstrapped together (one vectorised `scipy.stats.bootstrap` call,
    the same resampling indices for each, drawn from a fixed seed), so a sample's interval
    depends on its own values only. A sample of fewer than 2 values has no interval (NaN)."""
    from scipy.stats import bootstrap

    low, high = np.full(len(samples), np.nan), np.full(len(samples), np.nan)
    sizes = np.array([len(s) for s in samples])
    for n in np.unique(sizes[sizes >= 2]):
        members = np.flatnonzero(sizes == n)
        data = np.stack([samples[k] for k in members])  # [G, n]
        spread = np.ptp(data, axis=1) > 0
        low[members[~spread]] = high[members[~spread]] = data[~spread, 0]  # constant: the interval is the value
        if spread.any():
            ci = bootstrap(
                (data[spread],),
                np.mean,
                axis=-1,
                vectorized=True,
                n_resamples=resamples,
                confidence_level=confidence,
                method="percentile",
                batch=max(1, 2**22 // data.size),
                random_state=np.random.default_rng([BOOTSTRAP_SEED, int(n)]),
            ).confidence_interval
            low[members[spread]], high[members[spread]] = ci.low, ci.high
    return low, high


def key_means(values, keys: list[str]):
    """Per key of `values` (rows with value, unit, higher_is_better): the mean, the number of runs,
    unit, direction and the 95 % bootstrap interval of the mean (ci_low, ci_high), sorted by key."""
    groups = values.groupby(keys, sort=True)
    out = groups.agg(
        value=("value", "mean"),
        n_runs=("value", "size"),
        unit=("unit", "first"),
        higher_is_better=("higher_is_better", "first"),
    ).reset_index()
    samples = [g.to_numpy(float) for _, g in groups["value"]]  # the same key order as `out` (both sorted)
    out["ci_low"], out["ci_high"] = bootstrap_intervals(samples)
    return out


#: Fewer cells than this: no interval and no paired test worth printing (the per-cell values are shown).
MIN_CELLS = 5
#: Level of the paired tests (after Holm's correction over a family's pairs) that ranks read.
RANK_ALPHA = 0.05
#: Largest number of cells whose sign-flip test enumerates every sign pattern (2^n); above it,
#: `SIGN_FLIPS` random patterns from a fixed seed.
EXACT_SIGN_FLIP_CELLS = 12
SIGN_FLIPS = 4096


def condition_key(row) -> str:
    """The condition (observer and its settings) of a row as one text, for keys that must be
    exact: ``oracle box_px=1 noise_px=0`` (+ ``dropout=``, calibration errors where set),
    ``markers`` for a frame observer. Settings printed with repr-exact ``%g`` of 12 digits."""

    def get(name):
        value = getattr(row, name, None) if hasattr(row, "_fields") else row.get(name)
        return float(value) if value is not None else float("nan")

    parts = [str(getattr(row, "observer", None) if hasattr(row, "_fields") else row.get("observer"))]
    for k, name in enumerate(SETTING_COLUMNS):
        value = get(name)
        if np.isfinite(value) and (k < 2 or value != 0):  # box and noise always, the others where set
            parts.append(f"{name}={value:.12g}")
    return " ".join(parts)


def condition_of(row) -> dict:
    """A row's condition as a mapping of `CONDITION_COLUMNS` (settings as floats, NaN kept)."""
    get = (lambda n: getattr(row, n)) if hasattr(row, "_fields") else (lambda n: row[n])
    return {"observer": str(get("observer")), **{c: float(get(c)) for c in SETTING_COLUMNS}}


def condition_mask(df, condition: dict) -> np.ndarray:
    """bool[rows]: the rows of `df` in `condition` (a mapping of some `CONDITION_COLUMNS`; NaN
    matches NaN)."""
    mask = np.ones(len(df), dtype=bool)
    for col, want in condition.items():
        have = df[col].to_numpy()
        if col == "observer":
            mask &= have == want
        elif isinstance(want, float) and np.isnan(want):
            mask &= np.isnan(have.astype(float))
        else:
            mask &= np.isclose(have.astype(float), float(want), rtol=0, atol=1e-12)
    return mask


def cell_means(df, groups: tuple[str, ...] = ("all",)):
    """One row per cell x metric x joint group of the main matrix: the mean over the cell's
    successful replicates (``value``), their SD (``sd``, NaN with one) and count (``n``), unit
    and direction. Columns `SUMMARY_KEYS` + `CELL_COLUMNS` + value, sd, n, unit, higher_is_better."""
    values = run_values(df, groups)
    cells = (
        values.groupby(SUMMARY_KEYS + CELL_COLUMNS, sort=True, dropna=False)
        .agg(
            value=("value", "mean"),
            sd=("value", "std"),
            n=("value", "size"),
            unit=("unit", "first"),
            higher_is_better=("higher_is_better", "first"),
        )
        .reset_index()
    )
    cells["n"] = cells["n"].astype("int64")
    return cells


def _cell_intervals(samples: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """`bootstrap_intervals` of each sample of cell values; NaN for a sample of fewer than
    `MIN_CELLS` cells (too few cells for an interval)."""
    low, high = np.full(len(samples), np.nan), np.full(len(samples), np.nan)
    enough = np.flatnonzero([len(s) >= MIN_CELLS for s in samples])
    if len(enough):
        low[enough], high[enough] = bootstrap_intervals([samples[k] for k in enough])
    return low, high


def summarize(df, groups: tuple[str, ...] = ("all",), pairs=None, cells=None):
    """Per (track, condition, method, metric, joint_group) of the main matrix, a condition being
    the observer and its settings (`CONDITION_COLUMNS`): the mean over its cells (clip x rig x
    cameras) of the cell means over replicates, the 95 % interval of that mean from a
    percentile bootstrap over the cells (NaN below `MIN_CELLS` cells), the replicate spread
    (stability), and the ranks the paired comparisons allow (`pairwise`, `pairwise_ranks`;
    `pairs`, `cells`: those tables of `df` when already computed). Plus each method's failed-run
    share.

    Returns a DataFrame with columns `SUMMARY_KEYS`, value (mean of cell means), ci_low,
    ci_high, within_sd, replicate_sd, n_runs, n_cells, replicates, rank_best, rank_worst, unit,
    higher_is_better (see the module docstring)."""
    if cells is None:
        cells = cell_means(df, groups)
    keyed = cells.assign(var=np.square(cells["sd"])).groupby(SUMMARY_KEYS, sort=True, dropna=False)
    out = keyed.agg(
        value=("value", "mean"),
        within_var=("var", "mean"),
        replicate_sd=("sd", "median"),
        n_runs=("n", "sum"),
        n_cells=("n", "size"),
        replicates=("n", "max"),
        unit=("unit", "first"),
        higher_is_better=("higher_is_better", "first"),
    ).reset_index()
    out["ci_low"], out["ci_high"] = _cell_intervals([g.to_numpy(float) for _, g in keyed["value"]])
    out["within_sd"] = np.sqrt(out.pop("within_var"))
    for col in ("n_runs", "n_cells", "replicates"):
        out[col] = out[col].astype("int64")
    if pairs is None:
        pairs = pairwise(df, groups, cells=cells)
    ranks = pairwise_ranks(out, pairs)
    out = out.merge(ranks, on=SUMMARY_KEYS, how="left")
    return out[
        SUMMARY_KEYS
        + [
            "value",
            "ci_low",
            "ci_high",
            "within_sd",
            "replicate_sd",
            "n_runs",
            "n_cells",
            "replicates",
            "rank_best",
            "rank_worst",
            "unit",
            "higher_is_better",
        ]
    ].reset_index(drop=True)


def sign_flip_p_values(samples: list[np.ndarray]) -> np.ndarray:
    """float[K]: the two-sided sign-flip permutation p-value of the mean of each sample of
    paired differences (H0: each difference is as likely positive as negative). Every sign
    pattern for up to `EXACT_SIGN_FLIP_CELLS` values (so n = 12 differences of one sign give
    2 / 4096), else `SIGN_FLIPS` patterns drawn from a fixed seed with the observed one among
    them. All-zero differences give 1; an empty sample NaN. Samples of one size are tested
    together (one matrix product)."""
    p = np.full(len(samples), np.nan)
    sizes = np.array([len(s) for s in samples])
    for n in np.unique(sizes[sizes >= 1]):
        members = np.flatnonzero(sizes == n)
        data = np.stack([samples[k] for k in members])  # [G, n]
        if n <= EXACT_SIGN_FLIP_CELLS:
            signs = 1.0 - 2.0 * ((np.arange(2**n)[:, None] >> np.arange(n)) & 1)  # [2^n, n], row 0 all +1
        else:
            rng = np.random.default_rng([BOOTSTRAP_SEED, int(n)])
            signs = np.vstack([np.ones(n), rng.choice([-1.0, 1.0], size=(SIGN_FLIPS - 1, n))])
        observed = np.abs(data.sum(axis=1))  # [G]
        tol = 1e-9 * np.abs(data).sum(axis=1)
        batch = max(1, 2**22 // len(signs))
        for lo in range(0, len(members), batch):
            flipped = np.abs(data[lo : lo + batch] @ signs.T)  # [g, S]
            p[members[lo : lo + batch]] = (flipped >= (observed[lo : lo + batch] - tol[lo : lo + batch])[:, None]).mean(
                axis=1
            )
        p[members[np.all(data == 0, axis=1)]] = 1.0
    return p


def holm(p: np.ndarray, family: np.ndarray | None = None) -> np.ndarray:
    """Holm's step-down correction of p-values float[m], within each family (int[m] labels;
    default: one family). NaN stays NaN and is not counted."""
    import pandas as pd

    p = np.asarray(p, float)
    family = np.zeros(len(p), int) if family is None else np.asarray(family)
    out = np.full(p.shape, np.nan)
    finite = np.flatnonzero(np.isfinite(p))
    if not len(finite):
        return out
    order = finite[np.lexsort((p[finite], family[finite]))]  # by family, then p
    fam, pf = family[order], p[order]
    starts = np.r_[0, np.flatnonzero(np.diff(fam)) + 1]
    sizes = np.diff(np.r_[starts, len(fam)])
    rank = np.arange(len(fam)) - np.repeat(starts, sizes)  # 0 for a family's smallest p
    scaled = np.minimum(1.0, (np.repeat(sizes, sizes) - rank) * pf)
    out[order] = pd.Series(scaled).groupby(fam).cummax().to_numpy()  # step-down: never below an earlier one
    return out


#: What one family of paired comparisons shares (its methods are compared on its cells).
FAMILY_KEYS = [k for k in SUMMARY_KEYS if k != "method"]
#: Columns of pairwise.parquet / pairwise.csv, in order.
PAIRWISE_COLUMNS = [
    "track",
    *CONDITION_COLUMNS,
    "metric",
    "joint_group",
    "method_a",
    "method_b",
    "mean_diff",
    "ci_low",
    "ci_high",
    "wins_a",
    "wins_b",
    "n_cells",
    "p_value",
    "p_holm",
]


def pairwise(df, groups: tuple[str, ...] = ("all",), cells=None):
    """Every pair of methods compared on the cells both have, per (track, condition, metric,
    joint_group) of the main matrix: per-cell differences a - b of the cell means, their mean
    (``mean_diff``, in the metric's unit) and its 95 % percentile-bootstrap interval over the
    cells (NaN below `MIN_CELLS`), the cells each method is better in (``wins_a``, ``wins_b``,
    by the metric's direction), ``n_cells``, the two-sided sign-flip permutation p-value over
    the cells (``p_value``, `sign_flip_p_values`) and that p Holm-corrected over the family's
    pairs (``p_holm``). One row per pair with common cells (method_a < method_b by name);
    columns `PAIRWISE_COLUMNS`. `cells`: `cell_means` of `df` when already computed."""
    import pandas as pd

    if cells is None:
        cells = cell_means(df, groups)
    cells = cells.loc[np.isfinite(cells["value"]), FAMILY_KEYS + CELL_COLUMNS + ["method", "value", "higher_is_better"]]
    both = cells.merge(cells.drop(columns="higher_is_better"), on=FAMILY_KEYS + CELL_COLUMNS, suffixes=("_a", "_b"))
    both = both[both["method_a"] < both["method_b"]]
    if both.empty:
        return pd.DataFrame(columns=PAIRWISE_COLUMNS)
    d = both["value_a"].to_numpy(float) - both["value_b"].to_numpy(float)
    better = np.where(both["higher_is_better"].to_numpy(bool), -d, d)  # < 0: a is better
    both = both.assign(d=d, win_a=better < 0, win_b=better > 0)
    keyed = both.groupby(FAMILY_KEYS + ["method_a", "method_b"], sort=True, dropna=False)
    out = keyed.agg(
        mean_diff=("d", "mean"), wins_a=("win_a", "sum"), wins_b=("win_b", "sum"), n_cells=("d", "size")
    ).reset_index()
    group = keyed.ngroup().to_numpy()  # the rows' group numbers, in `out`'s order
    order = np.argsort(group, kind="stable")
    diffs = np.split(d[order], np.cumsum(np.bincount(group, minlength=len(out)))[:-1])
    out["ci_low"], out["ci_high"] = _cell_intervals(diffs)
    out["p_value"] = sign_flip_p_values(diffs)
    family = out.groupby(FAMILY_KEYS, sort=False, dropna=False).ngroup().to_numpy()
    out["p_holm"] = holm(out["p_value"].to_numpy(), family)
    for col in ("wins_a", "wins_b", "n_cells"):
        out[col] = out[col].astype("int64")
    return out[PAIRWISE_COLUMNS].reset_index(drop=True)


def pairwise_ranks(summary, pairs, alpha: float = RANK_ALPHA):
    """rank_best / rank_worst per row of `summary` (`SUMMARY_KEYS` + the two rank columns): in
    each (track, condition, metric, joint_group) family, a method ranks above another when the
    Holm-corrected paired test over their common cells (`pairwise`) says it is better at level
    `alpha` (better: the larger share of cells won, and the mean difference on its side); a
    method's best rank is 1 + the number of methods significantly better than it, its worst N -
    the number significantly worse, so methods the tests cannot tell apart share a range. A
    method whose coverage is below `MIN_COVERAGE_PCT` ranks after every method that answers
    more (the tiers are ranked apart)."""
    keys = ["track", *CONDITION_COLUMNS, "method"]
    cov = summary.loc[(summary["metric"] == "coverage") & (summary["joint_group"] == "all"), keys + ["value"]]
    ranked = summary[SUMMARY_KEYS].merge(cov.rename(columns={"value": "_coverage"}), on=keys, how="left")
    ranked["_short"] = ranked["_coverage"].to_numpy(float) < MIN_COVERAGE_PCT  # NaN coverage: not short
    family = ranked.groupby(FAMILY_KEYS, sort=False, dropna=False)
    ranked["_tier_size"] = ranked.groupby([*FAMILY_KEYS, "_short"], sort=False, dropna=False)["method"].transform(
        "size"
    )
    ranked["_offset"] = np.where(ranked["_short"], family["_short"].transform(lambda s: int((~s).sum())), 0)
    sig = pairs[np.isfinite(pairs["p_holm"].to_numpy(float)) & (pairs["p_holm"].to_numpy(float) < alpha)]
    sig = sig.astype({c: summary[c].dtype for c in FAMILY_KEYS})  # an empty table's columns are objects
    hib = sig.merge(
        summary[[*FAMILY_KEYS, "higher_is_better"]].drop_duplicates(FAMILY_KEYS), on=FAMILY_KEYS, how="left"
    )
    good = np.where(hib["higher_is_better"].to_numpy(bool), hib["mean_diff"], -hib["mean_diff"]) > 0
    a_wins = (hib["wins_a"].to_numpy() > hib["wins_b"].to_numpy()) & good
    b_wins = (hib["wins_b"].to_numpy() > hib["wins_a"].to_numpy()) & ~good
    winner = np.where(a_wins, hib["method_a"], np.where(b_wins, hib["method_b"], None))
    loser = np.where(a_wins, hib["method_b"], np.where(b_wins, hib["method_a"], None))
    decided = hib.assign(winner=winner, loser=loser)[a_wins | b_wins]
    tiers = ranked[[*FAMILY_KEYS, "method", "_short"]]
    for side in ("winner", "loser"):
        decided = decided.merge(
            tiers.rename(columns={"method": side, "_short": f"_short_{side}"}), on=[*FAMILY_KEYS, side], how="left"
        )
    decided = decided[decided["_short_winner"] == decided["_short_loser"]]  # tiers are ranked apart
    above = decided.groupby([*FAMILY_KEYS, "loser"], dropna=False).size().rename("_above")
    below = decided.groupby([*FAMILY_KEYS, "winner"], dropna=False).size().rename("_below")
    ranked = ranked.merge(
        above.rename_axis([*FAMILY_KEYS, "method"]).reset_index(),
        on=keys[:-1] + ["metric", "joint_group", "method"],
        how="left",
    )
    ranked = ranked.merge(
        below.rename_axis([*FAMILY_KEYS, "method"]).reset_index(),
        on=keys[:-1] + ["metric", "joint_group", "method"],
        how="left",
    )
    above_n = ranked["_above"].fillna(0).to_numpy(int)
    below_n = ranked["_below"].fillna(0).to_numpy(int)
    ranked["rank_best"] = (ranked["_offset"].to_numpy(int) + 1 + above_n).astype("int64")
    ranked["rank_worst"] = (ranked["_offset"].to_numpy(int) + ranked["_tier_size"].to_numpy(int) - below_n).astype(
        "int64"
    )
    return ranked[SUMMARY_KEYS + ["rank_best", "rank_worst"]]


def condition_label(row) -> str:
    """A display name of a row's condition: the oracle's settings (``box 1px, noise 0px``,
    `observer_label`) or the frame observer's name (``markers``)."""
    observer = row.observer if hasattr(row, "_fields") else row["observer"]
    return observer_label(row) if observer == "oracle" else str(observer)


def reference_condition(config) -> dict:
    """The condition a board's headline table shows (`CONDITION_COLUMNS` -> value): the preset's
    ``[report] reference`` (run.json's ``config.report.reference``; settings it does not name
    are the first observer level's), else the first observer level of the preset."""
    extra = getattr(config, "model_extra", None) or {}
    report = extra.get("report") if isinstance(extra, dict) else None
    ref = dict((report or {}).get("reference") or {})
    observer = ref.pop("observer", "oracle")
    if observer == "oracle":
        first = config.observers[0] if config.observers else {}
        base = {c: float(first.get(c, 0.0)) for c in SETTING_COLUMNS}
    else:
        base = settings_of(None)
    return {"observer": observer, **base, **{k: float(v) for k, v in ref.items() if v is not None}}


@dataclass(frozen=True)
class Board:
    """One track's leaderboard for one condition: methods (rows, best rank first) x
    `COMPACT_COLUMNS` metrics, each the mean over cells with its interval over cells; ranks
    from the paired comparisons; stability; the primary metric's per-cell values."""

    track: str
    condition: dict  # `CONDITION_COLUMNS` -> value
    mean: object  # DataFrame [methods, metrics]
    low: object  # DataFrame, lower end of the 95 % interval over cells (NaN: too few cells)
    high: object  # DataFrame, upper end
    rank_best: object  # Series of int
    rank_worst: object  # Series of int
    stability_mm: object  # Series: median over cells of the replicate SD of MPJPE, mm
    n_cells: object  # Series of int: cells behind each method's primary metric
    cell_values: dict  # method -> float[cells]: its primary metric per cell

    @property
    def empty(self) -> bool:
        return self.mean.empty

    @property
    def methods(self) -> list[str]:
        return list(self.mean.index)

    @property
    def too_few_cells(self) -> bool:
        """Whether some method's primary metric rests on fewer than `MIN_CELLS` cells."""
        return bool((self.n_cells.fillna(0) < MIN_CELLS).any())

    @property
    def label(self) -> str:
        return condition_label(self.condition)

    def rank_label(self, method: str) -> str:
        best, worst = int(self.rank_best[method]), int(self.rank_worst[method])
        return f"{best}" if best == worst else f"{best}–{worst}"

    def cell(self, method: str, metric: str) -> str:
        """``mean [low, high]`` for the primary metric, ``mean ±half-width`` for the others; with
        too few cells for an interval the primary metric lists its per-cell values."""
        mean, low, high = self.mean.at[method, metric], self.low.at[method, metric], self.high.at[method, metric]
        if metric == PRIMARY_METRIC and not np.isfinite(low) and len(self.cell_values.get(method, ())):
            per_cell = ", ".join(format_value(v) for v in self.cell_values[method])
            return f"{format_value(mean)} (cells: {per_cell})"
        return format_interval(mean, low, high, bracket=metric == PRIMARY_METRIC)


def leaderboard(summary, track: str, condition: dict | None = None, cells=None) -> Board:
    """The board of one track and condition (`CONDITION_COLUMNS` -> value; default: the
    summary's first oracle condition) from `summarize`'s table (group "all"). Ranks are the
    summary's (`pairwise_ranks`); a method without a primary-metric value ranks last. `cells`
    (`cell_means`) gives the per-cell values printed where there are too few cells."""
    import pandas as pd

    sub = summary[(summary["track"] == track) & (summary["joint_group"] == "all")]
    if condition is None:
        oracle = sub[sub["observer"] == "oracle"]
        condition = condition_of(oracle.iloc[0]) if len(oracle) else {"observer": "oracle"}
    sub = sub[condition_mask(sub, condition)]
    if len(sub):  # a condition given by some of its settings: the rows' own
        condition = condition_of(sub.iloc[0])
    wanted = [m for m, _ in COMPACT_COLUMNS if m in set(sub["metric"])]
    tables = {
        col: sub.pivot_table(index="method", columns="metric", values=col, aggfunc="first", dropna=False).reindex(
            columns=wanted
        )
        for col in ("value", "ci_low", "ci_high", "replicate_sd", "rank_best", "rank_worst", "n_cells")
    }
    # a band column no method has a value in is left out (every valid run shorter than the band needs:
    # wobble on the quick preset's windows, under 2 s; `bench.metrics.temporal.band_min_frames`)
    from .metrics import REGISTRY

    filled = [
        m
        for m in wanted
        if REGISTRY.get(m) is None or REGISTRY[m].family != "bands" or tables["value"][m].notna().any()
    ]
    tables = {col: table[filled] for col, table in tables.items()}
    mean = tables["value"]
    if PRIMARY_METRIC in mean.columns:
        ranks = tables["rank_best"][PRIMARY_METRIC].fillna(len(mean) + 1)
        mean = mean.assign(_rank=ranks).sort_values(["_rank", PRIMARY_METRIC], na_position="last", kind="stable")
        mean = mean.drop(columns="_rank")
    order = mean.index
    low, high = tables["ci_low"].reindex(order), tables["ci_high"].reindex(order)
    if PRIMARY_METRIC in mean.columns and len(order):
        best = tables["rank_best"][PRIMARY_METRIC].reindex(order).fillna(len(order)).astype(int)
        worst = tables["rank_worst"][PRIMARY_METRIC].reindex(order).fillna(len(order)).astype(int)
        stability = tables["replicate_sd"].reindex(order)[PRIMARY_METRIC]
        n_cells = tables["n_cells"].reindex(order)[PRIMARY_METRIC]
    else:
        best = worst = pd.Series(np.arange(1, len(order) + 1), index=order)
        stability = pd.Series(np.nan, index=order, dtype=float)
        n_cells = pd.Series(0, index=order)
    values: dict = {}
    if cells is not None and len(order):
        mine = cells[
            (cells["track"] == track)
            & (cells["metric"] == PRIMARY_METRIC)
            & (cells["joint_group"] == "all")
            & condition_mask(cells, condition)
        ]
        values = {m: g["value"].to_numpy(float) for m, g in mine.groupby("method")}
    return Board(
        track=track,
        condition=dict(condition),
        mean=mean,
        low=low,
        high=high,
        rank_best=best,
        rank_worst=worst,
        stability_mm=stability,
        n_cells=n_cells,
        cell_values=values,
    )


def conditions(summary, track: str) -> list[dict]:
    """The conditions of a track in `summary`, oracle levels first (by their settings), then the
    frame observers by name."""
    sub = summary[summary["track"] == track].drop_duplicates(CONDITION_COLUMNS)
    sub = sub.assign(_frame=sub["observer"] != "oracle").sort_values(
        ["_frame", "observer", *SETTING_COLUMNS], kind="stable"
    )
    return [condition_of(r) for _, r in sub.iterrows()]


def condition_matrix(summary, cells, track: str, reference: dict, metric: str = PRIMARY_METRIC):
    """Methods x conditions of one track for `metric` (joint group "all"): each the same number
    as that condition's board (the mean over its cells of the cell means; columns by
    `condition_label`), and for a condition on other cells than the reference's (a frame
    observer's rendered cells) a column ``<label> - reference, same cells``: the mean per-cell
    difference from the reference condition on the cells both have. Empty without rows."""
    import pandas as pd

    sub = summary[(summary["track"] == track) & (summary["metric"] == metric) & (summary["joint_group"] == "all")]
    if sub.empty:
        return pd.DataFrame()
    mine_all = cells[(cells["track"] == track) & (cells["metric"] == metric) & (cells["joint_group"] == "all")]
    ref_cells = mine_all[condition_mask(mine_all, reference)]
    columns = {}
    for cond in conditions(sub, track):
        label = condition_label(cond)
        columns[label] = sub[condition_mask(sub, cond)].set_index("method")["value"]
        mine = mine_all[condition_mask(mine_all, cond)]
        shared = mine.merge(ref_cells, on=["method", *CELL_COLUMNS], suffixes=("", "_ref"))
        if condition_mask(pd.DataFrame([cond]), reference)[0] or len(shared) == len(ref_cells) == len(mine):
            continue  # the reference itself, or a condition on the reference's own cells
        columns[f"{label} - reference, same cells"] = (
            shared.assign(d=shared["value"] - shared["value_ref"]).groupby("method")["d"].mean()
        )
    table = pd.DataFrame(columns)
    first = condition_label(reference)
    return table.sort_values(first if first in table.columns else table.columns[0], na_position="last")


def format_value(value: float) -> str:
    if not np.isfinite(value):
        return "—"
    return f"{value:.3g}" if abs(value) < 1000 else f"{value:.0f}"


def format_interval(mean: float, low: float, high: float, bracket: bool = False) -> str:
    """``302 [254, 350]`` (bracket) or ``302 ±48`` (half the interval's width); the mean alone
    where there is no interval."""
    if not np.isfinite(mean):
        return "—"
    if not (np.isfinite(low) and np.isfinite(high)):
        return format_value(mean)
    if bracket:
        return f"{format_value(mean)} [{format_value(low)}, {format_value(high)}]"
    return f"{format_value(mean)} ±{format_value((high - low) / 2)}"


def detector_quality(detector):
    """Detector quality per (observer, clip, rig): metric columns (`MARKER_QUALITY` order; NaN
    where an observer does not give one), means over the replicates, from the detector table
    (`read_detector`; the main matrix's rows, all joints)."""
    rows = main_matrix(detector)
    rows = rows[rows["joint_group"] == "all"]
    if rows.empty:
        return rows
    table = rows.pivot_table(index=["observer", "clip_name", "rig"], columns="metric", values="value", aggfunc="mean")
    return table[[m for m in MARKER_QUALITY if m in table.columns]]
