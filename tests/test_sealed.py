"""Sealed method runs: a method runs in its own sandboxed process, blind to the ground truth,
under limits it cannot lift; whatever it does becomes its own result rows."""

import shutil

import numpy as np
import pytest

from bench.conformance import conformance_task
from bench.plugins import get_method
from bench.results import RUN_KEYS
from bench.runner import expand_preset, run
from bench.sealed import Limits, SealedMethod
from bench.statistics import summarize
from bench.taskformat import read_task, write_task
from test_runner import write_preset

needs_bwrap = pytest.mark.skipif(
    shutil.which("bwrap") is None, reason="bubblewrap (bwrap) is not installed (make installs it as root)"
)


def test_a_task_folder_round_trips(tmp_path):
    task, _ = conformance_task(get_method("dlt"))
    back = read_task(write_task(task, tmp_path / "t"))
    assert np.array_equal(back.observations.uv_px, task.observations.uv_px, equal_nan=True)
    assert np.array_equal(back.initial_pose_m, task.initial_pose_m)
    assert back.skeleton.joint_names == task.skeleton.joint_names and back.fps == task.fps and back.seed == task.seed
    assert np.allclose(back.rig[0].K, task.rig[0].K)


def test_a_sealed_run_gives_the_in_process_answer_and_reuses_its_worker():
    method = get_method("dlt")
    task, _ = conformance_task(method)
    sealed = SealedMethod("dlt", Limits(time_s=60))
    try:
        first, second = sealed.run(task), sealed.run(task)
        assert first.reason == "" and np.array_equal(first.positions_m, method.reconstruct(task).positions_m)
        assert np.array_equal(second.positions_m, first.positions_m)
        pid = sealed._proc.pid
        sealed.run(task)
        assert sealed._proc.pid == pid  # one worker serves the method's tasks
    finally:
        sealed.close()


def test_an_allocation_past_the_memory_limit_is_stopped():
    task, _ = conformance_task(get_method("dlt"))
    sealed = SealedMethod("methods_for_tests:AllocatesTooMuch", Limits(time_s=60, memory_gb=2.0))
    try:
        result = sealed.run(task)
    finally:
        sealed.close()
    assert result.positions_m is None and "MemoryError" in result.reason


@pytest.fixture(scope="module")
def misbehaving_run(tmp_path_factory):
    """One in-process run (the default executor) of an honest method beside methods that exit their
    process, cancel their timer and cheat."""
    tmp = tmp_path_factory.mktemp("sealed")
    specs = [
        "seed-constraint-p0",
        "methods_for_tests:Hold",
        "methods_for_tests:ExitsProcess",
        "methods_for_tests:CancelsItsTimer",
        "methods_for_tests:ReadsTruthFromDisk",
        "methods_for_tests:ReadsTruthFromMemory",
    ]
    preset = write_preset(tmp, specs)
    preset.write_text(
        preset.read_text()
        .replace('rigs = ["mono-front", "stereo"]', 'rigs = ["mono-front"]')
        .replace("box_px = [1.0, 4.0]", "box_px = 1.0")
        .replace("time_limit_s = 10.0", "time_limit_s = 4.0")
    )
    df, info = run(expand_preset(str(preset)), tmp / "out", tmp / "cache")
    return tmp, df, info


@pytest.mark.slow
def test_exit_and_a_cancelled_timer_become_failure_rows_and_the_run_goes_on(misbehaving_run):
    _, df, _ = misbehaving_run
    failed = df[df.status == "failed"]
    reasons = dict(zip(failed.method, failed.reason))
    assert set(reasons) == {"methods_for_tests:ExitsProcess", "methods_for_tests:CancelsItsTimer"}
    assert "exited with code 1" in reasons["methods_for_tests:ExitsProcess"]
    assert "time limit" in reasons["methods_for_tests:CancelsItsTimer"]
    assert (df[df.method == "seed-constraint-p0"].status == "ok").all()


@pytest.mark.slow
@needs_bwrap
def test_the_cheats_score_like_an_honest_method_that_holds_the_first_pose(misbehaving_run):
    tmp, df, info = misbehaving_run
    s = summarize(df).set_index(["method", "metric"])["value"]
    hold = s[("methods_for_tests:Hold", "mpjpe")]
    for cheat in ("methods_for_tests:ReadsTruthFromDisk", "methods_for_tests:ReadsTruthFromMemory"):
        assert s[(cheat, "mpjpe")] == pytest.approx(hold, rel=1e-9), cheat  # found nothing: held the first pose
    assert hold > 100.0
    # ... while in the runner's own process both cheats would have won: the truth is there to find
    from bench.calibration import load_calibration_json
    from bench.dataset import load_dataset
    from bench.observe import Observations
    from bench.plugins import make_task

    job = next(j for j in info["jobs"] if j["method"] == "methods_for_tests:ReadsTruthFromDisk")
    dataset = load_dataset(job["dataset_dir"])
    task = make_task(
        Observations.load_npz(job["observations_path"]),
        load_calibration_json(job["task_rig_path"]),
        dataset.skeleton,
        dataset.bone_lengths_m,
        dataset.fps,
        job["seed"],
        dataset.positions_m[0],
        list(job["cameras"]),
    )
    for cheat in ("methods_for_tests:ReadsTruthFromDisk", "methods_for_tests:ReadsTruthFromMemory"):
        # (another test's cache in /tmp may hold the same clip computed with other rounding: to 1e-6 m)
        np.testing.assert_allclose(
            get_method(cheat).reconstruct(task).positions_m, dataset.positions_m, atol=1e-6, err_msg=cheat
        )


