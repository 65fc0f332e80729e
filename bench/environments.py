"""Method environments: a method's own Python packages, in a virtual environment built at set-up.

A method whose dependencies cannot live in the project's venv (mediapipe pins ``numpy<2``, the
project runs numpy 2) declares an `Environment` in its requirements::

    MY_ENV = Environment("mediapipe", requirements=("numpy==1.26.4", ...), no_deps=("mediapipe==0.10.21",))

    class MyMethod(Reconstructor):
        requirements = Requirements(needs_frames=True, environment=MY_ENV)

The environment is built once, at set-up (``make method-envs`` or
``mocapbench env build NAME``), with uv (plain ``venv`` + pip as the fallback), into
``<envs folder>/<name>-<lock>``: the envs folder is ``$MOCAPBENCH_ENVS``, else ``envs/`` in the
cache (``$MOCAPBENCH_CACHE``, default ``.mocapbench/``), and ``lock`` is a hash of the pinned
requirements, the ``--no-deps`` ones and the Python version (`Environment.lock`): change a pin and
it is another folder, never a stale one. A build ends with the environment's import check and a
manifest (``mocapbench-env.json``: lock, interpreter, base prefix) written last, so a half-built
folder is never taken for a built one. Nothing is downloaded at run time: a sealed run of a method
whose environment is not built is that run's failure, naming the command that builds it.

The sealed runner (`bench.sealed.SealedMethod`) starts that method's worker with the environment's
interpreter, ``python -m bench.sealed`` in *light* mode: the same zygote, child, courier and limits
as every method's, but the task folder is read by `bench.env_task` (numpy and the standard
library only: no scipy, no pydantic) and the sandbox binds, read-only, the environment's folder,
its base Python installation and the packages of mocapbench and of the method, never the
project's own site-packages. See docs/environments.md.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

from .errors import InputError

ENV_ENVS = "MOCAPBENCH_ENVS"
MANIFEST = "mocapbench-env.json"
MANIFEST_FORMAT = 1
_NAME_CHARS = set("abcdefghijklmnopqrstuvwxyz0123456789-_")


@dataclass(frozen=True)
class Environment:
    """A method's environment (module docstring).

    name: lower-case letters, digits, '-' and '_' (the folder's prefix, the build command's argument).
    requirements: pinned requirement strings, installed with their dependencies.
    no_deps: requirement strings installed first, ``--no-deps`` (a wheel whose declared
        dependencies are more than it needs, as mediapipe's).
    check: Python source run by the built interpreter to accept the build (its imports also leave
        their bytecode compiled: the environment is mounted read-only in the sandbox, where Python
        cannot cache it).
    """

    name: str
    requirements: tuple[str, ...] = ()
    no_deps: tuple[str, ...] = ()
    check: str = "import numpy"

    def __post_init__(self) -> None:
        if not self.name or not set(self.name) <= _NAME_CHARS:
            raise ValueError(f"environment name {self.name!r}: lower-case letters, digits, '-' and '_' only")
        for req in (*self.requirements, *self.no_deps):
            if not isinstance(req, str) or not req.strip() or req.lstrip().startswith("-"):
                raise ValueError(f"environment {self.name!r}: requirement {req!r} is not a requirement string")

    @property
    def python_version(self) -> str:
        """The interpreter version it is built with: the runner's own (major.minor)."""
        return f"{sys.version_info.major}.{sys.version_info.minor}"

    @property
    def lock(self) -> str:
        """16 hex digits of SHA-256 over what the build installs (requirements in order, the
        ``--no-deps`` ones, the check, the Python version)."""
        doc = {
            "requirements": list(self.requirements),
            "no_deps": list(self.no_deps),
            "check": self.check,
            "python": self.python_version,
        }
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]

    @property
    def folder_name(self) -> str:
        return f"{self.name}-{self.lock}"


def envs_dir() -> Path:
    """Where environments are built: $MOCAPBENCH_ENVS, else ``envs/`` in the cache folder."""
    if os.environ.get(ENV_ENVS):
        return Path(os.environ[ENV_ENVS])
    from .dataset import cache_dir

    return cache_dir() / "envs"


