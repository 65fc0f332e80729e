"""Argument types for the command line: every flag is checked when it is parsed, before any
work starts, and a bad value is reported as ``argument --flag: <why>`` (one line, exit 2).

Each function takes the flag's text and returns the parsed value, or raises
`argparse.ArgumentTypeError` saying what the value must be.
"""

from __future__ import annotations

import argparse
import math


def _float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be a finite number, got {text!r}")
    return value


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def finite(text: str) -> float:
    """Any finite number (no nan, no inf)."""
    return _float(text)


def positive_float(text: str) -> float:
    """A finite number > 0."""
    value = _float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number >= 0."""
    value = _float(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def probability(text: str) -> float:
    """A probability: a number in [0, 1]."""
    value = _float(text)
    if not 0.0 <= value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a probability in [0, 1], got {text}")
    return value


def percent(text: str) -> float:
    """A share in per cent: a number in [0, 100]."""
    value = _float(text)
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"must be a percentage in [0, 100], got {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 1, got {text}")
    return value


def non_negative_int(text: str) -> int:
    """A whole number >= 0."""
    value = _int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text}")
    return value


def pixels(text: str) -> int:
    """An image size: a whole number of pixels >= 1."""
    value = _int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a whole number of pixels >= 1, got {text}")
    return value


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