@pytest.mark.slow
def test_check_plugin_runs_the_method_sealed_under_the_same_limits(capsys):
    from bench.cli import main

    assert main(["check-plugin", "methods_for_tests:CancelsItsTimer", "--time-limit-s", "3"]) == 1
    out = capsys.readouterr().out
    assert "FAIL  runs" in out and "time limit" in out
    assert main(["check-plugin", "methods_for_tests:AllocatesTooMuch", "--memory-limit-gb", "2"]) == 1
    assert "MemoryError" in capsys.readouterr().out
    assert main(["check-plugin", "dlt"]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("method", ["dlt", "seed-constraint-p0", "taylor"])
def test_export_tasks_then_score_gives_the_run_table(tmp_path, method):
    """Blind submission: tasks without truth out, predictions in, the same table as `run`."""
    import json

    import pandas as pd

    from bench.cli import main

    preset = write_preset(tmp_path, ["seed-constraint-p0"])
    preset.write_text(preset.read_text().replace("box_px = [1.0, 4.0]", "box_px = 1.0"))
    cache = tmp_path / "cache"
    assert (
        main(
            ["run", "--preset", str(preset), "--method", method, "--out", str(tmp_path / "run"), "--cache", str(cache)]
        )
        == 0
    )
    tasks = tmp_path / "tasks"
    assert main(["export-tasks", str(tasks), "--preset", str(preset), "--cache", str(cache)]) == 0
    index = json.loads((tasks / "index.json").read_text())
    assert index["tasks"] and all((tasks / "tasks" / t["task_id"] / "task.json").exists() for t in index["tasks"])
    assert not list(tasks.rglob("gt.npz"))  # no truth leaves with the tasks
    assert main(["solve-tasks", str(tasks), "--method", method]) == 0
    # one submitted task is missing: that run's rows are failures, the others score
    assert (
        main(
            [
                "score",
                str(tasks),
                "--preset",
                str(preset),
                "--method",
                method,
                "--out",
                str(tmp_path / "scored"),
                "--cache",
                str(cache),
            ]
        )
        == 0
    )
    ran = pd.read_parquet(tmp_path / "run" / "results.parquet")
    scored = pd.read_parquet(tmp_path / "scored" / "results.parquet")
    pd.testing.assert_frame_equal(ran, scored)
    first = sorted((tasks / "predictions").glob("*.npz"))[0]
    first.unlink()
    assert (
        main(
            [
                "score",
                str(tasks),
                "--preset",
                str(preset),
                "--method",
                method,
                "--out",
                str(tmp_path / "short"),
                "--cache",
                str(cache),
            ]
        )
        == 0
    )
    short = pd.read_parquet(tmp_path / "short" / "results.parquet")
    failed = short[short.status == "failed"]
    assert len(failed) == 1 and failed.reason.iloc[0].startswith(f"no prediction submitted ({first.name})")
    runs = RUN_KEYS
    assert short.drop_duplicates(runs).shape[0] == ran.drop_duplicates(runs).shape[0]  # every run has its rows


def test_work_folders_of_dead_processes_are_swept(tmp_path):
    """A worker's folder is named after its owner; a process killed before cleaning up leaves one
    that the next sealed method removes."""
    import subprocess
    import sys
    import tempfile
    from pathlib import Path

    code = "import os; from bench.sealed import SealedMethod; m = SealedMethod('dlt'); print(m.root); os._exit(0)"
    root = Path(subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip())
    assert root.is_dir() and root.parent == Path(tempfile.gettempdir())
    SealedMethod("dlt").close()
    assert not root.exists()


def test_only_the_status_fields_the_runner_reads_go_up_flat_and_capped():
    """The method's process can write its status file: nesting, other types and long strings stop
    at the courier (a nested reason used to reach the runner's json.loads and str())."""
    from bench.sealed import REASON_CHARS, flat_status

    nested = [[[1]]] * 3
    raw = {"status": "ok", "reason": nested, "method_s": True, "traceback": "x" * 20000, "bytes": 10**12}
    assert flat_status(raw) == {"status": "ok", "traceback": "x" * 8000}
    raw = {"status": ["ok"], "reason": "r" * 10**5, "method_s": float("nan")}
    assert flat_status(raw) == {"status": "error", "reason": "r" * (8 * REASON_CHARS)}
    assert flat_status({"status": "ok", "method_s": 1})["method_s"] == 1.0
    with pytest.raises(ValueError):
        flat_status([1])
