"""The value types of the settings files (units in the names; ranges physical).

The scalars and the ranges a camera shares with calibration files and the command line come from
`bench.validation`; the compound types (lists of names, colours, points, plugin specs) are the
settings files' own.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BeforeValidator, Field
from pydantic.dataclasses import dataclass

from ..spec import parse_spec
from ..validation import (  # noqa: F401  (re-exported: the settings classes of observers use them)
    STRICT_CONFIG,
    Bool,
    ExposureS,
    Finite,
    Float,
    Fps,
    ImagePx,
    Int,
    Name,
    NonNegative,
    Positive,
    Str,
    Unit,
    _fail,
)


def _scalar_to_tuple(value: Any) -> Any:
    return value if isinstance(value, (tuple, list)) else (value,)


def _unique(values: tuple) -> tuple:
    seen = [v for i, v in enumerate(values) if v in values[:i]]
    if seen:
        raise ValueError(f"{seen[0]!r} is listed twice")
    return values


Names = Annotated[tuple[Name, ...], Field(min_length=1), AfterValidator(_unique)]
OptionalNames = Annotated[tuple[Name, ...], AfterValidator(_unique)]
Rgb = tuple[Unit, Unit, Unit]
Radiance = tuple[
    Annotated[Float, Field(ge=0, le=1e6)], Annotated[Float, Field(ge=0, le=1e6)], Annotated[Float, Field(ge=0, le=1e6)]
]
WorldM = Annotated[Float, Field(ge=-1e4, le=1e4)]
Point3 = tuple[WorldM, WorldM, WorldM]


def _canonical_spec(value: Any) -> Any:
    """A plugin spec written as text or as a TOML inline table, as its canonical text
    (``str(parse_spec(value))``), so everything downstream sees one string per spec."""
    if isinstance(value, (str, dict)):
        return str(parse_spec(value))
    return value  # not a spec: the string check names the type


def _keywords_only(text: str) -> str:
    """An observer's settings are keywords of its settings class: a positional argument is refused."""
    spec = parse_spec(text)
    if spec.args:
        raise ValueError(f"{text!r}: an observer's settings are named, as key=value (got a positional argument)")
    return text


def _distinct_specs(specs: tuple) -> tuple:
    """No spec twice (compared as canonical text, so ``x(a=1)`` and ``{ name = "x", a = 1 }`` are one)."""
    for i, spec in enumerate(specs):
        if spec in specs[:i]:
            _fail(f"[{i}]", f"{spec!r} is listed twice")
    return specs


#: A method spec (``lowpass(dlt, 6)`` or ``{ name = "lowpass", args = ["dlt", 6] }``), as canonical text.
MethodSpec = Annotated[Name, BeforeValidator(_canonical_spec)]
MethodSpecs = Annotated[tuple[MethodSpec, ...], AfterValidator(_distinct_specs)]
#: An observer spec (``markers(circle_fit=false)`` or ``{ name = "markers", circle_fit = false }``), as canonical text.
ObserverSpecText = Annotated[Name, BeforeValidator(_canonical_spec), AfterValidator(_keywords_only)]
ObserverSpecs = Annotated[tuple[ObserverSpecText, ...], Field(min_length=1), AfterValidator(_distinct_specs)]


def settings_dataclass(cls):
    """Decorate an observer's settings class: frozen and validated like every settings table here
    (unknown keys rejected with a "did you mean", strict types with `Float`, `Int`, `Bool`, `Str`)."""
    return dataclass(frozen=True, config=STRICT_CONFIG)(cls)


@dataclasses.dataclass(frozen=True)
class SettingsFile:
    """What every settings file parsed here has: its name (the file's stem or the name it gives),
    the file it was read from, and its one-line description."""

    name: str
    path: Path
    description: str
