"""Observers are plugins: the Observer interface, its registry, specs in presets, the conformance
check, and an external observer package installed, checked and run through the runner."""

import numpy as np
import pytest

from bench.cli import main
from bench.config import ConfigError, OracleConfig, load_preset
from bench.errors import InputError
from bench.observe import (
    FrameSource,
    MarkerObserver,
    Observations,
    Observer,
    OracleObserver,
    TruthSource,
    available_observers,
    detect_dataset,
    get_observer,
    observe_positions,
)
from bench.observe.conformance import check_observer, conformance_dataset
from bench.observe.registry import ObserverLoadError
from bench.spec import parse_spec
from plugin_packages import installed


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def tiny(cache):
    pytest.importorskip("mitsuba")
    return conformance_dataset(cache)


# ---- registry and specs ------------------------------------------------------------------------


def test_shipped_observers_register_through_entry_points():
    assert available_observers()["oracle"] == "mocapbench"
    assert available_observers()["markers"] == "mocapbench"
    assert isinstance(get_observer("oracle"), OracleObserver) and get_observer("oracle").needs == "truth"
    markers = get_observer("markers")
    assert isinstance(markers, MarkerObserver) and markers.needs == "frames" and markers.label == "markers"


def test_specs_carry_typed_settings_and_canonical_labels():
    observer = get_observer("markers(circle_fit=false, min_chroma=0.3)")
    assert observer.settings.circle_fit is False and observer.settings.min_chroma == 0.3
    assert observer.label == "markers(min_chroma=0.3, circle_fit=false)"  # field order, defaults left out
    assert get_observer("markers(min_chroma=0.2)").label == "markers"  # the default value
    assert get_observer("oracle(box_px=2, noise_px=1.0)").settings == OracleConfig(box_px=2.0, noise_px=1.0)
    assert str(parse_spec(' x ( a = 1 , b = "s", c = [1, 2] ) ')) == 'x(a=1, b="s", c=[1, 2])'
    assert get_observer("bench.observe.base:MarkerObserver").name == "markers"  # an unregistered class path


@pytest.mark.parametrize(
    "spec, cause",
    [
        ("markers(min_chrma=1)", "unknown key; did you mean 'min_chroma'?"),
        ("markers(min_chroma='x')", "expected a number"),
        ("markers(fit_iterations=1.5)", "expected an integer"),
        ("markers(1)", "settings are named"),
        ("markers(min_chroma=nope)", "expected a number, a quoted string"),  # a bare word is a name (bench.spec)
        ("markers(", "cannot parse"),
        ("no-such-observer", "unknown observer (available: markers, mediapipe, oracle"),
    ],
)
def test_bad_specs_are_input_errors(spec, cause):
    with pytest.raises(InputError) as info:
        get_observer(spec)
    assert cause in str(info.value) and spec.split("(")[0] in str(info.value)


def test_unloadable_and_wrong_classes_are_load_errors():
    with pytest.raises(ObserverLoadError, match="No module named 'no_such_pkg'"):
        get_observer("no_such_pkg.mod:Thing")
    with pytest.raises(ObserverLoadError, match="not an Observer subclass"):
        get_observer("bench.observe.oracle:observe_positions")


# ---- the shipped observers are the same numbers -------------------------------------------------


def test_oracle_observer_is_observe_positions(tiny):
    config = OracleConfig(noise_px=1.0, dropout=0.1, focal_error_pct=2.0, occlusion="flag")
    observer = OracleObserver(config)
    obs = observer.observe(TruthSource.from_dataset(tiny), seed=3)
    ref = observe_positions(tiny.positions_m, tiny.times_s, tiny.rig, tiny.skeleton, config, 3, tiny.clip)
    for key in ("uv_px", "d_px", "confidence", "occluded"):
        np.testing.assert_array_equal(getattr(obs, key), getattr(ref.observations, key))
    task_rig = observer.task_rig(tiny.rig, 3, tiny.clip)
    np.testing.assert_array_equal(task_rig[0].K, ref.task_rig[0].K)
    assert not np.array_equal(task_rig[0].K, tiny.rig[0].K)  # the calibration error reaches the method's rig


