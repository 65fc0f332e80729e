"""bench.cli: one module per command, and one error path (one line on stderr, exit code 2).

In-process through `bench.cli.main` (capsys) where possible; nothing here renders.
"""

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from bench.cli import COMMANDS, main
from bench.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
MOCAPBENCH = Path(sys.executable).with_name("mocapbench")


def one_error_line(capsys, *needles) -> str:
    """The single stderr line of a failed command (it names every needle, no traceback); returns stdout."""
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], err
    return out


# ---- the package ------------------------------------------------------------------------------


def test_every_command_has_its_module_and_help(capsys):
    for command, module in COMMANDS.items():
        assert module.startswith("bench.cli."), module
        assert main([command, "--help"]) == 0
        assert f"usage: mocapbench {command}" in capsys.readouterr().out


def test_stage_modules_keep_no_cli():
    import importlib

    for name in (
        "bench.motion.catalog",
        "bench.rigs",
        "bench.analysis",
        "bench.metrics",
        "bench.metrics.selftest",
        "bench.plugins",
        "bench.runner",
        "bench.blind",
        "bench.report",
        "bench.gate",
        "bench.perf",
        "bench.render",
    ):
        module = importlib.import_module(name)
        leftovers = [a for a in vars(module) if a == "register_cli" or a.startswith("_cmd_") or a == "cli_main"]
        assert not leftovers, (name, leftovers)
    with pytest.raises(ImportError):
        importlib.import_module("bench.observe.cli")


@pytest.mark.slow
def test_only_the_commands_module_is_imported():
    code = (
        "import sys\nfrom bench.cli import main\nassert main(['clips']) == 0\n"
        "loaded = sorted(m for m in sys.modules if m.split('.')[:2] in (['bench', 'render'], ['bench', 'runner'], "
        "['bench', 'report'], ['bench', 'gate'], ['bench', 'perf']) or (m.startswith('bench.cli.') and m not in "
        "('bench.cli.clips', 'bench.cli.checks', 'bench.cli.argtypes')))\n"
        "print('LOADED', loaded)\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "LOADED []" in proc.stdout, proc.stdout


@pytest.mark.slow
def test_python_dash_m_runs_the_cli():
    proc = subprocess.run(
        [sys.executable, "-m", "bench.cli", "--version"], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert proc.returncode == 0 and proc.stdout.startswith("mocapbench "), proc.stderr


# ---- InputError and argparse errors: one line, exit 2 -------------------------------------------


def test_input_error_is_one_line(tmp_path, capsys):
    assert main(["clips", "--export", "nope", str(tmp_path / "x.bvh")]) == 2
    one_error_line(capsys, "mocapbench clips: error:", "unknown clip 'nope'")
    assert not (tmp_path / "x.bvh").exists()


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["run", "--bogus", "x"], ["mocapbench run: error:", "unrecognized arguments: --bogus x"]),
        (["--bogus"], ["mocapbench: error:", "--bogus"]),
        (["no-such-command"], ["mocapbench: error:", "invalid choice: 'no-such-command'"]),
        (["analyze", "--samples", "abc"], ["mocapbench analyze: error:", "--samples", "'abc'"]),
        (["observe", "--clip", "walk", "--rig", "stereo"], ["mocapbench observe: error:", "--out"]),
        (["observe", "--clip", "walk", "--rig", "stereo", "--observer", "eyes", "--out", "o.npz"], ["--observer"]),
    ],
)
def test_argparse_errors_are_one_line(argv, needles, capsys):
    assert main(argv) == 2
    one_error_line(capsys, *needles)


# ---- flags checked when parsed, before any work -------------------------------------------------

OBSERVE = ["observe", "--clip", "walk", "--rig", "stereo"]


@pytest.mark.parametrize(
    "flags, flag, why",
    [
        (["--dropout", "1.5"], "--dropout", "[0, 1]"),
        (["--dropout", "nan"], "--dropout", "finite"),
        (["--noise-px", "-1"], "--noise-px", ">= 0"),
        (["--box-px", "-2"], "--box-px", ">= 0"),
        (["--width", "0", "--height", "0"], "--width", "pixels >= 1"),
        (["--height", "-5"], "--height", "pixels >= 1"),
        (["--width", "12.5"], "--width", "whole number"),
    ],
)
def test_observe_flags(flags, flag, why, tmp_path, capsys):
    out = tmp_path / "obs.npz"
    assert main(OBSERVE + ["--out", str(out), "--cache", str(tmp_path / "cache")] + flags) == 2
    one_error_line(capsys, f"argument {flag}:", why)
    assert list(tmp_path.iterdir()) == []  # nothing built, nothing written


