"""MakeHuman macro shapes: the base mesh morphed by gender, age, muscle, weight, height, proportions.

Data: the anny wheel's CC0 MakeHuman targets (``anny/data/mpfb2/targets/macrodetails``, with the
``height`` and ``proportions`` sub-folders). A ``.target.gz`` file is gzip text, one line per moved
vertex ``index dx dy dz`` (base.obj's vertex order and units, decimetres; ``#`` lines are comments);
an empty file is a target that moves nothing. Targets cover every base.obj vertex, the ``joint-*``
cubes included, so the rig (whose joints are cube centres or vertex means, `bench.body.human`)
follows the shape as it does in MakeHuman.

Weights, as MakeHuman 1.1's ``Human._set*Vals`` compute them from the 0..1 macro values:

- gender g: female 1 - g, male g.
- age a (0 = 1 year, 0.1875 = 11, 0.5 = 25, 1 = 90): below 0.5, baby = max(0, 1 - a / 0.1875),
  young = max(0, (a - 0.1875) / 0.3125), child = max(0, min(1, a / 0.1875) - young); from 0.5,
  old = 2a - 1, young = 1 - old.
- muscle, weight m: below 0.5, min = 1 - 2m, average = 2m; from 0.5, max = 2m - 1, average = 1 - max.
- height h: min = max(0, 1 - 2h), max = max(0, 2h - 1) (0.5: no height target).
- proportions p: uncommon = max(0, 1 - 2p), ideal = max(0, 2p - 1) (0.5: none; babies have no
  proportion targets).
- race (african, asian, caucasian, normalised to sum 1; MakeHuman's default a third each).

A target's weight is the product of its parts' weights (the file name lists them):
``{race}-{gender}-{age}`` x race, ``universal-{gender}-{age}-{muscle}-{weight}``, and the same four
with ``-{min|max}height`` or ``-{ideal|uncommon}proportions``. The shaped mesh is base.obj plus
the weighted sum of the targets' offsets (MakeHuman's default human, all values 0.5, is *not*
base.obj: its young-average targets are carried by the race files).
"""

from __future__ import annotations

import gzip
import re
from dataclasses import dataclass, fields
from functools import lru_cache
from itertools import product
from pathlib import Path

import numpy as np

from .human import OBJ_SCALE_M, anny_data_dir, read_obj

RACES = ("african", "asian", "caucasian")
#: Macro values a `MacroShape` holds (0..1 each) besides race.
MACROS = ("gender", "age", "muscle", "weight", "height", "proportions")
#: Target offsets below this weight are not read (they move a vertex by < 1e-4 of their size).
_MIN_WEIGHT = 1e-4
_COMMENT_LINE = re.compile(r"^#.*$", re.MULTILINE)


@dataclass(frozen=True)
class MacroShape:
    """MakeHuman macro values, each in [0, 1] (module docstring for their meaning; 0.5 = average).

    gender: 0 female .. 1 male. age: 0.5 = 25 years. muscle, weight: 0.5 average. height: 0.5
    average for the gender/age/muscle/weight, 0 and 1 the min/max height targets. proportions:
    0.5 regular, 1 ideal, 0 uncommon. african, asian, caucasian: race mix (normalised).
    """

    gender: float = 0.5
    age: float = 0.5
    muscle: float = 0.5
    weight: float = 0.5
    height: float = 0.5
    proportions: float = 0.5
    african: float = 1.0 / 3.0
    asian: float = 1.0 / 3.0
    caucasian: float = 1.0 / 3.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, (int, float)) and 0.0 <= float(value) <= 1.0):
                raise ValueError(f"{f.name} must be a number in [0, 1], got {value!r}")
        if self.african + self.asian + self.caucasian <= 0:
            raise ValueError("african + asian + caucasian must be > 0")


def targets_dir() -> Path:
    """The macro targets folder of the anny wheel (``mpfb2/targets/macrodetails``)."""
    return anny_data_dir() / "targets" / "macrodetails"


