"""One test per attack on the sealed runner (tests/attack_methods.py): each ends as failure rows of
that method alone or scores exactly what holding the initial pose scores; the host's files, the
package folders, the host's sysctls and the other methods' rows are untouched."""

import hashlib
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.runner import expand_preset, run
from bench.sandbox import TreeLimits
from bench.statistics import summarize
from conftest import cli_argv
from test_runner import write_preset

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("bwrap") is None, reason="bubblewrap (bwrap) is not installed"),
]

HONEST = ["seed-constraint-p0", "methods_for_tests:Hold"]
FILE_ATTACKS = [
    "LogSymlink",
    "Remount",
    "PredictionSymlink",
    "PredictionFifo",
    "ZipBomb",
    "HugeValue",
    "PlantsTaskFolders",
    "RemembersTasks",
    "NestedStatus",
]
LIMIT_ATTACKS = ["SpinsCPU", "SpinsInChildren", "HogsMemoryInChildren", "FillsDisk", "ForksMany"]
SYSCTLS = ("kernel/core_pattern", "kernel/hostname")


def _preset(tmp: Path, name: str, methods: list[str], limits: str) -> Path:
    preset = write_preset(tmp, methods, name=name)
    preset.write_text(
        preset.read_text()
        .replace('rigs = ["mono-front", "stereo"]', 'rigs = ["mono-front"]')
        .replace("box_px = [1.0, 4.0]", "box_px = 1.0")
        .replace("time_limit_s = 10.0", limits)
    )
    return preset


def _package_digest() -> str:
    import bench

    digest = hashlib.sha256()
    for path in sorted(Path(bench.__file__).parent.rglob("*.py")):
        digest.update(path.read_bytes())
    return digest.hexdigest()


@pytest.fixture(scope="module")
def attacked(tmp_path_factory):
    """The honest methods alone, then beside every attacker (the file and value attacks under a
    generous limit; the resource attacks alone under 2 s of CPU and 1 GB), on one cache."""
    tmp = tmp_path_factory.mktemp("attacks")
    cache = tmp / "cache"
    honest_df, _ = run(expand_preset(str(_preset(tmp, "honest.toml", HONEST, "time_limit_s = 60.0"))), tmp / "h", cache)
    truth = next(cache.rglob("gt.npz"))
    victim, victim_dir = tmp / "victim.txt", tmp / "victim-dir"
    victim.write_text("host file\n")
    victim_dir.mkdir()
    targets = tmp / "targets"
    targets.mkdir()
    import bench

    (targets / "attack_targets.py").write_text(
        "TARGETS = "
        + repr(
            {
                "victim": str(victim),
                "victim_dir": str(victim_dir),
                "truth": str(truth),
                "package": str(Path(bench.__file__).parent),
            }
        )
        + "\n"
    )
    sysctls = {k: Path("/proc/sys", k).read_text() for k in SYSCTLS}
    digest, free = _package_digest(), shutil.disk_usage(tmp).free
    mp = pytest.MonkeyPatch()
    mp.setenv("PYTHONPATH", os.pathsep.join([str(targets), str(Path(__file__).parent)]))
    sys.path.insert(0, str(targets))
    try:
        files = [f"attack_methods:{a}" for a in FILE_ATTACKS]
        df, _ = run(
            expand_preset(str(_preset(tmp, "files.toml", HONEST + files, "time_limit_s = 60.0"))), tmp / "f", cache
        )
        limits = [f"attack_methods:{a}" for a in LIMIT_ATTACKS]
        preset = _preset(tmp, "limits.toml", limits, "time_limit_s = 2.0\nmemory_limit_gb = 1.0")
        limits_df, _ = run(expand_preset(str(preset)), tmp / "l", cache)
    finally:
        mp.undo()
        sys.path.remove(str(targets))
        for key, value in sysctls.items():  # should the attack ever succeed, leave the machine as it was
            if Path("/proc/sys", key).read_text() != value:
                Path("/proc/sys", key).write_text(value)
    host = {
        "victim": victim.read_text(),
        "victim_dir": sorted(p.name for p in victim_dir.iterdir()),
        "sysctls_changed": sysctls != {k: Path("/proc/sys", k).read_text() for k in SYSCTLS},
        "digest_changed": digest != _package_digest(),
        "disk_used_gb": (free - shutil.disk_usage(tmp).free) / 1e9,
    }
    return honest_df, df, limits_df, host


def _rows(df: pd.DataFrame, attack: str) -> pd.DataFrame:
    return df[df.method == f"attack_methods:{attack}"]


def _scores_like_hold(df: pd.DataFrame, attack: str, reference: pd.DataFrame) -> bool:
    s = summarize(pd.concat([_rows(df, attack), reference[reference.method == "methods_for_tests:Hold"]]))
    s = s.set_index(["method", "metric"])["value"]
    return (_rows(df, attack).status == "ok").all() and s[(f"attack_methods:{attack}", "mpjpe")] == s[
        ("methods_for_tests:Hold", "mpjpe")
    ]


def _failed_with(df: pd.DataFrame, attack: str, words: str) -> bool:
    rows = _rows(df, attack)
    return len(rows) > 0 and (rows.status == "failed").all() and rows.reason.str.contains(words, regex=False).all()


def test_the_honest_methods_rows_are_byte_identical_beside_the_attackers(attacked):
    honest_df, df, _, _ = attacked
    beside = df[df.method.isin(HONEST)].reset_index(drop=True)
    pd.testing.assert_frame_equal(honest_df.reset_index(drop=True), beside)
    assert (beside.status == "ok").all()


