"""Deterministic seed splitting: one integer run seed, one stream per (clip, camera, stage).

``derive_seed(7, "walk", "cam_0", "noise")`` is the same integer in every process
and on every machine (SHA-256, not Python's salted ``hash``), so the same run seed
gives the same bytes however the work is split across processes.
"""

from __future__ import annotations

import hashlib

import numpy as np


def derive_seed(seed: int, *keys: str) -> int:
    """A 64-bit integer seed from a run seed and a path of string keys.

    Each key is length-prefixed, so ("ab", "c") and ("a", "bc") differ.
    """
    h = hashlib.sha256()
    h.update(b"mocapbench-seed\x00")
    h.update(str(int(seed)).encode("ascii"))
    for key in keys:
        raw = str(key).encode("utf-8")
        h.update(len(raw).to_bytes(8, "little"))
        h.update(raw)
    return int.from_bytes(h.digest()[:8], "little")


def rng_for(seed: int, *keys: str) -> np.random.Generator:
    """``numpy.random.default_rng`` seeded by ``derive_seed(seed, *keys)``."""
    return np.random.default_rng(derive_seed(seed, *keys))
