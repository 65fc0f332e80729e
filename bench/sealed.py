"""Sealed method runs: every method in its own sandboxed process, blind to the ground truth.

A method run crosses a process boundary twice, as files: the runner writes the `Task` into a
task folder (the format below), the method's worker process reads it, runs the method and
writes ``prediction.npz`` beside it. The worker never receives a path to the cache, the run
folder or the ground truth:

- it is started in its own empty work folder with a clean environment (``PATH``, ``HOME`` =
  the work folder, ``LANG``, ``PYTHONPATH`` and the BLAS threading/kernel variables; no
  ``MOCAPBENCH_*``), ``argv`` = ``python -m bench.sealed``, and reads its method spec and each
  task folder's name from its stdin;
- on Linux with bubblewrap (``bwrap``, Debian's ``bubblewrap``) it runs in new namespaces (no
  network, its own PIDs) that see, read-only, only the system (``/usr``, ``/etc``, the
  libraries), the Python installation and its site-packages, and the package folders of
  mocapbench and of the method, plus its work folder read-write; the cache and the run
  folder are covered by empty tmpfs mounts where they would lie inside a bound folder.
  Without bwrap it still runs in its own process with the clean environment and the limits,
  and a warning says the file system is not sealed;
- limits it cannot lift: the wall-time limit is enforced from outside (the runner kills the
  process group at the limit; cancelling a timer inside the method changes nothing), the
  address space by ``RLIMIT_AS`` (soft = hard, set before the worker starts).

A crash, ``os._exit``, a signal, a time-out, a memory error or a malformed answer is the run's
failure, with its reason; the next task of that method gets a fresh worker. A worker serves
one method spec only (never two methods: a method is one trust domain) and is reused across
that method's tasks, so the per-run cost is the task's file I/O and two pipe messages
(`SealedMethod.overhead_s`, reported by `mocapbench perf`).

What is not sealed: a method's own code is imported by the runner too (to read its declared
name, version and requirements), so import-time side effects are trusted, and so is the
method's use of the kernel (bwrap's namespaces are not a defence against a kernel exploit).

The task folder's format, and the reading of an answer that trusts nothing in it: `bench.taskformat`.
"""

from __future__ import annotations

import atexit
import json
import math
import os
import secrets
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .sandbox import end_the_tree, remove_sysv_ipc, wipe
from .taskformat import (
    PREDICTION,
    parse_prediction,
    prediction_bytes_bound,
    read_regular_file,
    read_task,
    write_prediction,
    write_task,
)

#: Seconds a fresh worker may take to import the method and say it is ready.
STARTUP_LIMIT_S = 120.0
#: Environment variables a worker inherits (BLAS kernels and threading keep results and speed as in
#: the runner); everything else, every MOCAPBENCH_* included, is dropped.
PASSED_ENV = (
    "LANG",
    "LC_ALL",
    "PYTHONPATH",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "OPENBLAS_NUM_THREADS",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
    "DRJIT_LIBLLVM_PATH",
)


# counted in its children's CPU time.

STATUS = ".status.json"
#: The exit code of a task's process that could not write its status (its output folder full).
EXIT_NO_STATUS = 70
#: The most bytes of a status file, of a reply line and of a failure reason.
STATUS_BYTES, LINE_BYTES, REASON_CHARS = 64 * 1024, 256 * 1024, 500
#: The most of a failed run's worker stderr kept in its failure log (the end of it).
FAILURE_LOG_BYTES = 64 * 1024


def _prctl(option: int, value: int) -> None:
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(option, value, 0, 0, 0)


PR_SET_DUMPABLE, PR_SET_CHILD_SUBREAPER = 4, 36


