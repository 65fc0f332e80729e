"""The capsule body: one capsule per bone, its radii, and the self-occlusion test.

The body is one capsule per bone (radius per segment below, metres, keyed by the bone's
child joint). The renderer draws these capsules (`bench.body.model.BodyModel`) and the
oracle observer (`bench.observe.oracle`) and the ground truth's visibility
(`bench.dataset.write_ground_truth`) test sight lines against them, so what is filmed and
what counts as occluded agree.

Joint j is occluded in a camera when the sight line from the camera centre to j passes
through a capsule of a bone that does not contain j — exactly when the distance between
that segment and the bone's axis segment is below the bone's radius (analytic
segment-segment distance, vectorised over frames x cameras x joints x bones). Bones
ending at j are skipped, and so are capsules that contain j itself: a joint embedded in a
neighbouring body part (the hip inside the pelvis) counts as lying on its surface.
"""

from __future__ import annotations

import numpy as np

from ..motion.core import Skeleton

#: Capsule radius (m) per body segment, keyed by the segment's child joint in the canonical
#: skeleton (with the left_/right_ prefix removed). Rough adult values: the torso is a
#: 26 cm thick cylinder, thighs 14 cm, forearms 7 cm across.
DEFAULT_CAPSULE_RADII_M: dict[str, float] = {
    "spine": 0.13,  # pelvis -> chest: lower torso
    "neck": 0.12,  # chest -> neck: upper torso
    "head": 0.09,  # neck -> head top
    "hip": 0.08,  # pelvis -> hip: the pelvis block
    "knee": 0.07,  # thigh
    "ankle": 0.05,  # shin
    "toe": 0.04,  # foot
    "shoulder": 0.05,  # neck -> shoulder: clavicle / trapezius
    "elbow": 0.045,  # upper arm
    "wrist": 0.035,  # forearm
}


def segment_segment_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Shortest distance between segments [p1, q1] and [p2, q2], broadcast over leading axes (m).

    Closed form (the clamped two-parameter minimisation, Ericson, *Real-Time Collision
    Detection* 5.1.9), branch-free with ``np.where`` so it vectorises; degenerate
    (zero-length) segments are handled.
    """
    eps = 1e-18
    d1 = q1 - p1
    d2 = q2 - p2
    r = p1 - p2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    a_ok, e_ok = a > eps, e > eps
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # general case: s from the unclamped minimum (0 for parallel segments), then t, then re-clamp s
    s = np.where(
        denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1), 0.0
    )
    t = (b * s + f) / e_safe
    s = np.where(t < 0, np.clip(-c / a_safe, 0, 1), np.where(t > 1, np.clip((b - c) / a_safe, 0, 1), s))
    t = np.clip(t, 0, 1)
    # degenerate segments
    s = np.where(a_ok, s, 0.0)
    t = np.where(a_ok, t, np.clip(f / e_safe, 0, 1))
    s = np.where(a_ok & ~e_ok, np.clip(-c / a_safe, 0, 1), s)
    t = np.where(e_ok, t, 0.0)
    diff = (p1 + s[..., None] * d1) - (p2 + t[..., None] * d2)
    return np.linalg.norm(diff, axis=-1)


def bone_radii_m(skeleton: Skeleton, overrides: dict | None = None) -> np.ndarray:
    """float[B] capsule radius per bone of ``skeleton.bones`` (by the child joint's segment name), m."""
    radii = {**DEFAULT_CAPSULE_RADII_M, **(overrides or {})}
    out = []
    for _, child in skeleton.bones:
        name = skeleton.joint_names[child]
        seg = name.split("_", 1)[1] if name.startswith(("left_", "right_")) else name
        if seg not in radii:
            raise KeyError(f"no capsule radius for joint {name!r} (segment {seg!r}); pass capsule_radii_m")
        out.append(radii[seg])
    return np.array(out, dtype=np.float64)


def occluded_by_capsules(
    centres_m: np.ndarray,
    positions_m: np.ndarray,
    skeleton: Skeleton,
    radii_m: np.ndarray,
    max_elements: int = 20_000_000,
) -> np.ndarray:
    """bool[F, C, J]: joint hidden from camera centre c by a capsule of the body.

    centres_m: float[C, 3] camera centres; positions_m: float[F, J, 3] joints (m);
    radii_m: float[B] capsule radius per ``skeleton.bones``. Vectorised over
    frames x cameras x joints x bones, in chunks of frames to bound memory.
    """
    bones = skeleton.bones
    f_n, j_n = positions_m.shape[:2]
    c_n, b_n = centres_m.shape[0], bones.shape[0]
    # bones that end at joint j are part of j's own limb: never its occluders
    own = (bones[None, :, 0] == np.arange(j_n)[:, None]) | (bones[None, :, 1] == np.arange(j_n)[:, None])  # [J, B]
    out = np.zeros((f_n, c_n, j_n), dtype=bool)
    chunk = max(1, int(max_elements // max(1, c_n * j_n * b_n * 3)))
    for start in range(0, f_n, chunk):  # chunks of frames, not one frame at a time
        pos = positions_m[start : start + chunk]  # [f, J, 3]
        a_end = pos[:, bones[:, 0]][:, None, None]  # [f, 1, 1, B, 3]
        b_end = pos[:, bones[:, 1]][:, None, None]
        eye = centres_m[None, :, None, None, :]  # [1, C, 1, 1, 3]
        joint = pos[:, None, :, None, :]  # [f, 1, J, 1, 3]
        sight = segment_segment_distance(eye, joint, a_end, b_end)  # [f, C, J, B]
        # does capsule b contain joint j? (then j lies on that body part's surface)
        inside = segment_segment_distance(joint, joint, a_end, b_end)  # [f, 1, J, B]
        hit = (sight < radii_m) & ~(inside < radii_m) & ~own[None, None]
        out[start : start + chunk] = hit.any(axis=-1)
    return out
