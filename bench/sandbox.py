"""The sandbox a method's worker runs in: bubblewrap's command line, the uid it runs as, and the
limits on its whole process tree.

The threat model is a hostile method (see `bench.sealed`): its code runs with whatever the sandbox
leaves it, and it may be run by root (``make demo`` on a fresh machine). What it gets:

- **No privilege.** bwrap runs ``--unshare-all --unshare-user --cap-drop ALL --disable-userns``
  (no capability inside, no nested user namespace to regain one, so nothing can be remounted),
  uid 65534 inside, ``--new-session`` (no terminal injection), ``--die-with-parent``. When the
  runner is root it also drops to an unprivileged host uid (`SANDBOX_UID`, nobody) before starting
  bwrap, so not even a file the sandbox could reach is root's to write. Where a folder bwrap must
  bind is not readable by that uid (a Python under ``/root/.pyenv``, pytest's
  ``/tmp/pytest-of-root``) bwrap runs as root and the sandbox is host uid 0 without capabilities:
  then ``/proc/sys`` must be read-only (it is bound so here), since a capability-less uid 0 still
  passes the owner check of root's sysctls.
- **A read-only world.** The system, the Python installation and the packages it imports are bound
  read-only; ``/`` and ``/dev`` are remounted read-only. The only writable places are three sized
  tmpfs mounts (``/out``, the method's own output folder; ``/tmp``; ``/dev/shm``): nothing a method
  writes reaches the host's disk, and the runner never opens anything the method can name.
- **Limits on the tree, not on a process.** A cgroup per worker where the runner can create one
  (cgroup v2 ``memory.max`` + ``pids.max``, or the v1 memory and pids controllers): memory and the
  process count of every process the method starts, together. Where no cgroup can be made (an
  unprivileged runner without a delegated cgroup), each process gets ``RLIMIT_AS`` (address
  space) and the uid ``RLIMIT_NPROC`` instead: a method can then hold the memory limit in each of
  several processes (documented in docs; the cgroup closes that). Every process also gets
  ``RLIMIT_FSIZE`` (`MAX_FILE_BYTES`) so the one host file it holds open, its log, stays bounded.
"""

from __future__ import annotations

import os
import shutil
import signal
import warnings
from dataclasses import dataclass
from pathlib import Path

SYSTEM_DIRS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/etc")
#: The host uid/gid a root runner's sandboxes run as (Debian's nobody / nogroup).
SANDBOX_UID = 65534
#: Where the sandbox sees its task folders (read-only) and writes its answer.
INBOX, OUTBOX = "/task", "/out"
#: Sizes of the writable tmpfs mounts (bytes) and of any one file a sandboxed process writes.
OUT_BYTES = 64 * 2**20
TMP_BYTES = 512 * 2**20
SHM_BYTES = 64 * 2**20
MAX_FILE_BYTES = 512 * 2**20
#: Processes (threads count) in a method's tree.
MAX_PROCESSES = 256

_WARNED: set[str] = set()


def _warn_once(key: str, message: str) -> None:
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message, stacklevel=3)


def bwrap_path() -> str | None:
    """The bubblewrap binary, or None (with one warning per process) where there is none."""
    path = shutil.which("bwrap")
    if path is None:
        _warn_once(
            "bwrap",
            "bubblewrap (bwrap) not found: methods run in their own process with a clean environment and "
            "limits, but the file system is not sealed (install Debian's bubblewrap)",
        )
    return path


def readable_by_others(path: Path) -> bool:
    """Whether a uid with no relation to the owner can reach `path` (x on every parent, r on it)."""
    path = path.resolve()
    try:
        for parent in path.parents:
            if not parent.stat().st_mode & 0o001:
                return False
        mode = path.stat().st_mode
    except OSError:
        return False
    return bool(mode & 0o004) and (not path.is_dir() or bool(mode & 0o001))