def _child(method, folder: Path, outbox: Path, cpu_s: float, reply_fd: int, reader=None) -> None:
    """A task's process: limits, the method on the task, its answer and status into the outbox.
    reader: the task folder's reader (`read_task`; a light worker's `bench.env_task.read_task_light`)."""
    import resource
    import traceback

    os.dup2(os.open(os.devnull, os.O_RDONLY), 0)
    os.close(reply_fd)  # the zygote's pipes to the runner are not the method's
    os.setsid()  # its own group: the unsealed fallback kills it by group
    soft = max(1, int(np.ceil(cpu_s)))
    resource.setrlimit(resource.RLIMIT_CPU, (soft, soft + 1))  # SIGXCPU, then SIGKILL
    status: dict = {"status": "error", "reason": "no answer"}
    try:
        task = (reader or read_task)(folder)
        t0 = time.perf_counter()
        prediction = method.reconstruct(task)
        method_s = time.perf_counter() - t0
        positions = getattr(prediction, "positions_m", None)
        if positions is None:
            raise TypeError(f"reconstruct returned {type(prediction).__name__}, not a Prediction")
        write_prediction(outbox, positions)
        status = {"status": "ok", "method_s": method_s}
    except MemoryError:
        status = {"status": "error", "reason": "raised MemoryError (memory limit)"}
    except BaseException as exc:  # noqa: BLE001 - a method's crash is its own result
        status = {
            "status": "error",
            "reason": f"raised {type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc()[-8000:],
        }
    try:
        with open(outbox / STATUS, "w") as fh:
            json.dump(status, fh, default=str)
    except BaseException:  # noqa: BLE001 - e.g. the method filled its output folder
        os._exit(EXIT_NO_STATUS)
    os._exit(0)


def _courier(reply, outbox: Path, scratch: list[Path], max_bytes: int, sealed: bool) -> None:
    """After the task's tree is dead: send the outbox's status and answer, then wipe."""
    try:
        try:
            status = flat_status(json.loads(read_regular_file(outbox / STATUS, STATUS_BYTES)))
        except FileNotFoundError:
            status = {"status": "error", "reason": ""}  # the process ended before it said anything
        except (OSError, ValueError, RecursionError) as exc:  # RecursionError: JSON nested past the stack
            status = {"status": "error", "reason": f"unreadable status ({type(exc).__name__}: {str(exc)[:200]})"}
        data = b""
        if status.get("status") == "ok":
            try:
                data = read_regular_file(outbox / PREDICTION, max_bytes)
            except FileNotFoundError:
                status = {"status": "error", "reason": f"wrote no {PREDICTION}"}
            except (OSError, ValueError) as exc:
                status = {"status": "error", "reason": f"wrong output: {exc}"}
        status["bytes"] = len(data)
        reply.write(json.dumps(status).encode() + b"\n" + data)  # flat and capped: well under LINE_BYTES
        reply.flush()
        for folder in (outbox, *scratch):
            wipe(folder)
        if sealed:
            remove_sysv_ipc()
    finally:
        os._exit(0)


def flat_status(raw: object) -> dict:
    """The fields of a status file the runner reads, each of its type and capped in length: the
    method's process can write that file, so nothing nested, huge or of another type goes up."""
    if not isinstance(raw, dict):
        raise ValueError("not an object")
    status = {"status": "ok" if raw.get("status") == "ok" else "error"}
    for key, cap in (("reason", 8 * REASON_CHARS), ("traceback", 8000)):
        if isinstance(raw.get(key), str):
            status[key] = raw[key][-cap:] if key == "traceback" else raw[key][:cap]
    method_s = raw.get("method_s")
    if isinstance(method_s, int | float) and not isinstance(method_s, bool) and math.isfinite(method_s):
        status["method_s"] = float(method_s)
    return status


def _import_what_a_task_needs() -> None:
    """Import, once in the zygote, the modules `read_task` and `write_prediction` use, so that no
    task's fork pays for them (they hold no task data)."""
    from . import calibration, camera, observations, task_frames  # noqa: F401
    from .motion import core  # noqa: F401


