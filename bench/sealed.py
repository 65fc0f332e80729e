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

Task folder (format 2; also what ``mocapbench export-tasks`` writes): ``task.json`` (format,
task_id, fps, seed, skeleton joint names / parents / rest offsets in m, bone lengths in m),
``observations.npz`` (`Observations.save_npz`: uv_px, d_px, confidence, occluded, times_s,
camera and joint names, noise_px), ``calibration.json`` (the rig handed to the method),
optionally ``initial_pose.npz`` (``initial_pose_m`` float[J, 3], m) and, only when the task
carries video (``Task.frames``: a method with ``needs_frames`` on a rendered cell), the frames a
camera records: ``frames/<camera>/<frame:06d>.exr``, RGB-only copies of the rendered EXRs (half
``R G B`` exactly as rendered, lossless PIZ; header frame, time_s, camera: no depth or part-id
channel, no true intrinsics) and their index ``frames.json`` (cameras in task order, size,
times_s[C][F]; `bench.task_frames`). RGB-only EXR rather than one compressed npz of float16 RGB:
the same half values, one file per frame that any EXR reader opens and a method reads lazily,
frame by frame (a video method need not hold the whole clip in its memory limit), and no
decoding at write time; it costs about 10-50 % more bytes (stereo x 6 frames: 120 KiB against
81 KiB at 64x48, 529 against 475 KiB at 160x120; the rendered EXRs, with depth and ids, are 188
and 995 KiB) and takes about as long to write (40-110 ms for those 12 frames). Never ``gt.npz``.
Format 1 (no frames) still reads. The answer:
``prediction.npz`` with ``positions_m`` float[F, J, 3] (world, m; a NaN row = a frame given up).
"""

from __future__ import annotations

import atexit
import json
import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_path, atomic_write_text

TASK_FORMAT = 2
#: Task-folder formats `read_task` reads (1: before frames).
READ_FORMATS = (1, 2)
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
SYSTEM_DIRS = ("/usr", "/bin", "/sbin", "/lib", "/lib32", "/lib64", "/etc")


# --------------------------------------------------------------------------- the task folder


def write_task(task, folder: Path) -> Path:
    """Write `task` (a `bench.plugins.Task`) into `folder` in the documented format; returns it."""
    from .camera import save_calibration_json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    obs = task.observations
    with atomic_path(folder / "observations.npz") as tmp, open(tmp, "wb") as fh:
        # `Observations.save_npz`'s keys, uncompressed: the folder is read once, right away
        np.savez(
            fh,
            uv_px=obs.uv_px,
            d_px=obs.d_px,
            confidence=obs.confidence,
            occluded=obs.occluded,
            times_s=obs.times_s,
            camera_names=np.array(obs.camera_names),
            joint_names=np.array(obs.joint_names),
            noise_px=np.array(obs.noise_px),
        )
    save_calibration_json(task.rig, folder / "calibration.json")
    if task.frames is not None:
        from .task_frames import write_task_frames

        write_task_frames(task.frames, folder)
    if task.initial_pose_m is not None:
        with atomic_path(folder / "initial_pose.npz") as tmp, open(tmp, "wb") as fh:
            np.savez(fh, initial_pose_m=np.asarray(task.initial_pose_m, dtype=np.float64))
    sk = task.skeleton
    atomic_write_text(
        folder / "task.json",
        json.dumps(
            {
                "format": TASK_FORMAT,
                "task_id": task.task_id,
                "fps": float(task.fps),
                "seed": int(task.seed),
                "skeleton": {
                    "joint_names": list(sk.joint_names),
                    "parents": np.asarray(sk.parents).tolist(),
                    "offsets_m": np.asarray(sk.offsets_m).tolist(),
                },
                "bone_lengths_m": np.asarray(task.bone_lengths_m, dtype=np.float64).tolist(),
            },
            indent=1,
        )
        + "\n",
    )
    return folder


def read_task(folder: Path):
    """The `Task` of a task folder written by `write_task`."""
    from .camera import load_calibration_json
    from .errors import InputError, read_json_file
    from .motion.core import Skeleton
    from .observe import Observations
    from .plugins import Task
    from .task_frames import read_task_frames

    folder = Path(folder)
    path = folder / "task.json"
    doc = read_json_file(path, "no task.json (not a task folder written by `mocapbench export-tasks`)")
    if not isinstance(doc, dict) or doc.get("format") not in READ_FORMATS:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise InputError(path, "format", f"expected task format {TASK_FORMAT}, got {got!r}")
    missing = [k for k in ("skeleton", "bone_lengths_m", "fps", "seed") if k not in doc]
    if missing:
        raise InputError(path, missing[0], "missing")
    sk = doc["skeleton"]
    initial = None
    if (folder / "initial_pose.npz").exists():
        with np.load(folder / "initial_pose.npz", allow_pickle=False) as z:
            initial = z["initial_pose_m"]
    return Task(
        observations=Observations.load_npz(folder / "observations.npz"),
        rig=load_calibration_json(folder / "calibration.json"),
        skeleton=Skeleton(tuple(sk["joint_names"]), np.asarray(sk["parents"]), np.asarray(sk["offsets_m"])),
        bone_lengths_m=np.asarray(doc["bone_lengths_m"], dtype=np.float64),
        fps=float(doc["fps"]),
        seed=int(doc["seed"]),
        initial_pose_m=initial,
        task_id=str(doc.get("task_id", "")),
        frames=read_task_frames(folder),
    )


def write_prediction(folder: Path, positions_m: np.ndarray) -> Path:
    path = Path(folder) / "prediction.npz"
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, positions_m=np.asarray(positions_m))
    return path


def read_prediction(path: Path) -> np.ndarray:
    """positions_m of a prediction file; ValueError naming the file when it is not one."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return np.asarray(z["positions_m"])
    except (OSError, KeyError, ValueError, EOFError) as exc:
        raise ValueError(f"{path}: not a prediction file ({type(exc).__name__}: {exc})") from None


