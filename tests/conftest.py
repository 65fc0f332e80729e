"""Shared fixtures: real clips from the embedded DeepMimic set and, when present, CMU BVH files; a builder
of small valid presets (`make_preset`)."""

import sys
from pathlib import Path

import pytest
import tomli_w

REPO = Path(__file__).resolve().parents[1]
CMU_DIR = REPO.parent / "shared" / "mocap" / "cmu"

# The smallest preset the suite runs: one clip, 0.4 s of it, one camera, 64x48 px, one method, one replicate.
# A `render` table, when a test adds one, takes scenes/studio.toml's quick settings (4 spp) by default.
TINY_PRESET = {
    "description": "test: one short clip, one camera, tiny images",
    "clips": ["walk"],
    "rigs": ["mono-front"],
    "clip_windows": {"walk": [0.0, 0.4]},
    "camera": {"width_px": 64, "height_px": 48},
    "observer": {"box_px": 1.0},
    "methods": {"monocular": ["taylor"], "multiview": []},
    "run": {"replicates": 1},
}


def preset_toml(**overrides) -> str:
    """TINY_PRESET with `overrides` as TOML text. A dict merges into the table of its name (a key set to
    None is removed); None removes a top-level key; a list of dicts is an array of tables (`render=[...]`
    writes `[[render]]` tables); any other value replaces the key."""
    doc = {k: dict(v) if isinstance(v, dict) else v for k, v in TINY_PRESET.items()}
    for key, value in overrides.items():
        if value is None:
            doc.pop(key, None)
        elif isinstance(value, dict) and isinstance(doc.get(key), dict):
            doc[key].update(value)
            doc[key] = {k: v for k, v in doc[key].items() if v is not None}
        else:
            doc[key] = value
    return tomli_w.dumps(doc)


def write_preset(tmp_path: Path, name: str = "p.toml", **overrides) -> Path:
    """Write `preset_toml(**overrides)` to tmp_path / name and return its path."""
    path = Path(tmp_path) / name
    path.write_text(preset_toml(**overrides))
    return path


@pytest.fixture(scope="session")
def make_preset():
    """`make_preset(tmp_path, name="p.toml", **overrides)`: a small valid preset file (see `preset_toml`).
    Session-scoped, so module-scoped fixtures can use it too."""
    return write_preset


@pytest.fixture
def cmu_dir() -> Path:
    if not CMU_DIR.is_dir():
        pytest.skip(f"CMU clips not present at {CMU_DIR} (../shared/mocap/cmu beside the repository)")
    return CMU_DIR


@pytest.fixture(scope="session")
def walk():
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    return read_deepmimic(clip_paths()["walk"])


def cli_argv(*args) -> list[str]:
    """``python -m bench.cli ARGS...`` (each arg as text) for a test that runs the command line in its own
    process, as a user's shell would."""
    return [sys.executable, "-m", "bench.cli", *map(str, args)]
