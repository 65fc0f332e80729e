"""The CI regression gate: compare a run's distributions with a committed baseline.

One run's number is one draw (another CPU's rounding moves a chaotic monocular solver's MPJPE
by several per cent), so the gate compares distributions, not values. The baseline
(``reports/baseline.json``) holds, per (track, observer, method, metric, group), the mean over
the run's main matrix (rows with ``sweep == ""``; the key's group is the table's
``joint_group``), its 95 % bootstrap interval, the replicate spread ``sd`` (the replicate
standard deviation pooled over cells, `bench.results`), the number of cells and replicates, the
unit and direction, plus the tolerances, and the run it was made from: preset, config key and
(format 3) the config itself, so that a run made with other settings is refused naming the
settings that differ (``config.monocular: run has [...], baseline has [...]``). The file is
schema-checked (`Baseline`): a missing, empty or mistyped field is an InputError naming it.

A key *regresses* when both hold:

- the change is one the replicate spread does not explain: a one-sided Welch t-test of the two
  means, whose standard error comes from the pooled replicate variances of the two runs over
  the same cells (``SE² = sd_b²/n_b + sd_r²/n_r``, n = cells x replicates, Welch-Satterthwaite
  degrees of freedom with cells x (replicates - 1) per side), at family-wise level ``alpha``
  (default 0.05) Bonferroni-split over the baseline's keys; with no replicate spread on either
  side (one replicate, or a deterministic value) any change past the floor counts;
- the change exceeds the floor ``max(absolute by unit, relative x |baseline|)``: what is too
  small to matter whatever its significance.

It *improves* when it moves the good way by as much. Exit codes: 0 pass, 1 regression (or a
method that now fails), 2 cannot compare (another preset or config, metrics missing, a
baseline without replicates).

Wiring it into a method author's CI::

    mocapbench run --preset quick --out run/
    mocapbench gate run/ --baseline reports/baseline.json   # fails the job on a regression
    # after an intended change:  mocapbench gate run/ --baseline reports/baseline.json --update
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    model_validator,
)

from .config import validation_error
from .errors import InputError, read_json_file
from .results import SUMMARY_GROUPS, load_run, main_matrix, summarize

#: Default floors: absolute, by unit (what is too small to matter), and relative.
DEFAULT_ABS_TOL = {
    "mm": 1.0,
    "%": 1.0,
    "px": 0.05,
    "1/min": 10.0,
    "m/s^2": 0.5,
    "mm/frame^2": 0.5,
    "m/s^3": 50.0,
    "mm/s": 5.0,
    "mm/frame": 0.2,
    "deg": 0.5,
}
DEFAULT_REL_TOL = 0.05
#: Family-wise false-alarm level of the significance test (split over the keys).
DEFAULT_ALPHA = 0.05
GROUPS = SUMMARY_GROUPS
#: Format 3 stores the run's config beside its key (a mismatch names the settings that differ);
#: format 2 (the key only) is still read.
BASELINE_FORMAT = 3
READS_FORMATS = (2, 3)


class _Record(BaseModel):
    model_config = ConfigDict(strict=True, extra="forbid", frozen=True, allow_inf_nan=False)


class KeyStats(_Record):
    """One baseline value: a (track, observer, method, metric, group) key's distribution."""

    value: float | None  # the mean over the run's matrix; None: no finite value
    ci_low: float | None  # its 95 % bootstrap interval (None: one run)
    ci_high: float | None
    sd: float | None  # replicate standard deviation pooled over cells
    n_runs: int = Field(ge=1)
    n_cells: int = Field(ge=1)
    replicates: int = Field(ge=1)
    unit: str
    higher_is_better: bool


class MetricTolerance(_Record):
    absolute: float | None = Field(default=None, ge=0)
    relative: float | None = Field(default=None, ge=0)


class Tolerances(_Record):
    relative: float = Field(default=DEFAULT_REL_TOL, ge=0)
    absolute_by_unit: dict[str, float] = Field(default_factory=lambda: dict(DEFAULT_ABS_TOL))
    per_metric: dict[str, MetricTolerance] = Field(default_factory=dict)
    alpha: float = Field(default=DEFAULT_ALPHA, gt=0, lt=1)


def _check_key(key: str) -> str:
    parts = key.split(" | ")
    if len(parts) != 5 or not all(parts):
        raise ValueError("expected 'track | observer | method | metric | group'")
    return key