# --------------------------------------------------------------------------- the worker side


def _worker_main() -> int:
    """``python -m bench.sealed``: serve one method's tasks. Reads the method spec, then one task
    folder name per line from stdin; answers one JSON line per request on its original stdout."""
    reply = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # whatever the method prints (Python or C level) goes to the log, never into the replies
    sys.stdout = sys.stderr
    spec = sys.stdin.readline().strip()
    try:
        from .plugins import get_method

        method = get_method(spec)
    except BaseException as exc:  # noqa: BLE001 - reported to the runner, which makes it the run's failure
        reply.write(
            json.dumps({"status": "error", "reason": f"cannot load {spec}: {type(exc).__name__}: {exc}"}) + "\n"
        )
        return 1
    reply.write(json.dumps({"status": "ready"}) + "\n")
    for line in sys.stdin:
        folder = Path(line.strip())
        try:
            task = read_task(folder)
            t0 = time.perf_counter()
            prediction = method.reconstruct(task)
            method_s = time.perf_counter() - t0
            positions = getattr(prediction, "positions_m", None)
            if positions is None:
                raise TypeError(f"reconstruct returned {type(prediction).__name__}, not a Prediction")
            write_prediction(folder, positions)
            reply.write(json.dumps({"status": "ok", "method_s": method_s}) + "\n")
        except MemoryError:
            reply.write(json.dumps({"status": "error", "reason": "raised MemoryError (memory limit)"}) + "\n")
        except BaseException as exc:  # noqa: BLE001 - a method's crash is its own result
            reply.write(json.dumps({"status": "error", "reason": f"raised {type(exc).__name__}: {exc}"[:500]}) + "\n")
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                return 1
    return 0


# --------------------------------------------------------------------------- the runner side


