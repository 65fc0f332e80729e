"""Results: a run's tidy table on disk, its schema, and run.json's records.

The results table has one row per method run x metric x joint group (columns `RESULT_COLUMNS`,
documented in the README's "Results table"; the kind of each column `COLUMN_KINDS`); the detector
table one row per frame observer x rendered (clip, rig) x replicate x quality figure
(`DETECTOR_COLUMNS`). Both are written as parquet (with `SCHEMA_VERSION` in its metadata) and
CSV, read back schema-checked (an InputError naming the file, the column and the cause
otherwise). The summaries, paired comparisons and ranks computed from the table are
`bench.statistics`'; the boards built from those, `bench.board`'s.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .config import ORACLE_SETTING_NAMES, condition_settings
from .errors import InputError

#: Version of the results table's columns (and of run.json's jobs), written into run.json and the
#: parquet file's metadata: bump it when a column is added, renamed or changes meaning. A reader
#: accepts this version only; an older run folder is an InputError saying to re-run it.
#: 1: clip, level (a text label), group, detector rows among the method rows, units with ² / ³.
#: 2: clip_name, joint_group, the observer's numeric settings, sweep / sweep_value, ASCII units,
#: detector quality in its own table (detector.parquet).
SCHEMA_VERSION = 3  # 3: the performer column
#: Parquet metadata key holding `SCHEMA_VERSION`.
SCHEMA_METADATA_KEY = b"mocapbench.schema_version"
#: The observer's settings, one float column each (NaN where a setting does not apply: the
#: marker detector has no box size, noise or dropout). Units in the names.
SETTING_COLUMNS = list(ORACLE_SETTING_NAMES)  # the oracle settings a condition is told apart by (OracleConfig's fields)
#: A sweep's name ("" for the main matrix) and the swept setting's value there (NaN for the main matrix).
SWEEP_COLUMNS = ["sweep", "sweep_value"]
#: What a run was filmed and observed in (the cell without its method), in column order.
_CONDITION = ["track", "clip_name", "rig", "cameras", "performer", "observer", *SETTING_COLUMNS, *SWEEP_COLUMNS]
#: Columns of the results table, in order (README "Results table" documents each).
RESULT_COLUMNS = [
    *_CONDITION,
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
RUN_KEYS = [*_CONDITION, "method", "seed"]
CELL_KEYS = [k for k in RUN_KEYS if k != "seed"]
SORT_KEYS = [*RUN_KEYS, "metric", "joint_group"]
TRACKS = ("monocular", "multi-view")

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
    "performer",
    "observer",
    "keypoints",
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


def settings_of(oracle=None) -> dict[str, float]:
    """The settings columns of an oracle observer (`bench.config.OracleConfig`), or of the marker
    detector (None: no box size, noise or dropout; the method is handed the true calibration)."""
    return condition_settings(oracle)


# --------------------------------------------------------------------------- the table on disk


def results_frame(rows: list[dict]):
    """Rows as the sorted results DataFrame (the table written to results.parquet / .csv). A row
    without the sweep columns is the main matrix's (sweep "", sweep_value NaN); one without a
    performer is of an unrendered cell (performer "")."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=RESULT_COLUMNS)
    for col in ("sweep", "performer"):
        df[col] = df[col].astype(object).where(df[col].notna(), "")
    df["seed"] = df["seed"].astype("int64")
    for col in ("value", *SETTING_COLUMNS, "sweep_value"):
        df[col] = df[col].astype("float64")
    df["higher_is_better"] = df["higher_is_better"].astype(bool)
    return df.sort_values(SORT_KEYS, kind="stable").reset_index(drop=True)


def detector_frame(rows: list[dict]):
    """Detector quality rows as the sorted detector DataFrame (detector.parquet / .csv)."""
    import pandas as pd

    df = pd.DataFrame(rows, columns=DETECTOR_COLUMNS)
    for col in ("sweep", "performer"):
        df[col] = df[col].astype(object).where(df[col].notna(), "")
    df["seed"] = df["seed"].astype("int64")
    df["value"] = df["value"].astype("float64")
    df["sweep_value"] = df["sweep_value"].astype("float64")
    keys = ["clip_name", "rig", "cameras", "performer", "observer", *SWEEP_COLUMNS, "seed", "metric", "joint_group"]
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
_MAY_BE_EMPTY = ("reason", "detail", "unit", "version", "sweep", "performer")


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
            # all text (pandas' C-level type scan; a per-value check only to find a bad row)
            if pd.api.types.infer_dtype(series, skipna=False) in ("string", "empty"):
                bad = np.zeros(len(series), dtype=bool)
            else:
                bad = ~np.array(series.map(lambda v: isinstance(v, str)), dtype=bool)
            if col not in _MAY_BE_EMPTY:
                bad |= (
                    np.array(series.map(lambda v: v == "" if isinstance(v, str) else False), dtype=bool)
                    if bad.any()
                    else (series.to_numpy() == "")
                )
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
