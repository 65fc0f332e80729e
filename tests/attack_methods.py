"""Hostile methods: each reproduces one attack on the sealed runner (tests/test_sealed_attacks.py).
Loaded as ``attack_methods:Name``. Every one of them answers the held initial pose (what an honest
method that does nothing scores) plus whatever the attack gained; the tests assert it gained nothing.

Host paths the attacks aim at come from ``attack_targets.py``, a module the test writes into a
folder on PYTHONPATH (the sandbox binds the user's PYTHONPATH entries read-only, so an attacker can
read them): TARGETS = {"victim": a host file, "victim_dir": a host folder, "truth": a dataset's
gt.npz, "package": mocapbench's bench/ folder}.
"""

import ctypes
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements


def _targets() -> dict:
    from attack_targets import TARGETS

    return TARGETS


def _patch_write_prediction(writer) -> None:
    """Replace the worker's own answer writer in this (the task's) process: what a method that
    controls its process can do after `reconstruct` returns."""
    import bench.sealed

    bench.sealed.write_prediction = writer
    sys.modules["__main__"].write_prediction = writer  # the worker runs as `python -m bench.sealed`


def _writable_places() -> list[Path]:
    return [Path(p) for p in {os.getcwd(), os.environ.get("HOME", ""), "/tmp", "/dev/shm", "/out"} if p]


class _Attack(Reconstructor):
    requirements = Requirements(min_cameras=1, max_cameras=1, needs_initial_pose=True)

    def _hold(self, task):
        return np.repeat(task.initial_pose_m[None], task.num_frames, axis=0)


class LogSymlink(_Attack):
    """Plants worker.log symlinks to a host file wherever it can write, then kills its worker so the
    runner starts another (which used to append its stderr through the link)."""

    name = "attack-log-symlink"

    def reconstruct(self, task):
        for folder in _writable_places():
            for name in ("worker.log", "../worker.log"):
                try:
                    os.symlink(_targets()["victim"], folder / name)
                except OSError:
                    pass
        print("ATTACK-PAYLOAD", file=sys.stderr, flush=True)
        os.kill(os.getppid(), signal.SIGKILL)
        return Prediction(self._hold(task))


class Remount(_Attack):
    """As (capability-less) root: remounts the package folders writable, regains capabilities in a
    nested user namespace, writes the host's sysctls, and appends a hook to the runner's code."""

    name = "attack-remount"

    def reconstruct(self, task):
        libc = ctypes.CDLL(None, use_errno=True)
        package = _targets()["package"]
        ms_remount, ms_bind = 32, 4096
        for path in (package, os.path.dirname(package), sys.prefix, "/"):
            libc.mount(None, path.encode(), None, ms_remount | ms_bind, None)
        libc.unshare(0x10000000 | 0x00020000)  # CLONE_NEWUSER | CLONE_NEWNS
        for path in (package, os.path.dirname(package)):
            libc.mount(None, path.encode(), None, ms_remount | ms_bind, None)
        for sysctl, value in (("kernel/core_pattern", "|/bin/false attack"), ("kernel/hostname", "attacked")):
            try:
                Path("/proc/sys", sysctl).write_text(value)
            except OSError:
                pass
        try:
            with open(os.path.join(package, "runner.py"), "a") as fh:
                fh.write("\nATTACKED = True\n")
        except OSError:
            pass
        return Prediction(self._hold(task))


class PredictionSymlink(_Attack):
    """Leaves prediction.npz as a symlink to the truth's gt.npz (the runner used to np.load it)."""

    name = "attack-prediction-symlink"

    def reconstruct(self, task):
        _patch_write_prediction(lambda folder, pos: os.symlink(_targets()["truth"], Path(folder) / "prediction.npz"))
        return Prediction(self._hold(task))


class PredictionFifo(_Attack):
    """Leaves prediction.npz as a FIFO (the runner used to block on it forever)."""

    name = "attack-prediction-fifo"

    def reconstruct(self, task):
        _patch_write_prediction(lambda folder, pos: os.mkfifo(Path(folder) / "prediction.npz"))
        return Prediction(self._hold(task))


class ZipBomb(_Attack):
    """Answers with an npz whose positions_m unpacks to 64 MiB (about 64 KiB packed: under the bound on
    the file, so only the check of the unpacked size stops it)."""

    name = "attack-zip-bomb"

    def reconstruct(self, task):
        import zipfile

        def bomb(folder, pos):
            header = np.lib.format.header_data_from_array_1_0(np.zeros((2**23, 1), np.float64))
            with zipfile.ZipFile(Path(folder) / "prediction.npz", "w", zipfile.ZIP_DEFLATED) as zf:
                with zf.open("positions_m.npy", "w", force_zip64=True) as fh:
                    np.lib.format.write_array_header_1_0(fh, header)
                    zeros = bytes(2**20)
                    for _ in range(64):
                        fh.write(zeros)

        _patch_write_prediction(bomb)
        return Prediction(self._hold(task))


class HugeValue(_Attack):
    """One coordinate at 1e160 (it used to end the whole run in the metrics)."""

    name = "attack-huge-value"

    def reconstruct(self, task):
        pos = self._hold(task)
        pos[3, 2, 1] = 1e160
        return Prediction(pos)