class Baseline(_Record):
    """reports/baseline.json: the run it was made from (preset, config and its key) and its values."""

    format: Literal[2, 3]
    preset: str
    config_key: str
    config: dict[str, Any] | None = None  # format 3: the run's config (run.json's), to name what differs
    tolerances: Tolerances = Field(default_factory=Tolerances)
    values: dict[Annotated[str, AfterValidator(_check_key)], KeyStats] = Field(min_length=1)

    @model_validator(mode="after")
    def _config_from_format_3(self):
        if self.format >= 3 and self.config is None:
            raise ValueError("format 3 stores the run's config: 'config' is missing")
        return self


def parse_baseline(doc, path: str | Path | None = None) -> Baseline:
    """A baseline document (parsed JSON) as a `Baseline`; InputError naming the file and the
    dotted field (``values['multi-view | oracle | dlt | mpjpe | all'].sd``) otherwise."""
    if isinstance(doc, Baseline):
        return doc
    if not isinstance(doc, dict):
        raise InputError(path, None, f"not a mocapbench baseline (a JSON object), got {type(doc).__name__}")
    if doc.get("format") not in READS_FORMATS:
        raise InputError(
            path,
            "format",
            f"baseline format {doc.get('format')!r}, this gate reads formats "
            f"{', '.join(map(str, READS_FORMATS))}; rewrite it with --update from a run with replicates",
        )
    if not doc.get("values"):
        raise InputError(
            path, "values", "the baseline holds no values (write one with --update from a run with replicates)"
        )
    try:
        return Baseline.model_validate(doc)
    except ValidationError as exc:
        raise validation_error(path, exc, Baseline, error=InputError) from None


def load_baseline(path: str | Path) -> dict:
    """The baseline document in `path`, schema-checked (`Baseline`): InputError naming the file
    and the field when it is missing, not JSON, another format, empty or mistyped."""
    doc = read_json_file(path, "no baseline (write one with --update)")
    parse_baseline(doc, path)
    return doc


def _key(row) -> str:
    return f"{row['track']} | {row['observer']} | {row['method']} | {row['metric']} | {row['joint_group']}"


