"""The render scene and render settings as data (``scenes/<name>.toml``).

A scene file names every parameter with its unit (see ``scenes/studio.toml``)::

    description = "..."
    [floor]        size_m, checker_rgb_a, checker_rgb_b, checker_square_m, roughness
    [[lights]]     centre_m [3], target_m [3], size_m [2] (width, height), radiance_rgb [3]
    [environment]  radiance_rgb [3]                 (constant, from every direction)
    [body]         diffuse_rgb [3]
    [markers]      radiance_scale, radius_factor    (marker radius = factor x limb radius at the joint)
    [render]       backend, spp, subframes, motion_blur, rolling_shutter, defocus,
                   aperture_radius_m, distortion, sensor
    [render.<preset>]   any [render] key, overriding it (``quick``, ``standard``, ...)

World frame Y up, metres. Colours are linear RGB reflectances in [0, 1]; radiances are
linear, >= 0. Every key is required except ``description``; an unknown key, a missing
key, a wrong type, a non-finite or out-of-range value raises `RenderError` naming the
file and the field (``studio.toml: lights[1].size_m: must be > 0, got -1.0``).

`load_scene` returns a `SceneSettings`; `render_settings(scene, preset, **overrides)`
returns the `RenderSettings` of ``[render]`` merged with ``[render.<preset>]`` and then the
overrides (validated again). Both have ``to_dict()``: plain JSON-able values, stable key
order, for cache keys and manifests.
"""

from __future__ import annotations

import math
import numbers
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from .errors import RenderError

SCENES_DIR = Path(__file__).resolve().parent.parent.parent / "scenes"

BACKENDS = ("mitsuba", "raster")

#: [render] keys and their types; every key must be present in [render].
RENDER_KEYS: dict[str, type] = {
    "backend": str, "spp": int, "subframes": int, "motion_blur": bool, "rolling_shutter": bool,
    "defocus": bool, "aperture_radius_m": float, "distortion": bool, "sensor": bool,
}


# ---- value checks (each names the file and the field) ------------------------------------------

def _number(value: Any, path, fld: str, *, positive: bool = False, integer: bool = False,
            at_most: float | None = None) -> float | int:
    """A finite number >= 0 (> 0 with positive=True), optionally an integer and <= at_most."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise RenderError(path, fld, f"expected a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise RenderError(path, fld, f"non-finite number {v}")
    if integer and not isinstance(value, numbers.Integral):
        raise RenderError(path, fld, f"expected an integer, got {value!r}")
    if positive and v <= 0:
        raise RenderError(path, fld, f"must be > 0, got {value!r}")
    if v < 0:
        raise RenderError(path, fld, f"must be >= 0, got {value!r}")
    if at_most is not None and v > at_most:
        raise RenderError(path, fld, f"must be <= {at_most}, got {value!r}")
    return int(value) if integer else v


def _vector(value: Any, n: int, path, fld: str, *, signed: bool = False, positive: bool = False,
            at_most: float | None = None) -> tuple[float, ...]:
    if not isinstance(value, list) or len(value) != n:
        raise RenderError(path, fld, f"expected a list of {n} numbers, got {value!r}")
    out = []
    for i, v in enumerate(value):
        if signed:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
                raise RenderError(path, f"{fld}[{i}]", f"expected a finite number, got {v!r}")
            out.append(float(v))
        else:
            out.append(_number(v, path, f"{fld}[{i}]", positive=positive, at_most=at_most))
    return tuple(out)


def _table(doc: dict, key: str, known: set[str], path, fld: str | None = None) -> dict:
    fld = fld or key
    table = doc.get(key)
    if not isinstance(table, dict):
        raise RenderError(path, fld, "missing table" if table is None else f"expected a table, got {table!r}")
    unknown = sorted(set(table) - known)
    if unknown:
        raise RenderError(path, f"{fld}.{unknown[0]}", f"unknown key (known: {', '.join(sorted(known))})")
    missing = sorted(known - set(table))
    if missing:
        raise RenderError(path, f"{fld}.{missing[0]}", "missing")
    return table


# ---- scene -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FloorSettings:
    """Square floor at y = 0 centred on the origin, with a checkerboard texture."""

    size_m: float                                 # edge length, m
    checker_rgb_a: tuple[float, float, float]     # reflectance of one set of squares, [0, 1]
    checker_rgb_b: tuple[float, float, float]     # reflectance of the other set, [0, 1]
    checker_square_m: float                       # edge length of one square, m
    roughness: float                              # microfacet alpha, [0, 1]


@dataclass(frozen=True)
class AreaLight:
    """A rectangular one-sided emitter centred at ``centre_m`` facing ``target_m``."""

    centre_m: tuple[float, float, float]          # world, m
    target_m: tuple[float, float, float]          # world, m (the light's normal points at it)
    size_m: tuple[float, float]                   # (width, height), m
    radiance_rgb: tuple[float, float, float]      # emitted radiance, linear, >= 0


@dataclass(frozen=True)
class MarkerSettings:
    radiance_scale: float    # emitted radiance = radiance_scale x marker colour (linear RGB)
    radius_factor: float     # marker radius / limb radius at the joint (> 1 so the marker shows through)


@dataclass(frozen=True)
class SceneSettings:
    """A scene file, validated. ``render_table`` is the raw (validated) ``[render]`` table with
    its presets: use `render_settings` to get a `RenderSettings`."""

    name: str
    path: Path
    description: str
    floor: FloorSettings
    lights: tuple[AreaLight, ...]
    environment_radiance_rgb: tuple[float, float, float]
    body_diffuse_rgb: tuple[float, float, float]
    markers: MarkerSettings
    render_table: dict[str, Any]

    @property
    def presets(self) -> tuple[str, ...]:
        """Names of the ``[render.<preset>]`` tables."""
        return tuple(k for k, v in self.render_table.items() if isinstance(v, dict))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (lists for vectors); the render table is left out (see RenderSettings)."""
        d = {
            "name": self.name, "description": self.description,
            "floor": asdict(self.floor),
            "lights": [asdict(light) for light in self.lights],
            "environment_radiance_rgb": self.environment_radiance_rgb,
            "body_diffuse_rgb": self.body_diffuse_rgb,
            "markers": asdict(self.markers),
        }
        return _listify(d)


