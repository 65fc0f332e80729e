"""The one plugin registry (bench/registry.py) behind methods and observers: lazy entry points, the
``package.module:Class`` fallback, one load error, the type check, and specs built with bench.spec."""

from importlib import metadata

import pytest

import bench.plugins as plugins
from bench.cli import main
from bench.errors import InputError
from bench.observe import MarkerObserver, Observer
from bench.observe.registry import OBSERVERS, ObserverLoadError, get_observer
from bench.plugins import METHODS, Reconstructor, get_method
from bench.registry import PluginLoadError, Registry

FAKE_PLUGINS = """
from bench.plugins import Prediction, Reconstructor


class Wrapped(Reconstructor):
    name = "wrapped"

    def __init__(self, inner, hz=1.0):
        self.inner, self.hz = inner, hz

    def reconstruct(self, task):
        return Prediction(task.initial_pose_m[None].repeat(task.num_frames, axis=0))


def wrap(inner, hz=1.0):
    return Wrapped(inner, hz)


def returns_an_int():
    return 3


class NotAMethod:
    pass


NOT_CALLABLE = 7
"""


@pytest.fixture
def fake_plugins(tmp_path, monkeypatch):
    """A module of plugins (good and bad) on sys.path, and one whose import fails."""
    (tmp_path / "fake_plugins.py").write_text(FAKE_PLUGINS)
    (tmp_path / "explodes_at_import.py").write_text('raise RuntimeError("boom\\non two lines")\n')
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "fake_plugins"


def _entry(name: str, value: str, group: str = "test.widgets") -> metadata.EntryPoint:
    return metadata.EntryPoint(name, value, group)


def _widgets(**entries: str) -> Registry:
    """A registry of Reconstructors (and their factories) whose group holds exactly `entries`."""
    eps = {name.replace("_", "-"): _entry(name.replace("_", "-"), value) for name, value in entries.items()}
    return Registry("widget", "test.widgets", Reconstructor, factories=True, scan=lambda: eps)


def test_methods_and_observers_are_served_by_the_one_registry():
    assert type(METHODS) is Registry and type(OBSERVERS) is Registry
    assert (METHODS.kind, METHODS.group, METHODS.base) == ("method", "mocapbench.reconstructors", Reconstructor)
    assert (OBSERVERS.kind, OBSERVERS.group, OBSERVERS.base) == ("observer", "mocapbench.observers", Observer)
    assert ObserverLoadError is PluginLoadError and plugins.PluginLoadError is PluginLoadError
    assert issubclass(PluginLoadError, InputError)


@pytest.mark.parametrize(
    "value, reason",
    [
        ("no_such_module:Nope", "ModuleNotFoundError: No module named 'no_such_module'"),
        ("fake_plugins:Nope", "AttributeError:"),
        ("explodes_at_import:Thing", "RuntimeError: boom on two lines"),
    ],
)
def test_an_entry_point_that_does_not_import_is_one_load_error_naming_it(fake_plugins, value, reason):
    widgets = _widgets(broken=value, fine="fake_plugins:Wrapped")
    with pytest.raises(PluginLoadError) as info:
        widgets.build("broken")
    assert info.value.field == "widget 'broken'"
    assert info.value.cause.startswith(f"cannot load: entry point {value!r}: {reason}")
    assert "\n" not in str(info.value)
    assert widgets.available() == {"broken": value, "fine": "fake_plugins:Wrapped"}  # listing loads nothing
    assert type(widgets.build("fine(dlt)")).__name__ == "Wrapped"  # the others still load


def test_a_broken_method_entry_point_is_listed_with_its_reason(fake_plugins, monkeypatch, capsys):
    real = plugins._entry_points
    monkeypatch.setattr(
        plugins, "_entry_points", lambda: {**real(), "broken": _entry("broken", "explodes_at_import:X")}
    )
    monkeypatch.setenv("COLUMNS", "400")  # one table row per line
    with pytest.raises(PluginLoadError, match="method 'broken': cannot load: entry point"):
        get_method("broken")
    assert main(["methods"]) == 0
    lines = capsys.readouterr().out.splitlines()
    (row,) = [line for line in lines if " broken " in line]
    assert "cannot load: entry point 'explodes_at_import:X': RuntimeError: boom on two lines" in row
    (row,) = [line for line in lines if " lowpass " in line]
    assert "(factory: lowpass(method, hz))" in row  # a factory is listed with how it is called


def test_a_broken_observer_entry_point_is_listed_and_fails_its_check(fake_plugins, monkeypatch, capsys):
    real = OBSERVERS.entry_points()
    broken = _entry("broken", "no_such_module:Nope", "mocapbench.observers")
    monkeypatch.setattr(OBSERVERS, "entry_points", lambda: {**real, "broken": broken})
    monkeypatch.setenv("COLUMNS", "400")
    assert main(["observers"]) == 0
    (row,) = [line for line in capsys.readouterr().out.splitlines() if " broken " in line]
    assert "cannot load: entry point 'no_such_module:Nope': ModuleNotFoundError" in row
    assert main(["check-observer", "broken"]) == 1
    assert "FAIL  loads  cannot load: entry point" in capsys.readouterr().out