@pytest.mark.parametrize(
    "flags, flag",
    [
        (["--link-m", "-1", "--samples", "0"], "--link-m"),
        (["--samples", "0"], "--samples"),
        (["--distance-m", "0"], "--distance-m"),
        (["--focal-px", "inf"], "--focal-px"),
        (["--d-px", "1", "-0.5"], "--d-px"),
        (["--elevations-deg", "nan"], "--elevations-deg"),
    ],
)
def test_analyze_flags(flags, flag, capsys):
    assert main(["analyze"] + flags) == 2
    assert one_error_line(capsys, f"mocapbench analyze: error: argument {flag}:") == ""  # no table


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["render", "--clip", "walk", "--rig", "stereo", "--width", "0"], "--width"),
        (["run", "--jobs", "0"], "--jobs"),
        (["run", "--workers", "-1"], "--workers"),
        (["check-plugin", "dlt", "--min-coverage", "150"], "--min-coverage"),
        (["check-plugin", "dlt", "--time-limit-s", "0"], "--time-limit-s"),
        (["check-plugin", "dlt", "--memory-limit-gb", "-1"], "--memory-limit-gb"),
        (["solve-tasks", "somewhere", "--method", "dlt", "--time-limit-s", "-3"], "--time-limit-s"),
    ],
)
def test_other_numeric_flags(argv, flag, capsys):
    assert main(argv) == 2
    one_error_line(capsys, f"argument {flag}:")