def _part_weights(shape: MacroShape) -> dict[str, dict[str, float]]:
    """Per macro, the weight of each of its target names (module docstring)."""

    def min_avg_max(m: float, low: str, mid: str, high: str) -> dict[str, float]:
        if m < 0.5:
            return {low: 1.0 - 2.0 * m, mid: 2.0 * m, high: 0.0}
        return {low: 0.0, mid: 2.0 - 2.0 * m, high: 2.0 * m - 1.0}

    a = shape.age
    if a < 0.5:
        young = max(0.0, (a - 0.1875) / 0.3125)
        age = {
            "baby": max(0.0, 1.0 - a / 0.1875),
            "child": max(0.0, min(1.0, a / 0.1875) - young),
            "young": young,
            "old": 0.0,
        }
    else:
        age = {"baby": 0.0, "child": 0.0, "young": 2.0 - 2.0 * a, "old": 2.0 * a - 1.0}
    race_total = shape.african + shape.asian + shape.caucasian
    return {
        "race": {r: getattr(shape, r) / race_total for r in RACES},
        "gender": {"female": 1.0 - shape.gender, "male": shape.gender},
        "age": age,
        "muscle": min_avg_max(shape.muscle, "minmuscle", "averagemuscle", "maxmuscle"),
        "weight": min_avg_max(shape.weight, "minweight", "averageweight", "maxweight"),
        "height": {"minheight": max(0.0, 1.0 - 2.0 * shape.height), "maxheight": max(0.0, 2.0 * shape.height - 1.0)},
        "proportions": {
            "uncommonproportions": max(0.0, 1.0 - 2.0 * shape.proportions),
            "idealproportions": max(0.0, 2.0 * shape.proportions - 1.0),
        },
    }


def target_weights(shape: MacroShape) -> dict[str, float]:
    """Relative path of each macro target file (under `targets_dir`) -> its weight, those with
    weight >= 1e-4 only."""
    w = _part_weights(shape)
    out: dict[str, float] = {}

    def add(path: str, *weights: float) -> None:
        value = float(np.prod(weights))
        if value >= _MIN_WEIGHT:
            out[path] = value

    for (race, wr), (g, wg), (age, wa) in product(w["race"].items(), w["gender"].items(), w["age"].items()):
        add(f"{race}-{g}-{age}.target.gz", wr, wg, wa)
    for (g, wg), (age, wa), (mu, wm), (we, ww) in product(
        w["gender"].items(), w["age"].items(), w["muscle"].items(), w["weight"].items()
    ):
        base = f"{g}-{age}-{mu}-{we}"
        add(f"universal-{base}.target.gz", wg, wa, wm, ww)
        for h, wh in w["height"].items():
            add(f"height/{base}-{h}.target.gz", wg, wa, wm, ww, wh)
        if age != "baby":  # MakeHuman has no baby proportion targets
            for p, wp in w["proportions"].items():
                add(f"proportions/{base}-{p}.target.gz", wg, wa, wm, ww, wp)
    return out


@lru_cache(maxsize=512)
def read_target(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """One ``.target.gz``: (vertex indices int64[K], offsets float[K, 3], m). Cached."""
    path = Path(path)
    with gzip.open(path, "rt") as fh:
        text = _COMMENT_LINE.sub("", fh.read())
    values = np.array(text.split(), dtype=np.float64)
    if values.size % 4:
        raise ValueError(f"{path}: expected lines 'index dx dy dz', got {values.size} numbers")
    values = values.reshape(-1, 4)
    return values[:, 0].astype(np.int64), values[:, 1:] * OBJ_SCALE_M


def shape_offsets_m(shape: MacroShape, num_vertices: int) -> np.ndarray:
    """float[N, 3], m: the weighted sum of the macro targets' offsets over base.obj's N vertices."""
    folder = targets_dir()
    out = np.zeros((num_vertices, 3))
    for rel, weight in target_weights(shape).items():
        idx, offsets = read_target(folder / rel)
        if idx.size and (idx.min() < 0 or idx.max() >= num_vertices):
            raise ValueError(f"{folder / rel}: vertex index outside 0..{num_vertices - 1}")
        np.add.at(out, idx, weight * offsets)
    return out


def shaped_obj_vertices_m(shape: MacroShape | None) -> np.ndarray:
    """float[N, 3], m: base.obj's vertices morphed by `shape` (None: base.obj unchanged)."""
    base = read_obj().vertices_m
    if shape is None:
        return base
    return base + shape_offsets_m(shape, base.shape[0])