def test_module_class_fallback_loads_an_unregistered_plugin(fake_plugins):
    assert OBSERVERS.target("bench.observe.base:MarkerObserver") is MarkerObserver
    assert get_observer("bench.observe.base:MarkerObserver(circle_fit=false)").settings.circle_fit is False
    widgets = _widgets()
    made = widgets.build("fake_plugins:Wrapped(dlt, hz=2)")
    assert (type(made).__name__, made.inner, made.hz) == ("Wrapped", "dlt", 2)
    with pytest.raises(PluginLoadError, match="widget 'no_such_pkg.mod:X': cannot load: ModuleNotFoundError"):
        widgets.target("no_such_pkg.mod:X")


def test_an_unknown_name_lists_what_is_available(fake_plugins):
    with pytest.raises(InputError) as info:
        _widgets(beta="fake_plugins:Wrapped", alpha="fake_plugins:wrap").build("gamma")
    assert not isinstance(info.value, PluginLoadError)  # a usage error, not a broken plugin
    assert str(info.value) == "widget 'gamma': unknown widget (available: alpha, beta)"
    with pytest.raises(InputError, match=r"observer 'nope': unknown observer \(available: markers, "):
        get_observer("nope")


@pytest.mark.parametrize(
    "value, got",
    [("fake_plugins:NotAMethod", "class NotAMethod"), ("fake_plugins:NOT_CALLABLE", "int")],
)
def test_a_thing_of_the_wrong_type_is_refused_when_it_loads(fake_plugins, value, got):
    with pytest.raises(PluginLoadError) as info:
        _widgets(odd=value).target("odd")
    assert info.value.cause == f"cannot load: not a Reconstructor subclass or factory (got {got})"
    observers = Registry(
        "observer", "test.widgets", Observer, scan=lambda: {"wrap": _entry("wrap", "fake_plugins:wrap")}
    )
    with pytest.raises(PluginLoadError, match=r"cannot load: not an Observer subclass \(got function\)"):
        observers.target("wrap")  # a factory is no observer: the listing reads the class's settings


def test_a_factory_that_returns_the_wrong_type_is_refused(fake_plugins):
    with pytest.raises(InputError, match=r"^widget 'fake_plugins:returns_an_int': not a Reconstructor \(got int\)$"):
        _widgets().build("fake_plugins:returns_an_int")


def test_build_passes_positional_and_keyword_arguments_and_nested_specs_as_text(fake_plugins):
    widgets = _widgets(wrap="fake_plugins:wrap")
    outer = widgets.build("wrap(wrap(dlt, 6), hz=3)")
    assert (outer.inner, outer.hz) == ("wrap(dlt, 6)", 3)  # the nested spec, canonical
    assert widgets.build({"name": "wrap", "args": ["dlt"], "hz": 0.5}).hz == 0.5  # a TOML inline table
    with pytest.raises(InputError, match=r"^widget 'wrap\(dlt, x=1\)': .*unexpected keyword argument 'x'"):
        widgets.build("wrap(dlt, x=1)")


def test_methods_take_keyword_and_nested_arguments():
    assert get_method("lowpass(dlt, 6)").hz == 6.0
    keyword = get_method("lowpass(dlt, hz=6)")
    assert keyword.hz == 6.0 and keyword.label == get_method("lowpass(dlt, 6)").label == "lowpass(dlt,6Hz)"
    nested = get_method("lowpass(lowpass(seed-constraint-p1, 6), 3)")
    assert nested.label == "lowpass(lowpass(seed-constraint-p1,6Hz),3Hz)"
    assert get_method('lowpass(method="dlt", hz=6)').inner.label == "dlt"
    with pytest.raises(InputError, match="a bare name is positional only"):
        get_method("lowpass(method=dlt, hz=6)")


def test_errors_name_the_preset_field_where_given():
    with pytest.raises(InputError) as info:
        get_observer("nope", "p.toml", "render.observers[0]")
    assert (info.value.path, info.value.field) == ("p.toml", "render.observers[0]")
    assert info.value.cause.startswith("unknown observer")
    with pytest.raises(PluginLoadError) as info:
        get_observer("no_such_pkg.mod:Thing", "p.toml", "render.observers[1]")
    assert str(info.value).startswith("p.toml: render.observers[1]: cannot load: ModuleNotFoundError")


def test_an_observer_refuses_positional_arguments():
    with pytest.raises(InputError) as info:
        get_observer("markers(0.3, circle_fit=false)")
    assert str(info.value) == (
        "observer 'markers(0.3, circle_fit=false)': an observer's settings are named, as key=value "
        "(got 1 positional argument)"
    )
