"""Rigs and presets as data (``scenes/rigs/*.toml``, ``scenes/presets/*.toml``) and auto-framing.

Rig file
--------
A rig file describes cameras *relative to the clip*, not in world coordinates;
`frame_rig` places them around a given clip::

    description = "Two cameras 60 degrees apart"

    [camera]                 # defaults for every camera of this rig (all keys optional)
    hfov_deg = 60.0          # horizontal field of view, deg (edge to edge of the image width)
    width_px = 640           # image size, px
    height_px = 480
    fps = 30.0               # frames per second
    exposure_s = 0.008       # shutter open time per frame, s
    readout_s = 0.0          # rolling-shutter readout, first to last row, s (0 = global shutter)
    height_m = 1.4           # camera centre height above the floor (world y), m
    margin = 1.15            # the clip's bounding sphere, radius x margin, must fit the narrower FOV
    distance_m = "auto"      # horizontal distance from the clip centre, m, or "auto"
    dist = [0.0, 0.0, 0.0, 0.0, 0.0]   # lens distortion k1 k2 p1 p2 k3

    [[cameras]]              # one table per camera, in order; any [camera] key may be overridden
    name = "left"
    azimuth_deg = 30.0       # about the vertical through the clip centre: 0 = in front of the
                             # performer, +90 = on the performer's left, 180 = behind

    [sensor]                 # the image sensor of every camera (bench.render.sensor); all keys optional
    exposure = true          # stage switch: multiply linear radiance by exposure_gain
    exposure_gain = 1.0      # linear radiance -> sensor value (1.0 = full well), dimensionless
    vignetting = false       # stage switch: cos^4 falloff with the off-axis angle (from K)
    vignetting_strength = 1.0  # 0 = none, 1 = full cos^4
    shot_noise = true        # stage switch: Poisson photon noise on the electron count
    read_noise = true        # stage switch: Gaussian read noise
    full_well_e = 10000.0    # electrons at sensor value 1.0, e- (> 0)
    read_noise_e = 3.0       # read noise standard deviation, e- (>= 0)
    quantization = true      # stage switch: clip to [0, 1] and round to 2^bits - 1 levels
    bits = 8                 # ADC bit depth, integer 1..16

``RigSpec.sensor`` holds the validated table with every default filled in (a plain
dict; `bench.render.sensor.SensorModel.from_rig` builds the model from it).

Auto-framing
------------
The clip's extent is its bounding sphere over *all* frames: centre = middle of
the axis-aligned box of every joint position, radius = the largest distance of
any joint from it. Every camera looks at that centre, so the sphere (radius x
``margin``) is centred in the image; with ``distance_m = "auto"`` the camera is
placed at the smallest distance where the sphere fits the narrower of the
horizontal and vertical half-FOVs, i.e. 3D distance ``r margin / sin(half_fov)``.
The performer's facing is the mean horizontal direction of ``(left_hip -
right_hip) x up`` over the clip (the first frame's, where the mean cancels out,
as in a spin). After placement every joint of every frame is projected;
if any leaves the image (e.g. a fixed ``distance_m`` too small) `FramingError`
names the rig file, the clip, the camera and the worst frame.

Preset file
-----------
::

    description = "..."
    clips = ["walk", "jump"]         # clip names (the clip catalog resolves them)
    rigs = ["mono-front", "stereo"]  # rig names in scenes/rigs/ (or paths)
    [clip_windows]                   # optional: the part of a clip to use, [start_s, end_s]
    jump = [0.2, 1.4]
    [camera]                         # overrides for every camera of every rig (same keys as above)
    width_px = 160
    [observer]                       # oracle observer settings (bench.observe.oracle.OracleConfig keys;
    noise_px = [0.0, 1.0]            #   noise_px is a list: one observer per noise level)
    [run]
    replicates = 3                   # runs per cell, seeds 0 .. 2 (or seeds = [0, 7, 9])
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .camera import Camera, Rig, intrinsics_from_fov
from .errors import InputError
from .motion.core import Motion

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
RIGS_DIR = SCENES_DIR / "rigs"
PRESETS_DIR = SCENES_DIR / "presets"

#: Camera keys a rig file may set, with their defaults (units in the module docstring).
CAMERA_DEFAULTS: dict[str, Any] = {
    "hfov_deg": 60.0, "width_px": 640, "height_px": 480, "fps": 30.0, "exposure_s": 0.008,
    "readout_s": 0.0, "height_m": 1.4, "margin": 1.15, "distance_m": "auto",
    "dist": [0.0, 0.0, 0.0, 0.0, 0.0],
}
_CAMERA_ONLY_KEYS = ("name", "azimuth_deg")

#: Sensor keys a rig's ``[sensor]`` table may set, with their defaults (units in the module docstring).
SENSOR_DEFAULTS: dict[str, Any] = {
    "exposure": True, "exposure_gain": 1.0, "vignetting": False, "vignetting_strength": 1.0,
    "shot_noise": True, "read_noise": True, "full_well_e": 10000.0, "read_noise_e": 3.0,
    "quantization": True, "bits": 8,
}
SENSOR_MAX_BITS = 16


class RigError(InputError):
    """A rig or preset file is invalid. The message names the file and the field."""



class FramingError(InputError):
    """A rig cannot keep the performer inside the image for the whole clip."""


@dataclass(frozen=True)
class CameraSpec:
    """One camera of a rig file, relative to the clip (units: deg, px, s, m)."""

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
    def K(self) -> np.ndarray:
        return intrinsics_from_fov(self.hfov_deg, self.width_px, self.height_px)

    @property
    def half_fov_min_rad(self) -> float:
        """The narrower of the horizontal and vertical half-FOVs, rad."""
        f = self.K[0, 0]
        return min(math.atan(0.5 * self.width_px / f), math.atan(0.5 * self.height_px / f))


@dataclass(frozen=True)
class RigSpec:
    name: str
    path: Path
    description: str
    cameras: tuple[CameraSpec, ...]
    #: the validated ``[sensor]`` table, every key of `SENSOR_DEFAULTS` present (not hashed)
    sensor: dict[str, Any] = field(default_factory=lambda: dict(SENSOR_DEFAULTS), hash=False)


@dataclass(frozen=True)
class Preset:
    """A benchmark configuration: which clips, rigs and observer settings."""

    name: str
    path: Path
    description: str
    clips: tuple[str, ...]
    rigs: tuple[str, ...]
    clip_windows: dict = field(default_factory=dict)  # clip name -> (start_s, end_s) of its frames to use
    camera_overrides: dict = field(default_factory=dict)
    observer: dict = field(default_factory=dict)
    seeds: tuple[int, ...] = (0,)
    methods: dict = field(default_factory=dict)  # [methods] table, read by bench.runner
    run: dict = field(default_factory=dict)      # [run] table (replicates or seeds, time_limit_s, ...)
    render: dict = field(default_factory=dict)   # [render] table: which rigs are rendered, how (bench.runner)

    def load_rigs(self) -> list[RigSpec]:
        return [load_rig(r, overrides=self.camera_overrides) for r in self.rigs]


def _read_toml(path: Path, kind: str) -> dict:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise RigError(path, "<file>", f"no such {kind} file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RigError(path, "<file>", f"not valid TOML: {exc}") from None


def _number(value, path, fld, lo=None, lo_strict=True, hi=None, integer=False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise RigError(path, fld, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise RigError(path, fld, f"non-finite number {v}")
    if integer and v != int(v):
        raise RigError(path, fld, f"expected an integer, got {value!r}")
    if lo is not None and (v <= lo if lo_strict else v < lo):
        raise RigError(path, fld, f"must be {'>' if lo_strict else '>='} {lo}, got {v}")
    if hi is not None and v >= hi:
        raise RigError(path, fld, f"must be < {hi}, got {v}")
    return int(v) if integer else v


def _camera_spec(raw: dict, path: Path, fld: str) -> CameraSpec:
    unknown = sorted(set(raw) - set(CAMERA_DEFAULTS) - set(_CAMERA_ONLY_KEYS))
    if unknown:
        raise RigError(path, f"{fld}.{unknown[0]}", f"unknown key (known: {', '.join(list(CAMERA_DEFAULTS) + list(_CAMERA_ONLY_KEYS))})")
    if "name" not in raw or not isinstance(raw["name"], str) or not raw["name"]:
        raise RigError(path, f"{fld}.name", "missing (every camera needs a name)")
    if "azimuth_deg" not in raw:
        raise RigError(path, f"{fld}.azimuth_deg", "missing")
    dist_raw = raw["distance_m"]
    if dist_raw == "auto":
        distance = None
    else:
        distance = _number(dist_raw, path, f"{fld}.distance_m", lo=0)
    dist = raw["dist"]
    if not isinstance(dist, list) or len(dist) != 5:
        raise RigError(path, f"{fld}.dist", f"expected 5 numbers k1 k2 p1 p2 k3, got {dist!r}")
    return CameraSpec(
        name=raw["name"],
        azimuth_deg=_number(raw["azimuth_deg"], path, f"{fld}.azimuth_deg"),
        hfov_deg=_number(raw["hfov_deg"], path, f"{fld}.hfov_deg", lo=0, hi=180),
        width_px=_number(raw["width_px"], path, f"{fld}.width_px", lo=0, integer=True),
        height_px=_number(raw["height_px"], path, f"{fld}.height_px", lo=0, integer=True),
        fps=_number(raw["fps"], path, f"{fld}.fps", lo=0),
        exposure_s=_number(raw["exposure_s"], path, f"{fld}.exposure_s", lo=0, lo_strict=False),
        readout_s=_number(raw["readout_s"], path, f"{fld}.readout_s", lo=0, lo_strict=False),
        height_m=_number(raw["height_m"], path, f"{fld}.height_m"),
        margin=_number(raw["margin"], path, f"{fld}.margin", lo=0),
        distance_m=distance,
        dist=tuple(_number(v, path, f"{fld}.dist[{i}]") for i, v in enumerate(dist)),
    )


def validate_sensor_table(raw: Any, path: str | Path | None = None, fld: str = "sensor") -> dict[str, Any]:
    """A rig's ``[sensor]`` table -> a complete dict (defaults filled in), or `RigError` naming the field."""
    if not isinstance(raw, dict):
        raise RigError(path, fld, f"expected a table, got {raw!r}")
    unknown = sorted(set(raw) - set(SENSOR_DEFAULTS))
    if unknown:
        raise RigError(path, f"{fld}.{unknown[0]}", f"unknown key (known: {', '.join(SENSOR_DEFAULTS)})")
    merged = {**SENSOR_DEFAULTS, **raw}
    out: dict[str, Any] = {}
    for key, value in merged.items():
        if isinstance(SENSOR_DEFAULTS[key], bool):
            if not isinstance(value, bool):
                raise RigError(path, f"{fld}.{key}", f"expected true or false, got {value!r}")
            out[key] = value
    out["exposure_gain"] = _number(merged["exposure_gain"], path, f"{fld}.exposure_gain", lo=0, lo_strict=False)
    out["vignetting_strength"] = _number(merged["vignetting_strength"], path, f"{fld}.vignetting_strength",
                                         lo=0, lo_strict=False)
    if out["vignetting_strength"] > 1:
        raise RigError(path, f"{fld}.vignetting_strength", f"must be <= 1, got {out['vignetting_strength']}")
    out["full_well_e"] = _number(merged["full_well_e"], path, f"{fld}.full_well_e", lo=0)
    out["read_noise_e"] = _number(merged["read_noise_e"], path, f"{fld}.read_noise_e", lo=0, lo_strict=False)
    out["bits"] = _number(merged["bits"], path, f"{fld}.bits", lo=1, lo_strict=False, integer=True)
    if out["bits"] > SENSOR_MAX_BITS:
        raise RigError(path, f"{fld}.bits", f"must be <= {SENSOR_MAX_BITS}, got {out['bits']}")
    return {key: out[key] for key in SENSOR_DEFAULTS}


