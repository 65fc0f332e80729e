"""Checks a command makes before any work starts: its output folder can be written, its
Dask scheduler answers. Each raises `InputError` naming the flag and the folder or address.
And `print_verdicts`, how the conformance commands print their checks."""

from __future__ import annotations

import os
import socket
import tempfile
from pathlib import Path
from urllib.parse import urlsplit

from ..atomic import TEMP_SUFFIX
from ..errors import InputError

#: Seconds `check_scheduler` waits for the scheduler to accept a TCP connection.
SCHEDULER_TIMEOUT_S = 3.0
#: Dask's default scheduler port, for an address without one.
DASK_DEFAULT_PORT = 8786


def writable_dir(folder: str | Path, flag: str | None, target: Path | None = None) -> Path:
    """`folder` can be created (if missing) and written, checked without creating anything: a bad
    input found later leaves no empty folder behind (``target``: the file to be written there, for
    the message)."""
    folder = Path(folder)
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise InputError(
            existing,
            flag,
            "is a file, expected a folder"
            if existing == folder and target is None
            else f"is a file, so {target or folder} cannot be created",
        )
    if existing == folder:
        try:
            fd, probe = tempfile.mkstemp(prefix=".write-test.", suffix=TEMP_SUFFIX, dir=folder)
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise InputError(folder, flag, f"folder is not writable ({exc.strerror or exc})") from None
    elif not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(existing, flag, f"folder is not writable, so {folder} cannot be created")
    return folder


def writable_file(path: str | Path, flag: str | None) -> Path:
    """`path` can be written (atomically, beside itself): not a folder, its folder writable."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, flag, "is a folder, expected a file")
    writable_dir(path.parent, flag, target=path)
    return path


def check_scheduler(address: str, timeout_s: float = SCHEDULER_TIMEOUT_S) -> None:
    """A TCP connection to the Dask scheduler at `address` (``tcp://host:port`` or ``host:port``)
    opens within `timeout_s`; other protocols (tls://, ucx://, inproc://) are left to Dask."""
    text = address.strip()
    parts = urlsplit(text if "://" in text else f"tcp://{text}")
    if parts.scheme != "tcp":
        return
    try:
        host, port = parts.hostname, parts.port or DASK_DEFAULT_PORT
    except ValueError as exc:  # a port that is not a number
        raise InputError(None, "--scheduler", f"cannot parse {address!r}: {exc}") from None
    if not host:
        raise InputError(None, "--scheduler", f"cannot parse {address!r}: expected tcp://HOST:PORT")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except TimeoutError:
        raise InputError(None, "--scheduler", f"cannot reach {address}: no answer within {timeout_s:g} s") from None
    except OSError as exc:
        reason = (
            (exc.strerror or str(exc)).lower() if not isinstance(exc, socket.gaierror) else f"unknown host {host!r}"
        )
        raise InputError(None, "--scheduler", f"cannot reach {address}: {reason}") from None


def print_verdicts(title: str, results) -> int:
    """Print a conformance check's results (``check``, ``verdict``, ``detail`` each) under `title`,
    one line per check and the verdict; the exit status: 1 when one failed, else 0."""
    width = max(len(r.check) for r in results)
    print(title)
    for r in results:
        print(f"  {r.verdict.upper():4}  {r.check:<{width}}  {r.detail}")
    failed = [r for r in results if r.verdict == "fail"]
    print("verdict:", "FAIL" if failed else "PASS")
    return 1 if failed else 0
