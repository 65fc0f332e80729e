"""Shared fixtures: real clips from the embedded DeepMimic set and, when present, CMU BVH files."""

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CMU_DIR = REPO.parent / "shared" / "mocap" / "cmu"


@pytest.fixture
def cmu_dir() -> Path:
    if not CMU_DIR.is_dir():
        pytest.skip(f"CMU clips not present at {CMU_DIR} (../shared/mocap/cmu beside the repository)")
    return CMU_DIR


@pytest.fixture(scope="session")
def walk():
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    return read_deepmimic(clip_paths()["walk"])
