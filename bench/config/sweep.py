"""A preset's ``[[sweeps]]``: one factor varied over a list of values (`SweepTable`, `SWEEP_FACTORS`)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field
from pydantic.dataclasses import dataclass

from .errors import _CONFIG, _fail
from .observer import ORACLE_SETTING_NAMES
from .types import Float, MethodSpecs, OptionalNames, Str, _unique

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
#: Oracle settings a sweep varies directly: every setting a condition is told apart by.
ORACLE_FACTORS = ORACLE_SETTING_NAMES
#: One calibration level's error, unless a sweep sets its own ``per_unit``.
CALIBRATION_PER_UNIT = {"focal_error_pct": 1.0, "rotation_error_deg": 0.5, "translation_error_mm": 10.0}


@dataclass(frozen=True, config=_CONFIG)
class CalibrationUnit:
    """One calibration-error level: the errors of the rig handed to the method."""

    focal_error_pct: Annotated[Float, Field(ge=0, le=100)] = CALIBRATION_PER_UNIT["focal_error_pct"]
    rotation_error_deg: Annotated[Float, Field(ge=0, le=45)] = CALIBRATION_PER_UNIT["rotation_error_deg"]
    translation_error_mm: Annotated[Float, Field(ge=0, le=1e4)] = CALIBRATION_PER_UNIT["translation_error_mm"]


SweepFactor = Literal[tuple(SWEEP_FACTORS)]
SweepValues = Annotated[
    tuple[Annotated[Float, Field(ge=0, le=1e6)], ...], Field(min_length=2, max_length=50), AfterValidator(_unique)
]


@dataclass(frozen=True, config=_CONFIG)
class SweepTable:
    """A preset's ``[[sweeps]]`` entry: one factor varied over `values`, everything else at the
    preset's reference setting (the first value of each ``[observer]`` list; the rig's own
    exposure; all of a rig's cameras). The cells: the preset's clips and rigs, or the listed
    ones; its methods, or the listed ones, where they fit."""

    factor: SweepFactor
    values: SweepValues  # ascending, in the factor's unit (SWEEP_FACTORS)
    name: Str = ""  # default: the factor
    clips: OptionalNames = ()  # default: the preset's clips (exposure_s: its rendered clips)
    rigs: OptionalNames = ()  # default: the preset's rigs (exposure_s: its rendered rigs; num_cameras: one rig)
    methods: MethodSpecs = ()  # default: the preset's methods (specs, canonical text)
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
