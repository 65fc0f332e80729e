"""``mocapbench perf``: time every stage and print throughput (the performance report)."""

from __future__ import annotations

import json

from ..atomic import atomic_write_text
from ..cores import default_jobs, usable_cores
from ..perf import perf_report
from .argtypes import positive_int
from .checks import writable_file


def _cmd_estimate(args) -> int:
    """``--estimate PRESET``: the predicted wall time, nothing of the preset run."""
    from rich.console import Console
    from rich.table import Table

    from ..estimate import estimate

    rows, total_s, work, costs = estimate(args.estimate, jobs=args.jobs)
    table = Table(title=f"mocapbench perf --estimate {args.estimate} (this machine, --jobs {args.jobs})")
    for col, justify in (("stage", "left"), ("units", "right"), ("unit cost (s)", "right"), ("predicted (s)", "right")):
        table.add_column(col, justify=justify)
    for r in rows:
        table.add_row(r.stage, f"{r.units:,} {r.unit}", f"{r.unit_cost_s:.4f}", f"{r.predicted_s:.1f}")
    table.add_row("total (wall)", f"{len(work.jobs):,} method runs", "", f"{total_s:.1f}", style="bold")
    Console(width=max(120, Console().width)).print(table)
    if args.jobs > 1:
        processes = min(args.jobs, usable_cores())
        model = (
            f"pool model: max(main process: datasets + oracle, pool work / {processes} processes); every pool "
            "process starts its own sealed worker per method"
        )
    else:
        model = "serial model (--jobs 1): the stages run one after another in one process, so the total is their sum"
    print(
        f"predicted wall time: {total_s:.1f} s ({total_s / 60:.1f} min). {model}. Unit costs: fixed cost per item "
        f"+ cost per unit, fitted to probes of the preset's own settings (measured in {costs.probe_s:.0f} s); "
        "writing the tables and the report are not counted; a loaded machine runs slower."
    )
    return 0


def _cmd_render_configs(args) -> int:
    """``--render-configs``: speed, image quality and detector error of each render configuration."""
    from rich.console import Console
    from rich.table import Table

    from ..perf_render import FRAMES_S, OLD, REFERENCE_SPP, render_configurations

    if args.json:
        writable_file(args.json, "--json")
    rows = render_configurations(progress=lambda text: print(text, flush=True))
    table = Table(
        title=f"render configurations: the walk's first {FRAMES_S[1] - FRAMES_S[0]:.1f} s, mono-front 320x240, "
        f"sensor off, against {REFERENCE_SPP} spp of the same sub-frames"
    )
    columns = (
        "body",
        "configuration",
        "ms / camera-frame",
        "speed-up",
        "PSNR (dB)",
        "SSIM",
        "detector",
        "error vs truth, median / p95 (px)",
        "shift vs reference, median / p95 (px)",
    )
    for col in columns:
        table.add_column(col, justify="left" if col in ("body", "configuration", "detector") else "right")
    for r in rows:
        table.add_row(
            r["body"],
            r["label"],
            f"{r['ms_per_camera_frame']:.0f}",
            f"{r['speedup']:.2f}x",
            f"{r['psnr_db']:.2f}",
            f"{r['ssim']:.4f}",
            r["detector"],
            f"{r['truth_median_px']:.2f} / {r['truth_p95_px']:.2f}",
            f"{r['shift_median_px']:.2f} / {r['shift_p95_px']:.2f} ({r['reported']} kp)",
        )
    Console(width=max(170, Console().width)).print(table)
    print(
        "error vs truth: the detector table's (markers: the LED-derived joints; mediapipe: COCO-17). "
        f"speed-up: over the body's '{OLD}' row. Equal quality is the detector's: a configuration whose detector "
        "shift is no larger than the old row's gives the detector the same data."
    )
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=2) + "\n")
    return 0


def _cmd_perf(args) -> int:
    from rich.console import Console
    from rich.table import Table

    if args.estimate:
        return _cmd_estimate(args)
    if args.render_configs:
        return _cmd_render_configs(args)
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
        "--estimate",
        metavar="PRESET",
        help="instead: predict PRESET's wall time (a name in scenes/presets/ or a path) on this machine, before "
        "running it: its work units counted from the plan, each stage's unit cost measured on short probes "
        "(about a minute); prints stage, units, unit cost and predicted seconds",
    )
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=default_jobs(),
        metavar="N",
        help="with --estimate: the `mocapbench run --jobs` to predict for (default: one per core, as run's, "
        f"{default_jobs()} here)",
    )
    p.add_argument(
        "--render-configs",
        action="store_true",
        help="instead: render the walk through mono-front at 320x240 with each render configuration (the old "
        "64 spp / 4 sub-frames, the leaderboard's per-body settings, OIDN on and off) and against a 1024-spp "
        "reference print ms per camera-frame, the speed-up over the old setting, PSNR and SSIM, and the "
        "detector's error and shift (LED markers on the capsules, MediaPipe on the human; median and p95 px); about 7 "
        "minutes",
    )
    p.add_argument(
        "--dask-scaling",
        action="store_true",
        help="also time the render stage (kick, stereo, 160x120, quick render preset) on started local "
        "Dask clusters of 1 and 2 workers and in-process, 3 interleaved rounds: best time and speed-ups "
        "(adds about 2 minutes)",
    )
    p.set_defaults(func=_cmd_perf)
