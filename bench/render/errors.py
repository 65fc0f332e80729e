"""The rendering stage's user error."""

from __future__ import annotations

from ..errors import InputError


class RenderError(InputError):
    """Bad render input: a scene or settings file, an EXR, an output folder.

    ``path`` is the file (None when there is none), ``field`` the key path in it
    (``render.spp``, ``lights[1].size_m``; None when the whole file is at fault)
    and ``cause`` what is wrong. The message is ``"<path>: <field>: <cause>"``
    with the missing parts left out.
    """