def sandbox_uid(binds: list[Path]) -> int | None:
    """The host uid to drop to before bwrap: `SANDBOX_UID` when this process is root and every bound
    path is readable by it; None (stay as we are) otherwise."""
    if os.geteuid() != 0:
        return None
    return SANDBOX_UID if all(readable_by_others(p) for p in binds) else None


def sandbox_command(
    python: str,
    binds: list[Path],
    hidden: list[Path],
    inbox: Path,
    env: dict[str, str],
    late_binds: list[Path] | None = None,
) -> list[str]:
    """bwrap's argv for a worker: `python -m bench.sealed` with `binds` read-only, `inbox` read-only at
    `INBOX`, `hidden` folders covered where a bind would show them, and the sized tmpfs mounts.

    late_binds: folders bound read-only *after* the hidden folders are covered, so that one inside a
    hidden folder shows (a method environment built in the cache, `bench.environments`): only that
    folder of the hidden one is seen, read-only."""
    args = [
        bwrap_path() or "bwrap",
        "--unshare-all",
        "--unshare-user",
        "--disable-userns",
        "--cap-drop",
        "ALL",
        "--uid",
        str(SANDBOX_UID),
        "--gid",
        str(SANDBOX_UID),
        "--die-with-parent",
        "--new-session",
        "--proc",
        "/proc",
        # bwrap covers these itself where it can; where it silently cannot, a uid-0 sandbox could
        # write the host's sysctls (kernel.core_pattern runs a program as root): bound read-only here
        "--ro-bind",
        "/proc/sys",
        "/proc/sys",
        "--ro-bind-try",
        "/proc/sysrq-trigger",
        "/proc/sysrq-trigger",
        "--dev",
        "/dev",
    ]
    # the writable mounts first: a bound folder under /tmp (a plugin in a temporary folder) shows through
    for size, where in ((OUT_BYTES, OUTBOX), (TMP_BYTES, "/tmp"), (SHM_BYTES, "/dev/shm")):
        args += ["--size", str(size), "--tmpfs", where]
    for d in map(Path, SYSTEM_DIRS):  # merged-/usr systems: /bin, /lib, ... are symlinks into /usr
        if d.is_symlink():
            args += ["--symlink", os.readlink(d), str(d)]
        elif d.exists():
            binds = [d, *binds]
    bound = list(dict.fromkeys(p.resolve() for p in binds if p.exists()))
    for path in bound:
        args += ["--ro-bind", str(path), str(path)]
    for path in dict.fromkeys(Path(h).resolve() for h in hidden):
        if path.is_dir() and any(path.is_relative_to(b) for b in bound):
            args += ["--tmpfs", str(path)]  # e.g. the cache inside a bound checkout: seen empty
    for path in dict.fromkeys(p.resolve() for p in late_binds or [] if p.exists()):
        if path not in bound:
            args += ["--ro-bind", str(path), str(path)]
    args += ["--ro-bind", str(inbox), INBOX]
    args += ["--remount-ro", "/dev", "--remount-ro", "/", "--chdir", OUTBOX, "--clearenv"]
    for key, value in env.items():
        args += ["--setenv", key, value]
    return args + [python, "-m", "bench.sealed"]


# --------------------------------------------------------------------------- the process tree's limits


def _cgroup_paths() -> dict[str, str]:
    """This process's cgroup per hierarchy: {"": v2 path, "memory": v1 path, ...}."""
    out = {}
    try:
        for line in Path("/proc/self/cgroup").read_text().splitlines():
            _, controllers, path = line.split(":", 2)
            for c in controllers.split(",") if controllers else [""]:
                out[c] = path
    except (OSError, ValueError):
        pass
    return out


def _v2_mount() -> Path | None:
    for where in ("/sys/fs/cgroup", "/sys/fs/cgroup/unified"):
        if (Path(where) / "cgroup.controllers").exists():
            return Path(where)
    return None


