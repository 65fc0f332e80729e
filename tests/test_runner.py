import json
import os

import pandas as pd
import pytest

from bench.cli import main
from bench.errors import InputError
from bench.gate import baseline_from_run, compare
from bench.results import RESULT_COLUMNS
from bench.runner import expand_preset, run
from bench.statistics import summarize

PRESET = """
description = "test: one clip, a mono and a stereo rig, tiny images"
clips = ["walk"]
rigs = ["mono-front", "stereo"]
[camera]
width_px = 160
height_px = 120
[observer]
box_px = [1.0, 4.0]
noise_px = 0.0
occlusion = "flag"
[methods]
monocular = {mono}
multiview = ["dlt"]
[run]
replicates = 2
# honest methods use up to ~0.1 s of CPU per task: room for a loaded machine (the limit tests set their own)
time_limit_s = 10.0
"""


def write_preset(tmp_path, mono=("seed-constraint-p0",), name="p.toml"):
    path = tmp_path / name
    path.write_text(PRESET.format(mono=json.dumps(list(mono))))
    return path


@pytest.fixture(scope="module")
def small_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    config = expand_preset(str(write_preset(tmp)))
    df, info = run(config, tmp / "out", tmp / "cache")
    return tmp, config, df, info


def test_matrix_runs_methods_where_they_fit(small_run):
    _, config, df, info = small_run
    assert list(df.columns) == RESULT_COLUMNS
    runs = df.drop_duplicates(["track", "rig", "cameras", "box_px", "noise_px", "method"])
    # seed-constraint-p0 (monocular) on the first camera of both rigs, dlt only on the stereo rig; 2 box sizes
    assert sorted(zip(runs.track, runs.rig, runs.method)) == sorted(
        [("monocular", "mono-front", "seed-constraint-p0")] * 2
        + [("monocular", "stereo", "seed-constraint-p0")] * 2
        + [("multi-view", "stereo", "dlt")] * 2
    )
    # the oracle's levels as numeric settings columns
    assert set(zip(df.box_px, df.noise_px)) == {(1.0, 0.0), (4.0, 0.0)}
    assert (df.dropout == 0).all() and (df.focal_error_pct == 0).all() and (df.translation_error_mm == 0).all()
    assert (df.sweep == "").all() and df.sweep_value.isna().all()
    assert not {"clip", "group", "level"} & set(df.columns)
    assert (df.clip_name == "walk").all() and len(df[df.clip_name == "walk"]) == len(df)
    assert (df.status == "ok").all()
    mpjpe = df[(df.metric == "mpjpe") & (df.joint_group == "all")]
    assert (mpjpe.unit == "mm").all() and mpjpe.value.between(0, 1000).all()
    assert all(unit.isascii() for unit in set(df.unit)) and "m/s^2" in set(df.unit)  # ASCII units in the data
    assert set(info["wall_s"]) == {"dataset_s", "observe_s", "methods_s", "total_s"}


@pytest.mark.slow
def test_same_seed_gives_byte_identical_tables_and_the_cache_is_reused(small_run, tmp_path):
    tmp, config, df, info = small_run
    before = sorted(p.name for p in (tmp / "cache" / "datasets").iterdir())
    df2, info2 = run(config, tmp_path / "again", tmp / "cache")
    assert sorted(p.name for p in (tmp / "cache" / "datasets").iterdir()) == before
    assert (tmp_path / "again" / "results.parquet").read_bytes() == (tmp / "out" / "results.parquet").read_bytes()
    assert (tmp_path / "again" / "results.csv").read_bytes() == (tmp / "out" / "results.csv").read_bytes()
    # cached stages take a fraction of building them
    assert info2["wall_s"]["dataset_s"] < info["wall_s"]["dataset_s"]


@pytest.mark.slow
def test_process_pool_gives_the_same_table(small_run, tmp_path):
    tmp, config, _, _ = small_run
    run(config, tmp_path / "pool", tmp / "cache", jobs=2)
    assert (tmp_path / "pool" / "results.csv").read_bytes() == (tmp / "out" / "results.csv").read_bytes()