def _finite_or_none(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _stats(row) -> dict:
    return {
        "value": _finite_or_none(row["value"]),
        "ci_low": _finite_or_none(row["ci_low"]),
        "ci_high": _finite_or_none(row["ci_high"]),
        "sd": _finite_or_none(row["within_sd"]),
        "n_runs": int(row["n_runs"]),
        "n_cells": int(row["n_cells"]),
        "replicates": int(row["replicates"]),
        "unit": row["unit"],
        "higher_is_better": bool(row["higher_is_better"]),
    }


def baseline_from_run(run_dir: str | Path) -> dict:
    """A baseline document from a run folder (its cells must have replicates)."""
    df, info = load_run(run_dir)
    summary = summarize(df, GROUPS)
    if summary.empty or int(summary["replicates"].max()) < 2:
        raise InputError(
            run_dir,
            None,
            "a baseline needs replicates (the run has one run per cell; set "
            "[run] replicates = 3 or more in the preset)",
        )
    return {
        "format": BASELINE_FORMAT,
        "preset": info.preset,
        "config_key": info.config_key,
        "config": info.config.model_dump(mode="json"),
        "tolerances": {
            "relative": DEFAULT_REL_TOL,
            "absolute_by_unit": DEFAULT_ABS_TOL,
            "per_metric": {},
            "alpha": DEFAULT_ALPHA,
        },
        "values": {_key(r): _stats(r) for _, r in summary.iterrows()},
    }


def config_differences(run: dict, baseline: dict, prefix: str = "config") -> list[str]:
    """``config.monocular: run has [...], baseline has [...]``, one line per setting that differs
    (nested tables and lists of tables field by field)."""
    out = []
    for name in sorted(set(run) | set(baseline)):
        field = f"{prefix}.{name}"
        r, b = run.get(name, "(not set)"), baseline.get(name, "(not set)")
        if r == b:
            continue
        if isinstance(r, dict) and isinstance(b, dict):
            out += config_differences(r, b, field)
        elif (
            isinstance(r, list) and isinstance(b, list) and len(r) == len(b) and all(isinstance(x, dict) for x in r + b)
        ):
            for k, (x, y) in enumerate(zip(r, b)):
                out += config_differences(x, y, f"{field}[{k}]")
        else:
            out.append(f"{field}: run has {json.dumps(r)}, baseline has {json.dumps(b)}")
    return out


def mismatch(info, baseline: Baseline) -> str:
    """Why the run cannot be compared with the baseline ("" when it can): what differs."""
    if baseline.preset == info.preset and baseline.config_key == info.config_key:
        return ""
    head = (
        f"different benchmark: baseline is preset {baseline.preset!r} (config {baseline.config_key}), run is "
        f"{info.preset!r} (config {info.config_key})"
    )
    if baseline.config is None:
        return (
            f"{head}; the baseline (format {baseline.format}) stores only the config key, not which settings "
            "differ (rewrite it with --update)"
        )
    diffs = config_differences(info.config.model_dump(mode="json"), baseline.config)
    if not diffs:
        return f"{head}; the settings are equal, only their keys differ (computed by another mocapbench version?)"
    return f"{head}: " + "; ".join(diffs)


def _floor(baseline: Baseline, metric: str, unit: str, value: float) -> float:
    tol = baseline.tolerances
    per = tol.per_metric.get(metric, MetricTolerance())
    absolute = per.absolute if per.absolute is not None else tol.absolute_by_unit.get(unit, 0.0)
    relative = per.relative if per.relative is not None else tol.relative
    return max(absolute, relative * abs(value))


def worse_p_value(worse: float, base: dict, now: dict) -> float:
    """One-sided p-value of a change ``worse`` (> 0: in the bad direction) of the mean under the
    hypothesis that both runs draw from one distribution (Welch, pooled replicate variances)."""
    from scipy.stats import t as student_t

    def side(stats):  # (variance of the mean, degrees of freedom of that variance)
        sd = stats.get("sd") or 0.0
        n = max(stats["n_runs"], 1)
        return sd * sd / n, max(stats["n_cells"] * (stats["replicates"] - 1), 0)

    (v_b, df_b), (v_n, df_n) = side(base), side(now)
    if v_b + v_n == 0.0:
        return 0.0 if worse > 0 else 1.0
    dof = (v_b + v_n) ** 2 / ((v_b**2 / df_b if df_b else 0.0) + (v_n**2 / df_n if df_n else 0.0) or math.inf)
    return float(student_t.sf(worse / math.sqrt(v_b + v_n), max(dof, 1.0)))


def compare(
    run_dir: str | Path, baseline: dict | Baseline, path: str | Path | None = None
) -> tuple[int, list[dict], str]:
    """(exit code, rows of what changed, reason when the code is 2). `baseline`: a baseline
    document (checked here; `path` names it in errors) or a `Baseline`."""
    baseline = parse_baseline(baseline, path)
    df, info = load_run(run_dir)
    reason = mismatch(info, baseline)
    if reason:
        return 2, [], f"{path}: {reason}" if path is not None else reason
    current = {_key(r): _stats(r) for _, r in summarize(df, GROUPS).iterrows()}
    df = main_matrix(df)  # the gate reads the main matrix only (sweep "")
    failed_methods = set(df.loc[df["status"] == "failed", "method"])
    alpha = baseline.tolerances.alpha / max(len(baseline.values), 1)
    rows, missing = [], []
    for key, stats in baseline.values.items():
        base = stats.model_dump()
        _, _, method, metric, _ = key.split(" | ")
        now = current.get(key)
        if now is None or base["value"] is None:
            if now is None and method in failed_methods:
                rows.append(
                    {
                        "key": key,
                        "baseline": base,
                        "run": None,
                        "unit": base["unit"],
                        "change": "regressed",
                        "why": "method runs now fail",
                    }
                )
            elif now is None:
                missing.append(key)
            continue
        value = now["value"]
        if value is None:
            rows.append(
                {
                    "key": key,
                    "baseline": base,
                    "run": now,
                    "unit": base["unit"],
                    "change": "regressed",
                    "why": "no finite value now",
                }
            )
            continue
        delta = value - base["value"]
        worse = -delta if base["higher_is_better"] else delta
        floor = _floor(baseline, metric, base["unit"], base["value"])
        p = worse_p_value(abs(worse), base, now)
        if abs(worse) > floor and p < alpha:
            change = "regressed" if worse > 0 else "improved"
            rows.append(
                {
                    "key": key,
                    "baseline": base,
                    "run": now,
                    "unit": base["unit"],
                    "change": change,
                    "why": f"{'worse' if worse > 0 else 'better'} by {abs(delta):.4g} > floor {floor:.4g}, "
                    f"p = {p:.2g} < {alpha:.2g}",
                }
            )
    if missing:
        return 2, rows, f"{len(missing)} baseline metrics missing from the run, e.g. {missing[0]}"
    return (1 if any(r["change"] == "regressed" for r in rows) else 0), rows, ""
