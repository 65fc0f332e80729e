"""Rig files (``scenes/rigs/*.toml``): cameras relative to the clip, merged and checked (`load_rig`).

The file's layout is in `bench.config`'s docstring; `bench.rigs.frame_rig` places a `RigSpec`'s
cameras around a clip.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import fields
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field
from pydantic.dataclasses import dataclass

from ..camera import intrinsics_from_fov
from .errors import _CONFIG, RIGS_DIR, ConfigError, parse, read_toml, resolve
from .types import Bool, ExposureS, Finite, Float, Fps, ImagePx, Int, Name, SettingsFile, Str, Unit

HfovDeg = Annotated[Float, Field(gt=0, lt=180)]
HeightM = Annotated[Float, Field(gt=0, le=1000)]
Margin = Annotated[Float, Field(ge=1, le=100)]
DistanceM = Literal["auto"] | Annotated[Float, Field(gt=0, le=1e4)]
Distortion = tuple[Finite, Finite, Finite, Finite, Finite]


@dataclass(frozen=True, config=_CONFIG)
class CameraPatch:
    """Camera keys a rig's ``[camera]``, a ``[[cameras]]`` entry or a preset's ``[camera]`` may set
    (None = not set here). Units: deg, px, frames per second, s, m."""

    hfov_deg: HfovDeg | None = None  # horizontal field of view, edge to edge of the image width
    width_px: ImagePx | None = None
    height_px: ImagePx | None = None
    fps: Fps | None = None
    exposure_s: ExposureS | None = None  # shutter open time per frame, <= 1/fps
    readout_s: ExposureS | None = None  # rolling-shutter readout, first to last row, <= 1/fps
    height_m: HeightM | None = None  # camera centre height above the floor (world y)
    margin: Margin | None = None  # bounding sphere radius x margin must fit the narrower FOV
    distance_m: DistanceM | None = None  # horizontal distance from the clip centre, or "auto"
    dist: Distortion | None = None  # lens distortion k1 k2 p1 p2 k3

    def items(self) -> dict[str, Any]:
        """The camera keys this patch sets (a [[cameras]] entry's name and azimuth are not among them)."""
        return {f.name: getattr(self, f.name) for f in fields(CameraPatch) if getattr(self, f.name) is not None}


#: Every camera key's default (a rig file's ``[camera]`` table overrides them).
CAMERA_DEFAULTS: dict[str, Any] = {
    "hfov_deg": 60.0,
    "width_px": 640,
    "height_px": 480,
    "fps": 30.0,
    "exposure_s": 0.008,
    "readout_s": 0.0,
    "height_m": 1.4,
    "margin": 1.15,
    "distance_m": "auto",
    "dist": (0.0, 0.0, 0.0, 0.0, 0.0),
}


@dataclass(frozen=True, config=_CONFIG, kw_only=True)
class CameraEntry(CameraPatch):
    """One ``[[cameras]]`` table: a name, an azimuth, and any camera key."""

    name: Name
    azimuth_deg: Annotated[Float, Field(ge=-360, le=360)]  # 0 = in front, +90 = on the performer's left


@dataclass(frozen=True, config=_CONFIG)
class SensorSettings:
    """A rig's ``[sensor]`` table: the image sensor of every camera (bench.render.sensor)."""

    exposure: Bool = True  # stage switch: multiply linear radiance by exposure_gain
    exposure_gain: Annotated[Float, Field(ge=0, le=1e6)] = 1.0  # linear radiance -> sensor value
    vignetting: Bool = False  # stage switch: cos^4 falloff with the off-axis angle
    vignetting_strength: Unit = 1.0  # 0 = none, 1 = full cos^4
    shot_noise: Bool = True  # stage switch: Poisson photon noise
    read_noise: Bool = True  # stage switch: Gaussian read noise
    full_well_e: Annotated[Float, Field(gt=0, le=1e9)] = 10000.0  # electrons at sensor value 1.0, e-
    read_noise_e: Annotated[Float, Field(ge=0, le=1e6)] = 3.0  # read noise standard deviation, e-
    quantization: Bool = True  # stage switch: clip to [0, 1], round to 2^bits - 1 levels
    bits: Annotated[Int, Field(ge=1, le=16)] = 8  # ADC bit depth


@dataclass(frozen=True, config=_CONFIG)
class RigFile:
    """A rig file as written (``scenes/rigs/*.toml``); `bench.rigs.load_rig` merges it into a RigSpec."""

    cameras: Annotated[tuple[CameraEntry, ...], Field(min_length=1)]
    description: Str = ""
    camera: CameraPatch = CameraPatch()
    sensor: SensorSettings = SensorSettings()


@dataclasses.dataclass(frozen=True)
class CameraSpec:
    """One camera of a rig file, every key merged and checked, relative to the clip (deg, px, s, m)."""

    name: str
    azimuth_deg: float
    hfov_deg: float
    width_px: int
    height_px: int
    fps: float
    exposure_s: float
    readout_s: float
    height_m: float
    margin: float
    distance_m: float | None  # None = auto
    dist: tuple[float, ...]

    @property
    def K(self):
        return intrinsics_from_fov(self.hfov_deg, self.width_px, self.height_px)

    @property
    def half_fov_min_rad(self) -> float:
        """The narrower of the horizontal and vertical half-FOVs, rad."""
        f = self.K[0, 0]
        return min(math.atan(0.5 * self.width_px / f), math.atan(0.5 * self.height_px / f))


@dataclasses.dataclass(frozen=True)
class RigSpec(SettingsFile):
    """A rig file, validated: its cameras (in order) and their sensor."""

    cameras: tuple[CameraSpec, ...]
    sensor: SensorSettings = SensorSettings()


def _patch(value: CameraPatch | dict | None, path, prefix: str) -> CameraPatch:
    if value is None:
        return CameraPatch()
    return value if isinstance(value, CameraPatch) else parse(CameraPatch, value, path, prefix)


def load_rig(
    name_or_path: str | Path, overrides: CameraPatch | dict | None = None, overrides_path: str | Path | None = None
) -> RigSpec:
    """Read a rig file (a name in scenes/rigs/ or a path). ``overrides`` (a preset's ``[camera]``
    table, from ``overrides_path``) win over every camera's values."""
    path = resolve(name_or_path, RIGS_DIR)
    rig = parse(RigFile, read_toml(path, "rig"), path)
    over = _patch(overrides, overrides_path, "camera")
    cameras = []
    for i, entry in enumerate(rig.cameras):
        values: dict[str, Any] = dict(CAMERA_DEFAULTS)
        origin: dict[str, tuple[Any, str]] = {}
        for source, where, prefix in (
            (rig.camera, path, "camera"),
            (entry, path, f"cameras[{i}]"),
            (over, overrides_path, "camera"),
        ):
            for key, value in source.items().items():
                values[key], origin[key] = value, (where, f"{prefix}.{key}")
        for key in ("exposure_s", "readout_s"):  # a frame's exposure and readout fit in the frame
            if values[key] > 1.0 / values["fps"]:
                blamed = max(
                    (origin.get(k, (path, f"cameras[{i}].{k}")) for k in (key, "fps")),
                    key=lambda o: o[0] == overrides_path and overrides_path is not None,
                )
                raise ConfigError(
                    blamed[0],
                    blamed[1],
                    f"camera {entry.name!r}: {key} = {values[key]:g} s is longer "
                    f"than one frame at {values['fps']:g} fps ({1.0 / values['fps']:.6g} s)",
                )
        distance = values.pop("distance_m")
        cameras.append(
            CameraSpec(
                name=entry.name,
                azimuth_deg=float(entry.azimuth_deg),
                distance_m=None if distance == "auto" else float(distance),
                **{k: (tuple(float(x) for x in v) if k == "dist" else v) for k, v in values.items()},
            )
        )
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise ConfigError(path, "cameras", f"camera names are not unique: {names}")
    return RigSpec(name=path.stem, path=path, description=rig.description, cameras=tuple(cameras), sensor=rig.sensor)


def list_rigs() -> list[str]:
    """Names of the rig files in scenes/rigs/, sorted."""
    return sorted(p.stem for p in RIGS_DIR.glob("*.toml"))