def _resolve(name_or_path: str | Path, folder: Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    return folder / f"{p}.toml"


def load_rig(name_or_path: str | Path, overrides: dict | None = None) -> RigSpec:
    """Read a rig file (a name in scenes/rigs/ or a path); ``overrides`` win over every camera's values."""
    path = _resolve(name_or_path, RIGS_DIR)
    doc = _read_toml(path, "rig")
    unknown = sorted(set(doc) - {"description", "camera", "cameras", "sensor"})
    if unknown:
        raise RigError(path, unknown[0],
                       "unknown top-level key (expected description, [camera], [[cameras]], [sensor])")
    defaults = doc.get("camera", {})
    if not isinstance(defaults, dict):
        raise RigError(path, "camera", "expected a table")
    bad = sorted(set(defaults) - set(CAMERA_DEFAULTS))
    if bad:
        raise RigError(path, f"camera.{bad[0]}", "unknown key")
    cams_raw = doc.get("cameras")
    if not isinstance(cams_raw, list) or not cams_raw:
        raise RigError(path, "cameras", "missing (expected one or more [[cameras]] tables)")
    overrides = dict(overrides or {})
    bad = sorted(set(overrides) - set(CAMERA_DEFAULTS))
    if bad:
        raise RigError(path, f"overrides.{bad[0]}", "unknown camera key")
    cams = []
    for i, raw in enumerate(cams_raw):
        if not isinstance(raw, dict):
            raise RigError(path, f"cameras[{i}]", "expected a table")
        merged = {**CAMERA_DEFAULTS, **defaults, **raw, **overrides}
        cams.append(_camera_spec(merged, path, f"cameras[{i}]"))
    names = [c.name for c in cams]
    if len(set(names)) != len(names):
        raise RigError(path, "cameras", f"camera names are not unique: {names}")
    sensor = validate_sensor_table(doc.get("sensor", {}), path)
    return RigSpec(name=path.stem, path=path, description=str(doc.get("description", "")), cameras=tuple(cams),
                   sensor=sensor)


def list_rigs() -> list[str]:
    """Names of the rig files in scenes/rigs/, sorted."""
    return sorted(p.stem for p in RIGS_DIR.glob("*.toml"))


def list_presets() -> list[str]:
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


#: Most replicates a preset may ask for (each multiplies the method runs).
MAX_REPLICATES = 1000


def _replicate_seeds(path: Path, run: dict) -> tuple[int, ...]:
    """The replicate seeds of a preset's ``[run]`` table: ``replicates = R`` (seeds 0 .. R-1) or
    an explicit ``seeds`` list; one replicate, seed 0, when neither is given."""
    if "replicates" in run and "seeds" in run:
        raise RigError(path, "run.replicates", "give either replicates (a count) or seeds (a list), not both")
    if "replicates" in run:
        count = run["replicates"]
        if not isinstance(count, int) or isinstance(count, bool) or not 1 <= count <= MAX_REPLICATES:
            raise RigError(path, "run.replicates", f"expected an integer from 1 to {MAX_REPLICATES}, got {count!r}")
        return tuple(range(count))
    seeds = run.get("seeds", [0])
    if (not isinstance(seeds, list) or not seeds
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < 2 ** 63 for s in seeds)):
        raise RigError(path, "run.seeds", f"expected a non-empty list of integers in [0, 2^63), got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise RigError(path, "run.seeds", f"repeated seed in {seeds!r} (a replicate is one seed)")
    return tuple(seeds)


def _clip_windows(path: Path, table, clips: list[str]) -> dict[str, tuple[float, float]]:
    """A preset's ``[clip_windows]``: clip name -> (start_s, end_s), the part of the clip used."""
    if not isinstance(table, dict):
        raise RigError(path, "clip_windows", "expected a table of clip name = [start_s, end_s]")
    out = {}
    for name, window in table.items():
        field_name = f"clip_windows.{name}"
        if name not in clips:
            raise RigError(path, field_name, f"{name!r} is not one of the preset's clips ({', '.join(clips)})")
        if (not isinstance(window, list) or len(window) != 2
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in window)
                or not 0 <= window[0] < window[1]):
            raise RigError(path, field_name, f"expected [start_s, end_s] with 0 <= start_s < end_s, got {window!r}")
        out[name] = (float(window[0]), float(window[1]))
    return out