@dataclass(frozen=True)
class Limits:
    """What a method run may use: wall time (s) and address space (GB; None = unlimited)."""

    time_s: float = 60.0
    memory_gb: float | None = 8.0


@dataclass(frozen=True)
class SealedResult:
    """A method run's outcome: positions_m (None on failure), the failure reason, the method's own
    time (s), the isolation overhead around it (s: task I/O and messages) and the time spent
    starting a worker for this run (s; 0 when the method's worker was reused)."""

    positions_m: np.ndarray | None
    reason: str
    method_s: float
    overhead_s: float
    start_s: float = 0.0


_WARNED: set[str] = set()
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


def bwrap_path() -> str | None:
    """The bubblewrap binary, or None (with one warning per process) where there is none."""
    path = shutil.which("bwrap")
    if path is None and "bwrap" not in _WARNED:
        _WARNED.add("bwrap")
        warnings.warn(
            "bubblewrap (bwrap) not found: methods run in their own process with a clean environment and "
            "limits, but the file system is not sealed (install Debian's bubblewrap)",
            stacklevel=2,
        )
    return path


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


def _sandbox_command(root: Path, spec: str, hidden: list[Path], env: dict) -> list[str]:
    import site

    args = [
        bwrap_path() or "bwrap",
        "--unshare-all",
        "--die-with-parent",
        "--new-session",
        "--dev",
        "/dev",
        "--proc",
        "/proc",
        "--tmpfs",
        "/tmp",
    ]
    binds = []
    for d in map(Path, SYSTEM_DIRS):  # merged-/usr systems: /bin, /lib, ... are symlinks into /usr
        if d.is_symlink():
            args += ["--symlink", os.readlink(d), str(d)]
        elif d.exists():
            binds.append(d)
    binds += [Path(sys.base_prefix), Path(sys.prefix), *map(Path, site.getsitepackages())]
    binds += _package_dirs(spec)[0]
    binds += [Path(p) for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]  # the user's own entries
    for path in dict.fromkeys(p.resolve() for p in binds if p.exists()):
        args += ["--ro-bind", str(path), str(path)]
    for path in dict.fromkeys(Path(h).resolve() for h in hidden):
        if any(path.is_relative_to(b.resolve()) for b in binds if b.exists()) and path.is_dir():
            args += ["--tmpfs", str(path)]  # e.g. the cache inside a bound checkout: seen empty
    args += ["--bind", str(root), str(root), "--chdir", str(root), "--clearenv"]
    for key, value in env.items():
        args += ["--setenv", key, value]
    return args + [sys.executable, "-m", "bench.sealed"]


