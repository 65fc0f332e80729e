"""The rendering stage's user error."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputError


class RenderError(InputError):
    """Bad render input: a scene or settings file, an EXR, an output folder.

    ``path`` is the file (None when there is none), ``field`` the key path in it
    (``render.spp``, ``lights[1].size_m``; None when the whole file is at fault)
    and ``cause`` what is wrong. The message is ``"<path>: <field>: <cause>"``
    with the missing parts left out.
    """

    def __init__(self, path: str | Path | None, field_name: str | None, cause: str):
        self.path = None if path is None else str(path)
        self.field = field_name
        self.cause = cause
        super().__init__(": ".join(part for part in (self.path, field_name, cause) if part))
