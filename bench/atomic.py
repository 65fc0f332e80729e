"""Atomic file writes, cache-entry locks and corrupt-file errors.

Every file the suite writes appears whole or not at all: data goes to a temporary
file ``.NAME.XXXXXXXX.tmp`` in the destination folder, is flushed to disk, then
renamed over the final name (rename is atomic on POSIX within a folder). A
process killed mid-write (SIGKILL) can leave such a temporary file behind;
`remove_temp_files` clears them, and `is_temp_name` tells them from final files.

`entry_lock` serialises the processes that build one cache entry (a dataset folder,
an observations file): a `filelock` lock file ``NAME.lock`` beside the entry, so
it lives on the same file system as the entry (NFS included) and is never inside
a dataset folder. The kernel drops the lock when its holder dies, even by SIGKILL.
"""

from __future__ import annotations

import contextlib
import errno
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from .errors import InputError

#: Suffix of the temporary files `atomic_path` writes (their names start with a dot).
TEMP_SUFFIX = ".tmp"
#: Suffix of the lock file beside a cache entry.
LOCK_SUFFIX = ".lock"


class CorruptFileError(InputError):
    """A cached or written file that is not what it should be (truncated, unreadable, not
    matching its manifest, non-finite where it must be finite). ``path`` names the file,
    ``cause`` says what is wrong; the message is ``"<path>: <cause>"``."""


def is_temp_name(name: str) -> bool:
    """A temporary or hidden name (``.x.exr.abc123.tmp``, ``.x.lock``): never a final file."""
    return name.startswith(".") or name.endswith(TEMP_SUFFIX)


def remove_temp_files(folder: str | Path) -> list[Path]:
    """Delete the temporary files `atomic_path` left under `folder` (at any depth) when its
    writer was killed; returns what was removed. Only call it while no one writes there
    (under the entry's lock)."""
    folder = Path(folder)
    removed = []
    if not folder.is_dir():
        return removed
    for p in sorted(folder.rglob(f".*{TEMP_SUFFIX}")):
        if p.is_file() or p.is_symlink():
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


def entry_lock(entry: str | Path):
    """The `filelock.FileLock` of a cache entry: ``<entry>.lock`` beside it (a context manager,
    waits as long as it takes). Two processes building one entry: the first builds, the
    second waits, then finds the entry built."""
    from filelock import FileLock

    entry = Path(entry)
    entry.parent.mkdir(parents=True, exist_ok=True)
    return FileLock(str(entry.with_name(entry.name + LOCK_SUFFIX)))


@contextlib.contextmanager
def locked(entry: str | Path, wait_note_s: float = 2.0) -> Iterator[None]:
    """Hold `entry`'s lock; says on stderr which entry it waits for when that takes more
    than `wait_note_s` (another process is building it)."""
    from filelock import Timeout

    lock = entry_lock(entry)
    try:
        lock.acquire(timeout=wait_note_s)
    except Timeout:
        print(f"mocapbench: waiting for another process building {entry}", file=sys.stderr, flush=True)
        lock.acquire()
    try:
        yield
    finally:
        lock.release()


def discard_entry(entry: str | Path) -> None:
    """Remove a cache entry (file or folder) under its lock: renamed aside first, so no reader
    ever sees half of it, then deleted."""
    entry = Path(entry)
    if not entry.exists() and not entry.is_symlink():
        return
    aside = Path(tempfile.mkdtemp(prefix=f".{entry.name}.discard.", dir=entry.parent))
    target = aside / entry.name
    os.rename(entry, target)
    shutil.rmtree(aside, ignore_errors=True)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside `path`; on success it is renamed to `path`.

    On any exception (Ctrl-C included) the temporary file is removed and
    `path` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        with open(tmp_path, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp_path, 0o644)
        os.replace(tmp_path, path)
    except BaseException as exc:
        tmp_path.unlink(missing_ok=True)
        if is_disk_full(exc) and getattr(exc, "filename", None) is None:  # a write(2) error names no file
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise


def is_disk_full(exc: BaseException) -> bool:
    """Whether `exc` is a full file system or quota (ENOSPC, EDQUOT; pyarrow says it in words only)."""
    if not isinstance(exc, OSError):
        return False
    return exc.errno in (errno.ENOSPC, errno.EDQUOT) or any(
        words in str(exc) for words in ("No space left on device", "Disk quota exceeded")
    )


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def check_writable_dir(folder: Path) -> None:
    """Create `folder` (and parents) and prove a file can be written in it; raises OSError."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    fd, probe = tempfile.mkstemp(
        prefix=".write-test.", suffix=TEMP_SUFFIX, dir=folder
    )  # unique: processes share folders
    os.close(fd)
    os.unlink(probe)