class SealedMethod:
    """One method's worker process, started on demand and reused across its tasks.

    hidden: folders the worker must not see (the cache, the run folder) where they lie inside
    a folder it is given (bwrap mode)."""

    def __init__(
        self, spec: str, limits: Limits = Limits(), hidden: list[Path] | None = None, sandbox: bool | None = None
    ):
        self.spec, self.limits = spec, limits
        self.hidden = [Path(h) for h in (hidden or [])]
        self.sandbox = (bwrap_path() is not None) if sandbox is None else sandbox
        _sweep_stale_roots()
        self.root = Path(tempfile.mkdtemp(prefix=f"{ROOT_PREFIX}{os.getpid()}-"))
        self._proc: subprocess.Popen | None = None
        self._reply = None
        self._count = 0
        self.start_s = 0.0

    def _env(self) -> dict:
        env = {k: os.environ[k] for k in PASSED_ENV if k in os.environ}
        # the worker starts elsewhere: absolute entries only, plus where the method's own code was found
        entries = [str(Path(p).resolve()) for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
        entries += [str(r) for r in _package_dirs(self.spec)[1]]
        if entries:
            env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(entries))
        env.update(PATH="/usr/local/bin:/usr/bin:/bin", HOME=str(self.root))
        env.setdefault("LANG", "C.UTF-8")
        return env

    def _limit(self):  # in the child, before exec: limits the method cannot lift
        import resource

        os.setsid()
        if self.limits.memory_gb is not None:
            limit = int(self.limits.memory_gb * 2**30)
            resource.setrlimit(resource.RLIMIT_AS, (limit, limit))

    def _start(self) -> str:
        """Start the worker; '' when it is ready, else why it is not."""
        t0 = time.perf_counter()
        env = self._env()
        cmd = (
            _sandbox_command(self.root, self.spec, self.hidden, env)
            if self.sandbox
            else [sys.executable, "-m", "bench.sealed"]
        )
        log = open(self.root / "worker.log", "ab")
        try:
            self._proc = subprocess.Popen(
                cmd,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=log,
                cwd=self.root,
                env=env,
                preexec_fn=self._limit,
                text=True,
                close_fds=True,
            )
        finally:
            log.close()
        self._reply = self._proc.stdout
        self._proc.stdin.write(self.spec + "\n")
        self._proc.stdin.flush()
        msg, why = self._receive(STARTUP_LIMIT_S)
        self.start_s += time.perf_counter() - t0
        if msg is None:
            return f"worker did not start: {why}"
        if msg.get("status") != "ready":
            self._kill()
            return msg.get("reason", "worker did not start")
        return ""

    def _receive(self, timeout_s: float) -> tuple[dict | None, str]:
        ready, _, _ = select.select([self._reply], [], [], max(timeout_s, 0.0))
        if not ready:
            self._kill()
            return None, f"time limit: still running after {timeout_s:g} s (killed)"
        line = self._reply.readline()
        if not line:  # the worker died
            code = self._proc.wait()
            self._close_pipes()
            self._proc = None
            return None, self._death(code)
        return json.loads(line), ""

    def _death(self, code: int) -> str:
        what = f"killed by signal {signal.Signals(-code).name}" if code < 0 else f"exited with code {code}"
        tail = ""
        log = self.root / "worker.log"
        if log.exists():
            lines = [ln for ln in log.read_text(errors="replace").splitlines() if ln.strip()]
            tail = f" ({lines[-1][:200]})" if lines else ""
        return f"method process {what}{tail}"

    def _kill(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            try:
                os.killpg(self._proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._proc.wait()
        self._close_pipes()
        self._proc = None

    def _close_pipes(self) -> None:
        for f in (self._proc.stdin, self._proc.stdout) if self._proc else ():
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        self._reply = None

    def run(self, task) -> SealedResult:
        """Run the method on `task` in its worker; never raises for the method's fault."""
        started = 0.0
        if self._proc is None or self._proc.poll() is not None:
            t_start = time.perf_counter()
            why = self._start()
            started = time.perf_counter() - t_start
            if why:
                return SealedResult(None, why, 0.0, 0.0, started)
        self._count += 1
        t0 = time.perf_counter()
        folder = write_task(task, self.root / f"task-{self._count:06d}")
        try:
            self._proc.stdin.write(folder.name + "\n")
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError):
            self._kill()
            return SealedResult(None, "method process died before its task", 0.0, 0.0)
        t_sent = time.perf_counter()
        msg, why = self._receive(self.limits.time_s)
        waited = time.perf_counter() - t_sent
        try:
            if msg is None:
                return SealedResult(None, why, waited, 0.0, started)
            if msg.get("status") != "ok":
                return SealedResult(None, msg.get("reason", "failed"), waited, 0.0, started)
            try:
                positions = read_prediction(folder / "prediction.npz")
            except ValueError as exc:
                return SealedResult(None, f"wrong output: {exc}", waited, 0.0, started)
            method_s = float(msg.get("method_s", waited))
            return SealedResult(positions, "", method_s, time.perf_counter() - t0 - method_s, started)
        finally:
            shutil.rmtree(folder, ignore_errors=True)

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
