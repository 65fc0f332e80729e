"""Blind submission, as public leaderboards run it: tasks out without the truth, predictions in.

1. ``mocapbench export-tasks --preset P DIR`` builds the preset's datasets and observations
   (the maintainer's cache keeps the truth) and writes every task a method of the preset
   would get — once per (observations, cameras, seed), whatever the method — into
   ``DIR/tasks/<task_id>/`` in the task-folder format of `bench.taskformat` (``task.json``,
   ``observations.npz``, ``calibration.json``, ``initial_pose.npz``; for a rendered cell also
   its cameras' RGB-only frames, ``frames/`` and ``frames.json``, for video methods), with
   ``DIR/index.json`` listing them (task id, track, cameras, frames, fps, whether it has video;
   no truth).
2. The method author runs their method anywhere and returns ``DIR/predictions/<task_id>.npz``
   holding ``positions_m`` float[F, J, 3] (world, m; a NaN row = a frame given up). With this
   package installed, ``mocapbench solve-tasks DIR --method SPEC`` does exactly that (each task
   in the method's sealed worker).
3. ``mocapbench score DIR --preset P --method NAME --out RUN`` scores the predictions against the
   truth into a run folder like `mocapbench run`'s (results table, summary, run.json): for a
   shipped method the same table as ``mocapbench run --preset P --method NAME``. A task without a
   prediction, or with a malformed one, becomes that run's failure rows.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text, check_writable_dir
from .dataset import cache_dir, content_key
from .errors import InputError, read_json_file

INDEX_FORMAT = 1


def task_id(job) -> str:
    """The method-independent id of a job's task: its observations, cameras and seed."""
    return content_key("task", Path(job.observations_path).name, list(job.cameras), job.seed)


def _task_of(job, with_frames: bool = False):
    """(dataset, task) of a job, its task id the blind one; with_frames: the task carries a rendered
    cell's frames."""
    from .execute import job_task

    return job_task(job, task_id(job), with_frames)


def _jobs(preset: str, methods: list[str] | None, out: Path, cache):
    from .runner import build_jobs, expand_preset

    config = expand_preset(preset, methods)
    return config, build_jobs(config, out, cache_dir(cache))


def export_tasks(preset: str, out_dir: str | Path, cache=None) -> dict:
    """Write every task of `preset` (no truth) into out_dir; returns the index document."""
    from .taskformat import write_task

    out = Path(out_dir)
    try:
        check_writable_dir(out / "tasks")
    except OSError as exc:
        raise InputError(out, None, f"folder is not writable ({exc.strerror})") from None
    config, jobs = _jobs(preset, None, out, cache)
    entries: dict[str, dict] = {}
    for job in jobs:
        tid = task_id(job)
        if tid in entries:
            continue
        _, task = _task_of(job, with_frames=True)
        write_task(task, out / "tasks" / tid)
        entries[tid] = {
            "task_id": tid,
            "track": job.track,
            "cameras": len(job.cameras),
            "frames": task.num_frames,
            "fps": task.fps,
            "video": task.frames is not None,
        }
    index = {
        "format": INDEX_FORMAT,
        "preset": config.preset,
        "tasks": sorted(entries.values(), key=lambda e: e["task_id"]),
    }
    atomic_write_text(out / "index.json", json.dumps(index, indent=1) + "\n")
    return index


def solve_tasks(task_dir: str | Path, method: str, time_limit_s: float = 60.0, memory_limit_gb: float = 8.0) -> dict:
    """Run `method` on every exported task (sealed), writing ``predictions/<task_id>.npz``;
    returns {task_id: failure reason} for the tasks it did not answer."""
    from .plugins import get_method
    from .sealed import Limits, SealedMethod
    from .taskformat import read_task, write_prediction

    root = Path(task_dir)
    index = _read_index(root)
    requirements = get_method(method).requirements
    tasks = [(entry, read_task(root / "tasks" / entry["task_id"])) for entry in index["tasks"]]  # all read first:
    sealed = SealedMethod(method, Limits(time_limit_s, memory_limit_gb))  # a damaged task folder is named
    failures = {}
    (root / "predictions").mkdir(exist_ok=True)  # before a worker starts or anything is written
    try:
        for entry, task in tasks:
            has = {"has_initial_pose": task.initial_pose_m is not None, "has_frames": task.frames is not None}
            if not requirements.fits(task.num_cameras, **has)[0]:
                continue
            result = sealed.run(task)
            if result.positions_m is None:
                failures[entry["task_id"]] = result.reason
                continue
            path = write_prediction(root / "predictions", result.positions_m)
            path.replace(root / "predictions" / f"{entry['task_id']}.npz")
    finally:
        sealed.close()
    return failures


def _read_index(root: Path) -> dict:
    path = root / "index.json"
    index = read_json_file(path, "no task index (write one with `mocapbench export-tasks`)")
    if not isinstance(index, dict) or index.get("format") != INDEX_FORMAT or not isinstance(index.get("tasks"), list):
        raise InputError(path, "format", f"not a mocapbench task index (format {INDEX_FORMAT})")
    return index


def score(task_dir: str | Path, preset: str, method: str, run_dir: str | Path, cache=None):
    """Score ``task_dir/predictions`` as method `method` of `preset` into run_dir; returns the table."""
    from .dataset import save_npz_atomic
    from .plugins import get_method, values_problem
    from .results import results_frame
    from .rundir import run_info, write_run_json, write_tables
    from .scoring import failure_rows, score_prediction, shape_problem
    from .taskformat import prediction_bytes_bound, read_prediction

    root, run = Path(task_dir), Path(run_dir)
    _read_index(root)
    try:
        check_writable_dir(run)
    except OSError as exc:
        raise InputError(run, None, f"run folder is not writable ({exc.strerror})") from None
    t0 = time.perf_counter()
    config, jobs = _jobs(preset, [method], run, cache)
    version = get_method(method).version
    rows: list[dict] = []
    for job in jobs:
        job = replace(job, predictions_path=str(run / "predictions" / f"{job.job_id}.npz"))
        path = root / "predictions" / f"{task_id(job)}.npz"
        if not os.path.lexists(path):
            rows += failure_rows(job, version, f"no prediction submitted ({path.name})")
            continue
        dataset, task = _task_of(job)
        try:  # a regular file of bounded size only: a submission folder is untrusted input
            pos = read_prediction(path, prediction_bytes_bound(task.num_frames, task.num_joints))
        except ValueError as exc:
            rows += failure_rows(job, version, f"wrong output: {exc}")
            continue
        problem = shape_problem(pos, (task.num_frames, task.num_joints, 3)) or values_problem(pos)
        if problem:
            rows += failure_rows(job, version, f"bad submission: {problem}")
            continue
        save_npz_atomic(job.predictions_path, positions_m=pos.astype(np.float64))
        rows += score_prediction(job, version, dataset, task, pos)
    df = results_frame(rows)
    write_tables(run, df)
    write_run_json(run, run_info(config, jobs, df, {"total_s": time.perf_counter() - t0}, submission=str(root)))
    return df
