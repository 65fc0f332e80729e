"""The observer registry: the entry-point group ``mocapbench.observers``, loaded lazily.

The shipped observers (``oracle``, ``markers``) are listed in mocapbench's own pyproject.toml,
exactly as any installed package lists its own::

    [project.entry-points."mocapbench.observers"]
    my-detector = "my_package.module:MyDetector"

An entry loads on first use. A spec names an observer with its settings, as keywords of its
settings dataclass: ``markers``, ``markers(circle_fit=false)``, ``noisy-centroid(sigma_px=0.5)``
(`bench.config.parse_observer_spec`); it may also name an unregistered class directly,
``my_package.module:MyDetector``.
"""

from __future__ import annotations

import importlib
from importlib import metadata
from pathlib import Path

from ..config import parse
from ..entrypoints import entry_points
from ..errors import InputError
from ..spec import Spec as ObserverSpec
from ..spec import parse_spec as parse_observer_spec
from .base import Observer

ENTRY_POINT_GROUP = "mocapbench.observers"


class ObserverLoadError(InputError):
    """An observer that is registered (or named ``package.module:Class``) but cannot be loaded: its
    module or class is missing or its import fails. ``field`` is ``observer '<name>'`` and ``cause``
    ``cannot load: <reason>``; `mocapbench observers` lists it with the reason, `check-observer`
    fails it."""


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return entry_points(ENTRY_POINT_GROUP)


def available_observers() -> dict[str, str]:
    """Registry name -> the distribution that provides it ("mocapbench" for the shipped ones)."""
    return {name: (ep.dist.name if ep.dist else ep.value) for name, ep in sorted(_entry_points().items())}


def _reason(exc: Exception) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def observer_class(name: str) -> type[Observer]:
    """The class registered as `name` (or ``package.module:Class``), not instantiated."""
    eps = _entry_points()
    if name in eps:
        try:
            target = eps[name].load()
        except Exception as exc:  # a broken plugin is reported, not raised as a traceback
            raise ObserverLoadError(
                None, f"observer '{name}'", f"cannot load: entry point {eps[name].value!r}: {_reason(exc)}"
            ) from None
    elif ":" in name:
        module, _, attr = name.partition(":")
        try:
            target = getattr(importlib.import_module(module), attr)
        except Exception as exc:
            raise ObserverLoadError(None, f"observer '{name}'", f"cannot load: {_reason(exc)}") from None
    else:
        raise InputError(
            None, f"observer '{name}'", f"unknown observer (available: {', '.join(available_observers())})"
        )
    if not (isinstance(target, type) and issubclass(target, Observer)):
        raise ObserverLoadError(
            None, f"observer '{name}'", f"cannot load: not an Observer subclass (got {type(target).__name__})"
        )
    return target


def get_observer(spec: str | ObserverSpec, path: str | Path | None = None, field: str | None = None) -> Observer:
    """An instance of the observer `spec` names, its settings validated (unknown keys with a "did you
    mean", strict types). Errors are `InputError` naming `path` and `field` (a preset's
    ``render.observers[0]``) or, without a field, the spec."""
    text = str(spec)
    where = field or f"observer '{text}'"
    if isinstance(spec, str):
        try:
            spec = parse_observer_spec(spec)
        except ValueError as exc:
            raise InputError(path, where, str(exc)) from None
    if spec.args:  # an observer's settings are keywords of its settings class
        raise InputError(path, where, f"{text!r}: an observer's settings are named, as key=value")
    try:
        cls = observer_class(spec.name)
    except ObserverLoadError as exc:
        raise ObserverLoadError(path, field or exc.field, exc.cause) from None
    except InputError as exc:
        raise InputError(path, where, exc.cause) from None
    settings = parse(cls.Settings, dict(spec.kwargs), path, where)
    return cls(settings)
