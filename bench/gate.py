"""The CI regression gate: compare a run with a committed baseline.

The baseline (``reports/baseline.json``) holds, per (track, observer, method, metric, group), the
mean value over the run's matrix with its unit and direction, plus the tolerances. A value
*regresses* when it moves in the bad direction by more than ``max(abs, rel x |baseline|)``
and *improves* when it moves the good way by as much. Exit codes: 0 pass, 1 regression
(or a method that now fails), 2 cannot compare (another preset or config, metrics missing).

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
from .errors import InputError
from .runner import load_run, summarize

#: Default tolerances: absolute, by unit (noise of one quick run across machines), and relative.
DEFAULT_ABS_TOL = {"mm": 1.0, "%": 1.0, "px": 0.05, "1/min": 10.0, "m/s²": 0.5, "mm/frame²": 0.5, "m/s³": 50.0,
                   "mm/s": 5.0, "mm/frame": 0.2, "degrees": 0.5}
DEFAULT_REL_TOL = 0.05
GROUPS = ("all", "torso", "legs", "arms")


def _key(row) -> str:
    return f"{row['track']} | {row['observer']} | {row['method']} | {row['metric']} | {row['group']}"


def baseline_from_run(run_dir: str | Path) -> dict:
    """A baseline document from a run folder."""
    df, info = load_run(run_dir)
    summary = summarize(df, GROUPS)
    return {
        "preset": info.get("preset"),
        "config_key": info.get("config_key"),
        "tolerances": {"relative": DEFAULT_REL_TOL, "absolute_by_unit": DEFAULT_ABS_TOL, "per_metric": {}},
        "values": {_key(r): {"value": None if not math.isfinite(r["value"]) else float(r["value"]),
                             "unit": r["unit"], "higher_is_better": bool(r["higher_is_better"])}
                   for _, r in summary.iterrows()},
    }


def _tolerance(baseline: dict, metric: str, unit: str, value: float) -> float:
    tol = baseline.get("tolerances", {})
    per = tol.get("per_metric", {}).get(metric, {})
    absolute = per.get("absolute", tol.get("absolute_by_unit", DEFAULT_ABS_TOL).get(unit, 0.0))
    relative = per.get("relative", tol.get("relative", DEFAULT_REL_TOL))
    return max(absolute, relative * abs(value))


def compare(run_dir: str | Path, baseline: dict) -> tuple[int, list[dict], str]:
    """(exit code, rows of what changed, reason when the code is 2)."""
    df, info = load_run(run_dir)
    if baseline.get("preset") != info.get("preset") or baseline.get("config_key") != info.get("config_key"):
        return 2, [], (f"different benchmark: baseline is preset {baseline.get('preset')!r} (config "
                       f"{baseline.get('config_key')}), run is {info.get('preset')!r} (config {info.get('config_key')})")
    current = {_key(r): r for _, r in summarize(df, GROUPS).iterrows()}
    failed_methods = set(df.loc[df["status"] == "failed", "method"])
    rows, missing = [], []
    for key, base in baseline["values"].items():
        track, observer, method, metric, group = key.split(" | ")
        now = current.get(key)
        if now is None or base["value"] is None:
            if now is None and method in failed_methods:
                rows.append({"key": key, "baseline": base["value"], "run": None, "unit": base["unit"],
                             "change": "regressed", "why": "method runs now fail"})
            elif now is None:
                missing.append(key)
            continue
        value = float(now["value"])
        delta = value - base["value"]
        worse = -delta if base["higher_is_better"] else delta
        tol = _tolerance(baseline, metric, base["unit"], base["value"])
        if not math.isfinite(value) or worse > tol:
            rows.append({"key": key, "baseline": base["value"], "run": value, "unit": base["unit"],
                         "change": "regressed", "why": f"worse by {abs(delta):.4g} > tolerance {tol:.4g}"})
        elif -worse > tol:
            rows.append({"key": key, "baseline": base["value"], "run": value, "unit": base["unit"],
                         "change": "improved", "why": f"better by {abs(delta):.4g} > tolerance {tol:.4g}"})
    if missing:
        return 2, rows, f"{len(missing)} baseline metrics missing from the run, e.g. {missing[0]}"
    return (1 if any(r["change"] == "regressed" for r in rows) else 0), rows, ""


def _cmd_gate(args) -> int:
    from rich.console import Console
    from rich.table import Table

    path = Path(args.baseline)
    if args.update:
        atomic_write_text(path, json.dumps(baseline_from_run(args.run), indent=1, sort_keys=True) + "\n")
        print(f"wrote baseline {path} from {args.run}")
        return 0
    try:
        baseline = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: no baseline (write one with --update)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}:{exc.lineno}: not valid JSON: {exc.msg}") from None
    if not isinstance(baseline, dict) or "values" not in baseline:
        raise InputError(f"{path}: not a mocapbench baseline (no 'values')")
    code, rows, reason = compare(args.run, baseline)
    if rows:
        table = Table(title=f"gate: {args.run} vs {path}")
        for col in ("change", "track | method | metric | group", "baseline", "run", "unit", "why"):
            table.add_column(col)
        for r in sorted(rows, key=lambda r: (r["change"] != "regressed", r["key"])):
            table.add_row(r["change"], r["key"], f"{r['baseline']:.4g}" if r["baseline"] is not None else "—",
                          f"{r['run']:.4g}" if r["run"] is not None else "—", r["unit"], r["why"])
        Console(width=max(140, Console().width)).print(table)
    verdict = {0: "PASS: no regression", 1: "FAIL: regression", 2: f"CANNOT COMPARE: {reason}"}[code]
    print(f"gate {verdict} ({len(baseline['values'])} baseline values, "
          f"{sum(r['change'] == 'regressed' for r in rows)} regressed, {sum(r['change'] == 'improved' for r in rows)} improved)")
    return code


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "gate", help="compare a run with a baseline; exit 1 on a regression (for CI)",
        description="Compare RUN (from `mocapbench run`) with a baseline: per (track, method, metric, joint group) "
        "the mean value, its direction and a tolerance (max of absolute-by-unit and relative; editable in the "
        "baseline file). Prints what regressed and improved. Exit 0 pass, 1 regression, 2 cannot compare "
        "(another preset or configuration, metrics missing). --update writes the baseline from RUN.")
    p.add_argument("run", help="run folder")
    p.add_argument("--baseline", default="reports/baseline.json", help="baseline file (default reports/baseline.json)")
    p.add_argument("--update", action="store_true", help="write the baseline from this run instead of comparing")
    p.set_defaults(func=_cmd_gate)
