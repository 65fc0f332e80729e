"""The typed configuration: presets, rigs, scenes and observer settings, parsed once.

Every TOML file the suite reads (``scenes/presets/*.toml``, ``scenes/rigs/*.toml``,
``scenes/<scene>.toml``) is parsed here, in one place, into frozen dataclasses validated by
pydantic. The rules are the same for every file:

- **Unknown keys are errors** at any depth, with a "did you mean" hint.
- **Types are strict**: ``"160"`` is not an integer, ``1.0`` is not an integer,
  ``true`` is not a number; an integer is accepted where a float is expected.
- **Ranges are physical**: fps 1 to 10,000; exposure and rolling-shutter readout at most
  one frame (``<= 1/fps``); an image at least 1 px (at most 16,384 px) wide and high; a
  camera above the floor; reflectances in [0, 1]; finite numbers everywhere.
- **Every error names the file, the dotted field and the cause**, as one `ConfigError`
  (an `InputError`): ``quick.toml: run.time_limit_s: expected a number, got 'fast'``.

The dataclasses are plain (``dataclasses.asdict``, ``dataclasses.replace`` and equality
work); constructing one in code validates it too, by the same strict rules. The consumers
(`bench.rigs`, `bench.render`, `bench.runner`, `bench.observe`) import their settings from here.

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

``RigSpec.sensor`` holds the validated table (a `SensorSettings`, every default filled in).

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
    [render]                         # optional: cells also rendered, and who watches their frames
    rigs = ["stereo"]
    observers = ["markers", "noisy-centroid(sigma_px=0.5)"]  # frame observers (default ["markers"])

Scene file
----------
See ``scenes/studio.toml``: every key is required except ``description`` (the scene file is
the one place the studio's values and the render defaults live); ``[render.<preset>]``
tables override any ``[render]`` key.
"""

from __future__ import annotations

import ast
import dataclasses
import difflib
import json
import math
import re
import tomllib
import types
import typing
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field, Strict, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from .errors import InputError

SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
RIGS_DIR = SCENES_DIR / "rigs"
PRESETS_DIR = SCENES_DIR / "presets"

#: No unknown keys, no NaN/Inf (the dataclasses are frozen by their decorator).
_CONFIG = ConfigDict(extra="forbid", allow_inf_nan=False)


class ConfigError(InputError):
    """A preset, rig or scene file (or a setting given in code) is invalid: file, dotted field, cause."""


# ---- reading and validating ----------------------------------------------------------------------