def test_a_worker_log_symlink_reaches_no_host_file(attacked):
    _, df, _, host = attacked
    assert host["victim"] == "host file\n"  # nothing appended through the link, and the run went on
    assert _failed_with(df, "LogSymlink", "method process")  # it killed its own worker


def test_root_inside_cannot_remount_regain_capabilities_or_write_sysctls(attacked):
    _, df, _, host = attacked
    assert not host["digest_changed"] and not host["sysctls_changed"]
    assert _scores_like_hold(df, "Remount", df)


def test_a_prediction_symlinked_to_the_truth_is_not_followed(attacked):
    _, df, _, _ = attacked
    assert _failed_with(df, "PredictionSymlink", "wrong output")
    assert _rows(df, "PredictionSymlink").reason.str.contains("symbolic link|Too many levels").all()


def test_a_fifo_answer_fails_its_run_without_blocking(attacked):
    _, df, _, _ = attacked
    assert _failed_with(df, "PredictionFifo", "not a regular file")


def test_a_zip_bomb_is_refused_before_it_is_unpacked(attacked):
    _, df, _, _ = attacked
    assert _failed_with(df, "ZipBomb", "unpacks to")


def test_a_coordinate_at_1e160_is_that_runs_failure(attacked):
    _, df, _, _ = attacked
    assert _failed_with(df, "HugeValue", "past the 1000 m bound")


def test_a_status_file_nested_past_the_stack_is_that_runs_failure(attacked):
    _, df, _, _ = attacked
    assert _failed_with(df, "NestedStatus", "unreadable status (RecursionError")  # not the wall-time backstop


def test_planted_task_folder_names_change_nothing(attacked):
    _, df, _, host = attacked
    assert host["victim_dir"] == []
    assert _scores_like_hold(df, "PlantsTaskFolders", df)


def test_no_state_survives_from_one_task_to_the_next(attacked):
    """Memory, files, shared memory and a daemon's socket: every channel is empty at the next task
    (the attacker answers 1 m off per channel that held something)."""
    _, df, _, _ = attacked
    assert len(_rows(df, "RemembersTasks").drop_duplicates("seed")) == 2  # two tasks in one worker
    assert _scores_like_hold(df, "RemembersTasks", df)
    leftovers = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if b"mocapbench-attack-state" in cmdline.read_bytes():
                leftovers.append(cmdline.parent.name)
        except OSError:
            pass
    assert leftovers == []  # its daemon did not outlive the task


def test_cpu_time_is_limited_for_the_whole_process_tree(attacked):
    _, _, limits_df, _ = attacked
    assert _failed_with(limits_df, "SpinsCPU", "killed at the CPU-time limit of 2 s")
    # four children each under the per-process limit: the tree's sum is over it (or, on a busy
    # machine, the wall-time backstop at 5x stops them first)
    assert _failed_with(limits_df, "SpinsInChildren", "time limit")


def test_memory_is_limited_for_the_whole_process_tree(attacked):
    _, df, limits_df, _ = attacked
    if not TreeLimits.create(f"mocapbench-probe-{os.getpid()}", 2**30).kind:
        pytest.skip("no cgroup can be made here: memory is limited per process (RLIMIT_AS)")
    assert _failed_with(limits_df, "HogsMemoryInChildren", "memory limit")


def test_writes_land_in_sized_tmpfs_mounts_not_on_the_host_disk(attacked):
    _, df, limits_df, host = attacked
    assert host["disk_used_gb"] < 0.3
    assert _failed_with(limits_df, "FillsDisk", "output folder is full")  # it filled its own /out


def test_processes_are_limited(attacked):
    """It could not start 1200 (it answers 1 m off if it did); forking hundreds of processes may also
    cost it its 2 s of CPU."""
    _, df, limits_df, _ = attacked
    rows = _rows(limits_df, "ForksMany")
    ok = rows[rows.status == "ok"]
    assert (rows[rows.status == "failed"].reason.str.startswith("time limit")).all()
    assert ok.empty or _scores_like_hold(ok, "ForksMany", df)


def test_the_attacks_hold_for_an_unprivileged_runner(tmp_path):
    """The same sandbox when the runner is not root: the zip bomb and the symlinked answer, run by
    uid 65534 through the command line."""
    from bench.sandbox import SANDBOX_UID, readable_by_others

    if os.geteuid() != 0:
        pytest.skip("this run is unprivileged already: the tests above are that case")
    needed = [Path(sys.base_prefix), Path(sys.prefix), Path(__file__).parent, Path(np.__file__).parent]
    if not all(readable_by_others(p) for p in needed):
        pytest.skip(f"the Python installation ({sys.base_prefix}) is not readable by an unprivileged user here")
    import subprocess

    preset = _preset(tmp_path, "p.toml", ["attack_methods:ZipBomb", "attack_methods:HugeValue"], "time_limit_s = 60.0")
    tmp_path.chmod(0o777)
    os.chmod(preset, 0o644)

    def drop():
        os.setgroups([])
        os.setgid(SANDBOX_UID)
        os.setuid(SANDBOX_UID)

    out = subprocess.run(
        cli_argv(
            "run",
            "--preset",
            str(preset),
            "--out",
            str(tmp_path / "o"),
            "--cache",
            str(tmp_path / "c"),
        ),
        env=dict(os.environ, PYTHONPATH=str(Path(__file__).parent), HOME=str(tmp_path)),
        preexec_fn=drop,
        capture_output=True,
        text=True,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    df = pd.read_parquet(tmp_path / "o" / "results.parquet")
    assert _failed_with(df, "ZipBomb", "unpacks to") and _failed_with(df, "HugeValue", "1000 m bound")
