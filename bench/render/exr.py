"""One EXR per camera-frame (OpenEXR 3.x Python API: ``OpenEXR.File``, a dict of channels).

Layout of ``frames/<camera>/<frame>.exr`` (single-part scanline image, ZIP compression):

=========  =======  ===================================================================
channel    type     meaning
=========  =======  ===================================================================
``R G B``  half     linear radiance (sensor values after the sensor model)
``Z``      float32  camera-frame depth z, m (``inf`` where a pixel sees no geometry)
``id``     uint32   part id: 0 = background, else a body segment or marker (body.py)
=========  =======  ===================================================================

Custom header attributes:

=================  ============================  =====================================
key                EXR type                      meaning
=================  ============================  =====================================
``K``              m33d (float64 3x3)            intrinsics of this image, px
``frame``          int                           video frame index
``time_s``         double vector, 1 element      mid-exposure time of the frame, s:
                                                 ``frame / fps + exposure_s / 2`` (with a
                                                 rolling shutter, of the first row; row v
                                                 is later by ``v / (H - 1) * readout_s``).
                                                 Stored as float64: a plain Python float
                                                 would be a 32-bit ``float``
``camera``         string                        camera name
=================  ============================  =====================================

Writes are atomic (temporary name beside the target, then rename). `read_exr` raises
`RenderError` naming the file and the cause for a missing, truncated or corrupt file, or
one without these channels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import OpenEXR

from ..atomic import atomic_path
from .errors import RenderError

RGB_CHANNELS = ("R", "G", "B")
DEPTH_CHANNEL = "Z"
PART_ID_CHANNEL = "id"
HEADER_KEYS = ("K", "frame", "time_s", "camera")


@dataclass(frozen=True)
class ExrFrame:
    rgb: np.ndarray  # float32[H, W, 3], linear (exactly the stored half values)
    depth_m: np.ndarray  # float32[H, W], camera z, m
    part_id: np.ndarray  # uint32[H, W], 0 = background
    header: dict  # K float64[3, 3], frame int, time_s float (mid-exposure, s), camera str (+ OpenEXR's own keys)


def write_exr(
    path: str | Path,
    rgb: np.ndarray,
    depth_m: np.ndarray,
    part_id: np.ndarray,
    *,
    K: np.ndarray,
    frame: int,
    time_s: float,
    camera: str,
) -> Path:
    """Write one camera-frame atomically.

    rgb: float[H, W, 3] linear (stored as half: values beyond +-65504 become inf);
    depth_m: float[H, W] camera z, m (stored as float32); part_id: int[H, W] >= 0 (uint32);
    K: float[3, 3] px; frame: index; time_s: mid-exposure time, s (the pipeline writes
    ``frame / fps + exposure_s / 2``, not the frame start); camera: name.
    """
    path = Path(path)
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"rgb must be [H, W, 3], got shape {rgb.shape}")
    height, width = rgb.shape[:2]
    depth = np.asarray(depth_m, dtype=np.float32)
    ids = np.asarray(part_id)
    for name, arr in (("depth_m", depth), ("part_id", ids)):
        if arr.shape != (height, width):
            raise ValueError(f"{name} must be [{height}, {width}] like rgb, got shape {arr.shape}")
    if ids.size and (ids.min() < 0 or ids.max() > np.iinfo(np.uint32).max):
        raise ValueError("part_id must fit in uint32")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"K must be 3x3, got shape {K.shape}")
    rgb_half = rgb.astype(np.float16)
    channels = {c: np.ascontiguousarray(rgb_half[..., i]) for i, c in enumerate(RGB_CHANNELS)}
    channels[DEPTH_CHANNEL] = np.ascontiguousarray(depth)
    channels[PART_ID_CHANNEL] = np.ascontiguousarray(ids.astype(np.uint32))
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        "K": K.copy(),
        "frame": int(frame),
        "time_s": np.array([float(time_s)], dtype=np.float64),
        "camera": str(camera),
    }
    with atomic_path(path) as tmp:
        with OpenEXR.File(header, channels) as exr:
            exr.write(str(tmp))
    return path


def read_exr(path: str | Path) -> ExrFrame:
    """Read a file written by `write_exr`; `RenderError` (file and cause) if it cannot be."""
    path = Path(path)
    if not path.is_file():
        raise RenderError(path, None, "no such EXR file")
    try:
        with OpenEXR.File(str(path), separate_channels=True) as exr:
            header: dict[str, Any] = dict(exr.header())
            channels = {name: ch.pixels for name, ch in exr.channels().items()}
    except Exception as exc:  # the binding raises RuntimeError for truncated / corrupt data
        raise RenderError(path, None, f"cannot read EXR (truncated or corrupt?): {exc}") from None
    wanted = RGB_CHANNELS + (DEPTH_CHANNEL, PART_ID_CHANNEL)
    missing = [c for c in wanted if c not in channels]
    if missing:
        raise RenderError(path, None, f"EXR lacks channel(s) {missing} (has {sorted(channels)})")
    missing = [k for k in HEADER_KEYS if k not in header]
    if missing:
        raise RenderError(path, None, f"EXR header lacks {missing}")
    expected = {"R": np.float16, "G": np.float16, "B": np.float16, "Z": np.float32, "id": np.uint32}
    for name, dtype in expected.items():
        if channels[name].dtype != dtype:
            raise RenderError(path, None, f"channel {name!r} is {channels[name].dtype}, expected {np.dtype(dtype)}")
    rgb = np.stack([channels[c] for c in RGB_CHANNELS], axis=-1).astype(np.float32)
    time_s = np.asarray(header["time_s"], dtype=np.float64).reshape(-1)
    header["K"] = np.asarray(header["K"], dtype=np.float64)
    header["frame"] = int(header["frame"])
    header["time_s"] = float(time_s[0])
    header["camera"] = str(header["camera"])
    return ExrFrame(
        rgb=rgb,
        depth_m=np.asarray(channels[DEPTH_CHANNEL], dtype=np.float32),
        part_id=np.asarray(channels[PART_ID_CHANNEL], dtype=np.uint32),
        header=header,
    )