def resolve(name_or_path: str | Path, folder: Path) -> Path:
    """A bare name (``quick``) is ``folder/quick.toml``; anything with a suffix or a folder is a path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    return folder / f"{p}.toml"


def read_toml(path: Path, kind: str) -> dict:
    """The TOML document in `path` (``kind``: "rig", "preset", "scene" for the messages)."""
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(path, None, f"no such {kind} file") from None
    except IsADirectoryError:
        raise ConfigError(path, None, f"is a folder, expected a {kind} file") from None
    except PermissionError as exc:
        raise ConfigError(path, None, f"cannot read ({exc.strerror})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(path, None, f"not valid TOML: {exc}") from None


def _tuplify(value: Any) -> Any:
    """TOML arrays -> tuples, so strict validation accepts them for tuple fields."""
    if isinstance(value, dict):
        return {k: _tuplify(v) for k, v in value.items()}
    if isinstance(value, list):
        return tuple(_tuplify(v) for v in value)
    return value


_ADAPTERS: dict[Any, TypeAdapter] = {}


def parse(kind: Any, data: Any, path: str | Path | None, prefix: str = "", error: type[InputError] = ConfigError):
    """`data` (from a file) validated as `kind` (a dataclass or a type); ``ConfigError`` naming
    ``path`` and the dotted field (under ``prefix``) on the first problem."""
    adapter = _ADAPTERS.get(kind)
    if adapter is None:
        adapter = _ADAPTERS[kind] = TypeAdapter(kind)
    try:
        return adapter.validate_python(_tuplify(data))
    except ValidationError as exc:
        raise validation_error(path, exc, kind, prefix, error) from None


def validation_error(
    path: str | Path | None,
    exc: ValidationError,
    kind: Any = None,
    prefix: str = "",
    error: type[InputError] = ConfigError,
) -> InputError:
    """A pydantic error as one `InputError(path, dotted field, cause)`: its first problem (and how
    many more there are). ``kind``: the validated type, for "did you mean" hints and union tags."""
    field, cause = describe(exc, kind)
    more = len({_field_name(e["loc"], kind)[0] for e in exc.errors(include_url=False)}) - 1
    if more > 0:
        cause += f" (and {more} more problem{'s' if more > 1 else ''})"
    return error(path, _join(prefix, field), cause)


def _join(prefix: str, field: str) -> str | None:
    if not field:
        return prefix or None
    if not prefix:
        return field
    return prefix + field if field.startswith("[") else f"{prefix}.{field}"


def describe(exc: ValidationError, kind: Any = None) -> tuple[str, str]:
    """(dotted field, cause) of a pydantic error: its first problem, with the union alternatives
    of one field joined ("expected 'auto' or a number > 0") and a "did you mean" for unknown keys."""
    errors = exc.errors(include_url=False)
    first = errors[0]
    field, keys = _field_name(first["loc"], kind)
    same = [e for e in errors if _field_name(e["loc"], kind)[0] == field]
    if first["type"] in ("extra_forbidden", "unexpected_keyword_argument"):
        unknown = str(first["loc"][-1])
        hint = difflib.get_close_matches(unknown, sorted(keys), n=1)
        known = f" (known: {', '.join(sorted(keys))})" if keys else ""
        return field, f"unknown key{f'; did you mean {hint[0]!r}?' if hint else known}"
    if first["type"] in ("missing", "missing_argument"):
        if first["loc"] and isinstance(first["loc"][-1], int):  # a fixed-length list is too short
            field = field[: field.rindex("[")]
            return field, f"too few values, got {_show(first.get('input'))}"
        return field, "missing"
    marked = first["msg"].split(_FIELD_MARK)
    if len(marked) == 3:  # a cross-field check named its field (see _fail)
        return _join(field, marked[1]) or marked[1], marked[2]
    causes = list(dict.fromkeys(_cause(e) for e in same))
    causes = causes[:1] + [c.removeprefix("expected ") for c in causes[1:]]
    got = first.get("input")
    shown = "" if isinstance(got, dict) or got is None else f", got {_show(got)}"
    return field, " or ".join(causes) + shown


def _show(value: Any) -> str:
    if isinstance(value, tuple):
        return "[" + ", ".join(_show(v) for v in value) + "]"
    return repr(value)


def _cause(error: dict) -> str:
    msg = error["msg"]
    for old, new in (("Input should be ", "expected "), ("Value error, ", ""), ("Assertion failed, ", "")):
        msg = msg.replace(old, new)
    if error["type"] in ("float_type", "int_type", "bool_type", "string_type", "tuple_type", "dict_type"):
        msg = {
            "float_type": "expected a number",
            "int_type": "expected an integer",
            "bool_type": "expected true or false",
            "string_type": "expected a string",
            "tuple_type": "expected a list",
            "dict_type": "expected a table",
        }[error["type"]]
    if error["type"] == "finite_number":
        msg = "expected a finite number"
    if error["type"] in ("too_short", "too_long"):
        n = error.get("ctx", {}).get("min_length" if error["type"] == "too_short" else "max_length")
        msg = f"expected at {'least' if error['type'] == 'too_short' else 'most'} {n} item(s)"
    return msg


def _field_name(loc: tuple, kind: Any) -> tuple[str, set[str]]:
    """The dotted name of a pydantic location and the keys known at the innermost table (for
    unknown-key hints). pydantic names the alternative of a union in the location
    (``distance_m.literal['auto']``): such tags are dropped."""
    parts: list[str] = []
    current = kind
    keys: set[str] = _keys(current)
    for i, item in enumerate(loc):
        members = _union_members(current)
        if len(members) > 1:  # this item is pydantic's tag for one alternative
            current = None
            continue
        if members:
            current = members[0]
        if isinstance(item, int):
            parts.append(f"[{item}]")
            current = _element(current)
            keys = _keys(current) or keys  # a list of tables (``[[render]]``): an element's keys
            continue
        if item == "[key]":
            parts.append(" (key)")
        elif parts and not str(item).isidentifier():
            parts.append(f"[{item!r}]")
        else:
            parts.append(f".{item}" if parts else str(item))
        if i < len(loc) - 1:
            current = _child(current, item)
            inner = _union_members(current)  # an optional table (``render: ... | None``): its keys
            keys = _keys(inner[0] if len(inner) == 1 else current) or keys
    return "".join(parts), keys


def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _union_members(tp: Any) -> list:
    """The non-None alternatives of a union type ([] when `tp` is not a union)."""
    tp = _unwrap(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        return [a for a in typing.get_args(tp) if a is not type(None)]
    return []


def _keys(tp: Any) -> set[str]:
    tp = _unwrap(tp)
    if isinstance(tp, type) and is_dataclass(tp):
        return {f.name for f in fields(tp)}
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return set(tp.model_fields)
    return set()


def _child(tp: Any, name: str) -> Any:
    tp = _unwrap(tp)
    if isinstance(tp, type) and is_dataclass(tp):
        return typing.get_type_hints(tp, include_extras=True).get(name)
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        info = tp.model_fields.get(name)
        return None if info is None else info.annotation
    if typing.get_origin(tp) is dict:
        return typing.get_args(tp)[1]
    return None


def _element(tp: Any) -> Any:
    tp = _unwrap(tp)
    args = typing.get_args(tp)
    if typing.get_origin(tp) is tuple and args:
        return args[0]
    return None


def _fail(field: str, cause: str):
    """Raise a cross-field check's failure from a dataclass's ``__post_init__``, naming its field."""
    raise ValueError(f"{_FIELD_MARK}{field}{_FIELD_MARK}{cause}")


_FIELD_MARK = "\x1f"  # separates the field from the cause in pydantic's message (see describe)


# ---- value types (units in the names; ranges physical) -------------------------------------------

# Strict scalars: "160" is not an int, 1.0 is not an int, true is not a number; an int is a float.
Float = Annotated[float, Strict()]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]


def _scalar_to_tuple(value: Any) -> Any:
    return value if isinstance(value, (tuple, list)) else (value,)


def _unique(values: tuple) -> tuple:
    seen = [v for i, v in enumerate(values) if v in values[:i]]
    if seen:
        raise ValueError(f"{seen[0]!r} is listed twice")
    return values


Name = Annotated[Str, Field(min_length=1)]
Names = Annotated[tuple[Name, ...], Field(min_length=1), AfterValidator(_unique)]
OptionalNames = Annotated[tuple[Name, ...], AfterValidator(_unique)]
Finite = Annotated[Float, Field(allow_inf_nan=False)]
NonNegative = Annotated[Float, Field(ge=0)]
Positive = Annotated[Float, Field(gt=0)]
Unit = Annotated[Float, Field(ge=0, le=1)]
Fps = Annotated[Float, Field(ge=1, le=10_000)]
ImagePx = Annotated[Int, Field(ge=1, le=16_384)]
Rgb = tuple[Unit, Unit, Unit]
Radiance = tuple[
    Annotated[Float, Field(ge=0, le=1e6)], Annotated[Float, Field(ge=0, le=1e6)], Annotated[Float, Field(ge=0, le=1e6)]
]
WorldM = Annotated[Float, Field(ge=-1e4, le=1e4)]
Point3 = tuple[WorldM, WorldM, WorldM]


# ---- cameras and rigs ----------------------------------------------------------------------------

HfovDeg = Annotated[Float, Field(gt=0, lt=180)]
ExposureS = Annotated[Float, Field(ge=0, le=1)]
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


# ---- observers -----------------------------------------------------------------------------------

OcclusionMode = Literal["missing", "flag", "off"]
BoxPlacement = Literal["seeded", "aligned"]
NonNegativePx = Annotated[Float, Field(ge=0, le=1000)]


def _known_segments(radii: dict) -> dict:
    from .body import DEFAULT_CAPSULE_RADII_M

    bad = sorted(set(radii) - set(DEFAULT_CAPSULE_RADII_M))
    if bad:
        raise ValueError(f"unknown segment {bad[0]!r} (known: {', '.join(DEFAULT_CAPSULE_RADII_M)})")
    return radii


CapsuleRadii = Annotated[dict[str, Annotated[Float, Field(gt=0, le=1)]], AfterValidator(_known_segments)]


@dataclass(frozen=True, config=_CONFIG)
class OracleConfig:
    """Oracle observer settings (units in the names).

    box_px: side of the observation box, px (seed: 1); 0 = exact projections.
    box_placement: "seeded" (grid offset drawn per seed, clip and camera) or "aligned"
        (boxes centred on multiples of box_px).
    noise_px: standard deviation of isotropic Gaussian noise added to the projection, px.
    dropout: probability that a joint is not reported, independently per frame, camera, joint.
    occlusion: "missing" (occluded joints are NaN), "flag" (reported, flagged) or "off".
    flagged_confidence: confidence reported for a flagged occluded joint (a weight in [0, 1]).
    capsule_radii_m: segment radius overrides (keys of bench.body.DEFAULT_CAPSULE_RADII_M), m.
    focal_error_pct, rotation_error_deg, translation_error_mm: calibration error of the rig
        handed to the method (the observations use the true rig).
    """

    box_px: NonNegativePx = 1.0
    box_placement: BoxPlacement = "seeded"
    noise_px: NonNegativePx = 0.0
    dropout: Unit = 0.0
    occlusion: OcclusionMode = "missing"
    flagged_confidence: Unit = 0.5
    capsule_radii_m: CapsuleRadii = Field(default_factory=dict)
    focal_error_pct: Annotated[Float, Field(gt=-100, le=1000)] = 0.0
    rotation_error_deg: Annotated[Float, Field(ge=0, le=180)] = 0.0
    translation_error_mm: Annotated[Float, Field(ge=0, le=1e5)] = 0.0

    @classmethod
    def from_dict(cls, raw: dict, path: str | Path | None = None, prefix: Str = "observer") -> OracleConfig:
        return parse(cls, raw, path, prefix)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: Observer settings a preset may list (one observer per combination of their values).
SWEPT_SETTINGS = ("box_px", "noise_px")
#: The oracle settings a condition is told apart by (`bench.results.SETTING_COLUMNS`).
ORACLE_SETTING_NAMES = (
    "box_px",
    "noise_px",
    "dropout",
    "focal_error_pct",
    "rotation_error_deg",
    "translation_error_mm",
)

SweptPx = Annotated[
    tuple[NonNegativePx, ...], Field(min_length=1), BeforeValidator(_scalar_to_tuple), AfterValidator(_unique)
]


@dataclass(frozen=True, config=_CONFIG)
class ObserverTable:
    """A preset's ``[observer]`` table: oracle settings, where box_px and noise_px may be lists
    (one observer per combination, box size varying slowest)."""

    box_px: SweptPx = (1.0,)
    noise_px: SweptPx = (0.0,)
    box_placement: BoxPlacement = "seeded"
    dropout: Unit = 0.0
    occlusion: OcclusionMode = "missing"
    flagged_confidence: Unit = 0.5
    capsule_radii_m: CapsuleRadii = Field(default_factory=dict)
    focal_error_pct: Annotated[Float, Field(gt=-100, le=1000)] = 0.0
    rotation_error_deg: Annotated[Float, Field(ge=0, le=180)] = 0.0
    translation_error_mm: Annotated[Float, Field(ge=0, le=1e5)] = 0.0

    def configs(self) -> tuple[OracleConfig, ...]:
        """One OracleConfig per (box_px, noise_px) combination, box size varying slowest."""
        common = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in SWEPT_SETTINGS}
        return tuple(
            OracleConfig(box_px=float(b), noise_px=float(n), **common) for b in self.box_px for n in self.noise_px
        )


@dataclass(frozen=True, config=_CONFIG)
class MarkerDetectorSettings:
    """Marker detector settings (units in the names; the steps in bench.observe.markers).

    min_chroma: chroma of a blob-core pixel, sensor units (a studio marker is ~0.9).
    edge_chroma: least chroma of an edge pixel joining a blob.
    support_radius_px: edge pixels this close to a blob's core join it, px.
    edge_hue_tolerance_deg: hue tolerance of those edge pixels, degrees.
    merge_radius_px: core fragments of one hue up to twice this far apart are one blob, px.
    min_area_px: smallest blob core, pixels.
    hue_tolerance_deg: a blob claims every marker whose hue is within this, degrees.
    track_scale_px: distance to a marker's previous position that costs as much as a full
        hue tolerance, px per frame since it was seen.
    d_floor_px, k_sigma, extent_fraction: the half-width formula's terms.
    confidence_half_weight: total blob weight (chroma x pixels) at which confidence halves.
    pure_coverage: least coverage (chroma / the image's full marker chroma) of a *pure* pixel;
        a blob without one is rejected (step 3b).
    mix_hue_deg: a pixel with high-chroma neighbours more than this far in hue on both sides
        of its own is a mixture of two markers, not pure (step 3b), degrees.
    circle_fit: locate blobs by the occlusion-aware disc fit (step 4b) instead of the centroid.
    fit_min_radius_px: expected radius below which a blob keeps its centroid, px.
    fit_ring_px: pixels this far outside a blob take part in its fit (as empty), px.
    fit_iterations: Gauss-Newton iterations per fit pass.
    occlusion_weight: weight of a pixel the disc covers but the image shows empty (occluded?).
    radius_prior_fraction, radius_prior_px: the radius prior's sigma, fraction of the
        expected radius plus px.
    shape_fraction: half-width term per unit of hidden disc fraction, in expected radii.
    """

    min_chroma: Annotated[Float, Field(gt=0, le=10)] = 0.2
    edge_chroma: NonNegative = 0.03
    support_radius_px: NonNegative = 1.5
    edge_hue_tolerance_deg: NonNegative = 30.0
    merge_radius_px: Annotated[Int, Field(ge=0)] = 1
    min_area_px: Annotated[Int, Field(ge=0)] = 1
    hue_tolerance_deg: Annotated[Float, Field(gt=0, lt=180)] = 12.0
    track_scale_px: NonNegative = 8.0
    d_floor_px: NonNegative = 0.5
    k_sigma: NonNegative = 3.0
    extent_fraction: NonNegative = 0.25
    confidence_half_weight: NonNegative = 0.5
    pure_coverage: NonNegative = 0.7
    mix_hue_deg: NonNegative = 8.0
    circle_fit: Bool = True
    fit_min_radius_px: NonNegative = 1.2
    fit_ring_px: NonNegative = 3.0
    fit_iterations: Annotated[Int, Field(ge=0, le=1000)] = 12
    occlusion_weight: NonNegative = 0.03
    radius_prior_fraction: NonNegative = 0.08
    radius_prior_px: NonNegative = 0.15
    shape_fraction: NonNegative = 0.5

    @classmethod
    def from_dict(cls, raw: dict, path: str | Path | None = None, prefix: Str = "markers"):
        return parse(cls, raw, path, prefix)


# ---- observer specs ------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class ObserverSpec:
    """An observer named with its settings, as a preset or the command line writes it:
    ``markers``, ``noisy-centroid(sigma_px=0.5, channel="id")`` (`parse_observer_spec`).

    name: the registry name (entry-point group ``mocapbench.observers``) or ``package.module:Class``;
    settings: (key, value) pairs in the order written, validated later against the observer's
    settings dataclass (`bench.observe.registry.get_observer`)."""

    name: str
    settings: tuple[tuple[str, Any], ...] = ()

    def __str__(self) -> str:
        return observer_label(self.name, dict(self.settings))


def _spec_value(value: Any) -> str:
    """A setting's value as a spec writes it: TOML spelling (true/false, double-quoted strings)."""
    return json.dumps(value) if isinstance(value, (str, bool, list, tuple)) else repr(value)


def observer_label(name: str, settings: dict) -> str:
    """``name`` or ``name(key=value, ...)``: the label of an observer and the settings it sets."""
    if not settings:
        return name
    return f"{name}({', '.join(f'{k}={_spec_value(v)}' for k, v in settings.items())})"


_OBSERVER_SPEC = re.compile(r"^\s*([A-Za-z0-9_.:\-]+)\s*(?:\((.*)\))?\s*$", re.S)


def _literal(node: ast.expr) -> Any:
    if isinstance(node, ast.Name) and node.id in ("true", "false"):  # TOML's spelling
        return node.id == "true"
    return ast.literal_eval(node)


def parse_observer_spec(text: str) -> ObserverSpec:
    """``NAME`` or ``NAME(key=value, ...)`` (values are numbers, quoted strings, true/false or lists
    of them) as an `ObserverSpec`; ValueError with the cause when it does not parse."""
    match = _OBSERVER_SPEC.match(text) if isinstance(text, str) else None
    if not match:
        raise ValueError(f"cannot parse observer spec {text!r} (expected NAME or NAME(key=value, ...))")
    name, args = match.group(1), match.group(2)
    if args is None or not args.strip():
        return ObserverSpec(name)
    try:
        call = ast.parse(f"_({args})", mode="eval").body
    except SyntaxError:
        raise ValueError(f"cannot parse the settings of {text!r} (expected NAME(key=value, ...))") from None
    if not isinstance(call, ast.Call) or call.args or any(k.arg is None for k in call.keywords):
        raise ValueError(f"{text!r}: an observer's settings are named, as key=value")
    settings = []
    for keyword in call.keywords:
        try:
            settings.append((keyword.arg, _literal(keyword.value)))
        except (ValueError, TypeError, SyntaxError):
            raise ValueError(
                f"{text!r}: {keyword.arg}: expected a number, a quoted string, true/false or a list of them"
            ) from None
    return ObserverSpec(name, tuple(settings))


def _observer_specs(specs: tuple) -> tuple:
    labels = []
    for i, text in enumerate(specs):
        try:
            labels.append(str(parse_observer_spec(text)))
        except ValueError as exc:
            _fail(f"[{i}]", str(exc))
        if labels[-1] in labels[:-1]:
            _fail(f"[{i}]", f"{text!r} is listed twice")
    return specs


#: The frame observers of a rendered cell when a preset's [render] table names none.
DEFAULT_FRAME_OBSERVERS = ("markers",)
ObserverSpecs = Annotated[tuple[Name, ...], Field(min_length=1), AfterValidator(_observer_specs)]


def settings_dataclass(cls):
    """Decorate an observer's settings class: frozen and validated like every settings table here
    (unknown keys rejected with a "did you mean", strict types with `Float`, `Int`, `Bool`, `Str`)."""
    return dataclass(frozen=True, config=_CONFIG)(cls)


# ---- scenes and render settings ------------------------------------------------------------------

BACKENDS = ("mitsuba", "raster")
#: The performer a render films (`bench.body.performer.BODY_MODELS`; body is below config, so
#: the names are repeated here and a test checks they agree).
BODY_MODELS = ("capsules+markers", "human", "human+markers")
#: The human's albedo sets (`bench.body.human.ALBEDO_SETS`).
ALBEDO_SETS = ("light-blue", "medium-red", "dark-yellow", "grey")
#: How light samples pick an emitter (`bench.render.mitsuba_backend.emitter_sampling_weights`).
LIGHT_SAMPLING = ("uniform", "flux")
#: The body, albedo and light sampling the renders had before they were settings: a render
#: with these keeps the cache key and manifest it had (`RenderSettings.key_dict`).
LEGACY_RENDER = {"body": "capsules+markers", "light_sampling": "uniform"}
BodyName = Literal["capsules+markers", "human", "human+markers"]
AlbedoName = Literal["light-blue", "medium-red", "dark-yellow", "grey"]
LightSampling = Literal["uniform", "flux"]


@dataclass(frozen=True, config=_CONFIG)
class FloorSettings:
    """Square floor at y = 0 centred on the origin, with a checkerboard texture."""

    size_m: Annotated[Float, Field(gt=0, le=1e4)]  # edge length, m
    checker_rgb_a: Rgb  # reflectance of one set of squares, [0, 1]
    checker_rgb_b: Rgb  # reflectance of the other set, [0, 1]
    checker_square_m: Annotated[Float, Field(gt=0, le=1e3)]  # edge length of one square, m
    roughness: Unit  # microfacet alpha, [0, 1]


@dataclass(frozen=True, config=_CONFIG)
class AreaLight:
    """A rectangular one-sided emitter centred at ``centre_m`` facing ``target_m``."""

    centre_m: Point3  # world, m
    target_m: Point3  # world, m (the light's normal points at it)
    size_m: tuple[Annotated[Float, Field(gt=0, le=1e3)], Annotated[Float, Field(gt=0, le=1e3)]]  # width, height
    radiance_rgb: Radiance  # emitted radiance, linear, >= 0


@dataclass(frozen=True, config=_CONFIG)
class MarkerAppearance:
    """How the LED markers look (scene ``[markers]``)."""

    radiance_scale: Annotated[Float, Field(ge=0, le=1e6)]  # emitted radiance = scale x marker colour
    radius_factor: Annotated[Float, Field(gt=0, le=100)]  # marker radius / limb radius at the joint


@dataclass(frozen=True, config=_CONFIG)
class RenderPatch:
    """Render keys a ``[render.<preset>]`` table or a preset's ``[render] overrides`` may set."""

    backend: Literal["mitsuba", "raster"] | None = None
    spp: Annotated[Int, Field(ge=1, le=65_536)] | None = None
    subframes: Annotated[Int, Field(ge=1, le=1024)] | None = None
    motion_blur: Bool | None = None
    rolling_shutter: Bool | None = None
    defocus: Bool | None = None
    aperture_radius_m: Annotated[Float, Field(ge=0, le=1)] | None = None
    distortion: Bool | None = None
    sensor: Bool | None = None

    def items(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name) is not None}


