"""Calibration files: a `bench.camera.Rig` read from and written to mocapbench JSON or anipose TOML.

Calibration files
-----------------
Two formats, read and written exactly (``load(save(rig)) == rig`` bit for bit;
floats are written with Python's shortest round-tripping ``repr``). Both files' keys are
pydantic models (`CalibrationFile`, `AniposeCamera`: unknown keys are errors, with a "did you
mean"); the values are checked by the camera model (`bench.camera.validate_camera_fields`).

**mocapbench JSON** (``*.json``)::

    {
      "format": "mocapbench.calibration",      # required, literally
      "version": 1,                             # required, integer
      "cameras": [                              # required, non-empty, ordered
        {
          "name": "cam_0",                      # str, unique within the file
          "width_px": 640, "height_px": 480,    # int > 0
          "K": [[fx, s, cx], [0, fy, cy], [0, 0, 1]],   # px; fx, fy > 0
          "dist": [k1, k2, p1, p2, k3],         # OpenCV Brown–Conrady, 5 numbers
          "R": [[...], [...], [...]],           # world -> camera, orthonormal, det +1
          "t": [tx, ty, tz],                    # m, x_cam = R x_world + t
          "fps": 30.0,                          # > 0
          "exposure_s": 0.008,                  # >= 0, shutter open time
          "readout_s": 0.0                      # >= 0, rolling-shutter top-to-bottom time (0 = global)
        }
      ],
      "metadata": {}                            # optional, free-form JSON object
    }

**anipose / aniposelib TOML** (``*.toml``), the layout ``CameraGroup.dump`` writes
and ``CameraGroup.load`` reads: one table per camera, ``[cam_0]``, ``[cam_1]``, …
with ``name`` (str), ``size = [width, height]`` (px), ``matrix`` (3x3 K, px),
``distortions`` (k1 k2 p1 p2 k3; 4 values are accepted, k3 = 0), ``rotation``
(Rodrigues vector, rad, world -> camera) and ``translation`` (the calibration
board's length unit; anipose users often calibrate in mm: pass
``length_unit_m=0.001``), plus a ``[metadata]`` table. We add keys aniposelib
ignores: ``fps``, ``exposure_s``, ``readout_s`` and ``rotation_matrix`` (the exact
R, so our own round trip is exact; when present it must agree with ``rotation``
to 1e-9). ``fisheye = true`` cameras are rejected (a different lens model).
aniposelib's own files carry no frame rate: loading one needs ``fps=`` from the caller
(``load_calibration(path, fps=60.0)``; a camera without ``fps`` and no ``fps=`` raises
`CalibrationError` naming ``cam_N.fps``); ``exposure_s`` then defaults to half the frame
interval (a 180-degree shutter) and ``readout_s`` to 0 (global shutter).
Cameras are read in numeric order of N in ``cam_N``. With 10 or more cameras the keys are
written zero-padded (``cam_00`` .. ``cam_11``): aniposelib orders its cameras by the key's text,
so ``cam_10`` would come before ``cam_2``; unpadded files are read as before.

A bad file raises `CalibrationError` naming the file and the field, e.g.
``rig.json: cameras[1].K: focal length must be > 0 px, got fx=-800.0, fy=800.0``.
"""

from __future__ import annotations

import json
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .atomic import atomic_write_text
from .camera import CalibrationError, Camera, Rig, check_rotation, checked_array, checked_value, validate_camera_fields
from .validation import Bool, Fps, validation_error

__all__ = [
    "CalibrationError",
    "CalibrationFile",
    "AniposeCamera",
    "JSON_FORMAT",
    "JSON_VERSION",
    "camera_to_dict",
    "rig_to_json",
    "rig_from_json",
    "save_calibration_json",
    "load_calibration_json",
    "anipose_keys",
    "rig_to_anipose_toml",
    "rig_from_anipose_toml",
    "save_anipose_toml",
    "load_anipose_toml",
    "load_calibration",
    "save_calibration",
]

JSON_FORMAT = "mocapbench.calibration"
JSON_VERSION = 1

_KEYS_ONLY = ConfigDict(extra="forbid", frozen=True)


# ---- mocapbench JSON ----------------------------------------------------------------------------


class CameraRecord(BaseModel):
    """One camera of a calibration JSON file: its keys (the values are the camera model's to check)."""

    model_config = _KEYS_ONLY
    name: Any
    width_px: Any
    height_px: Any
    K: Any
    dist: Any
    R: Any
    t: Any
    fps: Any
    exposure_s: Any
    readout_s: Any


class CalibrationFile(BaseModel):
    """A mocapbench calibration JSON document (schema in the module docstring)."""

    model_config = _KEYS_ONLY
    format: Literal["mocapbench.calibration"]
    version: Literal[1]
    cameras: list[CameraRecord] = Field(min_length=1)
    metadata: dict[str, Any] = Field(default_factory=dict)


