"""``mocapbench export-tasks``, ``solve-tasks`` and ``score``: blind submission (`bench.blind`)."""

from __future__ import annotations

from pathlib import Path

from ..blind import export_tasks, score, solve_tasks
from ..dataset import cache_dir
from .argtypes import method_spec, positive_float
from .checks import writable_dir


def _cmd_export(args) -> int:
    writable_dir(Path(args.dir) / "tasks", None)
    writable_dir(cache_dir(args.cache), "--cache")
    index = export_tasks(args.preset, args.dir, args.cache)
    print(
        f"wrote {len(index['tasks'])} tasks of preset {index['preset']} to {args.dir}/tasks "
        f"(index {args.dir}/index.json); "
        f"return predictions as {args.dir}/predictions/<task_id>.npz with positions_m float[F, J, 3] (m)"
    )
    return 0


def _cmd_solve(args) -> int:
    if (Path(args.dir) / "index.json").is_file():  # else solve_tasks says there is no task index
        writable_dir(Path(args.dir) / "predictions", None)
    failures = solve_tasks(args.dir, args.method, args.time_limit_s, args.memory_limit_gb)
    for tid, reason in sorted(failures.items()):
        print(f"{tid}: {reason}")
    print(f"predictions in {args.dir}/predictions ({len(failures)} tasks failed)")
    return 0


def _cmd_score(args) -> int:
    from ..report.terminal import print_leaderboard

    writable_dir(args.out, "--out")
    writable_dir(cache_dir(args.cache), "--cache")
    from ..rundir import read_run_info

    df = score(args.dir, args.preset, args.method, args.out, args.cache)
    print_leaderboard(df, config=read_run_info(args.out).config)
    print(f"results in {args.out}/results.parquet ({_failed_runs(df)} runs failed)")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "export-tasks",
        help="write a preset's tasks without ground truth (blind submission)",
        description="Build the preset's datasets and observations (the truth stays in the cache) "
        "and write every task a method would get into DIR/tasks/<task_id>/ (task.json, "
        "observations.npz, calibration.json, initial_pose.npz) with DIR/index.json. Predictions "
        "come back as DIR/predictions/<task_id>.npz (positions_m float[F, J, 3], m, NaN rows = "
        "frames given up); then `mocapbench score`.",
    )
    p.add_argument("dir", help="folder to write the tasks into")
    p.add_argument("--preset", default="quick", help="preset name or TOML path (default: quick)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_export)
    p = subparsers.add_parser(
        "solve-tasks",
        help="run an installed method on exported tasks (sealed)",
        description="Run METHOD on every task of DIR (from `export-tasks`) it fits, each in the "
        "method's sandboxed worker, and write DIR/predictions/<task_id>.npz.",
    )
    p.add_argument("dir", help="folder written by `mocapbench export-tasks`")
    p.add_argument("--method", required=True, type=method_spec, help="method spec, e.g. dlt")
    p.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=60.0,
        help="CPU-time limit per task, s, for the whole process tree (default 60; a wall-time backstop of 5x "
        "that stops a method that sleeps)",
    )
    p.add_argument(
        "--memory-limit-gb",
        type=positive_float,
        default=8.0,
        help="memory limit, GB: the process tree (cgroup) or else each process (default 8)",
    )
    p.set_defaults(func=_cmd_solve)
    p = subparsers.add_parser(
        "score",
        help="score submitted predictions against the truth (blind submission)",
        description="Score DIR/predictions (answers to `export-tasks` tasks) as METHOD on the "
        "preset's matrix against the ground truth in the cache; writes a run folder like "
        "`mocapbench run` (results table, summary, run.json) and prints the leaderboard. A task "
        "without a valid prediction becomes that run's failure rows.",
    )
    p.add_argument("dir", help="folder with tasks/, index.json and predictions/")
    p.add_argument("--preset", default="quick", help="preset name or TOML path (default: quick)")
    p.add_argument(
        "--method",
        required=True,
        type=method_spec,
        help="the method the predictions are from (its spec: its track and version are read from it)",
    )
    p.add_argument("--out", default=".mocapbench/runs/submission", help="run folder to write")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_score)


def _failed_runs(df) -> int:
    """Method runs (one per job, not per metric row) that ended in a failure."""
    from ..results import RUN_KEYS

    runs = df.drop_duplicates(RUN_KEYS)
    return int((runs.status == "failed").sum())