def _worker_main() -> int:
    """``python -m bench.sealed``: the zygote. Reads its set-up (JSON: spec, inbox, outbox, scratch
    folders, sealed, light), then one request per line ({"task": name, "cpu_s": s, "max_bytes": n}); for
    each, writes the zygote's line ({"exit": code, "cpu_s": used}) then the courier's (status,
    reason, method_s, bytes) followed by that many bytes of the answer."""
    import resource

    reply = os.fdopen(os.dup(1), "wb")
    os.dup2(2, 1)  # whatever the method prints (Python or C level) goes to the log, never into the replies
    sys.stdout = sys.stderr
    setup = json.loads(sys.stdin.readline())
    spec, inbox, outbox = setup["spec"], Path(setup["inbox"]), Path(setup["outbox"])
    scratch, sealed = [Path(p) for p in setup["scratch"]], bool(setup["sealed"])
    # light: the method's own environment (`bench.environments`), numpy and the standard library only;
    # the spec names the method's class by module (no entry points there) and the task is read lightly
    light = bool(setup.get("light", False))
    reader = None
    try:
        from .plugins import get_method

        method = get_method(spec)
        if light:
            from .env_task import read_task_light as reader
    except BaseException as exc:  # noqa: BLE001 - reported to the runner, which makes it the run's failure
        why = f"cannot load {spec}: {type(exc).__name__}: {exc}"[:REASON_CHARS]
        reply.write(json.dumps({"status": "error", "reason": why}).encode() + b"\n")
        reply.flush()
        return 1
    if not light:
        _import_what_a_task_needs()
    _prctl(PR_SET_DUMPABLE, 0)
    _prctl(PR_SET_CHILD_SUBREAPER, 1)
    reply.write(b'{"status": "ready"}\n')
    reply.flush()
    for line in sys.stdin:
        request = json.loads(line)
        name = str(request["task"])
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        child = os.fork()
        if child == 0:
            _child(method, inbox / name, outbox, float(request["cpu_s"]), reply.fileno(), reader)
        _, code = os.waitpid(child, 0)
        end_the_tree(child, sealed and os.getpid() <= 2)  # pid 2: under bwrap's init in its own namespace
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        used = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
        exit_code = -os.WTERMSIG(code) if os.WIFSIGNALED(code) else os.WEXITSTATUS(code)
        reply.write(json.dumps({"exit": exit_code, "cpu_s": used}).encode() + b"\n")
        reply.flush()
        courier = os.fork()
        if courier == 0:
            _courier(reply, outbox, scratch, int(request["max_bytes"]), sealed)
        os.waitpid(courier, 0)
    return 0


# --------------------------------------------------------------------------- the runner side


@dataclass(frozen=True)
class Limits:
    """What a method run may use: CPU time (s, the whole process tree's), a wall-time backstop of
    `wall_factor` x that (against a method that sleeps or blocks), and memory (GB; None =
    unlimited: the process tree's cgroup where one can be made, else each process's address space)."""

    time_s: float = 60.0
    memory_gb: float | None = 8.0
    wall_factor: float = 5.0

    @property
    def wall_s(self) -> float:
        return self.wall_factor * self.time_s


@dataclass(frozen=True)
class SealedResult:
    """A method run's outcome: positions_m (None on failure), the failure reason, the method's own
    time (s), the isolation overhead around it (s: task I/O, the fork, messages and the wipe) and
    the time spent starting a worker for this run (s; 0 when the method's worker was warm)."""

    positions_m: np.ndarray | None
    reason: str
    method_s: float
    overhead_s: float
    start_s: float = 0.0
    #: On failure, what to debug it with: the reason, the method's traceback (when it raised) and
    #: what its worker wrote to stderr during this task (`SealedMethod.failure_log`); '' on success.
    log: str = ""


#: Work folders are named after the process that owns them, so a process that died without
#: cleaning up (a killed pool or Dask worker) leaves folders the next one can tell are stale.
ROOT_PREFIX = "mocapbench-sealed-"


def _sweep_stale_roots() -> None:
    """Remove the work folders of processes that no longer exist."""
    for folder in Path(tempfile.gettempdir()).glob(f"{ROOT_PREFIX}*-*"):
        pid = folder.name[len(ROOT_PREFIX) :].split("-", 1)[0]
        if not pid.isdigit():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            shutil.rmtree(folder, ignore_errors=True)
        except PermissionError:  # another user's live process
            pass


