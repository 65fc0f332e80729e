"""``mocapbench perf``: time every stage and print throughput (the performance report)."""

from __future__ import annotations

import json

from ..atomic import atomic_write_text
from ..perf import perf_report
from .checks import writable_file


def _cmd_perf(args) -> int:
    from rich.console import Console
    from rich.table import Table

    if args.json:
        writable_file(args.json, "--json")
    rows = perf_report(args.preset, scaling=args.dask_scaling)
    table = Table(title="mocapbench perf (this machine; best of 3 for the micro-benchmarks)")
    for col, justify in (("stage", "left"), ("work", "right"), ("time (s)", "right"), ("throughput", "right")):
        table.add_column(col, justify=justify)
    for r in rows:
        rate = "—" if r["per_second"] is None else f"{r['per_second']:,.0f} {r['unit']}/s"
        table.add_row(r["stage"], f"{r['work']:,} {r['unit']}", f"{r['seconds']:.3f}", rate)
    Console(width=max(120, Console().width)).print(table)
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "perf",
        help="time every stage and print throughput (the performance report)",
        description="Run the preset cold (fresh cache) and time each stage: datasets and observations "
        "(camera-frames/s), each method's reconstruction and the scoring (frames/s); then method speed on a "
        "460-frame clip (frames/s; dlt also in points/s) and the metric suite on 10,000 frames (joint-frames/s) "
        "on one thread and on the default thread count.",
    )
    p.add_argument("--preset", default="quick", help="preset to time (default quick)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.add_argument(
        "--dask-scaling",
        action="store_true",
        help="also time the render stage (kick, stereo, 160x120, quick render preset) on started local "
        "Dask clusters of 1 and 2 workers and in-process, 3 interleaved rounds: best time and speed-ups "
        "(adds about 2 minutes)",
    )
    p.set_defaults(func=_cmd_perf)
