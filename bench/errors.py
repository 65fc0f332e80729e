"""Errors the user can fix: bad input files, settings, flags or folders.

Every such error is an `InputError(path, field, cause)`: the file (None when the input is
not a file: a flag, a spec), the dotted field in it (``run.time_limit_s``,
``cameras[1].K``, ``--noise-px``; None when the whole input is at fault) and what is wrong.
The message is ``"<path>[:<line>]: <field>: <cause>"`` with the missing parts left out.
The CLI prints it as one line and exits 2; anything else is a bug in mocapbench and keeps
its traceback.
"""

from __future__ import annotations

from pathlib import Path


class InputError(ValueError):
    """Bad input named precisely: which file, which field, and why.

    Stages subclass it only to say *where* an error comes from (`ClipError`,
    `CalibrationError`, `ConfigError`, ...); every subclass keeps this constructor.
    """

    def __init__(self, path: str | Path | None, field: str | None, cause: str, *, line: int | None = None):
        self.path = None if path is None else str(path)
        self.field = field
        self.cause = cause
        self.line = line
        where = self.path
        if where is not None and line is not None:
            where = f"{where}:{line}"
        super().__init__(": ".join(part for part in (where, field, cause) if part))

    def __reduce__(self):  # picklable across process pools with the keyword argument
        return _rebuild, (type(self), self.path, self.field, self.cause, self.line)


def _rebuild(cls, path, field, cause, line):
    return cls(path, field, cause, line=line)


def read_json_file(path, missing: str):
    """The JSON document in `path`; InputError naming the file (and line) when it is missing
    (``missing``: what to tell the user then) or not JSON."""
    import json

    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, None, missing) from None
    except IsADirectoryError:
        raise InputError(path, None, "is a folder, expected a JSON file") from None
    except PermissionError as exc:
        raise InputError(path, None, f"cannot read ({exc.strerror})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        line = exc.lineno if isinstance(exc, json.JSONDecodeError) else None
        raise InputError(path, None, f"not valid JSON: {getattr(exc, 'msg', exc)}", line=line) from None
