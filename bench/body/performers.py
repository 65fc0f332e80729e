"""Performers as data: ``scenes/performers.toml`` parsed once into `Performer`s, and their bodies.

A performer is a MakeHuman macro shape (`bench.body.shape.MacroShape`; or None, the base.obj
mesh as stored: performer ``base``, the body of the renders made before performers) and a
linear-RGB albedo per body region (`bench.body.human.REGIONS`). `performer_body` builds its
`HumanBody` (shaped mesh, rig refitted to it; cached per performer).

What changes with the performer, and what does not, for a human render of a clip:

- The mesh, the rig's rest joints (cube centres and vertex means on the shaped mesh) and so every
  bone length of the rig; the skinning weights, faces and regions do not change.
- Retargeting keeps the clip's bone *directions* (and, by name, its rotations) and composes them
  with the performer's own bone lengths; the pelvis path is scaled by performer leg length / clip
  leg length, so a tall performer takes longer strides and the soles stay on the floor.
- The ground truth of a human render is the posed rig's canonical joints
  (`bench.body.performer.filmed_joints`), so it is the performer's: joint positions differ
  between performers by their proportions, bone directions (and so joint angles) do not. The
  clip's own joint positions are the truth only of the capsule body, which has no performer.
- COCO-17 keypoints (`bench.body.keypoints`) are regressed from the performer's skinned mesh.
"""

from __future__ import annotations

import re
import tomllib
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..errors import InputError
from .human import REGIONS, HumanBody, build_human, load_human
from .shape import MacroShape, shaped_obj_vertices_m

PERFORMERS_FILE = Path(__file__).resolve().parents[2] / "scenes" / "performers.toml"
#: The performer whose body is base.obj as stored (the renders made before performers).
BASE_PERFORMER = "base"
BASE_MESH = "base-mesh"
_NAME = re.compile(r"^[a-z0-9][a-z0-9-]*$")
_SHAPE_KEYS = tuple(f.name for f in fields(MacroShape))
_KEYS = ("name", "description", "shape", "albedo_rgb")


class PerformerError(InputError):
    """A bad performers file: file, field (``performer[2].shape.height``) and cause."""


@dataclass(frozen=True)
class Performer:
    """One performer: name, one-line description, shape (None: base.obj as stored) and
    albedo_rgb, one linear-RGB triple per region in `REGIONS` order."""

    name: str
    description: str
    shape: MacroShape | None
    albedo_rgb: tuple[tuple[float, float, float], ...]

    def key_dict(self) -> dict:
        """Everything that changes the pixels and the truth (name, shape, albedo), JSON-able: for a
        render cache key, so editing a performer's entry re-renders it."""
        shape = None if self.shape is None else {f.name: getattr(self.shape, f.name) for f in fields(self.shape)}
        return {"name": self.name, "shape": shape, "albedo_rgb": self.albedo}

    @property
    def albedo(self) -> dict[str, tuple[float, float, float]]:
        """Region -> linear RGB (what `HumanBody.vertex_colors` takes)."""
        return dict(zip(REGIONS, self.albedo_rgb, strict=True))