@dataclass(frozen=True)
class BuiltEnvironment:
    """A built environment: its folder, its interpreter, and the folders a sandbox binds read-only
    for it (the environment and its base Python installation)."""

    env: Environment
    folder: Path
    python: Path
    base_prefix: Path

    @property
    def binds(self) -> list[Path]:
        return [self.folder, self.base_prefix]


def locate(env: Environment, root: Path | None = None) -> BuiltEnvironment:
    """The built `env` under `root` (default `envs_dir`); InputError naming the folder and the
    command that builds it where it is not built (or its manifest is not this lock's)."""
    folder = Path(root or envs_dir()).resolve() / env.folder_name
    manifest = folder / MANIFEST
    how = f"build it at set-up: `make method-envs` or `mocapbench env build {env.name}`"
    try:
        doc = json.loads(manifest.read_text())
    except FileNotFoundError:
        raise InputError(folder, f"environment '{env.name}'", f"not built (lock {env.lock}); {how}") from None
    except (OSError, ValueError) as exc:
        raise InputError(manifest, "manifest", f"unreadable ({exc}); {how}") from None
    if not isinstance(doc, dict) or doc.get("lock") != env.lock or doc.get("format") != MANIFEST_FORMAT:
        raise InputError(manifest, "lock", f"not lock {env.lock} of environment '{env.name}'; {how}")
    python = folder / "bin" / "python"
    base = Path(str(doc.get("base_prefix", "")))
    if not python.exists() or not base.is_absolute() or not base.is_dir():
        raise InputError(manifest, "base_prefix", f"the interpreter or its base installation is gone; {how}")
    return BuiltEnvironment(env, folder, python, base)


def _uv() -> str | None:
    beside = Path(sys.executable).parent / "uv"
    return str(beside) if beside.exists() else shutil.which("uv")


def _run(cmd: list[str]) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).strip().splitlines()[-3:])[:600]
        raise RuntimeError(f"`{' '.join(cmd[:4])} ...` failed with exit status {proc.returncode}: {tail}")


def build(env: Environment, root: Path | None = None, force: bool = False) -> BuiltEnvironment:
    """Build `env` (module docstring) unless it is built already; the built environment. The only
    place that installs packages (set-up, never a run). RuntimeError saying why a build failed (the
    half-built folder is removed)."""
    root = Path(root or envs_dir()).resolve()
    if not force:
        try:
            return locate(env, root)
        except InputError:
            pass
    folder = root / env.folder_name
    shutil.rmtree(folder, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    base_python = str(Path(sys._base_executable if hasattr(sys, "_base_executable") else sys.executable).resolve())
    python = str(folder / "bin" / "python")
    uv = _uv()
    try:
        if uv:
            _run([uv, "venv", "-q", "--python", base_python, str(folder)])
            install = [uv, "pip", "install", "-q", "--python", python]
        else:
            _run([base_python, "-m", "venv", str(folder)])
            install = [python, "-m", "pip", "install", "-q", "--disable-pip-version-check"]
        if env.no_deps:
            _run([*install, "--no-deps", *env.no_deps])
        if env.requirements:
            _run([*install, *env.requirements])
        probe = "import sys, json; print(json.dumps({'base_prefix': sys.base_prefix, 'version': sys.version}))"
        _run([python, "-I", "-c", env.check])
        out = subprocess.run([python, "-I", "-c", probe], capture_output=True, text=True, check=True).stdout
        info = json.loads(out)
    except (RuntimeError, OSError, ValueError, subprocess.CalledProcessError) as exc:
        shutil.rmtree(folder, ignore_errors=True)
        raise RuntimeError(f"environment '{env.name}' (lock {env.lock}): {exc}") from None
    doc = {
        "format": MANIFEST_FORMAT,
        "name": env.name,
        "lock": env.lock,
        "requirements": list(env.requirements),
        "no_deps": list(env.no_deps),
        "base_prefix": str(Path(info["base_prefix"]).resolve()),
        "python_version": info["version"],
    }
    tmp = folder / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, folder / MANIFEST)  # last: the folder counts as built from here on
    return locate(env, root)