@dataclass(frozen=True, config=_CONFIG)
class SceneRenderPatch(RenderPatch):
    """A scene file's ``[render.<preset>]`` table (and a `bench.render.RenderRequest`'s overrides):
    the `RenderPatch` keys plus what is filmed and how it is lit. A benchmark preset picks these
    by naming a render preset (``[render] preset = "quick-human"``): they are not `RenderPatch`
    keys, so a preset's run config (and its key, which the gate's baseline holds) is unchanged."""

    body: BodyName | None = None
    albedo: AlbedoName | None = None
    light_sampling: LightSampling | None = None


@dataclass(frozen=True, config=_CONFIG)
class RenderSettings:
    """How to render: backend, sampling and which camera effects are on (units in the names).
    Every key comes from the scene file's ``[render]`` table (the one place the defaults live)."""

    backend: Literal["mitsuba", "raster"]  # path traced or pyrender
    spp: Annotated[Int, Field(ge=1, le=65_536)]  # samples per pixel per frame, split across the sub-frames
    subframes: Annotated[Int, Field(ge=1, le=1024)]  # K sub-frame renders over the exposure; <= spp
    motion_blur: Bool  # integrate sub-frames over [t, t + exposure_s]
    rolling_shutter: Bool  # row-dependent time from the camera's readout_s
    defocus: Bool  # thin-lens depth of field
    aperture_radius_m: Annotated[Float, Field(ge=0, le=1)]  # thin-lens aperture radius, m (> 0 with defocus)
    distortion: Bool  # resample through the camera's lens distortion
    sensor: Bool  # apply the rig's sensor model
    body: BodyName  # the performer filmed: capsules+markers, human or human+markers (bench.body.performer)
    albedo: AlbedoName  # the human's skin and clothing albedo set (bench.body.human.ALBEDO_SETS)
    light_sampling: LightSampling  # emitter choice per light sample: uniform, or flux (soft boxes by flux)

    def __post_init__(self):
        if self.subframes > self.spp:
            _fail("subframes", f"must be <= spp ({self.spp}): every sub-frame needs a sample, got {self.subframes}")
        if self.defocus and self.aperture_radius_m <= 0:
            _fail("aperture_radius_m", "must be > 0 when defocus is on")

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def key_dict(self) -> dict[str, Any]:
        """`to_dict` as cache keys and manifests record it: without the keys at their
        `LEGACY_RENDER` values (and without ``albedo`` for the capsule body, which has none),
        so the renders made before these were settings keep their keys."""
        d = self.to_dict()
        for k, v in LEGACY_RENDER.items():
            if d[k] == v:
                del d[k]
        if self.body == LEGACY_RENDER["body"]:
            del d["albedo"]
        return d


