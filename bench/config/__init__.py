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

The package, by concern: `errors` (reading a file, one-line errors), `types` (value types),
`rig`, `observer`, `scene`, `sweep`, `preset`; every public name is importable from here.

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
    # a method or an observer may also be a TOML inline table: { name = "markers", circle_fit = false },
    # { name = "lowpass", args = ["dlt", 6] }; config turns each into its canonical text (bench.spec)

Scene file
----------
See ``scenes/studio.toml``: every key is required except ``description`` (the scene file is
the one place the studio's values and the render defaults live); ``[render.<preset>]``
tables override any ``[render]`` key.
"""

from __future__ import annotations

from .errors import (
    _CONFIG,
    PRESETS_DIR,
    RIGS_DIR,
    SCENES_DIR,
    ConfigError,
    describe,
    parse,
    read_toml,
    resolve,
    validation_error,
)
from .observer import (
    CONDITION,
    DEFAULT_FRAME_OBSERVERS,
    ORACLE_SETTING_NAMES,
    SWEPT,
    SWEPT_SETTINGS,
    MarkerDetectorSettings,
    ObserverTable,
    OracleConfig,
    condition_settings,
    observer_label,
)
from .preset import (
    MAX_REPLICATES,
    MethodsTable,
    Preset,
    PresetFile,
    ReferenceCondition,
    RenderRequestTable,
    ReportTable,
    RunTable,
    list_presets,
    load_preset,
)
from .rig import (
    CAMERA_DEFAULTS,
    CameraEntry,
    CameraPatch,
    CameraSpec,
    RigFile,
    RigSpec,
    SensorSettings,
    list_rigs,
    load_rig,
)
from .scene import (
    ALBEDO_NAMES,
    BACKENDS,
    BODY_MODELS,
    LEGACY_RENDER,
    LIGHT_SAMPLING,
    AreaLight,
    FloorSettings,
    MarkerAppearance,
    RenderPatch,
    RenderSettings,
    SceneFile,
    SceneRenderPatch,
    SceneSettings,
    load_scene,
    render_settings,
)
from .sweep import CALIBRATION_PER_UNIT, ORACLE_FACTORS, SWEEP_FACTORS, CalibrationUnit, SweepTable
from .types import (
    Bool,
    Finite,
    Float,
    Fps,
    ImagePx,
    Int,
    MethodSpecs,
    Name,
    Names,
    NonNegative,
    ObserverSpecs,
    OptionalNames,
    Positive,
    Str,
    Unit,
    settings_dataclass,
)

#: The albedo sets' names, as config has always exported them (their values: `bench.body.human.ALBEDO_SETS`).
ALBEDO_SETS = ALBEDO_NAMES

__all__ = [
    "_CONFIG",
    "ALBEDO_NAMES",
    "AreaLight",
    "BACKENDS",
    "BODY_MODELS",
    "Bool",
    "CALIBRATION_PER_UNIT",
    "CalibrationUnit",
    "CAMERA_DEFAULTS",
    "CameraEntry",
    "CameraPatch",
    "CameraSpec",
    "CONDITION",
    "condition_settings",
    "ConfigError",
    "DEFAULT_FRAME_OBSERVERS",
    "describe",
    "Finite",
    "Float",
    "FloorSettings",
    "Fps",
    "ImagePx",
    "Int",
    "LEGACY_RENDER",
    "LIGHT_SAMPLING",
    "list_presets",
    "list_rigs",
    "load_preset",
    "load_rig",
    "load_scene",
    "MarkerAppearance",
    "MarkerDetectorSettings",
    "MAX_REPLICATES",
    "MethodSpecs",
    "MethodsTable",
    "Name",
    "Names",
    "NonNegative",
    "observer_label",
    "ObserverSpecs",
    "ObserverTable",
    "OptionalNames",
    "ORACLE_FACTORS",
    "ORACLE_SETTING_NAMES",
    "OracleConfig",
    "parse",
    "Positive",
    "Preset",
    "PresetFile",
    "PRESETS_DIR",
    "read_toml",
    "ReferenceCondition",
    "render_settings",
    "RenderPatch",
    "RenderRequestTable",
    "RenderSettings",
    "ReportTable",
    "resolve",
    "RigFile",
    "RIGS_DIR",
    "RigSpec",
    "RunTable",
    "SceneFile",
    "SceneRenderPatch",
    "SCENES_DIR",
    "SceneSettings",
    "SensorSettings",
    "settings_dataclass",
    "Str",
    "SWEEP_FACTORS",
    "SweepTable",
    "SWEPT",
    "SWEPT_SETTINGS",
    "Unit",
    "validation_error",
    "ALBEDO_SETS",
]
