"""Floor height and foot contacts, the ground truth for foot-slide.

Thresholds are physical (m, m/s), not per frame, so labels do not change with
the frame rate. A foot joint (ankle or toe) is in contact while it is close to
its planted height and nearly still; a foot is in contact while either joint is.
Hysteresis: contact starts below the thresholds and ends only above
``hysteresis`` times them, so noise at the boundary does not flicker.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .canonical import FOOT_JOINTS, to_canonical
from .core import Motion


@dataclass(frozen=True)
class ContactSettings:
    """height_m: max height above the joint's planted height; speed_m_s: max speed;
    hysteresis: factor (> 1) on both for leaving contact; percentile: low percentile
    of heights taken as the floor / planted height."""

    height_m: float = 0.05
    speed_m_s: float = 0.35
    hysteresis: float = 1.5
    percentile: float = 2.0


@dataclass(frozen=True)
class FootContacts:
    """floor_y_m: estimated floor height (m); joints: FOOT_JOINTS;
    contact: bool[N, 4] per foot joint and frame; planted_height_m: float[4], each
    joint's height above the floor when planted (m)."""

    floor_y_m: float
    joints: tuple[str, ...]
    contact: np.ndarray
    planted_height_m: np.ndarray

    @property
    def feet(self) -> np.ndarray:
        """bool[N, 2]: (left, right) foot in contact (ankle or toe)."""
        return self.contact[:, 0::2] | self.contact[:, 1::2]

    def fraction(self) -> np.ndarray:
        """float[2]: share of frames each foot (left, right) is in contact."""
        return self.feet.mean(axis=0)


def estimate_floor_y(foot_positions_m: np.ndarray, percentile: float = 2.0) -> float:
    """Floor height (m): a low percentile of the lowest foot joint per frame.

    foot_positions_m: float[N, K, 3]. Not assumed 0: BVH clips put the floor anywhere.
    """
    return float(np.percentile(foot_positions_m[..., 1].min(axis=1), percentile))


def hysteresis_labels(on: np.ndarray, off: np.ndarray) -> np.ndarray:
    """bool[N, K]: True from a frame where `on` holds until one where `off` holds.

    on, off: bool[N, K] (on and off never both true). Vectorised: each frame
    takes the state of the latest decisive frame (forward fill).
    """
    n = on.shape[0]
    decisive = on | off
    idx = np.where(decisive, np.arange(n)[:, None], -1)
    last = np.maximum.accumulate(idx, axis=0)
    taken = np.take_along_axis(on, np.maximum(last, 0), axis=0)
    return np.where(last >= 0, taken, False)


def foot_contacts(motion: Motion, settings: ContactSettings = ContactSettings()) -> FootContacts:
    """Per-foot-joint contact labels for a motion (any skeleton the canonical map covers)."""
    canon = to_canonical(motion)
    idx = [canon.skeleton.index(j) for j in FOOT_JOINTS]
    feet = canon.positions_m[:, idx]  # [N, 4, 3]
    floor = estimate_floor_y(feet, settings.percentile)
    height = feet[..., 1] - floor
    planted = np.percentile(height, settings.percentile, axis=0)
    above = height - planted
    if canon.num_frames > 1:
        speed = np.linalg.norm(np.gradient(feet, axis=0), axis=-1) * canon.fps
    else:
        speed = np.zeros(height.shape)
    on = (above < settings.height_m) & (speed < settings.speed_m_s)
    off = (above > settings.height_m * settings.hysteresis) | (speed > settings.speed_m_s * settings.hysteresis)
    contact = hysteresis_labels(on, off & ~on)
    return FootContacts(floor, FOOT_JOINTS, contact, planted)