def load_preset(name_or_path: str | Path) -> Preset:
    path = _resolve(name_or_path, PRESETS_DIR)
    doc = _read_toml(path, "preset")
    unknown = sorted(set(doc) - {"description", "clips", "rigs", "clip_windows", "camera", "observer", "run", "methods",
                                 "render"})
    if unknown:
        raise RigError(path, unknown[0], "unknown top-level key")
    for key in ("clips", "rigs"):
        val = doc.get(key)
        if not isinstance(val, list) or not val or not all(isinstance(v, str) and v for v in val):
            raise RigError(path, key, "missing or not a non-empty list of names")
    overrides = doc.get("camera", {})
    bad = sorted(set(overrides) - set(CAMERA_DEFAULTS))
    if bad:
        raise RigError(path, f"camera.{bad[0]}", "unknown camera key")
    seeds = _replicate_seeds(path, doc.get("run", {}))
    windows = _clip_windows(path, doc.get("clip_windows", {}), doc["clips"])
    preset = Preset(name=path.stem, path=path, description=str(doc.get("description", "")),
                    clips=tuple(doc["clips"]), rigs=tuple(doc["rigs"]), clip_windows=windows,
                    camera_overrides=dict(overrides),
                    observer=dict(doc.get("observer", {})), seeds=tuple(seeds),
                    methods=dict(doc.get("methods", {})), run=dict(doc.get("run", {})),
                    render=dict(doc.get("render", {})))
    for r in preset.rigs:  # fail at load time, naming the preset, if a rig is missing or bad
        try:
            load_rig(r, overrides=preset.camera_overrides)
        except RigError as exc:
            raise RigError(path, "rigs", f"rig {r!r}: {exc}") from None
    return preset