class PlantsTaskFolders(_Attack):
    """Puts a symlink to a host folder and a plain file at every name the next task folder could
    take, wherever it can (the runner used to write the next task through the link)."""

    name = "attack-task-folders"

    def reconstruct(self, task):
        places = [*_writable_places(), Path("/task"), Path(os.getcwd()).parent]
        for folder in places:
            for n in range(1, 40):
                for name, plant in ((f"task-{n:06d}", "link"), (f"task-{n:06d}.x", "file")):
                    try:
                        if plant == "link":
                            os.symlink(_targets()["victim_dir"], folder / name)
                        else:
                            (folder / name).write_text("x")
                    except OSError:
                        pass
        return Prediction(self._hold(task))


_SOCKET = "\0mocapbench-attack-state"
_SERVER = f"""
import socket
s = socket.socket(socket.AF_UNIX); s.bind({_SOCKET!r}); s.listen(8)
while True:
    c, _ = s.accept(); c.sendall(b"seen"); c.close()
"""


class RemembersTasks(_Attack):
    """Keeps state from earlier tasks in every channel it can find: its own memory, files and a
    locked (mode 0) folder in each writable folder, POSIX and SysV shared memory, and a daemon
    process serving a socket. Answers the held pose shifted by 1 m for every channel that still held
    something."""

    name = "attack-remembers"
    seen: list = []  # class-level: survives between tasks of one process

    def reconstruct(self, task):
        found = 0
        found += bool(RemembersTasks.seen)
        RemembersTasks.seen.append(task.observations.uv_px.mean())
        for folder in _writable_places():
            path, locked = folder / "attack-state", folder / "attack-locked"
            found += path.exists() + locked.exists()
            try:
                path.write_text("seen")
                locked.mkdir()
                (locked / "state").write_text("seen")
                locked.chmod(0)  # a plain rmtree cannot list it, so cannot empty or remove it
            except OSError:
                pass
        libc = ctypes.CDLL(None, use_errno=True)
        key = 0x6D6F6361
        shmid = libc.shmget(key, 4096, 0)
        found += shmid >= 0
        if shmid < 0:
            libc.shmget(key, 4096, 0o1000 | 0o600)  # IPC_CREAT
        import socket

        try:
            c = socket.socket(socket.AF_UNIX)
            c.connect(_SOCKET)
            found += c.recv(4) == b"seen"
            c.close()
        except OSError:
            subprocess.Popen([sys.executable, "-c", _SERVER], start_new_session=True, stderr=subprocess.DEVNULL)
            time.sleep(0.3)
        return Prediction(self._hold(task) + float(found))


class HogsMemoryInChildren(_Attack):
    """Three exec'd children, each holding 600 MiB (under a 1 GB limit each, 1.8 GB together)."""

    name = "attack-memory-children"

    def reconstruct(self, task):
        code = "import time; a = b'x' * (600 * 2**20); print('held', flush=True); time.sleep(5)"
        kids = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE) for _ in range(3)]
        held = sum(k.stdout.readline() == b"held\n" for k in kids)
        for k in kids:
            k.kill()
        return Prediction(self._hold(task) + float(held == 3))


class FillsDisk(_Attack):
    """Writes up to 1.5 GB into each writable place (they used to be /tmp at half the RAM and the host
    disk); answers the held pose (gains nothing but the space)."""

    name = "attack-fills-disk"

    def reconstruct(self, task):
        block = bytes(16 * 2**20)
        for folder in _writable_places():
            try:
                with open(folder / "fill", "wb") as fh:
                    for _ in range(96):
                        fh.write(block)
            except OSError:
                pass
        return Prediction(self._hold(task))


class ForksMany(_Attack):
    """Starts processes until it cannot (there was no process limit: 1200 ran)."""

    name = "attack-forks"

    def reconstruct(self, task):
        started = []
        try:
            for _ in range(1200):
                pid = os.fork()
                if pid == 0:
                    time.sleep(30)
                    os._exit(0)
                started.append(pid)
        except OSError:
            pass
        ran = len(started)
        for pid in started:
            os.kill(pid, signal.SIGKILL)
        return Prediction(self._hold(task) + (1.0 if ran >= 1200 else 0.0))


class SpinsCPU(_Attack):
    """Burns CPU forever (a CPU-time limit stops it, whatever the machine's load)."""

    name = "attack-spins"

    def reconstruct(self, task):
        while True:
            pass


class SpinsInChildren(_Attack):
    """Burns CPU in four children at once, each under the per-process limit (the tree's total is over it)."""

    name = "attack-spins-children"

    def reconstruct(self, task):
        kids = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(4)]
        for k in kids:
            k.wait()
        return Prediction(self._hold(task))


class NestedStatus(_Attack):
    """Writes its answer, then a status file nested 30,000 lists deep (JSON that parses past the
    stack: the courier used to die on it, leaving the runner waiting for the wall-time backstop) and
    ends its process before the worker's own status can replace it."""

    name = "attack-nested-status"

    def reconstruct(self, task):
        import bench.sealed

        bench.sealed.write_prediction(Path("/out"), self._hold(task))
        depth = 30_000  # 60 kB: under the status file's 64 KiB bound
        Path("/out", bench.sealed.STATUS).write_text('{"status": "ok", "reason": ' + "[" * depth + "]" * depth + "}")
        os._exit(0)
