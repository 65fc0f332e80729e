"""A full file system under the cache or the run folder: one line naming the file and ENOSPC, exit 2,
nothing half-written, and a rerun after freeing space gives the same tables as a run that had room.

Each case runs the command line in its own mount namespace (``unshare``) with a tiny tmpfs mounted
where the cache or the run folder goes, then grows the tmpfs (``remount,size=``) and runs again."""

import os
import shutil
import subprocess
from pathlib import Path

import pandas as pd
import pytest

from conftest import cli_argv
from test_runner import write_preset

pytestmark = pytest.mark.slow


def _unshare() -> list[str]:
    if shutil.which("unshare") is None:
        pytest.skip("util-linux unshare is not installed")
    base = ["unshare", "--mount", "--propagation", "private"]
    if os.geteuid() != 0:
        base[1:1] = ["--user", "--map-root-user"]
    probe = subprocess.run([*base, "true"], capture_output=True)
    if probe.returncode != 0:
        pytest.skip(f"cannot make a mount namespace here: {probe.stderr.decode().strip()}")
    return base


def _run_full_then_freed(tmp_path: Path, full: str) -> tuple[subprocess.CompletedProcess, subprocess.CompletedProcess]:
    """`mocapbench run` with `full` ("cache" or "out") on a 16 KiB tmpfs, then with it grown to 64 MiB."""
    preset = write_preset(tmp_path, ["seed-constraint-p0"])
    preset.write_text(preset.read_text().replace('rigs = ["mono-front", "stereo"]', 'rigs = ["mono-front"]'))
    mount = tmp_path / "small"
    mount.mkdir()
    cache = mount / "cache" if full == "cache" else tmp_path / "cache"
    out = mount / "out" if full == "out" else tmp_path / "out"
    cli = cli_argv("run", "--preset", preset, "--out", out, "--cache", cache)
    if full == "out":  # the cache is built beforehand: only the run folder's writes meet the full disk
        subprocess.run([*cli[:-4], "--out", str(tmp_path / "warm"), "--cache", str(cache)], check=True)
    script = (
        f"mount -t tmpfs -o size=16k tmpfs {mount} || exit 99\n"
        f"{' '.join(cli)} 2>{tmp_path / 'full.err'}; echo $? > {tmp_path / 'full.code'}\n"
        f"find {mount} -name '.*' ! -name '*.lock' > {tmp_path / 'full.leftovers'}\n"
        f"mount -o remount,size=64m {mount}\n"
        f"{' '.join(cli)}; code=$?\n"
        f"cp {out / 'results.parquet'} {tmp_path / 'rerun.parquet'}; exit $code\n"  # out of the namespace's tmpfs
    )
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parent))
    rerun = subprocess.run([*_unshare(), "sh", "-c", script], capture_output=True, text=True, env=env)
    assert rerun.returncode != 99, rerun.stderr
    first = subprocess.CompletedProcess(
        cli,
        int((tmp_path / "full.code").read_text()),
        "",
        (tmp_path / "full.err").read_text(),
    )
    assert (tmp_path / "full.leftovers").read_text() == ""  # nothing half-written left behind
    return first, rerun


@pytest.mark.parametrize("full", ["cache", "out"])
def test_a_full_disk_is_one_line_and_the_rerun_after_freeing_space_completes(tmp_path, full):
    first, rerun = _run_full_then_freed(tmp_path, full)
    lines = [ln for ln in first.stderr.splitlines() if ln.strip() and "%" not in ln]  # (progress bars aside)
    assert first.returncode == 2, first.stderr[-3000:]
    assert "Traceback" not in first.stderr
    assert len(lines) == 1 and "ENOSPC" in lines[0] and str(tmp_path / "small") in lines[0], first.stderr
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    # the tables of the rerun match a run that never met a full disk
    reference = tmp_path / "reference"
    preset = tmp_path / "p.toml"
    subprocess.run(
        cli_argv(
            "run",
            "--preset",
            str(preset),
            "--out",
            str(reference),
            "--cache",
            str(tmp_path / "reference-cache"),
        ),
        check=True,
        capture_output=True,
        env=dict(os.environ, PYTHONPATH=str(Path(__file__).parent)),
    )
    got = pd.read_parquet(tmp_path / "rerun.parquet")
    pd.testing.assert_frame_equal(got, pd.read_parquet(reference / "results.parquet"))