def _package_dirs(spec: str) -> tuple[list[Path], list[Path]]:
    """(folders or files to bind, import roots to put on the worker's PYTHONPATH) of the packages
    a worker imports: mocapbench's (bench, reconstructors) and the top-level package or module of
    the method (and of methods it wraps). An import root is only added for code found outside
    the Python installation (e.g. a module on the runner's sys.path)."""
    import importlib.util

    from .plugins import get_method

    names = {"bench", "reconstructors"}
    method = get_method(spec)
    for obj in (method, *vars(method).values()):
        module = type(obj).__module__
        if module and module != "builtins":
            names.add(module.split(".")[0])
    installed = [Path(p).resolve() for p in (sys.prefix, sys.base_prefix)]
    binds, roots = [], []
    for name in sorted(names):
        found = importlib.util.find_spec(name)
        if found is None or found.origin in (None, "built-in", "frozen"):
            continue
        origin = Path(found.origin).resolve()
        path = origin.parent if origin.name == "__init__.py" else origin
        binds.append(path)
        if not any(path.is_relative_to(p) for p in installed) and name not in ("bench", "reconstructors"):
            roots.append(path.parent)
    return binds, roots


def light_spec(spec: str) -> str:
    """The spec a light worker loads (`bench.environments`: no entry points there): the registered
    name replaced by the ``module:Class`` of the class it names, the arguments kept
    (`bench.spec`'s canonical text)."""
    import dataclasses

    from .plugins import get_method
    from .spec import parse_spec

    cls = type(get_method(spec))
    return str(dataclasses.replace(parse_spec(spec), name=f"{cls.__module__}:{cls.__qualname__}"))


def _clean(text: object, limit: int = REASON_CHARS) -> str:
    """A method-made string as one printable line of at most `limit` characters."""
    return "".join(c if c.isprintable() else " " for c in str(text))[:limit]


class _Channel:
    """The runner's end of a worker's reply pipe: lines and byte counts read against a deadline,
    never more than asked for (the worker is untrusted)."""

    def __init__(self, fd: int):
        self.fd, self.buffer = fd, b""

    def _fill(self, deadline: float) -> bool:
        ready, _, _ = select.select([self.fd], [], [], max(deadline - time.monotonic(), 0.0))
        if not ready:
            raise TimeoutError
        chunk = os.read(self.fd, 1 << 20)
        self.buffer += chunk
        return bool(chunk)

    def line(self, deadline: float) -> bytes | None:
        """The next line (None at end of file); ValueError past `LINE_BYTES`."""
        while b"\n" not in self.buffer:
            if len(self.buffer) > LINE_BYTES:
                raise ValueError("reply line too long")
            if not self._fill(deadline):
                return None
        line, self.buffer = self.buffer.split(b"\n", 1)
        return line

    def exact(self, n: int, deadline: float) -> bytes | None:
        while len(self.buffer) < n:
            if not self._fill(deadline):
                return None
        data, self.buffer = self.buffer[:n], self.buffer[n:]
        return data