def camera_to_dict(cam: Camera) -> dict:
    return {
        "name": cam.name,
        "width_px": cam.width_px,
        "height_px": cam.height_px,
        "K": cam.K.tolist(),
        "dist": cam.dist.tolist(),
        "R": cam.R.tolist(),
        "t": cam.t.tolist(),
        "fps": cam.fps,
        "exposure_s": cam.exposure_s,
        "readout_s": cam.readout_s,
    }


def rig_to_json(rig: Rig) -> str:
    """The rig as mocapbench calibration JSON text (schema in the module docstring)."""
    doc = CalibrationFile(
        format=JSON_FORMAT,
        version=JSON_VERSION,
        cameras=[CameraRecord(**camera_to_dict(c)) for c in rig.cameras],
        metadata=rig.metadata,
    )
    return json.dumps(doc.model_dump(), indent=2, allow_nan=False) + "\n"


def rig_from_json(text: str, path: str | Path | None = None) -> Rig:
    """Parse mocapbench calibration JSON; CalibrationError names the file and field."""
    try:
        doc = json.loads(text, parse_constant=lambda c: float(c))  # NaN/Infinity reach the finiteness checks
    except json.JSONDecodeError as exc:
        raise CalibrationError(path, "<file>", f"not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise CalibrationError(path, "<file>", "expected a JSON object at the top level")
    calibration = _validated(CalibrationFile, doc, path, "")
    cams = [
        Camera(**validate_camera_fields(record.model_dump(), path, f"cameras[{i}]"))
        for i, record in enumerate(calibration.cameras)
    ]
    return _rig_checked(cams, calibration.metadata, path, "cameras")


def _validated(model: type[BaseModel], doc: dict, path, prefix: str) -> BaseModel:
    """`doc` as `model`, its lists kept as lists (free-form metadata round-trips as written)."""
    try:
        return model.model_validate(doc)
    except ValidationError as exc:
        raise validation_error(path, exc, model, prefix, CalibrationError) from None


def _rig_checked(cams: list[Camera], metadata: dict, path, field_name: str) -> Rig:
    names = [c.name for c in cams]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise CalibrationError(path, field_name, f"duplicate camera names {dup}")
    return Rig(tuple(cams), dict(metadata))


def save_calibration_json(rig: Rig, path: str | Path) -> Path:
    return atomic_write_text(path, rig_to_json(rig))


def load_calibration_json(path: str | Path) -> Rig:
    return rig_from_json(_read(path), Path(path))


def _read(path: str | Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise CalibrationError(path, "<file>", f"cannot read: {exc.strerror or exc}") from None


# ---- anipose TOML ----------------------------------------------------------------------------


class AniposeCamera(BaseModel):
    """One ``[cam_N]`` table of an anipose calibration: aniposelib's keys and ours (module docstring)."""

    model_config = _KEYS_ONLY
    name: Any
    size: Any
    matrix: Any
    distortions: Any
    rotation: Any
    translation: Any
    fisheye: Bool = False
    fps: Any = None
    exposure_s: Any = None
    readout_s: Any = None
    rotation_matrix: Any = None


_CAM_KEY = re.compile(r"cam_(\d+)")


def anipose_keys(count: int) -> list[str]:
    """The table names of `count` cameras: ``cam_0`` .. ``cam_9``, zero-padded from 10 cameras on
    (``cam_00`` .. ``cam_11``) so that aniposelib, which orders them by text, keeps their order."""
    width = len(str(max(count - 1, 0)))
    return [f"cam_{i:0{width}d}" for i in range(count)]


def rig_to_anipose_toml(rig: Rig, length_unit_m: float = 1.0) -> str:
    """The rig in aniposelib's ``CameraGroup.dump`` layout (translation in units of ``length_unit_m``)."""
    from scipy.spatial.transform import Rotation  # here: a sealed worker reads rigs without it (0.7 s of imports)

    doc: dict = {}
    for key, cam in zip(anipose_keys(len(rig.cameras)), rig.cameras):
        doc[key] = {
            "name": cam.name,
            "size": [cam.width_px, cam.height_px],
            "matrix": cam.K.tolist(),
            "distortions": cam.dist.tolist(),
            "rotation": Rotation.from_matrix(cam.R).as_rotvec().tolist(),
            "translation": (cam.t / length_unit_m).tolist(),
            "fps": cam.fps,
            "exposure_s": cam.exposure_s,
            "readout_s": cam.readout_s,
            "rotation_matrix": cam.R.tolist(),
        }
    doc["metadata"] = dict(rig.metadata)
    return tomli_w.dumps(doc)


def rig_from_anipose_toml(
    text: str,
    path: str | Path | None = None,
    length_unit_m: float = 1.0,
    fps: float | None = None,
    exposure_s: float | None = None,
    readout_s: float = 0.0,
) -> Rig:
    """Parse an aniposelib calibration TOML.

    Translations are multiplied by ``length_unit_m`` (1.0: file in metres; 0.001: mm).
    ``fps``, ``exposure_s``, ``readout_s`` are used for cameras whose section lacks them
    (aniposelib's ``CameraGroup.dump`` writes none of them). There is no default frame rate:
    a camera without ``fps`` in the file and no ``fps`` given raises `CalibrationError`
    naming ``cam_N.fps``. ``exposure_s`` defaults to half the frame interval (180-degree shutter).
    """
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(path, "<file>", f"not valid TOML: {exc}") from None
    sections = []
    for key, value in doc.items():
        m = _CAM_KEY.fullmatch(key)
        if m and isinstance(value, dict):
            sections.append((int(m.group(1)), key, value))
        elif key != "metadata":
            raise CalibrationError(path, key, "unexpected top-level key (expected [cam_N] tables and [metadata])")
    if not sections:
        raise CalibrationError(path, "cam_0", "missing (no [cam_N] tables in the file)")
    metadata = doc.get("metadata", {})
    if not isinstance(metadata, dict):
        raise CalibrationError(path, "metadata", "expected a table")
    cams = []
    for _, key, table in sorted(sections):
        sec = _validated(AniposeCamera, table, path, key)
        if sec.fisheye:
            raise CalibrationError(path, f"{key}.fisheye", "fisheye cameras are not supported (Brown–Conrady only)")
        if not isinstance(sec.size, (list, tuple)) or len(sec.size) != 2:
            raise CalibrationError(path, f"{key}.size", f"expected [width, height], got {sec.size!r}")
        dl = sec.distortions
        if not isinstance(dl, (list, tuple)) or len(dl) not in (4, 5):
            raise CalibrationError(
                path, f"{key}.distortions", f"expected 4 or 5 numbers (k1 k2 p1 p2 [k3]), got {dl!r}"
            )
        dist = checked_array(dl, (len(dl),), path, f"{key}.distortions")
        if dist.shape == (4,):
            dist = np.append(dist, 0.0)
        from scipy.spatial.transform import Rotation  # here: see rig_to_anipose_toml

        R = Rotation.from_rotvec(checked_array(sec.rotation, (3,), path, f"{key}.rotation")).as_matrix()
        if sec.rotation_matrix is not None:
            R_exact = checked_array(sec.rotation_matrix, (3, 3), path, f"{key}.rotation_matrix")
            check_rotation(R_exact, path, f"{key}.rotation_matrix")
            if np.abs(R_exact - R).max() > 1e-9:
                raise CalibrationError(
                    path, f"{key}.rotation_matrix", "disagrees with `rotation` (edit both, or remove rotation_matrix)"
                )
            R = R_exact
        t = checked_array(sec.translation, (3,), path, f"{key}.translation") * length_unit_m
        cam_fps = sec.fps if sec.fps is not None else fps
        if cam_fps is None:
            raise CalibrationError(
                path,
                f"{key}.fps",
                "missing: aniposelib does not store the frame rate; pass fps (and exposure_s, default half the "
                "frame interval) when loading, e.g. load_calibration(path, fps=30.0, exposure_s=1/60)",
            )
        cam_fps = checked_value(Fps, cam_fps, path, f"{key}.fps")
        if sec.exposure_s is not None:
            cam_exposure = sec.exposure_s
        else:  # the caller's, or a 180-degree shutter
            cam_exposure = 0.5 / cam_fps if exposure_s is None else exposure_s
        raw = dict(
            name=sec.name,
            K=sec.matrix,
            dist=dist,
            R=R,
            t=t,
            width_px=sec.size[0],
            height_px=sec.size[1],
            fps=cam_fps,
            exposure_s=cam_exposure,
            readout_s=sec.readout_s if sec.readout_s is not None else readout_s,
        )
        fields = validate_camera_fields(raw, path, key)
        cams.append(Camera(**fields))
    return _rig_checked(cams, metadata, path, "name")


def save_anipose_toml(rig: Rig, path: str | Path, length_unit_m: float = 1.0) -> Path:
    return atomic_write_text(path, rig_to_anipose_toml(rig, length_unit_m))


def load_anipose_toml(path: str | Path, length_unit_m: float = 1.0, **defaults) -> Rig:
    return rig_from_anipose_toml(_read(path), Path(path), length_unit_m=length_unit_m, **defaults)


def load_calibration(path: str | Path, **kwargs) -> Rig:
    """Load ``*.json`` (mocapbench) or ``*.toml`` (anipose) by suffix; `kwargs` go to
    `load_anipose_toml` (``length_unit_m``; ``fps`` and ``exposure_s``, needed for a file
    aniposelib wrote, which stores no frame rate)."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        return load_calibration_json(path)
    if path.suffix.lower() == ".toml":
        return load_anipose_toml(path, **kwargs)
    raise CalibrationError(path, "<file>", "unknown calibration format (expected .json or .toml)")


def save_calibration(rig: Rig, path: str | Path, **kwargs) -> Path:
    """Write ``*.json`` (mocapbench) or ``*.toml`` (anipose) by suffix, atomically."""
    path = Path(path)
    if path.suffix.lower() == ".json":
        return save_calibration_json(rig, path)
    if path.suffix.lower() == ".toml":
        return save_anipose_toml(rig, path, **kwargs)
    raise ValueError(f"{path}: unknown calibration format (expected .json or .toml)")
