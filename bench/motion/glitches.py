"""One-frame glitches of a ground truth: a joint jumps away for a single frame and back.

Real optical mocap has them (a marker swapped or lost for a frame, the solver snapping a joint
away and back). A prediction that does not copy such a spike is right, but the error spikes
where the truth does: it would read as a pop, as jitter, as damping. The metrics therefore
leave the frame of a glitch, and one frame either side, out of every temporal metric
(`bench.metrics.base`).

A glitch of joint j at frame t: the four steps around it, Δx[t-3], Δx[t-2] before and Δx[t+1],
Δx[t+2] after (Δx[k] = x[k+1] - x[k], m/frame), lie on a line (a steady acceleration: RMS off it
below ``GLITCH_KEEP`` (0.25) times the spike) that predicts the steps in and out, Δx[t-1] and
Δx[t]; both depart from that prediction by more than ``GLITCH_MIN_M`` (2 cm) and the opposite
way (cosine below -``GLITCH_REVERSAL``, 0.5); the spike is half the difference of the two
departures. The joint left its path for one frame and came back to it. A steady or steadily
accelerating motion departs by nothing, however fast; a sudden change of velocity that stays
changed (a foot striking the floor, the keyframe of an up-sampled clip) leaves the outer steps
off any line. Frames within three of either end are never glitches.

Found (a 4 cm spike on a random joint and frame, 10 per clip, of the embedded DeepMimic clips,
CMU 131_01-03 and a 4 m/s swing): 189 of 190 at 120 fps, 141 of 190 at 30 fps (there a 4 cm spike
is often within a fast joint's own frame-to-frame change); on the clips themselves no glitch
at 120 fps, 2 frames at 30 fps.
"""

from __future__ import annotations

import numpy as np

#: Smallest step in and out of a glitch (beyond the motion around it), m.
GLITCH_MIN_M = 0.02
#: The steps in and out must point the opposite way: cosine below minus this.
GLITCH_REVERSAL = 0.5
#: The four steps around must lie on their line to within this multiple of the spike (RMS): a
#: velocity step (a kink, as at the keyframes of an up-sampled clip) is off it by 0.31 spikes.
GLITCH_KEEP = 0.25


def glitch_mask(positions_m: np.ndarray) -> np.ndarray:
    """bool[F, J]: the frames (per joint) of positions_m[F, J, 3] (m) that are one-frame glitches
    (module notes; frames within three of either end, or near a non-finite frame, never are)."""
    x = np.asarray(positions_m, dtype=np.float64)
    f, j = x.shape[0], x.shape[1]
    out = np.zeros((f, j), dtype=bool)
    if f < 7:
        return out
    v = np.diff(x, axis=0)  # [F - 1, J, 3]: v[k] = x[k+1] - x[k]
    # around frame t (3 … F - 4): v[t-3], v[t-2] before, the steps in and out v[t-1], v[t], then v[t+1], v[t+2]
    b2, b1, into, out_of, a1, a2 = (v[k : f - 6 + k] for k in range(6))
    # the line through the four outer steps (at -2.5, -1.5, 1.5, 2.5 frames from t): a steady
    # acceleration, which predicts the steps in and out (at -0.5, +0.5)
    centre = 0.25 * (b2 + b1 + a1 + a2)
    slope = (-2.5 * b2 - 1.5 * b1 + 1.5 * a1 + 2.5 * a2) / 17.0
    a, b = into - (centre - 0.5 * slope), out_of - (centre + 0.5 * slope)
    off_line = np.sqrt(
        sum(
            np.einsum("tja,tja->tj", r, r)
            for r in (
                b2 - centre + 2.5 * slope,
                b1 - centre + 1.5 * slope,
                a1 - centre - 1.5 * slope,
                a2 - centre - 2.5 * slope,
            )
        )
        / 4.0
    )
    na, nb = np.linalg.norm(a, axis=2), np.linalg.norm(b, axis=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        cos = np.einsum("tja,tja->tj", a, b) / (na * nb)
    spike = 0.5 * np.linalg.norm(a - b, axis=2)
    keep = off_line < GLITCH_KEEP * spike
    hit = (na > GLITCH_MIN_M) & (nb > GLITCH_MIN_M) & (cos < -GLITCH_REVERSAL) & keep
    out[3 : f - 3] = np.where(np.isfinite(cos), hit, False)
    return out


def glitch_frames(positions_m: np.ndarray) -> np.ndarray:
    """int[G]: the frames with a glitch of any joint, sorted."""
    return np.flatnonzero(glitch_mask(positions_m).any(axis=1)).astype(np.int64)


def excluded_frames(positions_m: np.ndarray, margin: int = 1) -> np.ndarray:
    """bool[F]: the frames the temporal metrics leave out: every glitch frame and ``margin`` frames
    either side."""
    f = np.asarray(positions_m).shape[0]
    out = np.zeros(f, dtype=bool)
    frames = glitch_frames(positions_m)
    for k in range(-margin, margin + 1):  # a loop over the margin's offsets
        at = frames + k
        out[at[(at >= 0) & (at < f)]] = True
    return out


def repaired(positions_m: np.ndarray) -> np.ndarray:
    """float[F, J, 3]: positions_m with every glitch (per joint) replaced by the mean of its two
    neighbouring frames (positions_m itself when there is none)."""
    mask = glitch_mask(positions_m)
    if not mask.any():
        return positions_m
    out = np.array(positions_m, dtype=np.float64)
    t, j = np.nonzero(mask)
    out[t, j] = 0.5 * (out[t - 1, j] + out[t + 1, j])
    return out


def glitch_report(positions_m: np.ndarray, fps: float, joint_names: tuple[str, ...]) -> list[dict]:
    """One entry per glitch frame: frame, time (s), the joints and the largest spike (mm; half the
    difference of the steps in and out)."""
    x = np.asarray(positions_m, dtype=np.float64)
    mask = glitch_mask(x)
    out = []
    for t in np.flatnonzero(mask.any(axis=1)).tolist():  # a loop over glitch frames
        joints = np.flatnonzero(mask[t])
        spike = 0.5 * np.linalg.norm(2 * x[t, joints] - x[t - 1, joints] - x[t + 1, joints], axis=1)
        out.append(
            {
                "frame": int(t),
                "time_s": round(t / fps, 4),
                "joints": [joint_names[k] for k in joints.tolist()],
                "size_mm": round(1000.0 * float(spike.max()), 1),
            }
        )
    return out
