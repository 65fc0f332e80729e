"""Install an example plugin package the way a user would: ``pip install`` (no deps, no build
isolation, so offline) into a fresh folder put on ``sys.path``; the entry points are found there."""

from __future__ import annotations

import contextlib
import importlib
import subprocess
import sys
from pathlib import Path

PLUGINS = Path(__file__).parent / "plugins"


@contextlib.contextmanager
def installed(package_dir: str, module: str, target: Path):
    """`tests/plugins/<package_dir>` pip-installed into `target`, importable as `module` meanwhile."""
    cmd = [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation"]
    subprocess.run([*cmd, "--target", str(target), str(PLUGINS / package_dir)], check=True)
    sys.path.insert(0, str(target))
    importlib.invalidate_caches()
    try:
        yield target
    finally:
        sys.path.remove(str(target))
        sys.modules.pop(module, None)
