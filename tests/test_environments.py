"""Method environments (bench/environments.py): locks, locating a build, the sealed light worker in a
foreign interpreter (the ``mediapipe`` environment's numpy 1.26, ``make method-envs``), its sandbox,
the unit check of predictions and the conformance kit's cold and warm timing."""

from __future__ import annotations

import json
import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from bench.conformance import check_plugin, conformance_task
from bench.environments import MANIFEST, Environment, locate
from bench.errors import InputError
from bench.plugins import Prediction, Reconstructor, Requirements, values_problem
from bench.sandbox import sandbox_command
from bench.sealed import Limits, SealedMethod, light_spec

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mediapipe_env():
    """The built ``mediapipe`` environment; a test *fails* (never skips) when it is not built."""
    from reconstructors.mediapipe_world import MEDIAPIPE_ENV

    try:
        return locate(MEDIAPIPE_ENV)
    except InputError as exc:
        pytest.fail(f"the mediapipe environment is not built: {exc}")


def test_the_lock_follows_every_pin():
    a = Environment("x", requirements=("numpy==1.26.4",))
    assert a.lock == Environment("x", requirements=("numpy==1.26.4",)).lock
    assert a.lock != Environment("x", requirements=("numpy==1.26.3",)).lock
    assert a.lock != Environment("x", requirements=("numpy==1.26.4",), no_deps=("m==1",)).lock
    assert a.lock != Environment("x", requirements=("numpy==1.26.4",), check="import os").lock
    assert re.fullmatch(r"x-[0-9a-f]{16}", a.folder_name)
    for bad in ("", "Has Space", "../up"):
        with pytest.raises(ValueError, match="environment name"):
            Environment(bad)
    with pytest.raises(ValueError, match="not a requirement"):
        Environment("x", requirements=("--index-url=http://evil",))


def test_locate_names_the_build_command(tmp_path):
    env = Environment("never-built", requirements=("numpy==1.26.4",))
    with pytest.raises(InputError, match=r"not built .*make method-envs"):
        locate(env, tmp_path)
    folder = tmp_path / env.folder_name
    folder.mkdir()
    (folder / MANIFEST).write_text(json.dumps({"format": 1, "lock": "0" * 16, "base_prefix": sys.base_prefix}))
    with pytest.raises(InputError, match="lock"):
        locate(env, tmp_path)


def test_the_makefile_and_the_method_pin_the_same_mediapipe():
    from reconstructors.mediapipe_world import MEDIAPIPE_ENV

    text = (REPO / "Makefile").read_text()
    mp_deps = re.search(r"^MP_DEPS\s*:=\s*(.+)$", text, re.M).group(1).split()
    assert set(mp_deps) <= set(MEDIAPIPE_ENV.requirements)
    assert "--no-deps mediapipe==0.10.21" in text and MEDIAPIPE_ENV.no_deps == ("mediapipe==0.10.21",)


def test_late_binds_show_inside_a_hidden_folder(tmp_path):
    checkout, inbox = tmp_path / "checkout", tmp_path / "inbox"
    env_dir = checkout / ".mocapbench" / "envs" / "e-0123456789abcdef"
    env_dir.mkdir(parents=True)
    inbox.mkdir()
    argv = sandbox_command("python", [checkout], [checkout / ".mocapbench"], inbox, {}, [env_dir])
    cover = argv.index(str((checkout / ".mocapbench").resolve()))
    bind = [k for k, a in enumerate(argv) if a == str(env_dir.resolve())]
    assert argv[cover - 1] == "--tmpfs" and argv[bind[0] - 1] == "--ro-bind" and bind[0] > cover
    assert argv.index("--remount-ro") > bind[-1]


# ---- the light worker, in the mediapipe environment's interpreter -------------------------------

