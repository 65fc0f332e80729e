"""Entry points of one group, read once per ``sys.path``: the method and observer registries.

`importlib.metadata.entry_points` scans every distribution on ``sys.path`` (about 10 ms here);
a run asks the method registry once per job, hundreds of times. The scan is cached by the
path it read, so a plugin installed into a folder put on ``sys.path`` later is still found.
"""

from __future__ import annotations

import sys
from functools import lru_cache
from importlib import metadata


def entry_points(group: str) -> dict[str, metadata.EntryPoint]:
    """name -> EntryPoint of `group` on the current ``sys.path``."""
    return dict(_scan(group, tuple(sys.path)))


@lru_cache(maxsize=16)
def _scan(group: str, path: tuple[str, ...]) -> tuple[tuple[str, metadata.EntryPoint], ...]:
    return tuple((ep.name, ep) for ep in metadata.entry_points(group=group))