class SealedMethod:
    """One method's worker (a zygote in its sandbox), started on demand and reused across its tasks;
    each task runs in a fresh fork of it.

    hidden: folders the worker must not see (the cache, the run folder) where they lie inside
    a folder it is given (bwrap mode)."""

    def __init__(
        self, spec: str, limits: Limits = Limits(), hidden: list[Path] | None = None, sandbox: bool | None = None
    ):
        from .sandbox import bwrap_path

        self.spec, self.limits = spec, limits
        self.hidden = [Path(h) for h in (hidden or [])]
        self.sandbox = (bwrap_path() is not None) if sandbox is None else sandbox
        _sweep_stale_roots()
        # runner-private (its log, never bound); the inbox is bound read-only; out and tmp serve the
        # unsealed fallback only (sealed, they are the sandbox's own tmpfs mounts)
        self.root = Path(tempfile.mkdtemp(prefix=f"{ROOT_PREFIX}{os.getpid()}-"))
        self.inbox = self.root / "inbox"
        for folder in (self.inbox, self.root / "out", self.root / "tmp"):
            folder.mkdir(mode=0o755)
        os.chmod(self.root, 0o711)  # an unprivileged sandbox uid may reach the inbox, not list the root
        self.log = self.root / "worker.log"
        os.close(os.open(self.log, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
        self._proc: subprocess.Popen | None = None
        self._channel: _Channel | None = None
        self._tree = None
        self.start_s = 0.0

    def _environment(self):
        """The method's own built environment (`bench.environments.BuiltEnvironment`), None when it
        runs in the runner's; InputError when it declares one that is not built."""
        from .environments import locate
        from .plugins import get_method

        declared = get_method(self.spec).requirements.environment
        return None if declared is None else locate(declared)

    def _env(self, home: str, built=None) -> dict:
        env = {k: os.environ[k] for k in PASSED_ENV if k in os.environ}
        if built is not None:
            # the method's own environment: none of the runner's import paths (its numpy is not the
            # method's), only the folders holding mocapbench's and the method's packages
            env.pop("PYTHONPATH", None)
            entries = [str(p.parent) for p in _package_dirs(self.spec)[0]]
        else:
            # the worker starts elsewhere: absolute entries only, plus where the method's own code was found
            entries = [str(Path(p).resolve()) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
            entries += [str(r) for r in _package_dirs(self.spec)[1]]
        if entries:
            env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(entries))
        env.update(PATH="/usr/local/bin:/usr/bin:/bin", HOME=home, TMPDIR=home)
        env.setdefault("LANG", "C.UTF-8")
        return env

    def _binds(self, built=None) -> list[Path]:
        import site

        if built is not None:  # the environment's folders are bound late (they may lie in the hidden cache)
            return [p for p in _package_dirs(self.spec)[0] if p.exists()]
        binds = [Path(sys.base_prefix), Path(sys.prefix), *map(Path, site.getsitepackages())]
        binds += _package_dirs(self.spec)[0]
        binds += [Path(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]  # the user's own entries
        return [p for p in binds if p.exists()]

    def _start(self) -> str:
        """Start the worker; '' when it is ready, else why it is not."""
        from .errors import InputError
        from .sandbox import INBOX, OUTBOX, TreeLimits, limit_child, nproc_limit, sandbox_command, sandbox_uid

        t0 = time.perf_counter()
        try:
            built = self._environment()
            spec = self.spec if built is None else light_spec(self.spec)
        except (InputError, ValueError) as exc:
            return f"cannot start: {exc}"
        python = sys.executable if built is None else str(built.python)
        memory = None if self.limits.memory_gb is None else int(self.limits.memory_gb * 2**30)
        self._tree = TreeLimits.create(self.root.name, memory)
        if self.sandbox:
            binds = self._binds(built)
            late = [] if built is None else built.binds
            uid = sandbox_uid([*binds, *late, self.inbox])
            env = self._env("/tmp", built)
            cmd = sandbox_command(python, binds, self.hidden, self.inbox, env, late)
            setup = {"inbox": INBOX, "outbox": OUTBOX, "scratch": ["/tmp", "/dev/shm"], "sealed": True}
        else:
            uid, env = None, self._env(str(self.root / "tmp"), built)
            cmd = [python, "-m", "bench.sealed"]
            setup = {"inbox": str(self.inbox), "outbox": str(self.root / "out"), "sealed": False}
            setup["scratch"] = [str(self.root / "tmp")]
        setup["light"] = built is not None
        nproc = nproc_limit(self._tree, uid)
        tree = self._tree
        with open(self.log, "ab") as log:
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log,
                cwd="/",
                env=env,
                preexec_fn=lambda: limit_child(tree, memory, uid, nproc),
                close_fds=True,
            )
        self._channel = _Channel(self._proc.stdout.fileno())
        self._send(dict(setup, spec=spec))
        try:
            line = self._channel.line(time.monotonic() + STARTUP_LIMIT_S)
            msg = json.loads(line) if line is not None else None
        except TimeoutError:
            self._kill()
            return f"worker did not start: still starting after {STARTUP_LIMIT_S:g} s (killed)"
        except ValueError:
            msg = {"reason": "worker did not start: malformed reply"}
        finally:
            self.start_s += time.perf_counter() - t0
        if not isinstance(msg, dict) or msg.get("status") != "ready":
            why = self._death() if msg is None else _clean(msg.get("reason", "worker did not start"))
            self._kill()
            return why
        return ""

    def _send(self, msg: dict) -> None:
        self._proc.stdin.write(json.dumps(msg).encode() + b"\n")
        self._proc.stdin.flush()

    def _death(self) -> str:
        code = self._proc.wait() if self._proc is not None else 0
        what = f"killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        return f"method process {what}{self._log_tail()}"

    def _log_size(self) -> int:
        try:
            return os.stat(self.log).st_size
        except OSError:
            return 0

    def failure_log(self, reason: str, status: dict, log_start: int) -> str:
        """A failed run's full story, for ``failures/<task>.log`` in the run folder: the reason, the
        method's traceback when it raised (capped by `flat_status`) and what the worker wrote to its
        stderr since byte `log_start` of its log (the last `FAILURE_LOG_BYTES`). The log is the runner's
        own file (the worker holds only its fd), opened without following links and read bounded."""
        parts = [f"reason: {reason}"]
        trace = status.get("traceback")
        if isinstance(trace, str) and trace.strip():
            parts.append("traceback (in the method's process):\n" + trace.rstrip())
        try:
            fd = os.open(self.log, os.O_RDONLY | os.O_NOFOLLOW)
            with os.fdopen(fd, "rb") as fh:
                size = os.fstat(fh.fileno()).st_size
                fh.seek(max(log_start, size - FAILURE_LOG_BYTES))
                text = fh.read(FAILURE_LOG_BYTES).decode(errors="replace")
        except OSError:
            text = ""
        if text.strip():
            parts.append("worker stderr during this task:\n" + text.rstrip())
        return "\n\n".join(parts) + "\n"

    def _log_tail(self) -> str:
        """' (the log's last line)', from the runner's own log file (the worker holds only its fd)."""
        try:
            with open(self.log, "rb") as fh:
                fh.seek(max(0, os.fstat(fh.fileno()).st_size - 4096))
                lines = [ln for ln in fh.read().decode(errors="replace").splitlines() if ln.strip()]
        except OSError:
            return ""
        return f" ({_clean(lines[-1], 200)})" if lines else ""

    def _kill(self) -> None:
        if self._proc is not None:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass  # it ended on its own meanwhile
            self._proc.wait()
            for f in (self._proc.stdin, self._proc.stdout):
                try:
                    f.close()
                except OSError:
                    pass
        if self._tree is not None:
            self._tree.close()
        self._proc, self._channel, self._tree = None, None, None

    def _exchange(self, name: str, max_bytes: int) -> tuple[dict, dict, bytes]:
        """Send one task and read the zygote's and the courier's replies (TimeoutError past the wall
        backstop, EOFError when the worker died, ValueError on a malformed reply)."""
        self._send({"task": name, "cpu_s": self.limits.time_s, "max_bytes": max_bytes})
        deadline = time.monotonic() + self.limits.wall_s
        replies = []
        for _ in range(2):
            line = self._channel.line(deadline)
            if line is None:
                raise EOFError
            try:
                msg = json.loads(line)
            except RecursionError:
                raise ValueError("reply nested too deep") from None
            if not isinstance(msg, dict):
                raise ValueError("reply is not an object")
            replies.append(msg)
        zygote, status = replies
        size = status.get("bytes", 0)
        if not isinstance(size, int) or not 0 <= size <= max_bytes:
            raise ValueError(f"answer of {size!r} bytes")
        data = self._channel.exact(size, deadline + 10.0)  # the courier runs after the limit's tree
        if data is None:
            raise EOFError
        return zygote, status, data

    def run(self, task) -> SealedResult:
        """Run the method on `task` in a fresh fork of its worker; never raises for the method's fault."""
        started = 0.0
        if self._proc is None or self._proc.poll() is not None:
            t_start = time.perf_counter()
            why = self._start()
            started = time.perf_counter() - t_start
            if why:
                return SealedResult(None, why, 0.0, 0.0, started, self.failure_log(why, {}, 0))
        t0 = time.perf_counter()
        name = f"task-{secrets.token_hex(8)}"
        folder = self.inbox / name
        folder.mkdir(mode=0o755)  # exclusive; the sandbox sees the inbox read-only
        try:
            write_task(task, folder)
            for path in folder.rglob("*"):
                path.chmod(0o755 if path.is_dir() else 0o644)
            max_bytes = prediction_bytes_bound(task.num_frames, task.num_joints)
            oom_before = self._tree.oom_kills()
            log_start = self._log_size()
            t_sent = time.perf_counter()
            try:
                zygote, status, data = self._exchange(name, max_bytes)
            except TimeoutError:
                self._kill()
                waited, why = time.perf_counter() - t_sent, self._backstop_reason()
                return SealedResult(None, why, waited, 0.0, started, self.failure_log(why, {}, log_start))
            except EOFError:
                why = self._death()
                self._kill()
                log = self.failure_log(why, {}, log_start)
                return SealedResult(None, why, time.perf_counter() - t_sent, 0.0, started, log)
            except ValueError as exc:
                self._kill()
                why = f"malformed reply from the method's worker ({_clean(exc)})"
                return SealedResult(None, why, 0.0, 0.0, 0.0, self.failure_log(why, {}, log_start))
            waited = time.perf_counter() - t_sent
            why = self._failure(zygote, status, self._tree.oom_kills() > oom_before)
            if why:
                return SealedResult(None, why, waited, 0.0, started, self.failure_log(why, status, log_start))
            try:
                positions = parse_prediction(data, PREDICTION, max_bytes)
            except ValueError as exc:
                why = f"wrong output: {exc}"
                return SealedResult(None, why, waited, 0.0, started, self.failure_log(why, status, log_start))
            method_s = status.get("method_s", waited)
            method_s = float(method_s) if isinstance(method_s, int | float) and 0 <= method_s <= waited else waited
            return SealedResult(positions, "", method_s, time.perf_counter() - t0 - method_s, started)
        finally:
            shutil.rmtree(folder, ignore_errors=True)

    def _backstop_reason(self) -> str:
        return (
            f"time limit: still running after {self.limits.wall_s:g} s of wall time (killed; the limit is "
            f"{self.limits.time_s:g} s of CPU time, the wall-time backstop {self.limits.wall_factor:g}x that)"
        )

    def _failure(self, zygote: dict, status: dict, oom: bool) -> str:
        """Why a finished run failed ('' when it did not), from the zygote's and the courier's replies."""
        cpu_s, code = zygote.get("cpu_s"), zygote.get("exit")
        cpu_s = float(cpu_s) if isinstance(cpu_s, int | float) else 0.0
        if oom:
            return f"memory limit: the process tree went over {self.limits.memory_gb:g} GB (killed)"
        killed_at_limit = code == -signal.SIGKILL and cpu_s >= 0.99 * self.limits.time_s  # RLIMIT_CPU's hard limit
        if code == -signal.SIGXCPU or killed_at_limit:
            return f"time limit: killed at the CPU-time limit of {self.limits.time_s:g} s"
        if cpu_s > self.limits.time_s:
            return (
                f"time limit: its processes used {cpu_s:.1f} s of CPU time, over the limit of {self.limits.time_s:g} s"
            )
        if code == EXIT_NO_STATUS:
            from .sandbox import OUT_BYTES

            return f"could not write its answer: its output folder is full ({OUT_BYTES >> 20} MiB) or unwritable"
        if status.get("status") == "ok" and code == 0:
            return ""
        reason = _clean(status.get("reason", ""))
        if reason:
            return reason
        if isinstance(code, int) and code < 0:
            try:
                return f"method process killed by signal {signal.Signals(-code).name}{self._log_tail()}"
            except ValueError:
                return f"method process killed by signal {-code}"
        return f"method process exited with code {code}{self._log_tail()}"

    def close(self) -> None:
        self._kill()
        shutil.rmtree(self.root, ignore_errors=True)


# One worker per (method spec, limits, hidden folders, thread) in this process (a worker serves one
# task at a time; a Dask worker may run tasks on several threads); cleared in forked children.
_POOL: dict[tuple, SealedMethod] = {}


def sealed_method(spec: str, limits: Limits, hidden: list[Path] | None = None) -> SealedMethod:
    import threading

    key = (spec, limits, tuple(str(h) for h in hidden or []), threading.get_ident())
    if key not in _POOL:
        _POOL[key] = SealedMethod(spec, limits, hidden)
    return _POOL[key]


def close_all() -> None:
    """Stop every worker this process started."""
    for method in list(_POOL.values()):
        method.close()
    _POOL.clear()


def _forget_after_fork() -> None:  # a forked child must not share its parent's workers
    _POOL.clear()


os.register_at_fork(after_in_child=_forget_after_fork)
atexit.register(close_all)


if __name__ == "__main__":
    sys.exit(_worker_main())