PROBE = '''
import os, sys
import numpy as np
from bench.plugins import Prediction, Reconstructor, Requirements
from reconstructors.mediapipe_world import MEDIAPIPE_ENV


class Probe(Reconstructor):
    """Holds the initial pose if everything the sandbox promises holds; else says what did not."""

    name = "probe"
    requirements = Requirements(environment=MEDIAPIPE_ENV)

    def __init__(self, hidden="", env_dir=""):
        self.hidden, self.env_dir = hidden, env_dir

    def reconstruct(self, task):
        wrong = []
        if not np.__version__.startswith("1.26"):
            wrong.append(f"numpy {np.__version__}")
        heavy = sorted(m for m in sys.modules if m.split(".")[0] in ("scipy", "pydantic")
                       or m in ("bench.camera", "bench.observe", "bench.config"))
        if heavy:
            wrong.append(f"imported {heavy}")
        if self.hidden and os.path.exists(self.hidden):
            wrong.append(f"sees {self.hidden}")
        if self.env_dir:
            try:
                open(os.path.join(self.env_dir, "planted.py"), "w").close()
                wrong.append("wrote into its environment")
            except OSError:
                pass
            beside = os.listdir(os.path.dirname(self.env_dir))
            if beside != [os.path.basename(self.env_dir)]:
                wrong.append(f"sees {beside} beside its environment")
        if type(task.rig[0]).__name__ != "CameraModel" or task.rig[0].K.shape != (3, 3):
            wrong.append(f"rig of {type(task.rig[0]).__name__}")
        if wrong:
            raise RuntimeError("; ".join(wrong))
        return Prediction(np.repeat(task.initial_pose_m[None], task.num_frames, axis=0))
'''


@pytest.fixture
def probe_module(tmp_path, monkeypatch):
    folder = tmp_path / "plugin"
    folder.mkdir()
    (folder / "env_probe.py").write_text(textwrap.dedent(PROBE))
    monkeypatch.syspath_prepend(str(folder))
    yield "env_probe:Probe"
    sys.modules.pop("env_probe", None)


def test_a_method_runs_sealed_in_its_own_environment(mediapipe_env, probe_module):
    """The worker is the environment's interpreter (numpy 1.26, not the runner's 2.x), reads the task
    without scipy or pydantic, cannot see the project's site-packages nor write into its environment."""
    import site

    assert np.__version__.startswith("2.")
    project_site = next(p for p in site.getsitepackages() if Path(p).is_dir())
    spec = f"{probe_module}({project_site!r}, {str(mediapipe_env.folder)!r})"
    from bench.spec import parse_spec

    assert parse_spec(light_spec(spec)) == parse_spec(spec)  # already module:Class
    method = SealedMethod(spec, Limits(60.0, 4.0))
    decoy = mediapipe_env.folder.parent / "decoy-0000000000000000"  # another environment: not to be seen
    decoy.mkdir(exist_ok=True)
    try:
        task, _ = conformance_task(Probe())
        result = method.run(task)
        assert result.reason == "" and result.positions_m is not None, result.reason
        np.testing.assert_array_equal(result.positions_m, np.repeat(task.initial_pose_m[None], task.num_frames, 0))
        again = method.run(task)  # the same zygote serves the next task
        assert again.reason == "" and again.start_s == 0.0
    finally:
        method.close()
        decoy.rmdir()


def test_the_unsealed_fallback_also_runs_the_environments_interpreter(mediapipe_env, probe_module):
    """Without bwrap the worker is still the environment's interpreter with the light reader (the file
    system is not sealed there: docs/sealed.md)."""
    method = SealedMethod(probe_module, Limits(60.0, 4.0), sandbox=False)
    try:
        task, _ = conformance_task(Probe())
        result = method.run(task)
    finally:
        method.close()
    assert result.reason == "" and result.positions_m is not None, result.reason


class Probe(Reconstructor):  # only its requirements are read here (the conformance task's size)
    name = "probe-size"
    requirements = Requirements()


def test_a_registered_name_becomes_module_and_class():
    assert light_spec("mediapipe-world") == "reconstructors.mediapipe_world:MediaPipeWorld"
    assert light_spec("mediapipe-world(0.3)") == "reconstructors.mediapipe_world:MediaPipeWorld(0.3)"