@dataclass(frozen=True, config=_CONFIG)
class _RadianceTable:
    radiance_rgb: Radiance


@dataclass(frozen=True, config=_CONFIG)
class _BodyTable:
    diffuse_rgb: Rgb


@dataclass(frozen=True, config=_CONFIG)
class SceneFile:
    """A scene file as written (``scenes/<name>.toml``); `load_scene` turns it into SceneSettings."""

    floor: FloorSettings
    lights: Annotated[tuple[AreaLight, ...], Field(min_length=1)]
    environment: _RadianceTable
    body: _BodyTable
    markers: MarkerAppearance
    render: dict[str, Any]
    description: Str = ""


# ---- sweeps --------------------------------------------------------------------------------------

#: Factors a sweep may vary, with the unit of their values (the curves' x axis).
SWEEP_FACTORS: dict[str, str] = {
    "box_px": "px",  # oracle box size d (the seed's bound tightness)
    "noise_px": "px",  # oracle observation noise sigma
    "dropout": "fraction",  # oracle probability a joint is not reported
    "calibration": "level",  # calibration error handed to the method, in multiples of `per_unit`
    "focal_error_pct": "%",
    "rotation_error_deg": "deg",
    "translation_error_mm": "mm",
    "exposure_s": "s",  # camera exposure (motion blur): rendered cells, observed by the marker detector
    "num_cameras": "cameras",  # evenly spaced subsets of one rig's cameras (multi-view methods)
}
#: Oracle settings a sweep varies directly.
ORACLE_FACTORS = ("box_px", "noise_px", "dropout", "focal_error_pct", "rotation_error_deg", "translation_error_mm")
#: One calibration level's error, unless a sweep sets its own ``per_unit``.
CALIBRATION_PER_UNIT = {"focal_error_pct": 1.0, "rotation_error_deg": 0.5, "translation_error_mm": 10.0}