def test_marker_observer_is_the_detector_and_sees_only_frames(tiny):
    source = FrameSource.from_folder(tiny.path)
    assert source.num_frames == tiny.num_frames and source.camera_names == tuple(tiny.rig.names)
    np.testing.assert_allclose(source.times_s(), tiny.times_s, atol=1e-9)
    obs = MarkerObserver().observe(source, seed=0)
    ref = detect_dataset(tiny.path)
    np.testing.assert_array_equal(obs.uv_px, ref.uv_px)
    np.testing.assert_array_equal(obs.d_px, ref.d_px)


# ---- conformance -------------------------------------------------------------------------------


def test_shipped_observers_pass_the_conformance_check(cache, tiny):
    results = check_observer("markers", cache=cache)
    assert [r.check for r in results] == [
        "loads",
        "runs",
        "shape",
        "dtypes",
        "order",
        "not seen = NaN",
        "d_px >= 0",
        "confidence in [0, 1]",
        "times",
        "deterministic",
        "no ground truth",
        "quality",
    ]
    assert all(r.verdict == "pass" for r in results), results
    oracle = {r.check: r.verdict for r in check_observer("oracle(noise_px=1.0, dropout=0.2)", cache=cache)}
    assert oracle.pop("no ground truth") == "skip" and oracle.pop("quality") == "skip"
    assert set(oracle.values()) == {"pass"}, oracle


class _Frames(Observer):
    """A correct frame observer to break one way at a time: every joint at the image centre."""

    name = "test-frames"

    def _arrays(self, source):
        f_n, c_n = source.num_frames, len(source.rig)
        from bench.motion import CANONICAL_JOINTS

        uv = np.full((f_n, c_n, len(CANONICAL_JOINTS), 2), 10.0)
        return dict(
            uv_px=uv,
            d_px=np.ones(uv.shape[:3]),
            confidence=np.full(uv.shape[:3], 0.5),
            occluded=np.zeros(uv.shape[:3], bool),
            times_s=source.times_s(),
            camera_names=source.camera_names,
            joint_names=tuple(CANONICAL_JOINTS),
        )

    def observe(self, source, seed):
        return Observations(**self._arrays(source))


class ReadsTruth(_Frames):
    def observe(self, source, seed):
        arrays = self._arrays(source)
        with np.load(source.folder / "gt.npz") as gt:  # cheating: the truth's projections
            arrays["uv_px"] = gt["uv_px"]
        return Observations(**arrays)


class Random(_Frames):
    def observe(self, source, seed):
        arrays = self._arrays(source)
        arrays["uv_px"] = arrays["uv_px"] + np.random.default_rng().normal(size=arrays["uv_px"].shape)
        return Observations(**arrays)


class Overconfident(_Frames):
    def observe(self, source, seed):
        return Observations(**dict(self._arrays(source), confidence=np.full(self._arrays(source)["d_px"].shape, 2.0)))


class HalfNaN(_Frames):
    def observe(self, source, seed):
        arrays = self._arrays(source)
        arrays["uv_px"][0, 0, 0, 0] = np.nan  # v kept, confidence and d still set
        arrays["d_px"][0, 0, 1] = -1.0
        return Observations(**arrays)


class Reversed(_Frames):
    def observe(self, source, seed):
        arrays = self._arrays(source)
        return Observations(**dict(arrays, joint_names=arrays["joint_names"][::-1]))


class Raises(_Frames):
    def observe(self, source, seed):
        raise RuntimeError("model file missing")


@pytest.mark.parametrize(
    "observer, failed",
    [
        (_Frames(), set()),
        (ReadsTruth(), {"no ground truth"}),
        (Random(), {"deterministic"}),
        (Overconfident(), {"confidence in [0, 1]"}),
        (HalfNaN(), {"not seen = NaN", "d_px >= 0"}),
        (Reversed(), {"order"}),
        (Raises(), {"runs"}),
    ],
)
def test_conformance_fails_exactly_the_broken_contract(cache, tiny, observer, failed):
    results = check_observer(observer, cache=cache)
    assert {r.check for r in results if r.verdict == "fail"} == failed, results