@pytest.mark.slow
def test_broken_methods_cost_only_their_own_rows(small_run, tmp_path):
    tmp, _, good, _ = small_run
    broken = [
        "methods_for_tests:Raises",
        "methods_for_tests:WrongShape",
        "methods_for_tests:Garbage",
        "methods_for_tests:Sleeps",
    ]
    preset = write_preset(tmp_path, ["seed-constraint-p0", *broken])
    # a limit test: Sleeps (30 s) must outlast the wall-time backstop, 5x a 2 s limit
    preset.write_text(preset.read_text().replace("time_limit_s = 10.0", "time_limit_s = 2.0"))
    config = expand_preset(str(preset))
    df, info = run(config, tmp_path / "out", tmp / "cache", jobs=2)
    failed = df[df.status == "failed"]
    assert set(failed.method) == set(broken)
    reasons = dict(zip(failed.method, failed.reason))
    assert "RuntimeError: boom" in reasons["methods_for_tests:Raises"]
    assert "wrong output" in reasons["methods_for_tests:WrongShape"]
    assert "Inf" in reasons["methods_for_tests:Garbage"]
    assert "time limit" in reasons["methods_for_tests:Sleeps"]
    ok = df[df.status == "ok"].reset_index(drop=True)
    pd.testing.assert_frame_equal(ok, good.reset_index(drop=True))  # the good rows are untouched
    assert info["failures"] == len(failed)


@pytest.mark.slow
def test_failed_runs_show_in_the_summary(tmp_path, small_run):
    tmp = small_run[0]
    config = expand_preset(str(write_preset(tmp_path, ["methods_for_tests:Raises", "methods_for_tests:Hold"])))
    df, _ = run(config, tmp_path / "out", tmp / "cache")
    s = summarize(df)
    fail = s[(s.metric == "runs_failed") & (s.box_px == 1)].set_index("method")["value"]
    assert fail["methods_for_tests:Raises"] == 100.0 and fail["methods_for_tests:Hold"] == 0.0


@pytest.mark.slow
def test_a_method_that_gives_up_after_frame_zero_ranks_last(tmp_path, small_run):
    """Failed frames are never free: held at the last answered pose, they are scored; and a method
    below the coverage threshold ranks after every method above it (taylor's extrapolation is worse
    than standing still, yet it answers every frame)."""
    from bench.board import leaderboard

    tmp = small_run[0]
    config = expand_preset(
        str(write_preset(tmp_path, ["seed-constraint-p0", "taylor", "methods_for_tests:FrameZeroOnly"]))
    )
    df, _ = run(config, tmp_path / "out", tmp / "cache")
    board = leaderboard(summarize(df), "monocular")
    assert board.methods[-1] == "methods_for_tests:FrameZeroOnly"
    assert board.rank_worst["methods_for_tests:FrameZeroOnly"] == len(board.methods)
    s = summarize(df)
    s = s[s.box_px == 1].set_index(["method", "metric"])  # the board's condition: 1-px boxes
    assert s.loc[("methods_for_tests:FrameZeroOnly", "mpjpe_answered"), "value"] == pytest.approx(0.0, abs=1e-9)
    assert s.loc[("methods_for_tests:FrameZeroOnly", "coverage"), "value"] < 5.0
    # the held pose is scored: far from the 0 mm of its one answered frame, worse than seed-constraint-p0
    assert (
        s.loc[("methods_for_tests:FrameZeroOnly", "mpjpe"), "value"] > s.loc[("seed-constraint-p0", "mpjpe"), "value"]
    )


def test_bad_presets_are_user_errors(tmp_path):
    bad = write_preset(tmp_path, ["no-such-method"])
    with pytest.raises(InputError, match=r"p\.toml: methods\.monocular\[0\]: 'no-such-method': unknown method"):
        expand_preset(str(bad))
    text = PRESET.format(mono='["dlt"]').replace("[methods]", "[methods]\nmonocular_cameras = 'some'")
    (tmp_path / "b.toml").write_text(text)
    with pytest.raises(InputError, match="monocular_cameras"):
        expand_preset(str(tmp_path / "b.toml"))


