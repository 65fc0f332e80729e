"""One grammar for naming a plugin with its arguments: methods, observers and metrics alike.

On the command line and in presets a spec is text::

    dlt                                   a registered name
    markers(circle_fit=false)             keyword arguments (TOML spelling: true/false, "strings")
    lowpass(dlt, hz=6)                    positional arguments are sugar, kept in order; a bare name
                                          (dlt) is positional only, a keyword's string is quoted
    lowpass(lowpass(dlt, 6), 3)           an argument may itself be a spec
    my_package.module:MyMethod            an unregistered class

In a preset a spec may also be data, a TOML inline table: ``{ name = "markers", circle_fit = false }``,
with positional arguments under ``args = [...]`` (`Spec.from_table`). Both forms give the same `Spec`,
and ``str(spec)`` writes it back in the canonical text form. (Result tables label a method by its spec
as the preset writes it, and an observer by the observer's own `label`: neither is rewritten.)

`bench.registry.Registry.build` parses a spec with this grammar and instantiates the plugin it names.
"""

from __future__ import annotations

import ast
import dataclasses
import json
import re
from typing import Any

#: A registry name (``seed-constraint-p1``) or ``package.module:Class``.
NAME = re.compile(r"[A-Za-z0-9_.:\-]+")
_CALL = re.compile(r"^\s*([A-Za-z0-9_.:\-]+)\s*(?:\((.*)\))?\s*$", re.S)
_KEYWORD = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=(?!=)(.*)$", re.S)


@dataclasses.dataclass(frozen=True)
class Spec:
    """A plugin named with its arguments. ``args`` are positional values (numbers, strings, bools,
    tuples of them, or nested `Spec`s); ``kwargs`` are (key, value) pairs in the order written."""

    name: str
    args: tuple[Any, ...] = ()
    kwargs: tuple[tuple[str, Any], ...] = ()

    def __str__(self) -> str:
        parts = [_write(v, bare=True) for v in self.args] + [f"{k}={_write(v)}" for k, v in self.kwargs]
        return f"{self.name}({', '.join(parts)})" if parts else self.name

    @classmethod
    def from_table(cls, table: dict) -> Spec:
        """A spec written as data: ``{name = "lowpass", args = ["dlt"], cutoff_hz = 6}``. ValueError
        with the cause when the table has no string ``name`` or its ``args`` is not a list."""
        if not isinstance(table, dict) or not isinstance(table.get("name"), str) or not NAME.fullmatch(table["name"]):
            raise ValueError('a spec table needs name = "<registry name>"')
        args = table.get("args", [])
        if not isinstance(args, (list, tuple)):
            raise ValueError("a spec table's args must be a list")
        kwargs = tuple((k, _freeze(v)) for k, v in table.items() if k not in ("name", "args"))
        return cls(table["name"], tuple(_value(a) if isinstance(a, str) else _freeze(a) for a in args), kwargs)


def parse_spec(text: str | dict | Spec) -> Spec:
    """``NAME``, ``NAME(arg, ..., key=value, ...)`` or a spec table, as a `Spec`; ValueError naming the
    cause when it does not parse (the caller adds the file and field)."""
    if isinstance(text, Spec):
        return text
    if isinstance(text, dict):
        return Spec.from_table(text)
    match = _CALL.match(text) if isinstance(text, str) else None
    if not match:
        raise ValueError(f"cannot parse {text!r} (expected NAME or NAME(arg, ..., key=value, ...))")
    name, inner = match.group(1), match.group(2)
    if inner is None or not inner.strip():
        return Spec(name)
    args, kwargs = [], []
    for part in _split(inner, text):
        keyword = _KEYWORD.match(part)
        if keyword:
            key = keyword.group(1)
            if key in (k for k, _ in kwargs):
                raise ValueError(f"{text!r}: {key} is given twice")
            kwargs.append((key, _value(keyword.group(2).strip(), text, key)))
        elif kwargs:
            raise ValueError(f"{text!r}: a positional argument follows a keyword argument")
        else:
            args.append(_value(part, text))
    return Spec(name, tuple(args), tuple(kwargs))


def _split(inner: str, text: str) -> list[str]:
    """Top-level comma split, minding brackets and quotes, so specs nest."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(inner):
        if quote:
            quote = "" if ch == quote and inner[i - 1] != "\\" else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "([":
            depth += 1
        elif ch in ")]":
            depth -= 1
            if depth < 0:
                raise ValueError(f"cannot parse {text!r}: unbalanced brackets")
        elif ch == "," and depth == 0:
            parts.append(inner[start:i])
            start = i + 1
    if depth or quote:
        raise ValueError(f"cannot parse {text!r}: unbalanced brackets or quotes")
    parts.append(inner[start:])
    if any(not p.strip() for p in parts[:-1]):
        raise ValueError(f"cannot parse {text!r}: an empty argument")
    return [p.strip() for p in parts if p.strip()]


def _value(text: str, spec: str = "", key: str | None = None) -> Any:
    """An argument: a literal (number, quoted string, true/false, list), a nested spec, or, as a
    positional argument, a bare registry name (``dlt``, ``seed-constraint-p1``), which stays a string.
    A keyword's value (`key`) is TOML-spelled, as `str(spec)` writes it: ``min_chroma=nope`` is refused,
    not read as the string "nope" (a setting would then fail with a less exact cause)."""
    try:
        node = ast.parse(text, mode="eval").body
        return _freeze(_literal(node))
    except (ValueError, TypeError, SyntaxError):
        pass
    match = _CALL.match(text)
    if match and match.group(2) is not None:
        return parse_spec(text)
    if key is None and NAME.fullmatch(text):
        return text
    where = f"{spec!r}: {key}" if key else repr(spec)
    bare = "; a bare name is positional only: quote it" if key and NAME.fullmatch(text) else ""
    raise ValueError(
        f"{where}: cannot read {text!r} (expected a number, a quoted string, true/false, a list, a spec{bare})"
    )


def _literal(node: ast.expr) -> Any:
    if isinstance(node, ast.Name) and node.id in ("true", "false"):  # TOML's spelling
        return node.id == "true"
    if isinstance(node, ast.List):
        return [_literal(e) for e in node.elts]
    if isinstance(node, ast.Name):  # a bare registry name: not a literal (the caller keeps the text)
        raise ValueError(node.id)
    return ast.literal_eval(node)


def _freeze(value: Any) -> Any:
    """Lists become tuples, so a `Spec` is hashable and compares by value."""
    return tuple(_freeze(v) for v in value) if isinstance(value, (list, tuple)) else value


def _write(value: Any, bare: bool = False) -> str:
    """A value as a spec writes it: TOML spelling (true/false, double-quoted strings); nested specs as
    they are, and with `bare` a positional string that is a registry name unquoted (``lowpass(dlt, 6)``)."""
    if isinstance(value, Spec):
        return str(value)
    if isinstance(value, str):
        return value if bare and NAME.fullmatch(value) and not _is_number(value) else json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, tuple):
        return "[" + ", ".join(_write(v) for v in value) + "]"
    return repr(value)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True