def test_check_observer_cli_exit_codes(cache, tiny, capsys):
    assert main(["check-observer", "markers", "--cache", str(cache)]) == 0
    out = capsys.readouterr().out
    assert "PASS  no ground truth" in out and out.rstrip().endswith("verdict: PASS")
    assert main(["check-observer", "no_such_pkg.mod:Thing"]) == 1  # unloadable: a FAIL line, no traceback
    out = capsys.readouterr().out
    assert "FAIL  loads  cannot load: ModuleNotFoundError" in out and "verdict: FAIL" in out
    assert main(["check-observer", "markers(min_chrma=1)"]) == 2  # a bad spec is a user error
    assert "did you mean 'min_chroma'" in capsys.readouterr().err
    assert main(["observers"]) == 0
    assert "markers" in capsys.readouterr().out


# ---- presets -----------------------------------------------------------------------------------

PRESET = """
description = "observers as plugins"
clips = ["walk"]
rigs = ["stereo"]
[clip_windows]
walk = [0.0, 0.2]
[camera]
width_px = 64
height_px = 48
[methods]
monocular = ["taylor"]
multiview = ["dlt"]
[run]
replicates = 1
[render]
rigs = ["stereo"]
"""


def _preset(tmp_path, extra=""):
    path = tmp_path / "p.toml"
    path.write_text(PRESET + extra)
    return path


def test_render_observers_default_to_the_marker_detector_and_are_part_of_the_config_key(tmp_path):
    from bench.dataset import content_key
    from bench.runner import config_record, expand_preset

    (table,) = load_preset(_preset(tmp_path)).renders
    assert table.observers == ("markers",)
    plain = expand_preset(str(_preset(tmp_path)))
    assert config_record(plain)["renders"][0]["observers"] == ("markers",)  # recorded, default or not
    named = expand_preset(str(_preset(tmp_path, 'observers = ["markers"]\n')))
    assert content_key(config_record(named)) == content_key(config_record(plain))
    other = expand_preset(str(_preset(tmp_path, 'observers = ["markers(circle_fit=false)"]\n')))
    assert config_record(other)["renders"][0]["observers"] == ("markers(circle_fit=false)",)
    assert content_key(config_record(other)) != content_key(config_record(plain))


TWO_TABLES = PRESET.replace('[render]\nrigs = ["stereo"]\n', "")


def test_two_render_tables_film_one_cell_with_different_performers_and_observers(tmp_path):
    from bench.runner import expand_preset

    path = tmp_path / "p.toml"
    path.write_text(
        TWO_TABLES
        + '[[render]]\nrigs = ["stereo"]\nobservers = ["markers"]\n'
        + '[[render]]\nrigs = ["stereo"]\npreset = "quick-human"\nobservers = ["mediapipe"]\n'
    )
    config = expand_preset(str(path))
    assert [t.preset for t in config.render_tables("stereo", "walk")] == ["quick", "quick-human"]
    assert config.render_tables("mono-front", "walk") == ()


@pytest.mark.parametrize(
    "tables, field, cause",
    [
        (  # one observer filming one cell twice would give two result rows one key
            '[[render]]\nrigs = ["stereo"]\n[[render]]\nrigs = ["stereo"]\npreset = "quick-human"\n',
            "render[1].observers[0]",
            "'markers' already films walk / stereo in render[0]",
        ),
        ('[[render]]\nrigs = ["stereo"]\n[[render]]\nrigs = ["stereo"]\npreset = "quik"\n', "render[1].preset", "quik"),
        ('[[render]]\nrigs = ["stereo"]\n[[render]]\nrigs = ["stereo"]\nspp = 4\n', "render[1].spp", "unknown key"),
    ],
)
def test_bad_render_tables_name_the_table(tmp_path, tables, field, cause):
    from bench.runner import expand_preset

    path = tmp_path / "p.toml"
    path.write_text(TWO_TABLES + tables)
    with pytest.raises(InputError) as info:
        expand_preset(str(path))
    assert info.value.field == field and cause in info.value.cause and info.value.path.endswith("p.toml")