@dataclass(frozen=True, config=_CONFIG)
class CalibrationUnit:
    """One calibration-error level: the errors of the rig handed to the method."""

    focal_error_pct: Annotated[Float, Field(ge=0, le=100)] = CALIBRATION_PER_UNIT["focal_error_pct"]
    rotation_error_deg: Annotated[Float, Field(ge=0, le=45)] = CALIBRATION_PER_UNIT["rotation_error_deg"]
    translation_error_mm: Annotated[Float, Field(ge=0, le=1e4)] = CALIBRATION_PER_UNIT["translation_error_mm"]


SweepValues = Annotated[
    tuple[Annotated[Float, Field(ge=0, le=1e6)], ...], Field(min_length=2, max_length=50), AfterValidator(_unique)
]


@dataclass(frozen=True, config=_CONFIG)
class SweepTable:
    """A preset's ``[[sweeps]]`` entry: one factor varied over `values`, everything else at the
    preset's reference setting (the first value of each ``[observer]`` list; the rig's own
    exposure; all of a rig's cameras). The cells: the preset's clips and rigs, or the listed
    ones; its methods, or the listed ones, where they fit."""

    factor: Literal[
        "box_px",
        "noise_px",
        "dropout",
        "calibration",
        "focal_error_pct",
        "rotation_error_deg",
        "translation_error_mm",
        "exposure_s",
        "num_cameras",
    ]
    values: SweepValues  # ascending, in the factor's unit (SWEEP_FACTORS)
    name: Str = ""  # default: the factor
    clips: OptionalNames = ()  # default: the preset's clips (exposure_s: its rendered clips)
    rigs: OptionalNames = ()  # default: the preset's rigs (exposure_s: its rendered rigs; num_cameras: one rig)
    methods: OptionalNames = ()  # default: the preset's methods
    per_unit: CalibrationUnit = CalibrationUnit()  # factor "calibration": the error of one level

    def __post_init__(self):
        if list(self.values) != sorted(self.values):
            _fail("values", f"expected ascending values, got {list(self.values)}")
        if self.factor == "dropout" and max(self.values) > 1:
            _fail("values", f"a dropout is a probability in [0, 1], got {max(self.values):g}")
        if self.factor == "num_cameras":
            if any(v != int(v) or v < 1 for v in self.values):
                _fail("values", f"camera counts are whole numbers >= 1, got {list(self.values)}")
            if len(self.rigs) != 1:
                _fail("rigs", 'a num_cameras sweep takes subsets of one rig: name it (rigs = ["ring8"])')
        if self.factor == "exposure_s" and max(self.values) > 1:
            _fail("values", f"exposures are seconds, at most one frame, got {max(self.values):g}")

    @property
    def label(self) -> str:
        return self.name or self.factor

    @property
    def unit(self) -> str:
        return SWEEP_FACTORS[self.factor]