def _number(value, path: Path, field: str, low: float = 0.0, high: float = 1.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise PerformerError(path, field, f"expected a number in [{low:g}, {high:g}], got {value!r}")
    if not low <= float(value) <= high:
        raise PerformerError(path, field, f"must lie in [{low:g}, {high:g}], got {value!r}")
    return float(value)


def _parse_performer(entry, path: Path, where: str) -> Performer:
    if not isinstance(entry, dict):
        raise PerformerError(path, where, "expected a table")
    unknown = sorted(set(entry) - set(_KEYS))
    if unknown:
        raise PerformerError(path, f"{where}.{unknown[0]}", f"unknown key (known: {', '.join(_KEYS)})")
    for key in _KEYS:
        if key not in entry:
            raise PerformerError(path, f"{where}.{key}", "missing")
    name, description = entry["name"], entry["description"]
    if not isinstance(name, str) or not _NAME.match(name):
        raise PerformerError(path, f"{where}.name", f"expected lower-case letters, digits and '-', got {name!r}")
    if not isinstance(description, str) or not description.strip() or "\n" in description:
        raise PerformerError(path, f"{where}.description", "expected a non-empty one-line string")
    raw_shape = entry["shape"]
    if raw_shape == BASE_MESH:
        shape = None
    elif isinstance(raw_shape, dict):
        bad = sorted(set(raw_shape) - set(_SHAPE_KEYS))
        if bad:
            raise PerformerError(path, f"{where}.shape.{bad[0]}", f"unknown macro (known: {', '.join(_SHAPE_KEYS)})")
        values = {k: _number(v, path, f"{where}.shape.{k}") for k, v in raw_shape.items()}
        try:
            shape = MacroShape(**values)
        except ValueError as exc:
            raise PerformerError(path, f"{where}.shape", str(exc)) from None
    else:
        raise PerformerError(path, f"{where}.shape", f"expected a table of macro values or {BASE_MESH!r}")
    albedo = entry["albedo_rgb"]
    if not isinstance(albedo, dict):
        raise PerformerError(path, f"{where}.albedo_rgb", "expected a table region -> [r, g, b]")
    bad = sorted(set(albedo) - set(REGIONS)) or [r for r in REGIONS if r not in albedo]
    if bad:
        raise PerformerError(
            path, f"{where}.albedo_rgb.{bad[0]}", f"unknown or missing region (regions: {', '.join(REGIONS)})"
        )
    rgb = []
    for region in REGIONS:
        triple = albedo[region]
        field = f"{where}.albedo_rgb.{region}"
        if not isinstance(triple, list) or len(triple) != 3:
            raise PerformerError(path, field, f"expected [r, g, b], got {triple!r}")
        rgb.append(tuple(_number(c, path, field) for c in triple))
    return Performer(name, description.strip(), shape, tuple(rgb))


@lru_cache(maxsize=4)
def load_performers(path: str | Path | None = None) -> tuple[Performer, ...]:
    """The performers of a performers file (default `PERFORMERS_FILE`), in file order. Cached.

    PerformerError (an InputError: file, field, cause) on a bad file.
    """
    path = Path(path) if path else PERFORMERS_FILE
    try:
        with path.open("rb") as fh:
            doc = tomllib.load(fh)
    except FileNotFoundError:
        raise PerformerError(path, None, "no such performers file") from None
    except IsADirectoryError:
        raise PerformerError(path, None, "is a folder, expected a performers TOML file") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise PerformerError(path, None, f"not valid TOML: {exc}") from None
    unknown = sorted(set(doc) - {"performer"})
    if unknown:
        raise PerformerError(path, unknown[0], "unknown key (the file holds [[performer]] tables)")
    entries = doc.get("performer")
    if not isinstance(entries, list) or not entries:
        raise PerformerError(path, "performer", "expected at least one [[performer]] table")
    out = tuple(_parse_performer(e, path, f"performer[{i}]") for i, e in enumerate(entries))
    seen: set[str] = set()
    for i, p in enumerate(out):
        if p.name in seen:
            raise PerformerError(path, f"performer[{i}].name", f"duplicate name {p.name!r}")
        seen.add(p.name)
    return out


def performer_names(path: str | Path | None = None) -> tuple[str, ...]:
    return tuple(p.name for p in load_performers(path))


def load_performer(name: str, path: str | Path | None = None) -> Performer:
    """The performer called `name`; PerformerError naming the known ones when there is none."""
    for p in load_performers(path):
        if p.name == name:
            return p
    file = Path(path) if path else PERFORMERS_FILE
    raise PerformerError(file, "name", f"no performer {name!r} (known: {', '.join(performer_names(path))})")


@lru_cache(maxsize=8)
def shaped_body(shape: MacroShape | None) -> HumanBody:
    """The `HumanBody` of a macro shape (None: `load_human`'s base.obj body). Cached per shape."""
    if shape is None:
        return load_human()
    return build_human(shaped_obj_vertices_m(shape))


def performer_body(performer: Performer | str) -> HumanBody:
    """The performer's `HumanBody`: shaped mesh, rig refitted to it (cached per shape)."""
    p = load_performer(performer) if isinstance(performer, str) else performer
    return shaped_body(p.shape)


def measured_height_m(performer: Performer | str) -> float:
    """Rest T-pose height (m) measured on the performer's shaped mesh."""
    return float(np.ptp(performer_body(performer).rest_vertices_m[:, 1]))
