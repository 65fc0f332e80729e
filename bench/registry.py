"""One registry of plugins found through an entry-point group: methods and observers alike.

A `Registry` is made with the kind of thing it serves (``"method"``), its entry-point group
(``mocapbench.reconstructors``) and the base class what loads must be (`Reconstructor`)::

    [project.entry-points."mocapbench.reconstructors"]
    my-method = "my_package.module:MyMethod"

Entries load lazily, on first use; a name that is not registered but reads
``package.module:Class`` is imported directly. What loads is checked: a subclass of the base, or
(where the registry allows) a factory returning an instance of it. `build(spec)` parses a spec with
the one grammar (`bench.spec`) and instantiates: positional and keyword arguments passed as written,
a nested spec as its canonical text (a factory taking a method name loads it itself).

Every failure is an `InputError` naming ``<kind> '<name>'``: an unknown name lists the registered
ones, and one that is registered (or named by path) but cannot be imported, or is of the wrong type,
is a `PluginLoadError` with the cause ``cannot load: <reason>`` (the listing commands show it, the
conformance commands fail it, a run rejects it as any bad spec).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib import metadata
from pathlib import Path
from typing import Any, Generic, TypeVar

from .entrypoints import entry_points
from .errors import InputError
from .spec import Spec, parse_spec

T = TypeVar("T")


class PluginLoadError(InputError):
    """A plugin that is registered (or named ``package.module:Class``) but cannot be loaded: its
    module or class is missing, its import fails, or it is not what the registry serves. ``field``
    is ``<kind> '<name>'`` and ``cause`` is ``cannot load: <reason>``."""


def plain_arguments(spec: Spec) -> tuple[list[Any], dict[str, Any]]:
    """A spec's positional and keyword arguments as a plugin takes them: a nested spec as its canonical
    text (``lowpass(lowpass(dlt, 6), 3)`` hands the outer factory "lowpass(dlt, 6)", which it loads)."""
    args = [str(a) if isinstance(a, Spec) else a for a in spec.args]
    return args, {k: str(v) if isinstance(v, Spec) else v for k, v in spec.kwargs}


def call_with_arguments(target: Callable[..., T], spec: Spec, path: str | Path | None, where: str) -> T:
    """``target(*args, **kwargs)`` with the spec's arguments; a call they do not fit is an InputError."""
    args, kwargs = plain_arguments(spec)
    try:
        return target(*args, **kwargs)
    except TypeError as exc:  # wrong arguments for the class or factory
        raise InputError(path, where, str(exc)) from None


#: How a loaded class or factory and a parsed spec make an instance: (target, spec, path, field) -> T.
Construct = Callable[[Any, Spec, "str | Path | None", str], Any]


class Registry(Generic[T]):
    """The plugins of one entry-point group, loaded lazily and type-checked.

    kind: what a plugin is called in messages (``method``, ``observer``).
    group: the entry-point group (``mocapbench.reconstructors``).
    base: the class every plugin is, or (with `factories`) every factory returns an instance of.
    factories: whether a plain callable may be registered (a method factory such as ``lowpass``).
    construct: how `build` instantiates a loaded target with a parsed spec; by default
        `call_with_arguments` (an observer's instead validates the keywords as its settings).
    scan: () -> name -> EntryPoint of the group; by default `bench.entrypoints.entry_points`.
    """

    def __init__(
        self,
        kind: str,
        group: str,
        base: type[T],
        *,
        factories: bool = False,
        construct: Construct = call_with_arguments,
        scan: Callable[[], dict[str, metadata.EntryPoint]] | None = None,
    ):
        self.kind = kind
        self.group = group
        self.base = base
        self.factories = factories
        self._construct = construct
        self._scan = scan or (lambda: entry_points(group))

    def __repr__(self) -> str:
        return f"<Registry of {self.kind}s: {self.group}>"

    def entry_points(self) -> dict[str, metadata.EntryPoint]:
        """name -> EntryPoint of the group on the current ``sys.path`` (not loaded)."""
        return self._scan()

    def available(self) -> dict[str, str]:
        """Registry name -> the distribution that provides it ("mocapbench" for the shipped ones)."""
        return {name: (ep.dist.name if ep.dist else ep.value) for name, ep in sorted(self.entry_points().items())}

    def target(self, name: str, path: str | Path | None = None, field: str | None = None) -> type[T] | Callable[..., T]:
        """The class or factory registered as `name` (or ``package.module:Class``), not called.
        `PluginLoadError` when it cannot be imported or is of the wrong type, `InputError` listing
        the registered names when `name` is neither. Errors name `path` and `field` (a preset's
        ``render.observers[0]``) where given, else ``<kind> '<name>'``."""
        where = field or f"{self.kind} '{name}'"
        eps = self.entry_points()
        if name in eps:
            try:
                target = eps[name].load()
            except Exception as exc:  # a broken plugin (missing module or class, an error at import) is reported
                cause = f"cannot load: entry point {eps[name].value!r}: {_reason(exc)}"
                raise PluginLoadError(path, where, cause) from None
        elif ":" in name:  # "package.module:Class", for a plugin not (yet) registered
            module, _, attr = name.partition(":")
            try:
                target = getattr(importlib.import_module(module), attr)
            except Exception as exc:
                raise PluginLoadError(path, where, f"cannot load: {_reason(exc)}") from None
        else:
            raise InputError(path, where, f"unknown {self.kind} (available: {', '.join(self.available())})")
        if not self._serves(target):
            served = f"{_a(self.base)} subclass" + (" or factory" if self.factories else "")
            got = f"class {target.__name__}" if isinstance(target, type) else type(target).__name__
            raise PluginLoadError(path, where, f"cannot load: not {served} (got {got})")
        return target

    def _serves(self, target: Any) -> bool:
        if isinstance(target, type):
            return issubclass(target, self.base)
        return self.factories and callable(target)

    def build(self, spec: str | dict | Spec, path: str | Path | None = None, field: str | None = None) -> T:
        """An instance of what `spec` names (``dlt``, ``lowpass(dlt, cutoff_hz=6)``), parsed with
        `bench.spec` and made by the registry's `construct`. Errors name `path` and `field` where
        given, else the spec (or, for a name that does not load, ``<kind> '<name>'``)."""
        try:
            parsed = parse_spec(spec)
        except ValueError as exc:
            raise InputError(path, field or f"{self.kind} '{spec}'", str(exc)) from None
        target = self.target(parsed.name, path, field)
        where = field or f"{self.kind} '{spec if isinstance(spec, str) else parsed}'"
        made = self._construct(target, parsed, path, where)
        if not isinstance(made, self.base):  # a factory that returned something else
            raise InputError(
                path, field or f"{self.kind} '{parsed.name}'", f"not {_a(self.base)} (got {type(made).__name__})"
            )
        return made


def _a(cls: type) -> str:
    return ("an " if cls.__name__[0] in "AEIOU" else "a ") + cls.__name__


def _reason(exc: Exception) -> str:
    """What loading a plugin failed with, in one line."""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__