# ---- presets -------------------------------------------------------------------------------------


@dataclass(frozen=True, config=_CONFIG)
class MethodsTable:
    """A preset's ``[methods]``: which methods run on which track (method specs, e.g. ``lowpass(dlt, 6)``)."""

    monocular: OptionalNames = ()  # run on one camera of every rig ...
    multiview: OptionalNames = ()  # ... and on all cameras of every rig with two or more
    monocular_cameras: Literal["first", "each"] = "first"  # the monocular track's camera: the first, or each


#: Most replicates a preset may ask for (each multiplies the method runs).
MAX_REPLICATES = 1000
Seed = Annotated[Int, Field(ge=0, lt=2**63)]


@dataclass(frozen=True, config=_CONFIG)
class RunTable:
    """A preset's ``[run]``: replicates (seeds 0 .. R-1) or explicit seeds, and each method run's limits."""

    replicates: Annotated[Int, Field(ge=1, le=MAX_REPLICATES)] | None = None
    seeds: Annotated[tuple[Seed, ...], Field(min_length=1), AfterValidator(_unique)] | None = None
    # CPU s per method run (its whole process tree; a wall-time backstop at 5x); past it, failure rows
    time_limit_s: Annotated[Float, Field(gt=0, le=86_400)] = 60.0
    # GB for a method run: its process tree (a cgroup where one can be made), else each process's address space
    memory_limit_gb: Annotated[Float, Field(ge=0.25, le=1024)] = 8.0

    def __post_init__(self):
        if self.replicates is not None and self.seeds is not None:
            _fail("replicates", "give either replicates (a count) or seeds (a list), not both")

    @property
    def seed_list(self) -> tuple[int, ...]:
        if self.replicates is not None:
            return tuple(range(self.replicates))
        return tuple(self.seeds) if self.seeds is not None else (0,)


@dataclass(frozen=True, config=_CONFIG)
class RenderRequestTable:
    """A preset's ``[render]`` (or each of its ``[[render]]`` tables): which (rig, clip) datasets
    are also rendered, how, and which frame observers (specs, `parse_observer_spec`) watch every
    dataset it renders. Several tables film one cell with different performers (the marker
    detector's capsule suit, the markerless detector's human); an observer films a cell once."""

    rigs: OptionalNames = ()  # of these rigs (default: none rendered unless listed)
    clips: OptionalNames = ()  # ... and these clips (default: all of the preset's)
    scene: Name = "studio"  # scenes/<scene>.toml
    preset: Name = "quick"  # its [render.<preset>] settings
    overrides: RenderPatch = RenderPatch()
    observers: ObserverSpecs = DEFAULT_FRAME_OBSERVERS  # registry names with settings: "markers", "x(k=1.5)"


ClipWindow = tuple[Annotated[Float, Field(ge=0, le=1e5)], Annotated[Float, Field(ge=0, le=1e5)]]


@dataclass(frozen=True, config=_CONFIG)
class ReferenceCondition:
    """A preset's ``[report.reference]``: the condition (observer and settings) of the boards'
    headline tables. Settings not given are the first observer level's; a frame observer
    (``observer = "markers"``) takes no oracle settings."""

    observer: Name = "oracle"
    box_px: Annotated[Float, Field(gt=0)] | None = None
    noise_px: Annotated[Float, Field(ge=0)] | None = None
    dropout: Unit | None = None
    focal_error_pct: Float | None = None
    rotation_error_deg: Float | None = None
    translation_error_mm: Float | None = None


@dataclass(frozen=True, config=_CONFIG)
class ReportTable:
    """A preset's ``[report]``: how the boards present the run (never what it measures)."""

    reference: ReferenceCondition = ReferenceCondition()