def test_an_unbuilt_environment_is_the_runs_failure(tmp_path, monkeypatch):
    folder = tmp_path / "plugin"
    folder.mkdir()
    (folder / "unbuilt_env.py").write_text(
        textwrap.dedent(
            """
            from bench.environments import Environment
            from bench.plugins import Reconstructor, Requirements

            class Unbuilt(Reconstructor):
                name = "unbuilt"
                requirements = Requirements(environment=Environment("never-built", requirements=("numpy==1.26.4",)))
            """
        )
    )
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setenv("MOCAPBENCH_ENVS", str(tmp_path / "envs"))
    method = SealedMethod("unbuilt_env:Unbuilt", Limits(10.0, 1.0))
    try:
        result = method.run(conformance_task(Probe())[0])
    finally:
        method.close()
        sys.modules.pop("unbuilt_env", None)
    assert result.positions_m is None
    assert "environment 'never-built'" in result.reason and "make method-envs" in result.reason


# ---- units --------------------------------------------------------------------------------------


def test_predictions_in_another_unit_are_refused_naming_it():
    task, _ = conformance_task(Probe())
    pose = np.repeat(task.initial_pose_m[None], task.num_frames, axis=0)
    assert values_problem(pose, task) == ""
    assert values_problem(pose) == ""  # without the task: the old checks only
    mm = values_problem(pose * 1000, task)
    assert "bone lengths are ~1000x the task's: millimetres? predictions are in metres" in mm
    assert "cm" not in mm and "centimetres" in values_problem(pose * 100, task)
    assert "~0.001x the task's: kilometres?" in values_problem(pose / 1000, task)
    # a big person is no unit error; with no bone lengths in the task the initial pose decides
    assert values_problem(pose * 1.5, task) == ""
    from dataclasses import replace

    blind = replace(task, bone_lengths_m=np.full_like(task.bone_lengths_m, np.nan))
    assert "millimetres" in values_problem(pose * 1000, blind)


class _Hold(Reconstructor):
    name = "hold-env-test"
    requirements = Requirements(min_cameras=2, needs_initial_pose=True)

    def __init__(self, factor=1.0):
        self.factor = factor

    def reconstruct(self, task):
        return Prediction(self.factor * np.repeat(task.initial_pose_m[None], task.num_frames, axis=0))


def test_check_plugin_refuses_millimetres_and_times_cold_and_warm():
    verdicts = {r.check: r for r in check_plugin(_Hold(1000.0))}
    assert verdicts["values"].verdict == "fail" and "millimetres" in verdicts["values"].detail
    timing = {r.check: r for r in check_plugin(_Hold())}["time per frame"]
    assert timing.verdict == "pass"
    assert re.search(r"warm \d+\.\d+ ms/frame \(limit 200 ms/frame\), cold \d+\.\d+ ms/frame", timing.detail)


class _SlowFirst(_Hold):
    """Slow on its first call only (a model loaded once): the limit applies to the warm call."""

    def __init__(self):
        super().__init__()
        self.calls = 0

    def reconstruct(self, task):
        import time

        self.calls += 1
        if self.calls == 1:
            time.sleep(0.02 * task.num_frames)
        return super().reconstruct(task)


def test_the_time_limit_applies_to_the_warm_call():
    timing = {r.check: r for r in check_plugin(_SlowFirst(), max_ms_per_frame=10)}["time per frame"]
    assert timing.verdict == "pass", timing.detail
    cold = float(re.search(r"cold (\d+\.\d+)", timing.detail).group(1))
    assert cold >= 20.0


def test_env_command_lists_and_refuses_unknown_names(capsys):
    from bench.cli import main

    assert main(["env", "list"]) == 0
    assert re.search(r"^mediapipe  lock [0-9a-f]{16}  ", capsys.readouterr().out, re.M)
    assert main(["env", "build", "nope"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["mocapbench env: error: environment 'nope': unknown (declared: mediapipe)"]
