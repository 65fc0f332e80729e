"""Marker layout and colours: one LED marker per joint, each with its own saturated hue.

Marker colours (linear RGB, saturated, HSV with S = V = 1): 18 evenly spaced hues,
20 degrees apart, assigned as ``hue_j = (7 j mod 18) * 20 deg`` so that neighbouring
joints get far-apart hues. For the canonical skeleton (`MARKER_HUES_DEG`)::

     j  joint           hue   rgb
     0  pelvis              0  (1.000, 0.000, 0.000)
     1  spine             140  (0.000, 1.000, 0.333)
     2  neck              280  (0.667, 0.000, 1.000)
     3  head               60  (1.000, 1.000, 0.000)
     4  left_hip          200  (0.000, 0.667, 1.000)
     5  left_knee         340  (1.000, 0.000, 0.333)
     6  left_ankle        120  (0.000, 1.000, 0.000)
     7  left_toe          260  (0.333, 0.000, 1.000)
     8  right_hip          40  (1.000, 0.667, 0.000)
     9  right_knee        180  (0.000, 1.000, 1.000)
    10  right_ankle       320  (1.000, 0.000, 0.667)
    11  right_toe         100  (0.333, 1.000, 0.000)
    12  left_shoulder     240  (0.000, 0.000, 1.000)
    13  left_elbow         20  (1.000, 0.333, 0.000)
    14  left_wrist        160  (0.000, 1.000, 0.667)
    15  right_shoulder    300  (1.000, 0.000, 1.000)
    16  right_elbow        80  (0.667, 1.000, 0.000)
    17  right_wrist       220  (0.000, 0.333, 1.000)

A skeleton with J joints other than 18 gets ``hue_j = (k j mod J) * 360/J`` with k the
smallest integer near 0.39 J coprime with J (a permutation of J evenly spaced hues).
"""

from __future__ import annotations

import colorsys
import math

import numpy as np


def marker_hues_deg(num_joints: int) -> np.ndarray:
    """float[J]: marker hue per joint, degrees (module docstring)."""
    if num_joints == 18:
        k = 7
    else:
        k = max(1, round(0.39 * num_joints))
        while math.gcd(k, num_joints) != 1:
            k += 1
    return (np.arange(num_joints) * k % num_joints) * (360.0 / num_joints)


def marker_colors(num_joints: int) -> np.ndarray:
    """float[J, 3]: saturated linear RGB per joint marker (hue from `marker_hues_deg`)."""
    return np.array([colorsys.hsv_to_rgb(h / 360.0, 1.0, 1.0) for h in marker_hues_deg(num_joints)])


MARKER_HUES_DEG = marker_hues_deg(18)