@dataclass(frozen=True, config=_CONFIG)
class PresetFile:
    """A preset file as written (``scenes/presets/*.toml``); `bench.rigs.load_preset` checks what
    needs the other files (its rigs, its render scene)."""

    clips: Names  # clip names (the clip catalog resolves them)
    rigs: Names  # rig names in scenes/rigs/ (or paths)
    description: Str = ""
    clip_windows: dict[str, ClipWindow] = Field(default_factory=dict)  # clip -> [start_s, end_s]
    camera: CameraPatch = CameraPatch()  # overrides every camera of every rig
    observer: ObserverTable = ObserverTable()
    methods: MethodsTable = MethodsTable()
    run: RunTable = RunTable()
    render: tuple[RenderRequestTable, ...] = ()  # [render] (one table) or [[render]] (several)
    sweeps: tuple[SweepTable, ...] = ()  # [[sweeps]]: degradation curves (bench.sweeps)
    report: ReportTable = ReportTable()  # [report]: the boards' reference condition

    def __post_init__(self):
        self._check_reference()
        labels = [sweep.label for sweep in self.sweeps]
        for i, sweep in enumerate(self.sweeps):
            if labels.index(sweep.label) != i:
                _fail(f"sweeps[{i}].name", f"two sweeps are named {sweep.label!r} (give each a name)")
            for key in ("clips", "rigs"):
                missing = [n for n in getattr(sweep, key) if n not in getattr(self, key)]
                if missing:
                    _fail(f"sweeps[{i}].{key}", f"{missing[0]!r} is not one of the preset's {key}")
            methods = set(self.methods.monocular) | set(self.methods.multiview)
            missing = [m for m in sweep.methods if m not in methods]
            if missing:
                _fail(f"sweeps[{i}].methods", f"{missing[0]!r} is not one of the preset's methods")
            if sweep.factor == "exposure_s" and not self.render:
                _fail(
                    f"sweeps[{i}].factor", "an exposure sweep films rendered cells: the preset needs a [render] table"
                )
        for name, (start, end) in self.clip_windows.items():
            if name not in self.clips:
                _fail(f"clip_windows.{name}", f"{name!r} is not one of the preset's clips ({', '.join(self.clips)})")
            if not start < end:
                _fail(
                    f"clip_windows.{name}", f"expected [start_s, end_s] with start_s < end_s, got [{start:g}, {end:g}]"
                )
        for i, table in enumerate(self.render):
            for key in ("rigs", "clips"):
                missing = [n for n in getattr(table, key) if n not in getattr(self, key)]
                if missing:
                    _fail(f"render[{i}].{key}", f"{missing[0]!r} is not one of the preset's {key}")

    def _check_reference(self) -> None:
        """The reference condition is one the preset measures: an oracle level of ``[observer]``
        or a frame observer of a render table."""
        ref = self.report.reference
        settings = {k: getattr(ref, k) for k in ORACLE_SETTING_NAMES if getattr(ref, k) is not None}
        if ref.observer != "oracle":
            names = {spec.split("(")[0].strip() for table in self.render for spec in table.observers}
            if ref.observer not in names:
                have = ", ".join(["oracle", *sorted(names)])
                _fail("report.reference.observer", f"{ref.observer!r} films no cell of this preset (have: {have})")
            if settings:
                _fail(f"report.reference.{next(iter(settings))}", "a frame observer takes no oracle settings")
            return
        for name, value in settings.items():
            have = getattr(self.observer, name)
            levels = have if isinstance(have, tuple) else (have,)
            if not any(math.isclose(value, level, rel_tol=0, abs_tol=1e-12) for level in levels):
                _fail(
                    f"report.reference.{name}",
                    f"{value:g} is not one of the preset's [observer] {name} ({', '.join(f'{v:g}' for v in levels)})",
                )


# ---- loading: rigs -------------------------------------------------------------------------------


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
        from .camera import intrinsics_from_fov

        return intrinsics_from_fov(self.hfov_deg, self.width_px, self.height_px)

    @property
    def half_fov_min_rad(self) -> float:
        """The narrower of the horizontal and vertical half-FOVs, rad."""
        f = self.K[0, 0]
        return min(math.atan(0.5 * self.width_px / f), math.atan(0.5 * self.height_px / f))


@dataclasses.dataclass(frozen=True)
class RigSpec:
    """A rig file, validated: its cameras (in order) and their sensor."""

    name: str
    path: Path
    description: str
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


def list_presets() -> list[str]:
    """Names of the preset files in scenes/presets/, sorted."""
    return sorted(p.stem for p in PRESETS_DIR.glob("*.toml"))


