"""The observer registry: the entry-point group ``mocapbench.observers``, loaded lazily.

The shipped observers (``oracle``, ``markers``) are listed in mocapbench's own pyproject.toml,
exactly as any installed package lists its own::

    [project.entry-points."mocapbench.observers"]
    my-detector = "my_package.module:MyDetector"

An entry loads on first use, through the one `bench.registry.Registry` (`OBSERVERS`). A spec
(`bench.spec`) names an observer with its settings, as keywords of its settings dataclass:
``markers``, ``markers(circle_fit=false)``, ``noisy-centroid(sigma_px=0.5)``; it may also name an
unregistered class directly, ``my_package.module:MyDetector``.
"""

from __future__ import annotations

from pathlib import Path

from ..config import parse
from ..errors import InputError
from ..registry import PluginLoadError, Registry, plain_arguments
from ..spec import Spec
from .base import Observer

ENTRY_POINT_GROUP = "mocapbench.observers"

#: An observer that is registered (or named ``package.module:Class``) but cannot be loaded: its module
#: or class is missing, its import fails, or it is no `Observer` subclass. ``field`` is
#: ``observer '<name>'`` and ``cause`` ``cannot load: <reason>``; `mocapbench observers` lists it with
#: the reason, `check-observer` fails it. The one load error of every registry.
ObserverLoadError = PluginLoadError


def _with_settings(cls: type[Observer], spec: Spec, path: str | Path | None, where: str) -> Observer:
    """The observer with the spec's keywords as its settings (unknown keys with a "did you mean",
    strict types); a positional argument has no setting to name, so it is refused."""
    args, settings = plain_arguments(spec)
    if args:
        plural = "s" if len(args) > 1 else ""
        cause = f"an observer's settings are named, as key=value (got {len(args)} positional argument{plural})"
        raise InputError(path, where, cause)
    return cls(parse(cls.Settings, settings, path, where))


#: The observers: `Observer` subclasses only (a listing reads each class's Settings, version, needs).
OBSERVERS: Registry[Observer] = Registry("observer", ENTRY_POINT_GROUP, Observer, construct=_with_settings)


def available_observers() -> dict[str, str]:
    """Registry name -> the distribution that provides it ("mocapbench" for the shipped ones)."""
    return OBSERVERS.available()


def observer_class(name: str) -> type[Observer]:
    """The class registered as `name` (or ``package.module:Class``), not instantiated."""
    return OBSERVERS.target(name)


def get_observer(spec: str | Spec, path: str | Path | None = None, field: str | None = None) -> Observer:
    """An instance of the observer `spec` names, its settings validated (unknown keys with a "did you
    mean", strict types). Errors are `InputError` naming `path` and `field` (a preset's
    ``render.observers[0]``) or, without a field, the spec."""
    return OBSERVERS.build(spec, path, field)