@pytest.mark.slow
def test_gate_passes_on_a_rerun_and_fails_when_a_shipped_method_gets_worse(small_run, tmp_path, monkeypatch):
    tmp, config, _, _ = small_run
    baseline = baseline_from_run(tmp / "out")
    code, rows, _ = compare(tmp / "out", baseline)
    assert code == 0 and not [r for r in rows if r["change"] == "regressed"]

    # the same run with dlt's code made 3 cm noisier (its jobs re-run as methods_for_tests:NoisyDLT)
    from dataclasses import replace

    from bench.results import results_frame, write_results
    from bench.rundir import load_run
    from bench.runner import run_job

    df, info = load_run(tmp / "out")
    worse = tmp_path / "worse"
    worse.mkdir()
    (worse / "run.json").write_text((tmp / "out" / "run.json").read_text())
    redo = [j for j in info.jobs if j.method == "dlt"]
    rows = [
        dict(r, method="dlt")
        for job in redo
        for r in run_job(
            replace(job, method="methods_for_tests:NoisyDLT", predictions_path=str(worse / f"{job.job_id}.npz"))
        )[0]
    ]
    write_results(results_frame(df[df["method"] != "dlt"].to_dict("records") + rows), worse)
    code, rows, _ = compare(tmp_path / "worse", baseline)
    assert code == 1
    regressed = {r["key"] for r in rows if r["change"] == "regressed"}
    assert "multi-view | oracle box_px=1 noise_px=0 | dlt | mpjpe | all" in regressed
    assert "multi-view | oracle box_px=4 noise_px=0 | dlt | mpjpe | all" in regressed  # each condition its own key
    assert not [k for k in regressed if "| dlt |" not in k]


def test_gate_cannot_compare_another_preset(small_run, tmp_path):
    tmp, _, _, _ = small_run
    baseline = baseline_from_run(tmp / "out")
    baseline["preset"] = "standard"
    assert compare(tmp / "out", baseline)[0] == 2
    baseline = baseline_from_run(tmp / "out")
    baseline["values"]["multi-view | oracle box_px=1 noise_px=0 | dlt | no_such_metric | all"] = dict(
        baseline["values"]["multi-view | oracle box_px=1 noise_px=0 | dlt | mpjpe | all"]
    )
    code, _, reason = compare(tmp / "out", baseline)
    assert code == 2 and "missing" in reason


def test_gate_cli_exit_codes_and_update(small_run, tmp_path, capsys):
    tmp = small_run[0]
    base = tmp_path / "baseline.json"
    assert main(["gate", str(tmp / "out"), "--baseline", str(base), "--update"]) == 0
    assert main(["gate", str(tmp / "out"), "--baseline", str(base)]) == 0
    assert "PASS" in capsys.readouterr().out
    doc = json.loads(base.read_text())
    key = "multi-view | oracle box_px=1 noise_px=0 | dlt | mpjpe | all"
    doc["values"][key]["value"] /= 2  # the baseline was twice as good
    for cell in doc["values"][key]["cells"].values():
        cell["values"] = [v / 2 for v in cell["values"]]
    base.write_text(json.dumps(doc))
    assert main(["gate", str(tmp / "out"), "--baseline", str(base)]) == 1
    assert "regressed" in capsys.readouterr().out
    assert main(["gate", str(tmp / "out"), "--baseline", str(tmp_path / "none.json")]) == 2


