"""Strict value types and pydantic's errors as one line: file, dotted field, cause.

The foundation of every validated input: the settings files (`bench.config`), calibration files
(`bench.calibration`), a `bench.camera.Camera` built in code and the command line's flags
(`bench.cli.argtypes`) check their values with the types here, so a range is written once and a bad
value reads the same wherever it comes from.

`parse` validates data as a dataclass, a model or a type and raises one `InputError` (of the
caller's class) on the first problem, named as the file writes it
(``quick.toml: run.time_limit_s: expected a number, got 'fast'``), with a "did you mean" for an
unknown key. `describe` is the rewriting itself.
"""

from __future__ import annotations

import difflib
import types
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, TypeAdapter, ValidationError

from .errors import InputError

#: No unknown keys, no NaN/Inf (the dataclasses are frozen by their decorator).
STRICT_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)


def _tuplify(value: Any) -> Any:
    """TOML arrays -> tuples, so strict validation accepts them for tuple fields."""
    if isinstance(value, dict):
        return {k: _tuplify(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(_tuplify(v) for v in value)
    return value


_ADAPTERS: dict[Any, TypeAdapter] = {}


def parse(kind: Any, data: Any, path: str | Path | None, prefix: str = "", error: type[InputError] = InputError):
    """`data` (from a file) validated as `kind` (a dataclass or a type); `error` naming
    ``path`` and the dotted field (under ``prefix``) on the first problem."""
    adapter = _ADAPTERS.get(kind)
    if adapter is None:
        adapter = _ADAPTERS[kind] = TypeAdapter(kind)
    try:
        return adapter.validate_python(_tuplify(data))
    except ValidationError as exc:
        raise validation_error(path, exc, kind, prefix, error) from None


def validation_error(
    path: str | Path | None,
    exc: ValidationError,
    kind: Any = None,
    prefix: str = "",
    error: type[InputError] = InputError,
) -> InputError:
    """A pydantic error as one `InputError(path, dotted field, cause)`: its first problem (and how
    many more there are). ``kind``: the validated type, for "did you mean" hints and union tags."""
    field, cause = describe(exc, kind)
    more = len({_field_name(e["loc"], kind)[0] for e in exc.errors(include_url=False)}) - 1
    if more > 0:
        cause += f" (and {more} more problem{'s' if more > 1 else ''})"
    return error(path, _join(prefix, field), cause)


def _join(prefix: str, field: str) -> str | None:
    if not field:
        return prefix or None
    if not prefix:
        return field
    return prefix + field if field.startswith("[") else f"{prefix}.{field}"


def describe(exc: ValidationError, kind: Any = None) -> tuple[str, str]:
    """(dotted field, cause) of a pydantic error: its first problem, with the union alternatives
    of one field joined ("expected 'auto' or a number > 0") and a "did you mean" for unknown keys."""
    errors = exc.errors(include_url=False)
    first = errors[0]
    field, keys = _field_name(first["loc"], kind)
    same = [e for e in errors if _field_name(e["loc"], kind)[0] == field]
    if first["type"] in ("extra_forbidden", "unexpected_keyword_argument"):
        unknown = str(first["loc"][-1])
        hint = difflib.get_close_matches(unknown, sorted(keys), n=1)
        known = f" (known: {', '.join(sorted(keys))})" if keys else ""
        return field, f"unknown key{f'; did you mean {hint[0]!r}?' if hint else known}"
    if first["type"] in ("missing", "missing_argument"):
        if first["loc"] and isinstance(first["loc"][-1], int):  # a fixed-length list is too short
            field = field[: field.rindex("[")]
            return field, f"too few values, got {_show(first.get('input'))}"
        return field, "missing"
    marked = first["msg"].split(_FIELD_MARK)
    if len(marked) == 3:  # a cross-field check named its field (see _fail)
        return _join(field, marked[1]) or marked[1], marked[2]
    causes = list(dict.fromkeys(_cause(e) for e in same))
    causes = causes[:1] + [c.removeprefix("expected ") for c in causes[1:]]
    got = first.get("input")
    shown = "" if isinstance(got, dict) or got is None else f", got {_show(got)}"
    return field, " or ".join(causes) + shown


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _cause(error: dict) -> str:
    msg = error["msg"]
    for old, new in (("Input should be ", "expected "), ("Value error, ", ""), ("Assertion failed, ", "")):
        msg = msg.replace(old, new)
    if error["type"] in ("float_type", "int_type", "bool_type", "string_type", "tuple_type", "dict_type"):
        msg = {
            "float_type": "expected a number",
            "int_type": "expected an integer",
            "bool_type": "expected true or false",
            "string_type": "expected a string",
            "tuple_type": "expected a list",
            "dict_type": "expected a table",
        }[error["type"]]
    if error["type"] == "finite_number":
        msg = "expected a finite number"
    if error["type"] in ("too_short", "too_long"):
        n = error.get("ctx", {}).get("min_length" if error["type"] == "too_short" else "max_length")
        msg = f"expected at {'least' if error['type'] == 'too_short' else 'most'} {n} item(s)"
    return msg


def _field_name(loc: tuple, kind: Any) -> tuple[str, set[str]]:
    """The dotted name of a pydantic location and the keys known at the innermost table (for
    unknown-key hints). pydantic names the alternative of a union in the location
    (``distance_m.literal['auto']``): such tags are dropped."""
    parts: list[str] = []
    current = kind
    keys: set[str] = _keys(current)
    for i, item in enumerate(loc):
        members = _union_members(current)
        if len(members) > 1:  # this item is pydantic's tag for one alternative
            current = None
            continue
        if members:
            current = members[0]
        if isinstance(item, int):
            parts.append(f"[{item}]")
            current = _element(current)
            keys = _keys(current) or keys  # a list of tables (``[[render]]``): an element's keys
            continue
        if item == "[key]":
            parts.append(" (key)")
        elif parts and not str(item).isidentifier():
            parts.append(f"[{item!r}]")
        else:
            parts.append(f".{item}" if parts else str(item))
        if i < len(loc) - 1:
            current = _child(current, item)
            inner = _union_members(current)  # an optional table (``render: ... | None``): its keys
            keys = _keys(inner[0] if len(inner) == 1 else current) or keys
    return "".join(parts), keys


def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _union_members(tp: Any) -> list:
    """The non-None alternatives of a union type ([] when `tp` is not a union)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(tp) if a is not type(None)]
    return []


def _keys(tp: Any) -> set[str]:
    tp = _unwrap(tp)
    if isinstance(tp, type) and is_dataclass(tp):
        return {f.name for f in fields(tp)}
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return set(tp.model_fields)
    return set()


def _child(tp: Any, name: str) -> Any:
    tp = _unwrap(tp)
    if isinstance(tp, type) and is_dataclass(tp):
        return typing.get_type_hints(tp, include_extras=True).get(name)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        info = tp.model_fields.get(name)
        return None if info is None else info.annotation
    if typing.get_origin(tp) is dict:
        return typing.get_args(tp)[1]
    return None


def _element(tp: Any) -> Any:
    tp = _unwrap(tp)
    args = typing.get_args(tp)
    if typing.get_origin(tp) in (tuple, list) and args:
        return args[0]
    return None


def _fail(field: str, cause: str):
    """Raise a cross-field check's failure from a dataclass's ``__post_init__``, naming its field."""
    raise ValueError(f"{_FIELD_MARK}{field}{_FIELD_MARK}{cause}")


_FIELD_MARK = "\x1f"  # separates the field from the cause in pydantic's message (see describe)


# ---- value types (units in the names; ranges physical) -------------------------------------------

# Strict scalars: "160" is not an int, 1.0 is not an int, true is not a number; an int is a float.
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]

#: Frames per second a camera may run at, and an image's least and greatest side, px.
FPS_RANGE = (1, 10_000)
IMAGE_PX_RANGE = (1, 16_384)


def _fps_in_range(fps: float) -> float:
    if not FPS_RANGE[0] <= fps <= FPS_RANGE[1]:
        raise ValueError(f"frame rate must be {FPS_RANGE[0]:,} to {FPS_RANGE[1]:,} fps, got {fps:g}")
    return fps


def _image_px_in_range(px: int) -> int:
    if not IMAGE_PX_RANGE[0] <= px <= IMAGE_PX_RANGE[1]:
        raise ValueError(f"image size must be {IMAGE_PX_RANGE[0]:,} to {IMAGE_PX_RANGE[1]:,} px, got {px}")
    return px


Name = Annotated[Str, Field(min_length=1)]
Finite = Annotated[Float, Field(allow_inf_nan=False)]
NonNegative = Annotated[Float, Field(ge=0)]
Positive = Annotated[Float, Field(gt=0)]
Unit = Annotated[Float, Field(ge=0, le=1)]
Percent = Annotated[Float, Field(ge=0, le=100)]
Fps = Annotated[Float, AfterValidator(_fps_in_range)]
ImagePx = Annotated[Int, AfterValidator(_image_px_in_range)]
WholeNumber = Annotated[Int, Field(ge=0)]
Count = Annotated[Int, Field(ge=1)]
#: A shutter time (exposure, rolling-shutter readout), s: at most one second (and one frame, checked by the user).
ExposureS = Annotated[Float, Field(ge=0, le=1)]


def check(kind: Any, value: Any) -> Any:
    """`value` validated as the value type `kind`; ValueError with the cause (no field) otherwise."""
    adapter = _ADAPTERS.get(kind)
    if adapter is None:
        adapter = _ADAPTERS[kind] = TypeAdapter(kind)
    try:
        return adapter.validate_python(value)
    except ValidationError as exc:
        raise ValueError(describe(exc, kind)[1]) from None
