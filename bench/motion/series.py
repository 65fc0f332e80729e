"""Helpers on a series of frames, shared by the metrics and the methods that filter along time:
the runs of a frame mask, and the edge padding of a zero-phase filter."""

from __future__ import annotations

import numpy as np


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, stops) int[R]: the maximal runs of True in bool[N], as half-open ranges."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask).astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def filtfilt_padlen(sos: np.ndarray) -> int:
    """``scipy.signal.sosfiltfilt``'s default edge padding of a filter in second-order sections."""
    # scipy.signal._signaltools.sosfiltfilt: 3 x (2 x sections + 1 - trailing zero coefficients)
    return 3 * (2 * len(sos) + 1 - min((sos[:, 2] == 0).sum(), (sos[:, 5] == 0).sum()))