@pytest.mark.parametrize(
    "argv, needles",
    [
        (["run", "--method", "lowpass(taylor,-6)"], ["mocapbench run: error: argument --method:", "lowpass", "-6"]),
        (["run", "--method", "lowpass(dlt, 0)"], ["argument --method:", "> 0"]),
        (["run", "--method", "no-such-method"], ["argument --method:", "unknown method"]),
        (["check-plugin", "lowpass(dlt)"], ["argument method:", "hz"]),
        (["score", "d", "--method", "lowpass(dlt, x)"], ["argument --method:", "'x'"]),
    ],
)
def test_method_specs_resolve_when_parsed(argv, needles, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    one_error_line(capsys, *needles)
    assert list(tmp_path.iterdir()) == []


def test_lowpass_rejects_a_bad_cutoff():
    from bench.plugins import get_method

    for spec in ("lowpass(taylor, -6)", "lowpass(dlt, 0)", "lowpass(dlt, nan)", "lowpass(dlt, x)"):
        with pytest.raises(InputError, match="cut-off"):
            get_method(spec)
    assert get_method("lowpass(dlt, 6)").hz == 6.0


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # nothing listens once it is closed


def test_unreachable_scheduler_fails_fast(tmp_path, capsys):
    import time

    address = f"tcp://127.0.0.1:{_closed_port()}"
    t0 = time.perf_counter()
    assert main(["run", "--scheduler", address, "--out", str(tmp_path / "run"), "--cache", str(tmp_path / "c")]) == 2
    assert time.perf_counter() - t0 < 10
    one_error_line(capsys, "mocapbench run: error: --scheduler:", f"cannot reach {address}", "refused")
    assert list(tmp_path.iterdir()) == []


def test_scheduler_check_accepts_a_listening_address():
    from bench.cli.checks import check_scheduler

    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        port = server.getsockname()[1]
        check_scheduler(f"tcp://127.0.0.1:{port}")
        check_scheduler(f"127.0.0.1:{port}")
    check_scheduler("inproc://whatever")  # not TCP: left to Dask
    with pytest.raises(InputError, match="--scheduler: cannot parse"):
        check_scheduler("tcp://host:notaport")


# ---- output folders checked before any work -----------------------------------------------------


@pytest.fixture
def a_file(tmp_path):
    """A plain file: a folder below it can never be created (NotADirectoryError, even as root)."""
    path = tmp_path / "plain-file"
    path.write_text("x")
    return path


@pytest.mark.parametrize(
    "make_argv, flag",
    [
        (lambda f: ["run", "--out", str(f / "run"), "--cache", str(f.parent / "c")], "--out"),
        (lambda f: ["run", "--out", str(f.parent / "run"), "--cache", str(f / "c")], "--cache"),
        (
            lambda f: ["run", "--out", str(f.parent / "run"), "--cache", str(f.parent / "c"), "--report", str(f / "r")],
            "--report",
        ),
        (lambda f: ["observe", "--clip", "walk", "--rig", "stereo", "--out", str(f / "o.npz")], "--out"),
        (lambda f: ["render", "--clip", "walk", "--rig", "stereo", "--cache", str(f / "c")], "--cache"),
        (lambda f: ["report", str(f.parent / "no-run"), "--out", str(f / "rep")], "--out"),
        (lambda f: ["score", str(f.parent), "--method", "dlt", "--out", str(f / "run")], "--out"),
        (lambda f: ["gate", str(f.parent / "no-run"), "--update", "--baseline", str(f / "b.json")], "--baseline"),
        (lambda f: ["analyze", "--samples", "4", "--out", str(f / "a.csv")], "--out"),
        (lambda f: ["perf", "--json", str(f / "perf.json")], "--json"),
        (lambda f: ["clips", "--export", "walk", str(f / "walk.bvh")], "--export"),
    ],
)
def test_unwritable_output_is_named_before_work(make_argv, flag, a_file, capsys):
    argv = make_argv(a_file)
    assert main(argv) == 2
    one_error_line(capsys, f"mocapbench {argv[0]}: error:", str(a_file), flag, "cannot be created")
    assert [p.name for p in a_file.parent.rglob("*")] == ["plain-file"]  # no work done, no folder made


def test_export_tasks_folder_is_checked(a_file, capsys):
    assert main(["export-tasks", str(a_file / "tasks-here")]) == 2
    one_error_line(capsys, "mocapbench export-tasks: error:", str(a_file), "cannot be created")


def test_output_file_that_is_a_folder(tmp_path, capsys):
    assert main(["analyze", "--samples", "4", "--out", str(tmp_path)]) == 2
    one_error_line(capsys, str(tmp_path), "--out", "is a folder")
    assert main(["report", str(tmp_path / "no-run"), "--out", str(tmp_path / "f")]) == 2  # f does not exist: fine
    capsys.readouterr()
    (tmp_path / "g").write_text("")
    assert main(["report", str(tmp_path / "no-run"), "--out", str(tmp_path / "g")]) == 2
    one_error_line(capsys, str(tmp_path / "g"), "is a file, expected a folder")


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="root writes into read-only folders")
def test_read_only_folder(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        assert main(["report", str(tmp_path / "no-run"), "--out", str(ro / "rep")]) == 2
        one_error_line(capsys, str(ro / "rep"), "--out", "not writable")
    finally:
        ro.chmod(0o700)


# ---- errors that reach the top ------------------------------------------------------------------


@pytest.mark.parametrize(
    "exc, needles",
    [
        (
            PermissionError(13, "Permission denied", "/some/where/file.npz"),
            ["/some/where/file.npz", "Permission denied"],
        ),
        (IsADirectoryError(21, "Is a directory", "/a/folder"), ["/a/folder", "Is a directory"]),
        (NotADirectoryError(20, "Not a directory", "/a/file/x"), ["/a/file/x", "Not a directory"]),
    ],
)
def test_file_errors_reaching_the_top_are_one_line(exc, needles, monkeypatch, capsys):
    def fails(args):
        raise exc

    monkeypatch.setattr("bench.cli.rigs.rigs_command", fails)
    assert main(["rigs"]) == 2
    one_error_line(capsys, "mocapbench rigs: error:", *needles)


def test_an_os_error_without_a_file_keeps_its_traceback(monkeypatch):
    def fails(args):
        raise PermissionError("no file named")

    monkeypatch.setattr("bench.cli.rigs.rigs_command", fails)
    with pytest.raises(PermissionError):
        main(["rigs"])


def test_keyboard_interrupt(monkeypatch, capsys):
    def interrupted(args):
        raise KeyboardInterrupt

    monkeypatch.setattr("bench.cli.rigs.rigs_command", interrupted)
    assert main(["rigs"]) == 130
    assert capsys.readouterr().err.strip() == "interrupted"


class _ClosedPipe:
    """A stdout whose reader has gone (``| head -1``)."""

    def write(self, text):
        raise BrokenPipeError(32, "Broken pipe")

    def flush(self):
        raise BrokenPipeError(32, "Broken pipe")

    def fileno(self):
        raise OSError("not a real file")


def test_broken_pipe_in_process(monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdout", _ClosedPipe())
    assert main(["rigs"]) == 0
    monkeypatch.undo()
    assert capsys.readouterr().err == ""


@pytest.mark.slow
@pytest.mark.skipif(not MOCAPBENCH.exists(), reason="the mocapbench script is not installed in this environment")
def test_broken_pipe_exits_quietly():
    # unbuffered: every line is its own write, so the pipe closes while the command still prints
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.run(
        ["bash", "-o", "pipefail", "-c", f"'{MOCAPBENCH}' rigs --frame walk | head -1"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=env,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith("rigs (") and proc.stdout.count("\n") == 1
    assert proc.stderr == "", proc.stderr


# ---- the tests' preset builder (tests/conftest.py) ----------------------------------------------


def test_make_preset_writes_a_valid_tiny_preset_with_overrides(tmp_path, make_preset):
    from bench.config import load_preset

    tiny = load_preset(make_preset(tmp_path))
    assert (tiny.clips, tiny.rigs, tiny.clip_windows) == (("walk",), ("mono-front",), {"walk": (0.0, 0.4)})
    assert (tiny.camera.width_px, tiny.camera.height_px, tiny.seeds, tiny.renders) == (64, 48, (0,), ())
    path = make_preset(
        tmp_path,
        "q.toml",
        rigs=["stereo"],
        description=None,
        run={"replicates": 2},
        observer={"noise_px": [0.0, 1.0]},
        methods={"multiview": None},
        render=[{"rigs": ["stereo"], "overrides": {"subframes": 1}}, {"rigs": ["stereo"], "preset": "quick-human"}],
    )
    assert path == tmp_path / "q.toml"
    preset = load_preset(path)
    assert preset.rigs == ("stereo",) and preset.seeds == (0, 1) and preset.camera.width_px == 64  # merged, kept
    assert tiny.description and preset.description == ""  # removed: the default
    assert preset.observer.noise_px == (0.0, 1.0) and preset.methods.monocular == ("taylor",)
    assert preset.methods.multiview == ()
    assert [r.preset for r in preset.renders] == ["quick", "quick-human"] and not preset.single_render
    assert preset.renders[0].overrides.subframes == 1