@dataclass
class TreeLimits:
    """A cgroup holding one worker's whole process tree (memory and process count together), or
    nothing where none can be made (`kind` == ""; the per-process rlimits then stand alone).

    `enter()` runs in the worker's child before exec (moves it in); `oom_kills()` counts the
    kernel's out-of-memory kills inside; `close()` removes the groups."""

    kind: str
    dirs: tuple[Path, ...]

    @classmethod
    def create(cls, name: str, memory_bytes: int | None, max_processes: int = MAX_PROCESSES) -> TreeLimits:
        own = _cgroup_paths()
        v2 = _v2_mount()
        if v2 is not None and "" in own:
            parent = v2 / own[""].lstrip("/")
            try:
                enabled = (parent / "cgroup.subtree_control").read_text().split()
            except OSError:
                enabled = []
            if "memory" in enabled and "pids" in enabled:
                made = cls._make("v2", [parent / name])
                if made is not None:
                    made._write(
                        {
                            "memory.max": memory_bytes,
                            "memory.swap.max": 0 if memory_bytes else None,
                            "pids.max": max_processes,
                        }
                    )
                    return made
        v1 = Path("/sys/fs/cgroup")
        if all((v1 / c / "cgroup.procs").exists() for c in ("memory", "pids")) and "memory" in own:
            made = cls._make("v1", [v1 / c / own.get(c, "/").lstrip("/") / name for c in ("memory", "pids")])
            if made is not None:
                made._write(
                    {
                        "memory.limit_in_bytes": memory_bytes,
                        "memory.memsw.limit_in_bytes": memory_bytes,
                        "pids.max": max_processes,
                    }
                )
                return made
        return cls("", ())

    @classmethod
    def _make(cls, kind: str, dirs: list[Path]) -> TreeLimits | None:
        made = []
        try:
            for d in dirs:
                d.mkdir()
                made.append(d)
        except OSError:
            for d in made:
                d.rmdir()
            return None
        return cls(kind, tuple(dirs))

    def _write(self, values: dict[str, int | None]) -> None:
        for key, value in values.items():
            if value is None:
                continue
            for d in self.dirs:
                if (d / key).exists():
                    try:
                        (d / key).write_text(str(int(value)))
                    except OSError:  # e.g. memsw without swap accounting: the memory limit still holds
                        pass

    def enter(self) -> None:
        """Move the calling process (a child before exec) into the groups."""
        for d in self.dirs:
            with open(d / "cgroup.procs", "w") as fh:
                fh.write(str(os.getpid()))

    def oom_kills(self) -> int:
        """How many processes the kernel killed inside for want of memory."""
        for d in self.dirs:
            for name in ("memory.events", "memory.oom_control"):
                try:
                    for line in (d / name).read_text().splitlines():
                        key, _, value = line.partition(" ")
                        if key == "oom_kill":
                            return int(value)
                except (OSError, ValueError):
                    continue
        return 0

    def close(self) -> None:
        import time

        for d in self.dirs:
            for _ in range(50):  # the killed tree may take a moment to leave
                try:
                    d.rmdir()
                    break
                except FileNotFoundError:
                    break
                except OSError:
                    time.sleep(0.02)


def nproc_limit(tree: TreeLimits, uid: int | None) -> int | None:
    """The RLIMIT_NPROC for a worker where no cgroup counts its processes: the kernel counts every
    task (thread) of the uid, so it is `MAX_PROCESSES` more than that uid runs now (None: the cgroup's
    pids.max holds)."""
    if tree.kind:
        return None
    owner = os.getuid() if uid is None else uid
    running = 0
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            fields = dict(line.split(":", 1) for line in status.read_text().splitlines() if ":" in line)
            if int(fields["Uid"].split()[0]) == owner:
                running += int(fields["Threads"])
        except (OSError, KeyError, ValueError):
            continue  # a process that ended while we looked
    return running + MAX_PROCESSES


