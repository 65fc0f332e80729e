"""Errors the user can fix: bad input files, settings or folders.

The CLI prints such an error as one line and exits 2; anything else is a bug
and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input named precisely: the message says which file/field and why."""


def read_json_file(path, missing: str):
    """The JSON document in `path`; InputError naming the file (and line) when it is missing
    (``missing``: what to tell the user then) or not JSON."""
    import json
    from pathlib import Path

    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"{path}: {missing}") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        where = f":{exc.lineno}" if isinstance(exc, json.JSONDecodeError) else ""
        raise InputError(f"{path}{where}: not valid JSON: {getattr(exc, 'msg', exc)}") from None
