"""The CI regression gate: compare a run's distributions with a committed baseline.

One run's number is one draw (another CPU's rounding moves a chaotic monocular solver's MPJPE
by several per cent), so the gate compares distributions, not values. The baseline
(``reports/baseline.json``) holds, per (track, observer, method, metric, group), the mean over
the run's matrix, its 95 % bootstrap interval, the replicate spread ``sd`` (the replicate
standard deviation pooled over cells, `bench.results`), the number of cells and replicates, the
unit and direction, plus the tolerances.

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

from .atomic import atomic_write_text
from .errors import InputError, read_json_file
from .results import SUMMARY_GROUPS, format_interval, load_run, summarize

#: Default floors: absolute, by unit (what is too small to matter), and relative.
DEFAULT_ABS_TOL = {"mm": 1.0, "%": 1.0, "px": 0.05, "1/min": 10.0, "m/s²": 0.5, "mm/frame²": 0.5, "m/s³": 50.0,
                   "mm/s": 5.0, "mm/frame": 0.2, "degrees": 0.5}
DEFAULT_REL_TOL = 0.05
#: Family-wise false-alarm level of the significance test (split over the keys).
DEFAULT_ALPHA = 0.05
GROUPS = SUMMARY_GROUPS
BASELINE_FORMAT = 2


def _key(row) -> str:
    return f"{row['track']} | {row['observer']} | {row['method']} | {row['metric']} | {row['group']}"


def _finite_or_none(value) -> float | None:
    value = float(value)
    return value if math.isfinite(value) else None


def _stats(row) -> dict:
    return {"value": _finite_or_none(row["value"]), "ci_low": _finite_or_none(row["ci_low"]),
            "ci_high": _finite_or_none(row["ci_high"]), "sd": _finite_or_none(row["within_sd"]),
            "n_runs": int(row["n_runs"]), "n_cells": int(row["n_cells"]), "replicates": int(row["replicates"]),
            "unit": row["unit"], "higher_is_better": bool(row["higher_is_better"])}


def baseline_from_run(run_dir: str | Path) -> dict:
    """A baseline document from a run folder (its cells must have replicates)."""
    df, info = load_run(run_dir)
    summary = summarize(df, GROUPS)
    if summary.empty or int(summary["replicates"].max()) < 2:
        raise InputError(run_dir, None, f"a baseline needs replicates (the run has one run per cell; set "
                         "[run] replicates = 3 or more in the preset)")
    return {
        "format": BASELINE_FORMAT,
        "preset": info.get("preset"),
        "config_key": info.get("config_key"),
        "tolerances": {"relative": DEFAULT_REL_TOL, "absolute_by_unit": DEFAULT_ABS_TOL, "per_metric": {},
                       "alpha": DEFAULT_ALPHA},
        "values": {_key(r): _stats(r) for _, r in summary.iterrows()},
    }


def _floor(baseline: dict, metric: str, unit: str, value: float) -> float:
    tol = baseline.get("tolerances", {})
    per = tol.get("per_metric", {}).get(metric, {})
    absolute = per.get("absolute", tol.get("absolute_by_unit", DEFAULT_ABS_TOL).get(unit, 0.0))
    relative = per.get("relative", tol.get("relative", DEFAULT_REL_TOL))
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
    dof = (v_b + v_n) ** 2 / ((v_b ** 2 / df_b if df_b else 0.0) + (v_n ** 2 / df_n if df_n else 0.0) or math.inf)
    return float(student_t.sf(worse / math.sqrt(v_b + v_n), max(dof, 1.0)))


def compare(run_dir: str | Path, baseline: dict) -> tuple[int, list[dict], str]:
    """(exit code, rows of what changed, reason when the code is 2)."""
    df, info = load_run(run_dir)
    if baseline.get("preset") != info.get("preset") or baseline.get("config_key") != info.get("config_key"):
        return 2, [], (f"different benchmark: baseline is preset {baseline.get('preset')!r} (config "
                       f"{baseline.get('config_key')}), run is {info.get('preset')!r} (config {info.get('config_key')})")
    if baseline.get("format") != BASELINE_FORMAT:
        return 2, [], (f"baseline format {baseline.get('format')!r}, this gate reads format {BASELINE_FORMAT} "
                       "(distributions); rewrite it with --update from a run with replicates")
    current = {_key(r): _stats(r) for _, r in summarize(df, GROUPS).iterrows()}
    failed_methods = set(df.loc[df["status"] == "failed", "method"])
    alpha = baseline.get("tolerances", {}).get("alpha", DEFAULT_ALPHA) / max(len(baseline["values"]), 1)
    rows, missing = [], []
    for key, base in baseline["values"].items():
        track, observer, method, metric, group = key.split(" | ")
        now = current.get(key)
        if now is None or base["value"] is None:
            if now is None and method in failed_methods:
                rows.append({"key": key, "baseline": base, "run": None, "unit": base["unit"],
                             "change": "regressed", "why": "method runs now fail"})
            elif now is None:
                missing.append(key)
            continue
        value = now["value"]
        if value is None:
            rows.append({"key": key, "baseline": base, "run": now, "unit": base["unit"], "change": "regressed",
                         "why": "no finite value now"})
            continue
        delta = value - base["value"]
        worse = -delta if base["higher_is_better"] else delta
        floor = _floor(baseline, metric, base["unit"], base["value"])
        p = worse_p_value(abs(worse), base, now)
        if abs(worse) > floor and p < alpha:
            change = "regressed" if worse > 0 else "improved"
            rows.append({"key": key, "baseline": base, "run": now, "unit": base["unit"], "change": change,
                         "why": f"{'worse' if worse > 0 else 'better'} by {abs(delta):.4g} > floor {floor:.4g}, "
                                f"p = {p:.2g} < {alpha:.2g}"})
    if missing:
        return 2, rows, f"{len(missing)} baseline metrics missing from the run, e.g. {missing[0]}"
    return (1 if any(r["change"] == "regressed" for r in rows) else 0), rows, ""


def _interval(stats: dict | None) -> str:
    if stats is None or stats.get("value") is None:
        return "—"
    nan = float("nan")
    low, high = stats.get("ci_low"), stats.get("ci_high")
    return format_interval(stats["value"], nan if low is None else low, nan if high is None else high, bracket=True)


def _cmd_gate(args) -> int:
    from rich.console import Console
    from rich.table import Table

    path = Path(args.baseline)
    if args.update:
        atomic_write_text(path, json.dumps(baseline_from_run(args.run), indent=1, sort_keys=True) + "\n")
        print(f"wrote baseline {path} from {args.run}")
        return 0
    baseline = read_json_file(path, "no baseline (write one with --update)")
    if not isinstance(baseline, dict) or "values" not in baseline:
        raise InputError(path, "values", "not a mocapbench baseline (no 'values')")
    code, rows, reason = compare(args.run, baseline)
    if rows:
        table = Table(title=f"gate: {args.run} vs {path} (mean [95 % interval])")
        for col in ("change", "track | observer | method | metric | group", "baseline", "run", "unit", "why"):
            table.add_column(col)
        for r in sorted(rows, key=lambda r: (r["change"] != "regressed", r["key"])):
            table.add_row(r["change"], r["key"], _interval(r["baseline"]), _interval(r["run"]), r["unit"], r["why"])
        Console(width=max(160, Console().width)).print(table)
    verdict = {0: "PASS: no regression", 1: "FAIL: regression", 2: f"CANNOT COMPARE: {reason}"}[code]
    print(f"gate {verdict} ({len(baseline['values'])} baseline values, "
          f"{sum(r['change'] == 'regressed' for r in rows)} regressed, {sum(r['change'] == 'improved' for r in rows)} improved)")
    return code


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "gate", help="compare a run with a baseline; exit 1 on a regression (for CI)",
        description="Compare RUN (from `mocapbench run`) with a baseline, per (track, observer, method, metric, joint "
        "group): a change regresses when the replicate spread does not explain it (one-sided Welch t-test on the "
        "pooled replicate variances, family-wise level alpha Bonferroni-split over the keys) and it exceeds the floor "
        "(max of absolute-by-unit and relative; both editable in the baseline file). Prints the baseline's and the "
        "run's mean and 95 %% interval for each flagged key. Exit 0 pass, 1 regression, 2 cannot compare (another "
        "preset or configuration, metrics missing). --update writes the baseline from RUN, which needs replicates.")
    p.add_argument("run", help="run folder")
    p.add_argument("--baseline", default="reports/baseline.json", help="baseline file (default reports/baseline.json)")
    p.add_argument("--update", action="store_true",
                   help="write the baseline from this run (one with replicates) instead of comparing")
    p.set_defaults(func=_cmd_gate)
