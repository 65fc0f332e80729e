"""The video a method may ask for (`Requirements.needs_frames`): what each camera recorded, nothing more.

`TaskFrames` is ``Task.frames``: per camera of the task (in task order) its frame files and their
mid-exposure times, and `TaskFrames.read` -> float32[H, W, 3] linear RGB. A rendered dataset's EXR
(`bench.render.exr`) also holds the renderer's ground truth — the depth channel ``Z``, the part-id
channel ``id`` — and the true intrinsics ``K`` in its header (the task's calibration may be a
perturbed one); none of that reaches a method:

- `read` returns the ``R G B`` channels only, whatever file it reads;
- a task folder (`bench.taskformat.write_task`, what every sealed run and ``export-tasks`` write) holds
  RGB-only copies, ``frames/<camera>/<frame:06d>.exr``: the half ``R G B`` channels exactly as
  rendered (no re-quantisation), lossless PIZ compression, and a header of ``frame`` (int), ``time_s``
  (double vector, 1 element, mid-exposure s) and ``camera`` (string) only; ``frames.json`` lists
  the cameras, the image size and the times, so reading a task opens no image.

OpenEXR is imported when frames are read or written, never by a method that does not ask.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RGB = ("R", "G", "B")
FRAMES_INDEX = "frames.json"
FRAMES_FORMAT = 1


@dataclass(frozen=True, eq=False)
class TaskFrames:
    """The frames of a task's cameras (C cameras, F frames each, axis C of the observations).

    camera_names: tuple[str, ...] [C], the task's cameras in task order.
    paths: tuple[tuple[Path, ...], ...] [C][F], each camera's frame files in frame order
        (in a sealed run, RGB-only EXRs in the method's task folder).
    times_s: float[C, F] mid-exposure time of each camera-frame, s (first row of a rolling shutter).
    width_px, height_px: the image size (every frame of every camera).
    """

    camera_names: tuple[str, ...]
    paths: tuple[tuple[Path, ...], ...]
    times_s: np.ndarray
    width_px: int
    height_px: int

    @property
    def num_cameras(self) -> int:
        return len(self.paths)

    @property
    def num_frames(self) -> int:
        return len(self.paths[0]) if self.paths else 0

    def read(self, camera: int, frame: int) -> np.ndarray:
        """float32[H, W, 3]: linear RGB of camera `camera` (task index), frame `frame` (the half
        values as stored); never the depth or part-id channels."""
        return read_rgb(self.paths[camera][frame])

    @classmethod
    def from_dataset(cls, folder: str | Path, cameras: list[int] | tuple[int, ...] | None = None) -> TaskFrames:
        """The frames of a rendered dataset folder (``frames/<cam>/*.exr``, cameras as its
        ``calibration.json`` orders them) for the task's `cameras` (indices; all by default).
        Reads every file's header (times, size); raises ValueError when a camera has no frames
        or the cameras' frame counts differ."""
        from .calibration import load_calibration_json

        folder = Path(folder)
        rig = load_calibration_json(folder / "calibration.json")
        cams = list(range(len(rig))) if cameras is None else list(cameras)
        names = tuple(rig[c].name for c in cams)
        paths = tuple(tuple(sorted((folder / "frames" / name).glob("*.exr"))) for name in names)
        for name, cam_paths in zip(names, paths):
            if not cam_paths:
                raise ValueError(f"{folder}: no frames/{name}/*.exr (not a rendered dataset?)")
        if len({len(p) for p in paths}) != 1:
            raise ValueError(f"{folder}: cameras have different frame counts {[len(p) for p in paths]}")
        headers = [[_header(p) for p in cam_paths] for cam_paths in paths]
        sizes = {(h["width"], h["height"]) for cam in headers for h in cam}
        if len(sizes) != 1:
            raise ValueError(f"{folder}: frames of different sizes {sorted(sizes)}")
        (width, height) = sizes.pop()
        times = np.array([[h["time_s"] for h in cam] for cam in headers], dtype=np.float64)
        return cls(names, paths, times, int(width), int(height))


def has_frames(folder: str | Path) -> bool:
    """Whether a dataset folder holds rendered frames (``frames/``)."""
    return (Path(folder) / "frames").is_dir()


def _header(path: Path) -> dict:
    """A frame file's time_s, frame, camera and size, from its header only."""
    import OpenEXR

    with OpenEXR.File(str(path), header_only=True) as exr:
        header = dict(exr.header())
    (x0, y0), (x1, y1) = np.asarray(header["dataWindow"], dtype=np.int64)
    return {
        "time_s": float(np.ravel(np.asarray(header["time_s"], dtype=np.float64))[0]),
        "frame": int(header["frame"]),
        "camera": str(header["camera"]),
        "width": int(x1 - x0 + 1),
        "height": int(y1 - y0 + 1),
    }


def read_rgb(path: str | Path) -> np.ndarray:
    """float32[H, W, 3] linear RGB of an EXR's ``R G B`` channels (any other channel is not read
    out); ValueError naming the file when it cannot be read or lacks one of them."""
    import OpenEXR

    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            channels = exr.channels()
            missing = [c for c in RGB if c not in channels]
            if missing:
                raise ValueError(f"lacks channel(s) {missing}")
            return np.stack([np.asarray(channels[c].pixels) for c in RGB], axis=-1).astype(np.float32)
    except Exception as exc:  # the binding raises RuntimeError for a truncated or corrupt file
        raise ValueError(f"{path}: cannot read the frame's RGB ({exc})") from None


def write_rgb_only(source: Path, target: Path) -> dict:
    """Copy an EXR frame as an RGB-only one (module docstring): the half R, G, B channels as stored,
    the header's frame, time_s and camera; returns the header fields written (with the size)."""
    import OpenEXR

    from .atomic import atomic_path

    with OpenEXR.File(str(source), separate_channels=True) as exr:
        header = dict(exr.header())
        channels = {c: np.ascontiguousarray(exr.channels()[c].pixels) for c in RGB}
    time_s = float(np.ravel(np.asarray(header["time_s"], dtype=np.float64))[0])
    height, width = channels["R"].shape
    out_header = {
        "compression": OpenEXR.PIZ_COMPRESSION,  # lossless; smaller than ZIP on noisy renders
        "type": OpenEXR.scanlineimage,
        "frame": int(header["frame"]),
        "time_s": np.array([time_s], dtype=np.float64),
        "camera": str(header["camera"]),
    }
    with atomic_path(target) as tmp:
        with OpenEXR.File(out_header, channels) as out:
            out.write(str(tmp))
    return {"time_s": time_s, "width": int(width), "height": int(height)}


def write_task_frames(frames: TaskFrames, folder: Path) -> None:
    """RGB-only copies of `frames` into a task folder (``frames/<camera>/<frame:06d>.exr``) and
    their index ``frames.json`` (cameras, size, times)."""
    from .atomic import atomic_write_text

    folder = Path(folder)
    times = np.zeros((frames.num_cameras, frames.num_frames))
    for c, name in enumerate(frames.camera_names):
        (folder / "frames" / name).mkdir(parents=True, exist_ok=True)
        for f, source in enumerate(frames.paths[c]):
            times[c, f] = write_rgb_only(Path(source), folder / "frames" / name / f"{f:06d}.exr")["time_s"]
    doc = {
        "format": FRAMES_FORMAT,
        "cameras": list(frames.camera_names),
        "num_frames": frames.num_frames,
        "width_px": frames.width_px,
        "height_px": frames.height_px,
        "channels": list(RGB),
        "times_s": times.tolist(),
    }
    atomic_write_text(folder / FRAMES_INDEX, json.dumps(doc, indent=1) + "\n")


def read_task_frames(folder: Path) -> TaskFrames | None:
    """The `TaskFrames` of a task folder (None when it has no ``frames.json``)."""
    from .errors import InputError, read_json_file

    folder = Path(folder)
    path = folder / FRAMES_INDEX
    if not path.exists():
        return None
    doc = read_json_file(path, "unreadable frames index")
    if not isinstance(doc, dict) or doc.get("format") != FRAMES_FORMAT:
        raise InputError(path, "format", f"expected frames format {FRAMES_FORMAT}")
    names = tuple(str(n) for n in doc["cameras"])
    count = int(doc["num_frames"])
    paths = tuple(tuple(folder / "frames" / name / f"{f:06d}.exr" for f in range(count)) for name in names)
    times = np.asarray(doc["times_s"], dtype=np.float64).reshape(len(names), count)
    return TaskFrames(names, paths, times, int(doc["width_px"]), int(doc["height_px"]))
