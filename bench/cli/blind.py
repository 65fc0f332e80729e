"""``mocapbench export-tasks``, ``solve-tasks`` and ``score``: blind submission (`bench.blind`)."""

from __future__ import annotations

from pathlib import Path

from ..blind import SUBMISSION, TRACKS, declared_submission, export_tasks, read_submission, score, solve_tasks
from ..dataset import cache_dir
from ..errors import InputError
from .argtypes import method_spec, positive_float
from .checks import writable_dir


def _cmd_export(args) -> int:
    writable_dir(Path(args.dir) / "tasks", None)
    writable_dir(cache_dir(args.cache), "--cache")
    index = export_tasks(args.preset, args.dir, args.cache)
    print(
        f"wrote {len(index['tasks'])} tasks of preset {index['preset']} to {args.dir}/tasks "
        f"(index {args.dir}/index.json, manifest template {args.dir}/{SUBMISSION}); "
        f"return predictions as {args.dir}/predictions/<task_id>.npz with positions_m float[F, J, 3] (m); "
        "the format: docs/tasks.md"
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


def _method_of(args):
    """What `score` scores the predictions as: a declaration (flags, or the manifest) or an installed
    method's spec; InputError naming the flag otherwise. Nothing is written before it is known."""
    declared = args.version is not None or args.track is not None or args.video
    if args.manifest is not None and (args.method is not None or declared):
        raise InputError(None, "--manifest", "give the manifest or --method (with --version, --track), not both")
    if declared:
        missing = [
            flag
            for flag, v in (("--method", args.method), ("--version", args.version), ("--track", args.track))
            if v is None
        ]
        if missing:
            raise InputError(
                None, missing[0], "a method that is not installed is declared by --method, --version and --track"
            )
        return declared_submission(args.method, args.version, args.track, args.video)
    if args.method is not None:
        import argparse

        try:
            return method_spec(args.method)
        except argparse.ArgumentTypeError as exc:
            raise InputError(None, "argument --method", str(exc)) from None
    return read_submission(args.manifest if args.manifest is not None else Path(args.dir) / SUBMISSION)


def _cmd_score(args) -> int:
    from ..report.terminal import print_leaderboard

    method = _method_of(args)
    writable_dir(args.out, "--out")
    writable_dir(cache_dir(args.cache), "--cache")
    from ..rundir import read_run_info

    df = score(args.dir, args.preset, method, args.out, args.cache)
    print_leaderboard(df, config=read_run_info(args.out).config)
    print(f"results in {args.out}/results.parquet ({_failed_runs(df)} runs failed)")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "export-tasks",
        help="write a preset's tasks without ground truth (blind submission)",
        description="Build the preset's datasets and observations (the truth stays in the cache) "
        "and write every task a method would get into DIR/tasks/<task_id>/ (task.json, "
        "observations.npz, calibration.json, initial_pose.npz; a rendered cell's task also its "
        "cameras' RGB frames, frames/<camera>/<frame>.exr, indexed by frames.json) with "
        "DIR/index.json (each task's track, cameras, frames, fps, video, performer, observer) and a "
        f"submission manifest template DIR/{SUBMISSION} (kept when it is there). Predictions come "
        "back as DIR/predictions/<task_id>.npz (positions_m float[F, J, 3], m, NaN rows = frames "
        "given up) with the filled-in manifest; then `mocapbench score`. The format, for a method "
        "author: docs/tasks.md.",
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
        description="Score DIR/predictions (answers to `export-tasks` tasks; the tasks' frames/ and "
        "frames.json are for video methods) on the preset's matrix against the ground truth in the "
        f"cache, as the method DIR/{SUBMISSION} (or --manifest) declares: its name, version, track, "
        "whether it is a video method and which performers and observers it answers, so the method "
        "need not be installed here; or as declared by --method, --version and --track; or, with "
        "--method alone, as that installed method. Writes a run folder like `mocapbench run` "
        "(results table, summary, run.json) and prints the leaderboard. A task the method answers "
        "without a valid prediction (missing, malformed, not in metres) becomes that run's failure "
        "rows; a task the manifest's filters leave out is not scored. The format: docs/tasks.md.",
    )
    p.add_argument("dir", help="folder with tasks/, index.json, predictions/ and submission.toml")
    p.add_argument("--preset", default="quick", help="preset name or TOML path (default: quick)")
    p.add_argument(
        "--manifest",
        default=None,
        help=f"the submission manifest (default DIR/{SUBMISSION} when --method is not given)",
    )
    p.add_argument(
        "--method",
        default=None,
        help="the method the predictions are from: an installed method's spec (its track and version "
        "are read from it), or with --version and --track the name of one that is not installed",
    )
    p.add_argument("--version", default=None, help="the declared method's version (with --method and --track)")
    p.add_argument("--track", default=None, choices=TRACKS, help="the declared method's track")
    p.add_argument("--video", action="store_true", help="the declared method is a video method (tasks with frames)")
    p.add_argument("--out", default=".mocapbench/runs/submission", help="run folder to write")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_score)


def _failed_runs(df) -> int:
    """Method runs (one per job, not per metric row) that ended in a failure."""
    from ..results import RUN_KEYS

    runs = df.drop_duplicates(RUN_KEYS)
    return int((runs.status == "failed").sum())
