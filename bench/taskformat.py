"""The task folder: how a `Task` crosses a process boundary as files, and how the answer comes back.

Every sealed run (`bench.sealed`) and ``mocapbench export-tasks`` (`bench.blind`) write one; the
method's worker reads it, and its answer is read back without trusting it (`read_prediction`,
`parse_prediction`).

Task folder (format 2): ``task.json`` (format,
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

import errno
import json
import os
from pathlib import Path

import numpy as np

from .atomic import atomic_path, atomic_write_text

TASK_FORMAT = 2
#: Task-folder formats `read_task` reads (1: before frames).
READ_FORMATS = (1, 2)
#: The answer's file name in the task's output folder.
PREDICTION = "prediction.npz"


def write_task(task, folder: Path) -> Path:
    """Write `task` (a `bench.plugins.Task`) into `folder` in the documented format; returns it."""
    from .calibration import save_calibration_json

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    task.observations.save_npz(folder / "observations.npz", compressed=False)  # read once, right away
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


def read_task(folder: Path, read_observations=None, read_calibration=None):
    """The `Task` of a task folder written by `write_task`. `read_observations` (path -> observations)
    and `read_calibration` (path -> rig) read ``observations.npz`` and ``calibration.json``: by default
    `bench.observations.Observations.load_npz` and `bench.calibration.load_calibration_json`; the worker of
    a method's own environment passes readers that need numpy only (`bench.env_task`)."""
    from .errors import InputError, read_json_file
    from .motion.core import Skeleton
    from .plugins import Task
    from .task_frames import read_task_frames

    if read_observations is None:
        from .observations import Observations

        read_observations = Observations.load_npz
    if read_calibration is None:
        from .calibration import load_calibration_json as read_calibration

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
        observations=read_observations(folder / "observations.npz"),
        rig=read_calibration(folder / "calibration.json"),
        skeleton=Skeleton(tuple(sk["joint_names"]), np.asarray(sk["parents"]), np.asarray(sk["offsets_m"])),
        bone_lengths_m=np.asarray(doc["bone_lengths_m"], dtype=np.float64),
        fps=float(doc["fps"]),
        seed=int(doc["seed"]),
        initial_pose_m=initial,
        task_id=str(doc.get("task_id", "")),
        frames=read_task_frames(folder),
    )


def write_prediction(folder: Path, positions_m: np.ndarray) -> Path:
    path = Path(folder) / PREDICTION
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, positions_m=np.asarray(positions_m))
    return path


def prediction_bytes_bound(num_frames: int, num_joints: int) -> int:
    """The most bytes an answer of F x J x 3 float64 needs as an npz (data, headers, slack)."""
    return num_frames * num_joints * 3 * 8 + 64 * 1024


def parse_prediction(data: bytes, where: str, max_bytes: int) -> np.ndarray:
    """positions_m of an npz's bytes, read without trusting them: no pickle, the array's unpacked
    size checked (against `max_bytes`) before it is decompressed. ValueError naming `where`."""
    import io
    import zipfile

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as zf:
            try:
                info = zf.getinfo("positions_m.npy")
            except KeyError:
                raise ValueError(f"no positions_m array (has {', '.join(zf.namelist()[:5]) or 'nothing'})") from None
            if info.file_size > max_bytes:
                raise ValueError(f"positions_m unpacks to {info.file_size} bytes, over the {max_bytes} it may take")
            with zf.open(info) as fh:
                raw = fh.read(max_bytes + 1)
        if len(raw) > max_bytes:
            raise ValueError(f"positions_m unpacks to over {max_bytes} bytes")
        return np.lib.format.read_array(io.BytesIO(raw), allow_pickle=False)
    except Exception as exc:  # noqa: BLE001 - hostile bytes: whatever the parsers raise is the answer's fault
        raise ValueError(f"{where}: not a prediction file ({type(exc).__name__}: {exc})"[:500]) from None


def read_regular_file(path: Path, max_bytes: int) -> bytes:
    """The bytes of `path` when it is a regular file of at most `max_bytes`: never follows a symlink,
    never opens a FIFO or a device for reading (OSError/ValueError naming the file otherwise)."""
    import stat

    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise ValueError(f"{path.name} is not a regular file")
        if info.st_size > max_bytes:
            raise ValueError(f"{path.name} is {info.st_size} bytes, over the {max_bytes} it may take")
        chunks, left = [], max_bytes + 1
        while left > 0:
            chunk = os.read(fd, min(left, 1 << 20))
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        data = b"".join(chunks)
        if len(data) > max_bytes:
            raise ValueError(f"{path.name} grew past {max_bytes} bytes while read")
        return data
    finally:
        os.close(fd)


def read_prediction(path: Path, max_bytes: int) -> np.ndarray:
    """positions_m of a prediction file (a blind submission's); ValueError naming the file when it is
    not a regular npz file of at most `max_bytes` holding one."""
    path = Path(path)
    try:
        data = read_regular_file(path, max_bytes)
    except OSError as exc:
        why = "a symbolic link" if exc.errno == errno.ELOOP else (exc.strerror or str(exc))
        raise ValueError(f"{path}: not a prediction file ({why})") from None
    except ValueError as exc:
        raise ValueError(f"{path}: not a prediction file ({exc})") from None
    return parse_prediction(data, str(path), max_bytes)


# --------------------------------------------------------------------------- the worker side
#
# A worker is a zygote: it imports the method, then forks one child per task, so each task runs in
# a process that has seen no other task. The zygote itself never touches a task's data: the child
# reads the task and writes its answer and status into the outbox; once the child and everything it
# started are dead, a second short-lived fork (the courier) reads the outbox, sends it to the
# runner, and wipes every writable place (outbox, /tmp, /dev/shm, SysV IPC) for the next task. The
# zygote learns only the child's exit status and CPU time. It is not dumpable (no ptrace, no
# /proc/<pid>/fd or mem for its children) and a child subreaper, so every orphan is reaped by it and
