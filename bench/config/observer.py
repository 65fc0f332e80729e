"""Observer settings: the oracle's (`OracleConfig`, and a preset's ``[observer]`` table of levels),
the marker detector's, and the frame observers a preset names (specs, as canonical text).

The oracle's settings are written once, as the fields of `OracleConfig`; the names a results
table tells conditions apart by (`ORACLE_SETTING_NAMES`, `bench.results.SETTING_COLUMNS`), the
settings a preset may list as levels (`SWEPT_SETTINGS`) and the ``[observer]`` table
(`ObserverTable`) are derived from those fields' metadata.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import fields
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field
from pydantic.dataclasses import dataclass

from ..body import DEFAULT_CAPSULE_RADII_M
from ..spec import Spec
from .errors import _CONFIG, parse
from .types import Bool, Float, Int, NonNegative, Str, Unit, _scalar_to_tuple, _unique

OcclusionMode = Literal["missing", "flag", "off"]
BoxPlacement = Literal["seeded", "aligned"]
NonNegativePx = Annotated[Float, Field(ge=0, le=1000)]


def _known_segments(radii: dict) -> dict:
    bad = sorted(set(radii) - set(DEFAULT_CAPSULE_RADII_M))
    if bad:
        raise ValueError(f"unknown segment {bad[0]!r} (known: {', '.join(DEFAULT_CAPSULE_RADII_M)})")
    return radii


CapsuleRadii = Annotated[dict[str, Annotated[Float, Field(gt=0, le=1)]], AfterValidator(_known_segments)]

#: Field metadata of an `OracleConfig` setting that tells conditions apart (a results column):
#: "observation" (what the method is shown: NaN for a frame observer, which has no such setting) or
#: "calibration" (the error of the rig handed to the method: 0 for a frame observer, the true rig).
CONDITION = "condition"
#: Field metadata of a setting a preset's ``[observer]`` table may list (one observer per level).
SWEPT = "swept"


def _observation(default: float, swept: bool = False):
    return dataclasses.field(default=default, metadata={CONDITION: "observation", SWEPT: swept})


def _calibration(default: float):
    return dataclasses.field(default=default, metadata={CONDITION: "calibration"})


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

    The field order is the results columns' order and part of a run's config key: append, never reorder.
    """

    box_px: NonNegativePx = _observation(1.0, swept=True)
    box_placement: BoxPlacement = "seeded"
    noise_px: NonNegativePx = _observation(0.0, swept=True)
    dropout: Unit = _observation(0.0)
    occlusion: OcclusionMode = "missing"
    flagged_confidence: Unit = 0.5
    capsule_radii_m: CapsuleRadii = Field(default_factory=dict)
    focal_error_pct: Annotated[Float, Field(gt=-100, le=1000)] = _calibration(0.0)
    rotation_error_deg: Annotated[Float, Field(ge=0, le=180)] = _calibration(0.0)
    translation_error_mm: Annotated[Float, Field(ge=0, le=1e5)] = _calibration(0.0)

    @classmethod
    def from_dict(cls, raw: dict, path: str | Path | None = None, prefix: Str = "observer") -> OracleConfig:
        return parse(cls, raw, path, prefix)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


#: The oracle settings a condition is told apart by (`bench.results.SETTING_COLUMNS`), in field order.
ORACLE_SETTING_NAMES = tuple(f.name for f in fields(OracleConfig) if CONDITION in f.metadata)
#: Observer settings a preset may list (one observer per combination of their values).
SWEPT_SETTINGS = tuple(f.name for f in fields(OracleConfig) if f.metadata.get(SWEPT))


def condition_settings(oracle: OracleConfig | None = None) -> dict[str, float]:
    """The `ORACLE_SETTING_NAMES` of an oracle observer, or of a frame observer (None: NaN for what
    it has no setting of, the observation's; 0 for the calibration error, it hands over the true rig)."""
    if oracle is not None:
        return {name: float(getattr(oracle, name)) for name in ORACLE_SETTING_NAMES}
    return {
        f.name: float("nan") if f.metadata[CONDITION] == "observation" else 0.0
        for f in fields(OracleConfig)
        if CONDITION in f.metadata
    }


def _levels_of(field: dataclasses.Field) -> Any:
    """The type of a swept setting in the ``[observer]`` table: one value or a list of distinct levels."""
    level = typing.get_type_hints(OracleConfig, include_extras=True)[field.name]
    return Annotated[tuple[level, ...], Field(min_length=1), BeforeValidator(_scalar_to_tuple), AfterValidator(_unique)]


def _observer_table() -> type:
    """`OracleConfig`'s fields, where a `SWEPT` one holds a list of levels (its default: one level)."""
    annotations, namespace = {}, {}
    hints = typing.get_type_hints(OracleConfig, include_extras=True)
    for f in fields(OracleConfig):
        if f.metadata.get(SWEPT):
            annotations[f.name], namespace[f.name] = _levels_of(f), (f.default,)
        else:
            annotations[f.name] = hints[f.name]
            no_default = f.default is dataclasses.MISSING
            namespace[f.name] = dataclasses.field(default_factory=f.default_factory) if no_default else f.default

    def configs(self) -> tuple[OracleConfig, ...]:
        """One OracleConfig per combination of the listed levels, the first setting varying slowest."""
        combos: list[dict] = [{}]
        for name in SWEPT_SETTINGS:
            combos = [{**c, name: float(v)} for c in combos for v in getattr(self, name)]
        common = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in SWEPT_SETTINGS}
        return tuple(OracleConfig(**common, **combo) for combo in combos)

    namespace.update(
        __annotations__=annotations,
        __module__=__name__,
        __qualname__="ObserverTable",
        __doc__="A preset's ``[observer]`` table: `OracleConfig`'s settings, where the `SWEPT` ones "
        "(box_px, noise_px) may be lists (one observer per combination, box size varying slowest).",
        configs=configs,
    )
    return dataclass(frozen=True, config=_CONFIG)(type("ObserverTable", (), namespace))


ObserverTable = _observer_table()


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


def observer_label(name: str, settings: dict) -> str:
    """``name`` or ``name(key=value, ...)``: the label of an observer and the settings it sets, the
    canonical text of its spec (`bench.spec.Spec`), so a label and the spec that made it agree."""
    return str(Spec(name, kwargs=tuple(settings.items())))


#: The frame observers of a rendered cell when a preset's [render] table names none.
DEFAULT_FRAME_OBSERVERS = ("markers",)
