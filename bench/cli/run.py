"""``mocapbench run``: the benchmark matrix of a preset, into a results table."""

from __future__ import annotations

from ..cores import default_jobs
from ..dataset import cache_dir
from ..plan import expand_preset
from ..runner import run
from .argtypes import method_spec, non_negative_int, positive_int
from .checks import check_scheduler, writable_dir


def _cmd_run(args) -> int:
    if args.scheduler:
        check_scheduler(args.scheduler)
    writable_dir(args.out, "--out")
    writable_dir(cache_dir(args.cache), "--cache")
    if args.report:
        writable_dir(args.report, "--report")
    config = expand_preset(args.preset, args.method, args.add_method)
    from ..report.terminal import print_leaderboard

    df, info = run(
        config,
        args.out,
        args.cache,
        jobs=args.jobs,
        scheduler=args.scheduler,
        workers=args.workers,
        verify=args.verify,
        resume=args.resume,
    )
    from ..results import read_detector
    from ..rundir import read_run_info

    print_leaderboard(df, read_detector(args.out), read_run_info(args.out).config)
    if config.sweeps:
        from ..report.curves import print_sweeps

        print_sweeps(args.out)
    wall = info["wall_s"]
    kept = f", {info['resumed_jobs']} of them kept from the killed run" if info.get("resumed_jobs") else ""
    print(
        f"{len(info['jobs'])} method runs ({info['failures']} failed{kept}) in {wall['total_s']:.1f} s "
        f"(datasets {wall['dataset_s']:.1f} s, observations {wall['observe_s']:.1f} s, "
        f"methods+metrics {wall['methods_s']:.1f} s); results in {args.out}/results.parquet"
    )
    if args.report:
        from ..report import build_report

        paths = build_report(args.out, args.report)
        print("report: " + ", ".join(str(p) for p in paths))
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        help="run the benchmark matrix of a preset and write the results table",
        description="Expand a preset (scenes/presets/NAME.toml: clips x rigs x observers x seeds x methods) and "
        "run it: datasets and observations are cached by content in $MOCAPBENCH_CACHE (default .mocapbench/), "
        "every method run is isolated (a crash, bad output or time-out becomes failure rows). Writes "
        "OUT/results.parquet, OUT/results.csv (one row per run x metric x joint group, with units; columns in "
        "docs/results.md), "
        "OUT/detector.parquet (each frame observer's detections against the projected truth: error, misses, "
        "swaps, per rendered cell), OUT/summary.parquet, OUT/pairwise.parquet, OUT/run.json, failures/<job>.log "
        "for each failed run, and prints each track's board.",
    )
    p.add_argument("--preset", default="quick", help="preset name or TOML path (default: quick)")
    p.add_argument("--out", default=".mocapbench/runs/latest", help="run folder (default .mocapbench/runs/latest)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=default_jobs(),
        metavar="N",
        help="worker processes for the renders, detectors and method runs (default: one per core, "
        f"{default_jobs()} here; 1: everything in this process, one cell at a time)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="run method jobs on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 (cache and --out "
        "must be on storage every worker sees)",
    )
    p.add_argument(
        "--workers",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="run method jobs on a local Dask cluster of N worker processes",
    )
    p.add_argument(
        "--method",
        action="append",
        type=method_spec,
        metavar="SPEC",
        help="run only these methods (repeatable), e.g. --method dlt --method 'lowpass(dlt, 6)'",
    )
    p.add_argument(
        "--add-method",
        action="append",
        type=method_spec,
        metavar="SPEC",
        help="also run this method (repeatable), beside the preset's, on the tracks whose camera counts its "
        "requirements fit; not with --method. The run's config then differs from the preset's, so a gate "
        "baseline of the plain preset will not compare",
    )
    p.add_argument(
        "--verify",
        action="store_true",
        help="check every cached file against its manifest's SHA-256 (by default: sizes and that the "
        "ground truth reads whole and finite); a corrupt entry is rebuilt",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="restart a killed run on its --out folder: the method runs it finished (rows/<job>.json, same "
        "mocapbench and method version) are taken, not run again; renders and observations always resume "
        "from the cache. Without it every method runs",
    )
    p.add_argument(
        "--report",
        metavar="DIR",
        default=None,
        help="also write the leaderboard report (Markdown + HTML) into DIR, e.g. reports",
    )
    p.set_defaults(func=_cmd_run)
