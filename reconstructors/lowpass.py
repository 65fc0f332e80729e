"""`lowpass(METHOD, hz)`: run METHOD, then a 4th-order zero-phase Butterworth low-pass.

The filter (``scipy.signal.butter(4, hz, fs=task.fps, output="sos")`` applied
forwards and backwards by ``sosfiltfilt``, so the effective order is 8 and there
is no lag) runs along time over each run of consecutive valid (non-NaN) frames
separately — never across a frame the inner method gave up on. filtfilt pads
each run by reflection with ``padlen`` samples (scipy's default, 12 for this
filter); a run of n <= padlen frames is filtered with ``padlen = n - 1``, and a
run of a single frame is left as it is. ``hz`` must be below Nyquist (fps / 2).
"""

from __future__ import annotations

import math

import numpy as np

from bench.errors import InputError
from bench.motion.series import filtfilt_padlen, true_runs
from bench.plugins import Prediction, Reconstructor, Task, get_method

ORDER = 4


def lowpass_positions(positions_m: np.ndarray, fps: float, hz: float) -> np.ndarray:
    """float[F, J, 3] -> the same filtered along F per valid run (module docstring)."""
    # imported here: scipy.signal takes 0.8 s, paid by every command that lists the methods
    from scipy.signal import butter, sosfiltfilt

    if not 0 < hz < fps / 2:
        raise ValueError(f"lowpass cut-off must be in (0, {fps / 2}) Hz (Nyquist at {fps} fps), got {hz}")
    sos = butter(ORDER, hz, btype="low", fs=fps, output="sos")
    default_padlen = filtfilt_padlen(sos)
    out = positions_m.copy()
    valid = np.all(np.isfinite(positions_m), axis=tuple(range(1, positions_m.ndim)))
    for start, stop in zip(*true_runs(valid)):
        n = stop - start
        if n < 2:
            continue
        out[start:stop] = sosfiltfilt(sos, positions_m[start:stop], axis=0, padlen=min(default_padlen, n - 1))
    return out


class Lowpass(Reconstructor):
    """Wrapper: the inner method's prediction, low-passed (module docstring)."""

    name = "lowpass"
    version = "1"

    def __init__(self, method: str | Reconstructor, hz: float):
        try:
            self.hz = math.nan if isinstance(hz, bool) else float(hz)
        except (TypeError, ValueError):
            self.hz = math.nan
        if not (math.isfinite(self.hz) and self.hz > 0):
            raise InputError(None, "lowpass", f"the cut-off must be a number of Hz > 0, got {hz!r}")
        self.inner = get_method(method) if isinstance(method, str) else method
        self.requirements = self.inner.requirements  # instance attribute: the inner method's needs
        self.version = f"1+{self.inner.version}"

    @property
    def label(self) -> str:
        return f"lowpass({self.inner.label},{self.hz:g}Hz)"

    def reconstruct(self, task: Task) -> Prediction:
        inner = self.inner.reconstruct(task)
        positions = lowpass_positions(np.asarray(inner.positions_m, dtype=np.float64), task.fps, self.hz)
        return Prediction(positions, {**inner.info, "lowpass_hz": self.hz, "inner": self.inner.label})


def lowpass(method: str | Reconstructor, hz: float) -> Lowpass:
    """The registry factory: ``lowpass(dlt, 6)`` -> Lowpass(get_method("dlt"), 6)."""
    return Lowpass(method, hz)