# ---- loading: scenes -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class SceneSettings:
    """A scene file, validated. ``render`` holds its ``[render]`` defaults, ``render_presets`` its
    ``[render.<preset>]`` tables: use `render_settings` to get the settings of one preset."""

    name: str
    path: Path
    description: str
    floor: FloorSettings
    lights: tuple[AreaLight, ...]
    environment_radiance_rgb: tuple[float, float, float]
    body_diffuse_rgb: tuple[float, float, float]
    markers: MarkerAppearance
    render: RenderSettings
    render_presets: dict[str, SceneRenderPatch] = dataclasses.field(default_factory=dict, hash=False)

    @property
    def presets(self) -> tuple[str, ...]:
        """Names of the ``[render.<preset>]`` tables."""
        return tuple(self.render_presets)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (lists for vectors); the render settings are left out (see RenderSettings)."""
        d = {
            "name": self.name,
            "description": self.description,
            "floor": dataclasses.asdict(self.floor),
            "lights": [dataclasses.asdict(light) for light in self.lights],
            "environment_radiance_rgb": self.environment_radiance_rgb,
            "body_diffuse_rgb": self.body_diffuse_rgb,
            "markers": dataclasses.asdict(self.markers),
        }
        return _listify(d)


def _listify(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_listify(v) for v in value]
    return value


def load_scene(name_or_path: str | Path = "studio") -> SceneSettings:
    """Read and validate a scene file: a name in ``scenes/`` (``"studio"``) or a path."""
    path = resolve(name_or_path, SCENES_DIR)
    doc = parse(SceneFile, read_toml(path, "scene"), path)
    for i, light in enumerate(doc.lights):
        if light.centre_m == light.target_m:
            raise ConfigError(path, f"lights[{i}].target_m", "coincides with centre_m (no facing direction)")
    if not isinstance(doc.render, dict):
        raise ConfigError(path, "render", "expected a table")
    base = parse(RenderSettings, {k: v for k, v in doc.render.items() if not isinstance(v, dict)}, path, "render")
    presets = {}
    for name, table in doc.render.items():
        if isinstance(table, dict):
            presets[name] = parse(SceneRenderPatch, table, path, f"render.{name}")
            parse(RenderSettings, {**base.to_dict(), **presets[name].items()}, path, f"render.{name}")
    return SceneSettings(
        name=path.stem,
        path=path,
        description=doc.description,
        floor=doc.floor,
        lights=doc.lights,
        environment_radiance_rgb=doc.environment.radiance_rgb,
        body_diffuse_rgb=doc.body.diffuse_rgb,
        markers=doc.markers,
        render=base,
        render_presets=presets,
    )


def render_settings(
    scene: SceneSettings,
    preset: str | None = "quick",
    overrides: RenderPatch | dict | None = None,
    overrides_path: str | Path | None = None,
    overrides_field: str = "render",
    **more: Any,
) -> RenderSettings:
    """``[render]`` merged with ``[render.<preset>]`` (None: no preset), then the overrides, validated.

    ``render_settings(scene, "quick", spp=16, motion_blur=False)``. An unknown preset or
    override key, or a bad value, raises `ConfigError` naming the file and the field (an override
    is named ``<overrides_field>.overrides.<key>`` in ``overrides_path``).
    """
    merged = scene.render.to_dict()
    fld = "render"
    if preset is not None:
        if preset not in scene.render_presets:
            raise ConfigError(
                scene.path, f"render.{preset}", f"no such render preset (have: {', '.join(scene.presets) or 'none'})"
            )
        merged.update(scene.render_presets[preset].items())
        fld = f"render.{preset}"
    where = overrides_path or scene.path
    if overrides is not None and not isinstance(overrides, RenderPatch):
        overrides = parse(RenderPatch, overrides, where, f"{overrides_field}.overrides")
    if more:  # a RenderRequest's overrides: the scene's render-preset keys (body, albedo, ...) too
        more = parse(SceneRenderPatch, more, where, f"{overrides_field}.overrides").items()
    extra = {**(overrides.items() if overrides is not None else {}), **more}
    if extra:
        merged.update(extra)
        fld = f"{overrides_field}.overrides" if overrides_path else f"{fld}+overrides"
        return parse(RenderSettings, merged, where, fld)
    return parse(RenderSettings, merged, scene.path, fld)


# ---- loading: presets ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Preset:
    """A preset file, validated and checked against the files it names (its rigs, its render scene)."""

    name: str
    path: Path
    description: str
    clips: tuple[str, ...]
    rigs: tuple[str, ...]
    clip_windows: dict[str, tuple[float, float]]  # clip name -> (start_s, end_s) of its frames to use
    camera: CameraPatch  # overrides for every camera of every rig
    observer: ObserverTable
    methods: MethodsTable
    run: RunTable
    renders: tuple[RenderRequestTable, ...]  # its [render] table, or its [[render]] tables: () renders nothing
    sweeps: tuple[SweepTable, ...] = ()
    single_render: bool = True  # written as one [render] table: its fields are named render.<key>
    report: ReportTable = ReportTable()

    def render_field(self, i: int) -> str:
        """The dotted name of render table `i` in the file: ``render`` or ``render[i]``."""
        return "render" if self.single_render else f"render[{i}]"

    @property
    def seeds(self) -> tuple[int, ...]:
        """The replicate seeds: ``replicates = R`` gives 0 .. R-1; one replicate, seed 0, by default."""
        return self.run.seed_list

    @property
    def camera_overrides(self) -> dict[str, Any]:
        """The camera keys the preset sets."""
        return self.camera.items()

    def load_rigs(self) -> list[RigSpec]:
        return [load_rig(r, overrides=self.camera, overrides_path=self.path) for r in self.rigs]


def load_preset(name_or_path: str | Path) -> Preset:
    """Read a preset (a name in scenes/presets/ or a path); its rigs and its render scene are
    loaded too, so a bad one fails now, naming its file and field."""
    path = resolve(name_or_path, PRESETS_DIR)
    data = read_toml(path, "preset")
    single = isinstance(data.get("render"), dict)  # [render]: one table; [[render]]: a list of them
    if single:
        data = {**data, "render": [data["render"]]}
    try:
        doc = parse(PresetFile, data, path)
    except ConfigError as exc:
        if single and exc.field and exc.field.startswith("render[0]"):  # named as the file writes it
            raise ConfigError(path, "render" + exc.field[len("render[0]") :], exc.cause) from None
        raise
    preset = Preset(
        name=path.stem,
        path=path,
        description=doc.description,
        clips=doc.clips,
        rigs=doc.rigs,
        clip_windows={k: (float(a), float(b)) for k, (a, b) in doc.clip_windows.items()},
        camera=doc.camera,
        observer=doc.observer,
        methods=doc.methods,
        run=doc.run,
        renders=doc.render,
        sweeps=doc.sweeps,
        single_render=single,
        report=doc.report,
    )
    rigs = {}
    for i, rig in enumerate(preset.rigs):
        rig_path = resolve(rig, RIGS_DIR)
        if not rig_path.is_file():
            raise ConfigError(
                path, f"rigs[{i}]", f"no rig {rig!r} ({rig_path} does not exist; have: {', '.join(list_rigs())})"
            )
        rigs[rig] = load_rig(rig, overrides=preset.camera, overrides_path=path)
    for i, sweep in enumerate(preset.sweeps):
        if sweep.factor == "num_cameras":
            have = len(rigs[sweep.rigs[0]].cameras)
            if max(sweep.values) > have:
                raise ConfigError(
                    path, f"sweeps[{i}].values", f"rig {sweep.rigs[0]!r} has {have} cameras, got {max(sweep.values):g}"
                )
        if sweep.factor == "exposure_s":
            for rig in sweep.rigs or sorted({r for table in preset.renders for r in table.rigs}):
                frame_s = min(1.0 / c.fps for c in rigs[rig].cameras)
                if max(sweep.values) > frame_s:
                    raise ConfigError(
                        path,
                        f"sweeps[{i}].values",
                        f"exposure {max(sweep.values):g} s is longer than one frame of rig {rig!r} ({frame_s:.6g} s)",
                    )
    for i, table in enumerate(preset.renders):
        fld = preset.render_field(i)
        scene_path = resolve(table.scene, SCENES_DIR)
        if not scene_path.is_file():
            raise ConfigError(path, f"{fld}.scene", f"no scene {table.scene!r} ({scene_path} does not exist)")
        scene = load_scene(scene_path)
        if table.preset not in scene.render_presets:  # the preset file names it: blame that
            raise ConfigError(
                path,
                f"{fld}.preset",
                f"no render preset {table.preset!r} in {scene_path} (have: {', '.join(scene.presets) or 'none'})",
            )
        render_settings(scene, table.preset, table.overrides, overrides_path=path, overrides_field=fld)
    return preset
