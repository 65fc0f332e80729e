"""Reading a settings file, and its errors: one `ConfigError` naming the file, the dotted field and the cause.

The rewriting of pydantic's messages is `bench.validation` (shared with calibration files and the
command line); here it is bound to `ConfigError`, the error of preset, rig and scene files.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

from ..errors import InputError
from ..validation import STRICT_CONFIG as _CONFIG  # noqa: F401  (re-exported: settings classes elsewhere)
from ..validation import _fail, describe  # noqa: F401  (re-exported)
from ..validation import parse as _parse
from ..validation import validation_error as _validation_error

SCENES_DIR = Path(__file__).resolve().parents[2] / "scenes"
RIGS_DIR = SCENES_DIR / "rigs"
PRESETS_DIR = SCENES_DIR / "presets"


class ConfigError(InputError):
    """A preset, rig or scene file (or a setting given in code) is invalid: file, dotted field, cause."""


def resolve(name_or_path: str | Path, folder: Path) -> Path:
    """A bare name (``quick``) is ``folder/quick.toml``; anything with a suffix or a folder is a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    return folder / f"{p}.toml"


def read_toml(path: Path, kind: str) -> dict:
    """The TOML document in `path` (``kind``: "rig", "preset", "scene" for the messages)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(path, None, f"no such {kind} file") from None
    except IsADirectoryError:
        raise ConfigError(path, None, f"is a folder, expected a {kind} file") from None
    except PermissionError as exc:
        raise ConfigError(path, None, f"cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, None, f"not valid TOML: {exc}") from None


def parse(kind: Any, data: Any, path: str | Path | None, prefix: str = "", error: type[InputError] = ConfigError):
    """`data` (from a file) validated as `kind` (a dataclass or a type); ``ConfigError`` naming
    ``path`` and the dotted field (under ``prefix``) on the first problem."""
    return _parse(kind, data, path, prefix, error)


def validation_error(
    path, exc, kind: Any = None, prefix: str = "", error: type[InputError] = ConfigError
) -> InputError:
    """A pydantic error as one `ConfigError(path, dotted field, cause)` (`bench.validation.validation_error`)."""
    return _validation_error(path, exc, kind, prefix, error)
