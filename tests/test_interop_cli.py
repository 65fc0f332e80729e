"""Interop a user reaches from the command line (issue 18): `rigs --export`, the files `observe`
writes beside its .npz, aniposelib calibrations without a frame rate, a broken plugin in
`methods` / `check-plugin`, and `run --add-method`."""

import json
from importlib import metadata

import numpy as np
import pytest

from bench import plugins
from bench.calibration import (
    load_anipose_toml,
    load_calibration,
    load_calibration_json,
    rig_from_anipose_toml,
    save_anipose_toml,
)
from bench.camera import CalibrationError
from bench.cli import main
from bench.config import load_rig
from bench.errors import InputError
from bench.motion.canonical import to_canonical
from bench.motion.catalog import find_clip
from bench.observe import Observations
from bench.rigs import frame_rig
from bench.runner import expand_preset
from test_camera import PLAIN_ANIPOSE


def framed(rig: str, clip: str):
    return frame_rig(load_rig(rig), to_canonical(find_clip(clip).load()))


def no_temp_files(folder):
    return not [p for p in folder.rglob("*") if p.name.startswith(".") or p.name.endswith(".tmp")]


# ---- 1. rigs --export ---------------------------------------------------------------------------


@pytest.mark.parametrize("suffix, load", [(".toml", load_anipose_toml), (".json", load_calibration_json)])
def test_rigs_export_writes_the_rig_framed_on_the_default_clip(tmp_path, capsys, suffix, load):
    out = tmp_path / f"stereo{suffix}"
    assert main(["rigs", "--export", "stereo", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}: rig stereo framed on clip walk, 2 cameras"
    rig = load(out)  # our TOML carries fps: no fps= needed
    assert rig == framed("stereo", "walk")  # exactly the cameras a dataset of walk is filmed through
    assert rig.metadata["clip"] == "walk" and no_temp_files(tmp_path)


def test_rigs_export_frames_on_the_clip_given(tmp_path, capsys):
    out = tmp_path / "quad.json"
    assert main(["rigs", "--export", "quad", str(out), "--clip", "kick"]) == 0
    assert "rig quad framed on clip kick, 4 cameras" in capsys.readouterr().out
    assert load_calibration(out) == framed("quad", "kick") != framed("quad", "walk")


@pytest.mark.parametrize(
    "argv, words",
    [
        (["rigs", "--export", "stereo", "{tmp}/rig.yaml"], ["rig.yaml: --export: unknown calibration format '.yaml'"]),
        (["rigs", "--export", "stereo", "{tmp}/rig"], ["--export: unknown calibration format '(no extension)'"]),
        (["rigs", "--export", "stereo", "{tmp}/folder.json"], ["folder.json: --export: is a folder"]),
        (["rigs", "--export", "nope", "{tmp}/rig.json"], ["--export: unknown rig 'nope'", "stereo"]),
        (["rigs", "--export", "stereo", "{tmp}/rig.json", "--clip", "nope"], ["--clip: unknown clip 'nope'"]),
        (["rigs", "--clip", "walk"], ["--clip: only with --export"]),
        (["rigs", "--export", "stereo"], ["--export: expected 2 arguments"]),
    ],
)
def test_rigs_export_errors_are_one_line_naming_the_flag(tmp_path, capsys, argv, words):
    (tmp_path / "folder.json").mkdir()
    assert main([a.format(tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("mocapbench rigs: error:")
    assert all(w in err for w in words), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.json"]  # nothing written


def test_rigs_help_explains_the_framing(capsys):
    assert main(["rigs", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--export NAME FILE" in text and "auto-framed on --clip" in text and "anipose" in text


# ---- 2. observe --out writes the calibration and the ground truth ------------------------------


def test_observe_writes_calibration_and_ground_truth_beside_the_npz(tmp_path, capsys):
    out = tmp_path / "out" / "x.npz"
    argv = ["observe", "--clip", "walk", "--rig", "stereo", "--width", "160", "--height", "120"]
    assert main(argv + ["--out", str(out), "--cache", str(tmp_path / "cache")]) == 0
    text = capsys.readouterr().out
    folder = out.parent
    assert sorted(p.name for p in folder.iterdir()) == [
        "x.calibration.json",
        "x.gt.npz",
        "x.gt_calibration.json",
        "x.npz",
    ]  # atomic: no temporary file left
    for name in ("x.npz", "x.calibration.json", "x.gt_calibration.json", "x.gt.npz"):
        assert str(folder / name) in text
    (dataset,) = [p for p in (tmp_path / "cache" / "datasets").iterdir() if p.is_dir()]
    assert f"dataset folder: {dataset}" in text

    obs = Observations.load_npz(out)
    true_rig = load_calibration_json(dataset / "calibration.json")
    task_rig = load_calibration_json(folder / "x.calibration.json")
    assert task_rig == true_rig == load_calibration_json(folder / "x.gt_calibration.json")  # no calibration error
    assert task_rig.names == obs.camera_names
    with np.load(folder / "x.gt.npz") as gt, np.load(dataset / "gt.npz") as ds:
        f_n, j_n = obs.uv_px.shape[0], len(obs.joint_names)
        assert gt["positions_m"].shape == (f_n, j_n, 3)
        np.testing.assert_array_equal(gt["positions_m"], ds["positions_m"])
        np.testing.assert_array_equal(gt["times_s"], obs.times_s)
        assert tuple(gt["joint_names"]) == obs.joint_names and gt["parents"].shape == (j_n,)
        assert float(gt["fps"]) == float(ds["fps"]) == task_rig[0].fps
    # the observations are the projections through the written calibration (1-px boxes: within half a pixel)
    with np.load(folder / "x.gt.npz") as gt:
        uv = task_rig.project(gt["positions_m"]).transpose(1, 0, 2, 3)
    seen = np.isfinite(obs.uv_px)
    assert np.abs(obs.uv_px[seen] - uv[seen]).max() <= 0.5 + 1e-9


def test_observe_checks_every_output_is_writable_before_work(tmp_path, capsys):
    (tmp_path / "x.gt.npz").mkdir()  # the ground-truth file's name is taken by a folder
    argv = ["observe", "--clip", "walk", "--rig", "stereo", "--out", str(tmp_path / "x.npz")]
    assert main(argv + ["--cache", str(tmp_path / "cache")]) == 2
    assert "x.gt.npz: --out: is a folder" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.gt.npz"]  # no dataset built, nothing written


def test_observe_help_documents_the_files(capsys):
    assert main(["observe", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    for words in ("x.calibration.json", "x.gt_calibration.json", "x.gt.npz", "positions_m[F, J, 3]", "dataset folder"):
        assert words in text


# ---- 3. a calibration aniposelib wrote has no frame rate -----------------------------------------

# The layout aniposelib's CameraGroup.dump writes (toml.dump of Camera.get_dict per camera + metadata):
# no fps, exposure or readout keys.
ANIPOSELIB_DUMP = PLAIN_ANIPOSE


@pytest.fixture
def aniposelib_file(tmp_path):
    path = tmp_path / "calibration.toml"
    path.write_text(ANIPOSELIB_DUMP)
    return path


@pytest.mark.parametrize("load", [load_anipose_toml, load_calibration])
def test_aniposelib_file_without_fps_is_an_input_error_naming_the_camera(aniposelib_file, load):
    with pytest.raises(CalibrationError) as exc:
        load(aniposelib_file, length_unit_m=0.001)
    assert isinstance(exc.value, InputError)
    assert exc.value.path == str(aniposelib_file) and exc.value.field == "cam_0.fps"
    assert exc.value.cause.startswith("missing: aniposelib does not store the frame rate; pass fps (and exposure_s")
    assert "\n" not in str(exc.value)


def test_aniposelib_file_loads_with_the_frame_rate_given(aniposelib_file):
    rig = load_calibration(aniposelib_file, length_unit_m=0.001, fps=60.0)
    assert [c.fps for c in rig] == [60.0, 60.0]
    assert [c.exposure_s for c in rig] == [1 / 120, 1 / 120]  # half the frame interval
    assert [c.readout_s for c in rig] == [0.0, 0.0]
    np.testing.assert_allclose(rig["A"].t, [0.1, -0.05, 2.0])
    rig = load_anipose_toml(aniposelib_file, fps=25.0, exposure_s=0.004)
    assert {(c.fps, c.exposure_s) for c in rig} == {(25.0, 0.004)}


def test_a_camera_missing_fps_is_named_when_another_has_it(aniposelib_file):
    mixed = ANIPOSELIB_DUMP.replace('[cam_0]\nname = "A"', '[cam_0]\nname = "A"\nfps = 50.0')
    with pytest.raises(CalibrationError) as exc:
        rig_from_anipose_toml(mixed, aniposelib_file)
    assert exc.value.field == "cam_1.fps" and exc.value.cause.startswith("missing: aniposelib")
    assert [c.fps for c in rig_from_anipose_toml(mixed, fps=30.0)] == [50.0, 30.0]  # the file's own fps wins
    both = mixed.replace('[cam_1]\nname = "B"', '[cam_1]\nname = "B"\nfps = 50.0')
    assert [c.fps for c in rig_from_anipose_toml(both)] == [50.0, 50.0]  # every camera has it: no fps= needed


def test_bad_fps_argument_is_rejected(aniposelib_file):
    with pytest.raises(CalibrationError, match="cam_0.fps: frame rate must be 1 to 10,000 fps"):
        load_anipose_toml(aniposelib_file, fps=0.5)


def test_our_own_toml_round_trip_stays_exact(tmp_path):
    rig = framed("ring8", "walk")
    path = save_anipose_toml(rig, tmp_path / "ring8.toml")
    again = load_anipose_toml(path)  # the file carries fps, exposure_s, readout_s: no fps= needed
    assert again == rig and [c.exposure_s for c in again] == [c.exposure_s for c in rig]
    assert load_calibration(path, fps=999.0) == rig  # the file's values win over the caller's


# ---- 4. a broken plugin ------------------------------------------------------------------------


@pytest.fixture(params=["no_such_module:Nope", "reconstructors.dlt:Nope"])
def broken_plugin(request, monkeypatch):
    """An installed plugin whose entry point names a missing module (or a missing class)."""
    real = plugins._entry_points
    broken = metadata.EntryPoint("broken-method", request.param, plugins.ENTRY_POINT_GROUP)
    monkeypatch.setattr(plugins, "_entry_points", lambda: {**real(), "broken-method": broken})
    monkeypatch.setenv("COLUMNS", "400")  # one table row per line
    return request.param


def test_methods_lists_a_broken_plugin_and_every_other_method(broken_plugin, capsys):
    assert main(["methods"]) == 0
    lines = capsys.readouterr().out.splitlines()
    (row,) = [line for line in lines if "broken-method" in line]
    assert "cannot load: entry point" in row and broken_plugin in row
    assert ("ModuleNotFoundError" if broken_plugin.startswith("no_such") else "AttributeError") in row
    for name in plugins.available_methods():
        if name != "broken-method":
            (other,) = [line for line in lines if f" {name} " in line]
            assert "cameras " in other or "factory" in other  # still listed with its requirements


def test_check_plugin_on_a_broken_plugin_fails_in_one_line(broken_plugin, capsys):
    assert main(["check-plugin", "broken-method"]) == 1
    out, err = capsys.readouterr()
    assert err == "" and out.count("\n") == 1
    assert out.startswith("verdict: FAIL: method 'broken-method': cannot load: entry point") and broken_plugin in out


def test_check_plugin_on_a_missing_module_path_fails_too(capsys):
    assert main(["check-plugin", "no_such_module:Nope"]) == 1
    out = capsys.readouterr().out
    assert out.startswith("verdict: FAIL: method 'no_such_module:Nope': cannot load: ModuleNotFoundError")


def test_check_plugin_on_an_unknown_method_stays_a_usage_error(capsys):
    assert main(["check-plugin", "nope"]) == 2
    assert "unknown method" in capsys.readouterr().err


def test_run_with_a_broken_plugin_stays_an_input_error(broken_plugin, tmp_path, capsys):
    assert main(["run", "--method", "broken-method", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--method" in err and "cannot load" in err
    with pytest.raises(plugins.PluginLoadError):
        plugins.get_method("broken-method")


# ---- 5. run --add-method -----------------------------------------------------------------------

PRESET = """
description = "test: one short clip, the stereo rig, tiny images"
clips = ["walk"]
rigs = ["stereo"]
[clip_windows]
walk = [0.0, 0.4]
[camera]
width_px = 96
height_px = 72
[observer]
box_px = 1.0
occlusion = "flag"
[methods]
monocular = ["seed-constraint-p0"]
multiview = ["dlt"]
[run]
replicates = 2
time_limit_s = 20.0
"""


@pytest.fixture
def preset(tmp_path):
    path = tmp_path / "tiny.toml"
    path.write_text(PRESET)
    return str(path)


def test_add_method_adds_to_the_tracks_it_fits(preset):
    config = expand_preset(preset, add_methods=["taylor", "skeleton-fit"])
    assert config.monocular == ("seed-constraint-p0", "taylor")  # taylor: 1+ cameras, both tracks
    assert config.multiview == ("dlt", "taylor", "skeleton-fit")  # skeleton-fit: 2+ cameras
    plain = expand_preset(preset)
    assert (plain.monocular, plain.multiview) == (("seed-constraint-p0",), ("dlt",))


@pytest.mark.parametrize(
    "kwargs, words",
    [
        (dict(add_methods=["dlt"]), "'dlt' is already listed"),
        (dict(add_methods=["taylor", "taylor"]), "'taylor' is already listed"),
        (dict(methods=["dlt"], add_methods=["taylor"]), "cannot be combined with --method"),
    ],
)
def test_add_method_errors_name_the_flag(preset, kwargs, words):
    with pytest.raises(InputError) as exc:
        expand_preset(preset, **kwargs)
    assert exc.value.field == "--add-method" and words in exc.value.cause


@pytest.mark.parametrize(
    "flags, words",
    [
        (["--add-method", "dlt"], "--add-method: 'dlt' is already listed"),
        (["--method", "dlt", "--add-method", "taylor"], "--add-method: cannot be combined with --method"),
        (["--add-method", "nope"], "argument --add-method: method 'nope': unknown method"),
    ],
)
def test_run_add_method_errors_on_the_command_line(preset, tmp_path, capsys, flags, words):
    out = tmp_path / "run"
    assert main(["run", "--preset", preset, "--out", str(out), "--cache", str(tmp_path / "c"), *flags]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and words in err
    assert not (out / "results.parquet").exists()


def test_run_add_method_reaches_the_matrix(preset, tmp_path, monkeypatch):
    import bench.cli.run as run_cli

    seen = {}

    def fake_run(config, *args, **kwargs):  # stop before any work: the config is what the flag changes
        seen["config"] = config
        raise InputError(None, None, "stopped by the test")

    monkeypatch.setattr(run_cli, "run", fake_run)
    argv = ["run", "--preset", preset, "--out", str(tmp_path / "run"), "--cache", str(tmp_path / "c")]
    assert main(argv + ["--add-method", "taylor", "--add-method", "lowpass(dlt, 6)"]) == 2
    assert seen["config"].monocular == ("seed-constraint-p0", "taylor")
    assert seen["config"].multiview == ("dlt", "taylor", "lowpass(dlt, 6)")


@pytest.mark.slow
def test_gate_against_the_plain_preset_names_the_added_method(tmp_path, capsys):
    from bench.runner import run

    preset = tmp_path / "dlt.toml"  # the multi-view track only: the smallest run with replicates
    preset.write_text(PRESET.replace('monocular = ["seed-constraint-p0"]\n', ""))
    cache, plain, added = tmp_path / "cache", tmp_path / "plain", tmp_path / "added"
    run(expand_preset(str(preset)), plain, cache)
    baseline = tmp_path / "baseline.json"
    assert main(["gate", str(plain), "--baseline", str(baseline), "--update"]) == 0
    run(expand_preset(str(preset), add_methods=["lowpass(dlt, 6)"]), added, cache)  # what --add-method runs
    capsys.readouterr()
    assert main(["gate", str(added), "--baseline", str(baseline)]) == 2
    out = " ".join(capsys.readouterr().out.split())
    assert "CANNOT COMPARE" in out and "config.multiview" in out and "lowpass(dlt, 6)" in out
    assert json.loads(baseline.read_text())["config"]["multiview"] == ["dlt"]