@pytest.mark.parametrize(
    "line, field, cause",
    [
        ('observers = ["markers", "markers"]', "render.observers[1]", "listed twice"),
        ('observers = ["markers("]', "render.observers[0]", "cannot parse"),
        ("observers = []", "render.observers", "at least 1"),
        ('observers = "markers"', "render.observers", "expected a list"),
        ('observer = ["markers"]', "render.observer", "did you mean 'observers'"),
    ],
)
def test_bad_observer_lists_name_the_file_and_field(tmp_path, line, field, cause):
    with pytest.raises(ConfigError) as info:
        load_preset(_preset(tmp_path, line + "\n"))
    assert info.value.field == field and cause in info.value.cause and info.value.path.endswith("p.toml")


@pytest.mark.parametrize(
    "spec, field, cause",
    [
        ("nope", "render.observers[0]", "unknown observer"),
        ("markers(min_chrma=1)", "render.observers[0].min_chrma", "did you mean 'min_chroma'"),
        ("oracle", "render.observers[0]", "observes the ground truth"),
        ('markers", "markers(min_chroma=0.2)', "render.observers[1]", "listed twice (with its defaults)"),
    ],
)
def test_unknown_observers_and_settings_fail_when_the_preset_is_expanded(tmp_path, spec, field, cause):
    from bench.runner import expand_preset

    with pytest.raises(InputError) as info:
        expand_preset(str(_preset(tmp_path, f'observers = ["{spec}"]\n')))
    assert info.value.field == field and cause in info.value.cause and info.value.path.endswith("p.toml")


# ---- an external observer package ----------------------------------------------------------------


@pytest.fixture(scope="module")
def external_observer(tmp_path_factory):
    """Install the example observer package the way a user would (pip), into a folder on sys.path."""
    with installed("example_observer", "mocapbench_example_observer", tmp_path_factory.mktemp("site")) as target:
        yield target


def test_external_observer_is_listed_and_passes_the_check(external_observer, cache, tiny, capsys):
    assert available_observers()["noisy-centroid"] == "mocapbench-example-observer"
    observer = get_observer("noisy-centroid(sigma_px=0.25)")
    assert type(observer).__module__ == "mocapbench_example_observer" and observer.settings.sigma_px == 0.25
    assert main(["observers"]) == 0
    assert "mocapbench-example-observer" in capsys.readouterr().out
    assert main(["check-observer", "noisy-centroid", "--cache", str(cache)]) == 0
    out = capsys.readouterr().out
    assert "PASS  no ground truth" in out and "verdict: PASS" in out
    # its guesses are real: near the truth's projections where it reports a joint
    obs = observer.observe(FrameSource.from_folder(tiny.path), seed=0)
    err = np.linalg.norm(obs.uv_px - tiny.uv_px, axis=-1)[tiny.visible & obs.visible]
    assert err.size > 100 and np.median(err) < 1.5


@pytest.mark.slow
def test_external_observer_runs_inside_a_preset(external_observer, cache, tmp_path):
    from bench.results import read_detector
    from bench.runner import expand_preset, run

    config = expand_preset(str(_preset(tmp_path, 'observers = ["markers", "noisy-centroid"]\n')))
    df, info = run(config, tmp_path / "run", cache=cache)
    assert info["failures"] == 0
    rendered = df[df["observer"] != "oracle"]
    assert set(rendered["observer"]) == {"markers", "noisy-centroid"}
    mpjpe = rendered[(rendered["metric"] == "mpjpe") & (rendered["joint_group"] == "all")]
    assert set(mpjpe.groupby("observer")["method"].apply(frozenset)) == {frozenset({"taylor", "dlt"})}
    detector = read_detector(tmp_path / "run")
    figures = detector[detector["observer"] == "noisy-centroid"].set_index("metric")["value"]
    assert {"detection_median_error", "detection_miss_rate", "detection_identity_swaps"} <= set(figures.index)
    assert figures["detection_median_error"] < 1.5
