"""Argument types for the command line: every flag is checked when it is parsed, before any
work starts, and a bad value is reported as ``argument --flag: <why>`` (one line, exit 2).

Each function takes the flag's text and returns the parsed value, or raises
`argparse.ArgumentTypeError` saying what the value must be.
"""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..validation import Count, Finite, NonNegative, Percent, Positive, Unit, WholeNumber, check
from ..validation import ImagePx as _ImagePx


def _flag(text: str, number: type, kind: Any, must: str) -> Any:
    """The flag's text as a `number` of the value type `kind` (`bench.validation`: the ranges the
    settings and calibration files use); `must` says what the value must be when it is not."""
    try:
        value = number(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected {'a whole number' if number is int else 'a number'}, got {text!r}"
        ) from None
    if number is float and not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    try:
        return check(kind, value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{must}, got {text}") from None


def _flag_type(name: str, number: type, kind, must: str, doc: str):
    """An argparse type: `number` parsed from the flag's text, checked against the validator `kind`
    (the range the settings files use), one line ``<must>, got <text>`` otherwise."""

    def parse(text: str):
        return _flag(text, number, kind, must)

    parse.__name__, parse.__doc__ = name, doc
    return parse


finite = _flag_type("finite", float, Finite, "must be a finite number", "Any finite number (no nan, no inf).")
positive_float = _flag_type("positive_float", float, Positive, "must be > 0", "A finite number > 0.")
non_negative_float = _flag_type("non_negative_float", float, NonNegative, "must be >= 0", "A finite number >= 0.")
probability = _flag_type(
    "probability", float, Unit, "must be a probability in [0, 1]", "A probability: a number in [0, 1]."
)
percent = _flag_type(
    "percent", float, Percent, "must be a percentage in [0, 100]", "A share in per cent: a number in [0, 100]."
)
positive_int = _flag_type("positive_int", int, Count, "must be a whole number >= 1", "A whole number >= 1.")
non_negative_int = _flag_type(
    "non_negative_int", int, WholeNumber, "must be a whole number >= 0", "A whole number >= 0."
)
pixels = _flag_type(
    "pixels",
    int,
    _ImagePx,
    "must be a whole number of pixels >= 1 (at most 16,384)",
    "An image size: a whole number of pixels, the range a camera's image has (1 to 16,384).",
)


def method_spec(text: str) -> str:
    """A method spec (``dlt``, ``lowpass(dlt, 6)``) that resolves: returned as given."""
    from ..errors import InputError
    from ..plugins import get_method

    try:
        get_method(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def checkable_spec(load, unloadable: type[Exception]):
    """The argument type of a conformance command (`check-plugin`, `check-observer`): a spec that
    `load` accepts, returned as given (exit 2 otherwise); one naming an installed plugin that
    cannot be loaded (`unloadable`) passes too, for the command to fail it (exit 1)."""
    from ..errors import InputError

    def spec(text: str) -> str:
        try:
            load(text)
        except unloadable:
            return text
        except InputError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
        return text

    return spec