@pytest.mark.slow
def test_ctrl_c_leaves_no_half_written_file(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    preset = write_preset(tmp_path, ["methods_for_tests:Sleeps"])
    preset.write_text(preset.read_text().replace("time_limit_s = 10.0", "time_limit_s = 60.0"))
    # faulthandler: a run that does not stop is made to print every thread's stack (below)
    env = dict(os.environ, PYTHONPATH=str(os.path.dirname(__file__)), PYTHONFAULTHANDLER="1")
    out, cache = tmp_path / "out", tmp_path / "cache"
    proc = subprocess.Popen(
        [sys.executable, "-m", "bench.cli", "run", "--preset", str(preset), "--out", str(out), "--cache", str(cache)],
        env=env,
        stderr=subprocess.PIPE,
        text=True,
        # As a terminal's foreground job has it. A shell without job control starts background jobs
        # (a CI script run with `&`) with SIGINT ignored, and Python then never raises KeyboardInterrupt.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
        start_new_session=True,  # its own process group: what is left of it after it exits is seen
    )
    deadline = time.time() + 60
    while not list(cache.glob("observations/*.npz")) and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(1.0)  # inside the sleeping methods now (the default run: a pool, one per core)
    interrupted = time.monotonic()
    proc.send_signal(signal.SIGINT)  # to the main process only: it stops the pool's work itself
    try:
        code = proc.wait(timeout=60)
    except subprocess.TimeoutExpired:  # say where it hangs: SIGABRT makes faulthandler dump the stacks
        proc.send_signal(signal.SIGABRT)
        pytest.fail("the run went on 60 s after Ctrl-C; its stderr:\n" + proc.communicate(timeout=30)[1][-6000:])
    stopped_s = time.monotonic() - interrupted
    assert code == 130, proc.stderr.read()
    # on purpose a time: a run that waits for its running and queued methods takes 30 s per sleep
    assert stopped_s < 20, f"Ctrl-C took {stopped_s:.1f} s: the running methods were not stopped"
    with pytest.raises(ProcessLookupError):  # no pool worker outlives the run
        os.killpg(proc.pid, 0)
    assert not (out / "results.parquet").exists() and not (out / "results.csv").exists()
    leftovers = [p for p in tmp_path.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert leftovers == []


def test_progress_prints_plain_lines_when_not_a_terminal():
    import io

    from bench.execute import Progress

    log = io.StringIO()  # what a CI log is: no terminal
    with Progress(25, "methods", stream=log) as bar:
        for k in range(25):
            bar.advance(f"job {k}")
    lines = log.getvalue().splitlines()
    # a line every tenth (3 of 25, rounded up) and one at the end, counting up
    assert [line.split()[1] for line in lines] == [f"{n}/25" for n in (3, 6, 9, 12, 15, 18, 21, 24, 25)]
    assert lines[-1].startswith("methods: 25/25 (100 %) in ") and lines[-1].endswith("(job 24)")


def test_a_job_failing_every_dask_try_is_its_failure_row_and_elsewhere_it_raises(tmp_path):
    from concurrent.futures import Future

    from bench.execute import DASK_RETRIES, outcome
    from bench.rundir import Job

    job = Job(
        job_id="j",
        track="multi-view",
        clip="walk",
        rig="stereo",
        cameras=(0, 1),
        camera_label="all",
        seed=0,
        method="dlt",
        dataset_dir=str(tmp_path),
        observations_path=str(tmp_path / "o.npz"),
        task_rig_path=str(tmp_path / "rig.json"),
        time_limit_s=1.0,
        predictions_path=str(tmp_path / "p.npz"),
        num_frames=10,
    )
    failed: Future = Future()
    failed.set_exception(OSError("worker lost"))
    rows, timing = outcome(failed, job, DASK_RETRIES)
    assert [(r["metric"], r["status"], r["value"]) for r in rows] == [("failure_rate", "failed", 100.0)]
    assert rows[0]["reason"] == f"job failed on every try ({DASK_RETRIES + 1}): OSError: worker lost"
    assert rows[0]["method"] == job.method and timing["reconstruct_s"] == 0.0
    with pytest.raises(OSError, match="worker lost"):
        outcome(failed, job, None)  # a pool or this process: not re-run, so raised


def test_a_run_defaults_to_one_worker_process_per_core_and_jobs_1_stays_in_process(monkeypatch):
    from bench.cli import build_parser
    from bench.cores import usable_cores
    from bench.execute import open_executors

    for argv in (["run"], ["perf"], ["sweep", "--factor", "noise_px", "--values", "0", "1"]):
        assert build_parser(argv[0]).parse_args(argv).jobs == usable_cores()
    with open_executors(jobs=2) as executors:  # what the default is on a machine of two cores or more
        assert executors.parallel and executors.pooled_stages and executors.label == "process pool (2 workers)"
        assert executors.jobs.submit(os.getpid).result() != os.getpid()
    with open_executors(jobs=1) as executors:
        assert executors.label == "in-process" and executors.jobs.submit(os.getpid).result() == os.getpid()


def test_the_pool_forks_unless_drjit_is_loaded_here(monkeypatch):
    import sys
    import types

    from bench.cores import pool_context

    monkeypatch.delitem(sys.modules, "drjit", raising=False)
    assert pool_context().get_start_method() == "fork"
    # after a render here drjit's thread pool lives; a forked child would wait on its missing threads
    monkeypatch.setitem(sys.modules, "drjit", types.ModuleType("drjit"))
    assert pool_context().get_start_method() == "spawn"