def _listify(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _listify(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_listify(v) for v in value]
    return value


def _resolve_scene(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.parent != Path("."):
        return p
    return SCENES_DIR / f"{p}.toml"


def load_scene(name_or_path: str | Path = "studio") -> SceneSettings:
    """Read and validate a scene file: a name in ``scenes/`` (``"studio"``) or a path."""
    path = _resolve_scene(name_or_path)
    try:
        with open(path, "rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise RenderError(path, None, "no such scene file") from None
    except tomllib.TOMLDecodeError as exc:
        raise RenderError(path, None, f"not valid TOML: {exc}") from None

    unknown = sorted(set(doc) - {"description", "floor", "lights", "environment", "body", "markers", "render"})
    if unknown:
        raise RenderError(path, unknown[0], "unknown top-level key")

    f = _table(doc, "floor", {"size_m", "checker_rgb_a", "checker_rgb_b", "checker_square_m", "roughness"}, path)
    floor = FloorSettings(
        size_m=_number(f["size_m"], path, "floor.size_m", positive=True),
        checker_rgb_a=_vector(f["checker_rgb_a"], 3, path, "floor.checker_rgb_a", at_most=1.0),
        checker_rgb_b=_vector(f["checker_rgb_b"], 3, path, "floor.checker_rgb_b", at_most=1.0),
        checker_square_m=_number(f["checker_square_m"], path, "floor.checker_square_m", positive=True),
        roughness=_number(f["roughness"], path, "floor.roughness", at_most=1.0),
    )

    raw_lights = doc.get("lights")
    if not isinstance(raw_lights, list) or not raw_lights:
        raise RenderError(path, "lights", "missing (expected one or more [[lights]] tables)")
    lights = []
    for i, _ in enumerate(raw_lights):
        fld = f"lights[{i}]"
        t = _table({"x": raw_lights[i]}, "x", {"centre_m", "target_m", "size_m", "radiance_rgb"}, path, fld)
        light = AreaLight(
            centre_m=_vector(t["centre_m"], 3, path, f"{fld}.centre_m", signed=True),
            target_m=_vector(t["target_m"], 3, path, f"{fld}.target_m", signed=True),
            size_m=_vector(t["size_m"], 2, path, f"{fld}.size_m", positive=True),
            radiance_rgb=_vector(t["radiance_rgb"], 3, path, f"{fld}.radiance_rgb"),
        )
        if light.centre_m == light.target_m:
            raise RenderError(path, f"{fld}.target_m", "coincides with centre_m (no facing direction)")
        lights.append(light)

    env = _table(doc, "environment", {"radiance_rgb"}, path)
    body = _table(doc, "body", {"diffuse_rgb"}, path)
    m = _table(doc, "markers", {"radiance_scale", "radius_factor"}, path)
    markers = MarkerSettings(
        radiance_scale=_number(m["radiance_scale"], path, "markers.radiance_scale"),
        radius_factor=_number(m["radius_factor"], path, "markers.radius_factor", positive=True),
    )

    render = doc.get("render")
    if not isinstance(render, dict):
        raise RenderError(path, "render", "missing table")
    base = {k: v for k, v in render.items() if not isinstance(v, dict)}
    _table({"render": base}, "render", set(RENDER_KEYS), path)  # every key present, none unknown
    _validate_render(base, path, "render")
    for preset, table in render.items():
        if isinstance(table, dict):
            _validate_render({**base, **table}, path, f"render.{preset}", partial=table)

    return SceneSettings(
        name=path.stem, path=path, description=str(doc.get("description", "")), floor=floor,
        lights=tuple(lights),
        environment_radiance_rgb=_vector(env["radiance_rgb"], 3, path, "environment.radiance_rgb"),
        body_diffuse_rgb=_vector(body["diffuse_rgb"], 3, path, "body.diffuse_rgb", at_most=1.0),
        markers=markers, render_table=render,
    )


# ---- render settings ---------------------------------------------------------------------------

@dataclass(frozen=True)
class RenderSettings:
    """How to render: backend, sampling and which camera effects are on (units in the names)."""

    backend: str               # "mitsuba" | "raster"
    spp: int                   # samples per pixel per frame (> 0), split across the sub-frames
    subframes: int             # K sub-frame renders over the exposure (> 0; 1 = no blur); <= spp
    motion_blur: bool          # integrate sub-frames over [t, t + exposure_s]
    rolling_shutter: bool      # row-dependent time from the camera's readout_s
    defocus: bool              # thin-lens depth of field
    aperture_radius_m: float   # thin-lens aperture radius, m (>= 0; > 0 when defocus is on)
    distortion: bool           # resample through the camera's lens distortion
    sensor: bool               # apply the rig's sensor model

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _validate_render(table: dict, path, fld: str, partial: dict | None = None) -> RenderSettings:
    """Check a complete [render] table; errors name ``fld.<key>`` (keys of `partial` must be known)."""
    for key in sorted(partial if partial is not None else table):
        if key not in RENDER_KEYS:
            raise RenderError(path, f"{fld}.{key}", f"unknown key (known: {', '.join(RENDER_KEYS)})")
    out: dict[str, Any] = {}
    for key, kind in RENDER_KEYS.items():
        value = table[key]
        if kind is bool:
            if not isinstance(value, bool):
                raise RenderError(path, f"{fld}.{key}", f"expected true or false, got {value!r}")
            out[key] = value
        elif kind is str:
            if value not in BACKENDS:
                raise RenderError(path, f"{fld}.{key}", f"unknown backend {value!r} (known: {', '.join(BACKENDS)})")
            out[key] = value
        else:
            out[key] = _number(value, path, f"{fld}.{key}", positive=(kind is int), integer=(kind is int))
    if out["subframes"] > out["spp"]:
        raise RenderError(path, f"{fld}.subframes",
                          f"must be <= spp ({out['spp']}): every sub-frame needs a sample, got {out['subframes']}")
    if out["defocus"] and out["aperture_radius_m"] <= 0:
        raise RenderError(path, f"{fld}.aperture_radius_m", "must be > 0 when defocus is on")
    return RenderSettings(**out)


def render_settings(scene: SceneSettings, preset: str | None = "quick", **overrides: Any) -> RenderSettings:
    """``[render]`` merged with ``[render.<preset>]`` (None: no preset), then `overrides`, validated.

    ``render_settings(scene, "quick", spp=16, motion_blur=False)``. An unknown preset or
    override key, or a bad value, raises `RenderError` naming the scene file and the field.
    """
    base = {k: v for k, v in scene.render_table.items() if not isinstance(v, dict)}
    merged = dict(base)
    if preset is not None:
        table = scene.render_table.get(preset)
        if not isinstance(table, dict):
            raise RenderError(scene.path, f"render.{preset}",
                              f"no such render preset (have: {', '.join(scene.presets) or 'none'})")
        merged.update(table)
    fld = f"render.{preset}" if preset is not None else "render"
    for key in sorted(overrides):
        if key not in RENDER_KEYS:
            raise RenderError(scene.path, f"overrides.{key}", f"unknown render setting (known: {', '.join(RENDER_KEYS)})")
    merged.update(overrides)
    return _validate_render(merged, scene.path, f"{fld}+overrides" if overrides else fld)