def limit_child(tree: TreeLimits, memory_bytes: int | None, uid: int | None, nproc: int | None) -> None:
    """In the worker's child before exec: a new session, the cgroup, the rlimits, then the uid.
    Limits set here bind bwrap, the worker and everything it starts (soft = hard: not liftable)."""
    import resource

    os.setsid()
    tree.enter()
    resource.setrlimit(resource.RLIMIT_FSIZE, (MAX_FILE_BYTES, MAX_FILE_BYTES))
    if memory_bytes is not None:
        resource.setrlimit(resource.RLIMIT_AS, (memory_bytes, memory_bytes))
    if nproc is not None:
        resource.setrlimit(resource.RLIMIT_NPROC, (nproc, nproc))
    if uid is not None:
        os.setgroups([])
        os.setgid(uid)
        os.setuid(uid)


# --------------------------------------------------------------------------- ending a task, inside the sandbox
# (run by the sealed worker's zygote and courier after each task: `bench.sealed`)


def own_children() -> list[int]:
    """The pids of this process's children (``/proc/self/task/*/children``, else a scan of /proc)."""
    tasks = list(Path("/proc/self/task").glob("*/children"))
    if tasks:
        return [int(pid) for t in tasks for pid in t.read_text().split()]
    me, out = os.getpid(), []
    for stat_file in Path("/proc").glob("[0-9]*/stat"):
        try:
            if int(stat_file.read_text().rsplit(")", 1)[1].split()[1]) == me:
                out.append(int(stat_file.parent.name))
        except (OSError, IndexError, ValueError):
            continue
    return out


def end_the_tree(child: int, own_pid_namespace: bool) -> None:
    """Kill the task's child and everything it started, and reap them all (so their CPU time counts)."""
    try:
        os.kill(child, signal.SIGKILL)
    except ProcessLookupError:
        pass
    if own_pid_namespace:
        try:
            os.kill(-1, signal.SIGKILL)  # every process here but init and the zygote (it is sandbox-wide)
        except ProcessLookupError:
            pass  # nobody else was left
    else:  # unsealed: orphans come to us (subreaper); kill our children until none is left
        for _ in range(1000):
            kids = own_children()
            if not kids:
                break
            for kid in kids:
                try:
                    os.kill(kid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            for kid in kids:  # reaped, they leave the list (and their children come to us)
                try:
                    os.waitpid(kid, 0)
                except ChildProcessError:
                    pass
    reap()


def reap() -> None:
    """Wait for every child left (all were killed)."""
    while True:
        try:
            os.waitpid(-1, 0)
        except ChildProcessError:
            return


def wipe(folder: Path) -> None:
    """Empty `folder` without following anything in it. The method's uid owns what it made and may
    have locked it (a folder of mode 0 keeps its files from a plain rmtree): each folder is made
    listable before it is emptied. Every process of the task is dead, so nothing changes meanwhile."""
    try:
        if not os.access(folder, os.R_OK | os.W_OK | os.X_OK):
            os.chmod(folder, 0o700)
        entries = list(os.scandir(folder))
    except OSError:
        return
    for entry in entries:
        path = Path(entry.path)
        if entry.is_dir(follow_symlinks=False):
            wipe(path)
            try:
                path.rmdir()
            except OSError:
                pass
        else:
            try:
                path.unlink()
            except OSError:
                pass


def remove_sysv_ipc() -> None:
    """Remove the SysV shared memory, semaphores and queues a task left (the IPC namespace is the
    sandbox's own, so everything there is the method's)."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    for kind, remove in (
        ("shm", lambda i: libc.shmctl(i, 0, None)),
        ("sem", lambda i: libc.semctl(i, 0, 0)),
        ("msg", lambda i: libc.msgctl(i, 0, None)),
    ):
        try:
            lines = Path(f"/proc/sysvipc/{kind}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and fields[1].lstrip("-").isdigit():
                remove(int(fields[1]))
