"""``mocapbench gate``: compare a run with a baseline; exit 1 on a regression (for CI)."""

from __future__ import annotations

import json
from pathlib import Path

from ..atomic import atomic_write_text
from ..board import display_unit, format_interval
from ..gate import baseline_from_run, compare, ignored_differences, load_baseline, parse_baseline
from ..rundir import read_run_info
from .checks import writable_file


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
        writable_file(path, "--baseline")
        atomic_write_text(path, json.dumps(baseline_from_run(args.run), indent=1, sort_keys=True) + "\n")
        print(f"wrote baseline {path} from {args.run}")
        return 0
    baseline = load_baseline(path)
    code, rows, reason = compare(args.run, baseline, path)
    if code != 2:
        for line in ignored_differences(read_run_info(args.run), parse_baseline(baseline, path)):
            print(f"gate: not compared (a rerun may change it): {line}")
    if rows:
        table = Table(title=f"gate: {args.run} vs {path} (mean [95 % interval])")
        for col in ("change", "track | condition | method | metric | group", "baseline", "run", "unit", "why"):
            table.add_column(col)
        for r in sorted(rows, key=lambda r: (r["change"] != "regressed", r["key"])):
            table.add_row(
                r["change"], r["key"], _interval(r["baseline"]), _interval(r["run"]), display_unit(r["unit"]), r["why"]
            )
        Console(width=max(160, Console().width)).print(table)
    verdict = {0: "PASS: no regression", 1: "FAIL: regression", 2: f"CANNOT COMPARE: {reason}"}[code]
    print(
        f"gate {verdict} ({len(baseline['values'])} baseline values, "
        f"{sum(r['change'] == 'regressed' for r in rows)} regressed, "
        f"{sum(r['change'] == 'improved' for r in rows)} improved)"
    )
    return code


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "gate",
        help="compare a run with a baseline; exit 1 on a regression (for CI)",
        description="Compare RUN (from `mocapbench run`) with a baseline, per (track, condition, method, metric, "
        "joint group): a change is flagged when the replicate spread does not explain it (a t-test paired per cell, "
        "and per seed where the seeds are the baseline's; false alarms controlled over all keys at level alpha by "
        "Benjamini-Bogomolov selection over the (track, method) families) and it exceeds the floor (max of "
        "absolute-by-unit and relative, and one step of the metric where the baseline's SD is 0; editable in the "
        "baseline file). A rerun with other seeds or another replicate count is comparable; the gate names those "
        "fields. Prints the baseline's and the run's mean and 95 % interval for each flagged key. Exit 0 pass, 1 "
        "regression, 2 cannot compare (another preset or configuration, metrics missing). --update writes the "
        "baseline from RUN, which needs replicates. Details: docs/statistics.md.",
    )
    p.add_argument("run", help="run folder")
    p.add_argument("--baseline", default="reports/baseline.json", help="baseline file (default reports/baseline.json)")
    p.add_argument(
        "--update",
        action="store_true",
        help="write the baseline from this run (one with replicates) instead of comparing",
    )
    p.set_defaults(func=_cmd_gate)