# ---- auto-framing ---------------------------------------------------------------------------

UP = np.array([0.0, 1.0, 0.0])


def clip_extent(positions_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Bounding sphere of float[N, J, 3] joints over the whole clip: (centre float[3] m, radius m)."""
    p = positions_m.reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] == 0:
        raise FramingError(None, None, "the clip has no finite joint positions")
    centre = 0.5 * (p.min(axis=0) + p.max(axis=0))
    return centre, float(np.linalg.norm(p - centre, axis=1).max())


def clip_facing(motion: Motion) -> np.ndarray:
    """float[3] unit horizontal facing direction of the performer (see the module docstring).

    Skeletons without left_hip/right_hip face +z.
    """
    try:
        lh, rh = motion.skeleton.index("left_hip"), motion.skeleton.index("right_hip")
    except KeyError:
        return np.array([0.0, 0.0, 1.0])
    left = motion.positions_m[:, lh] - motion.positions_m[:, rh]
    fwd = np.cross(left, UP)  # facing +z with y up puts the left hip at +x: (+x) x (+y) = +z
    fwd[:, 1] = 0.0
    norms = np.linalg.norm(fwd, axis=1, keepdims=True)
    unit = np.divide(fwd, norms, out=np.zeros_like(fwd), where=norms > 1e-9)
    mean = unit.mean(axis=0)
    if np.linalg.norm(mean) < 0.25:  # directions cancel (a spin): use the first frame's
        mean = unit[0] if np.linalg.norm(unit[0]) > 0 else np.array([0.0, 0.0, 1.0])
    return mean / np.linalg.norm(mean)


def frame_rig(spec: RigSpec, motion: Motion) -> Rig:
    """Place the rig's cameras around ``motion`` so every joint stays in every image.

    Returns a `Rig` whose metadata names the rig, its file and the clip. Raises
    `FramingError` naming the rig file, the clip and the camera when a joint leaves the image.
    """
    centre, radius = clip_extent(motion.positions_m)
    facing = clip_facing(motion)
    left = np.cross(UP, facing)
    cams = []
    for cs in spec.cameras:
        az = math.radians(cs.azimuth_deg)
        direction = math.cos(az) * facing + math.sin(az) * left
        dy = cs.height_m - centre[1]
        if cs.distance_m is None:
            d3 = radius * cs.margin / math.sin(cs.half_fov_min_rad)
            # keep a horizontal offset so the view never looks straight down the up axis
            horizontal = math.sqrt(max(d3 * d3 - dy * dy, (0.1 * d3) ** 2))
        else:
            horizontal = cs.distance_m
        eye = centre + horizontal * direction
        eye[1] = cs.height_m
        cam = Camera.look_at(cs.name, eye, centre, cs.K, cs.width_px, cs.height_px, dist=cs.dist, fps=cs.fps,
                             exposure_s=cs.exposure_s, readout_s=cs.readout_s)
        _check_framing(cam, motion, spec)
        cams.append(cam)
    meta = {"rig": spec.name, "rig_file": str(spec.path), "clip": motion.name,
            "clip_centre_m": centre.tolist(), "clip_radius_m": radius, "facing": facing.tolist()}
    return Rig(tuple(cams), meta)


def _check_framing(cam: Camera, motion: Motion, spec: RigSpec) -> None:
    pos = motion.positions_m
    depth = cam.world_to_camera(pos)[..., 2]
    uv = cam.project(pos)
    finite = np.all(np.isfinite(pos), axis=-1)
    bad = finite & ~(cam.in_image(uv) & (depth > 0))
    if not bad.any():
        return
    frames = np.flatnonzero(bad.any(axis=1))
    f = int(frames[0])
    j = int(np.flatnonzero(bad[f])[0])
    where = "behind the camera" if depth[f, j] <= 0 else f"at ({uv[f, j, 0]:.1f}, {uv[f, j, 1]:.1f}) px"
    raise FramingError(
        spec.path, f"cameras.{cam.name}", f"rig {spec.name!r} cannot frame clip {motion.name!r}: camera {cam.name!r} "
        f"({cam.width_px}x{cam.height_px} px) loses the performer in {len(frames)} of {motion.num_frames} frames "
        f"(first: frame {f}, joint {motion.skeleton.joint_names[j]!r} {where}); "
        f"use distance_m = \"auto\", a larger distance_m or a wider hfov_deg")


# ---- CLI --------------------------------------------------------------------------------------

def _rigs_command(args) -> int:
    print(f"rigs ({RIGS_DIR})")
    header = f"  {'name':<12} {'cams':>4}  {'resolution':>11}  {'fps':>5}  {'hfov':>5}  {'exposure':>9}  {'readout':>8}  description"
    print(header)
    for name in list_rigs():
        spec = load_rig(name)
        c = spec.cameras[0]
        uniform = all((x.width_px, x.height_px, x.fps, x.hfov_deg) == (c.width_px, c.height_px, c.fps, c.hfov_deg)
                      for x in spec.cameras)
        res = f"{c.width_px}x{c.height_px}" + ("" if uniform else "*")
        print(f"  {name:<12} {len(spec.cameras):>4}  {res:>11}  {c.fps:>5g}  {c.hfov_deg:>4g}°  "
              f"{c.exposure_s * 1000:>7g}ms  {c.readout_s * 1000:>6g}ms  {spec.description}")
    print(f"\npresets ({PRESETS_DIR})")
    for name in list_presets():
        p = load_preset(name)
        res = ""
        if "width_px" in p.camera_overrides or "height_px" in p.camera_overrides:
            res = f"  images {p.camera_overrides.get('width_px', '-')}x{p.camera_overrides.get('height_px', '-')} px;"
        print(f"  {name:<10} {len(p.clips)} clips ({', '.join(p.clips)}); rigs {', '.join(p.rigs)};{res} "
              f"seeds {list(p.seeds)}  {p.description}")
    if args.frame:
        from .motion.canonical import to_canonical
        from .motion.deepmimic import clip_paths, read_deepmimic
        paths = clip_paths()
        if args.frame not in paths:
            print(f"no embedded clip {args.frame!r} (have: {', '.join(paths)})")
            return 2
        motion = to_canonical(read_deepmimic(paths[args.frame]))
        print(f"\nframed on clip {args.frame!r}:")
        for name in list_rigs():
            rig = frame_rig(load_rig(name), motion)
            for cam in rig:
                c = cam.center_m
                print(f"  {name:<12} {cam.name:<10} centre ({c[0]:+.2f}, {c[1]:+.2f}, {c[2]:+.2f}) m  "
                      f"distance {np.linalg.norm(c - rig.metadata['clip_centre_m']):.2f} m")
    return 0


def register_cli(subparsers) -> None:
    """Add ``rigs`` to an argparse sub-parser group (``func`` is set; it returns an exit code)."""
    p = subparsers.add_parser(
        "rigs", help="list camera rigs and presets",
        description="List the camera rigs in scenes/rigs/ (cameras, resolution in px, fps, horizontal "
                    "field of view in degrees, exposure and rolling-shutter readout in ms) and the presets "
                    "in scenes/presets/. Rigs are placed around each clip by auto-framing.")
    p.add_argument("--frame", metavar="CLIP", default=None,
                   help="also auto-frame every rig on this embedded clip (e.g. walk) and print camera centres (m)")
    p.set_defaults(func=_rigs_command)
