"""Zero-phase band decomposition of a signal (an error, a truth, a prediction) into drift, wobble
and jitter bands, with band powers that add up to the signal's power.

Definitions, the power identity and the short-run rule: docs/metrics.md#frequency-bands.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.signal import butter, sosfilt, sosfilt_zi

from bench.motion.series import filtfilt_padlen

try:  # sosfilt's own compiled kernel (in place on C-contiguous float64 [M, L], zi [M, S, 2]): no copies
    from scipy.signal._sosfilt import _sosfilt as _sosfilt_kernel
except ImportError:  # pragma: no cover - other scipy layouts: the public function
    _sosfilt_kernel = None


#: A run is filtered at a cut-off only when it spans at least this many of its periods (and more
#: samples than the filter's edge padding): `frames_needed`. Band metrics need as much (NaN otherwise).
MIN_PERIODS = 2.0


@lru_cache(maxsize=64)
def lowpass_sos(cutoff_hz: float, fps: float, order: int) -> np.ndarray | None:
    """Second-order sections of a Butterworth low-pass; None when the cut-off is at or above Nyquist
    (the filter would pass everything)."""
    if cutoff_hz >= 0.5 * fps:
        return None
    return butter(order, cutoff_hz, btype="low", fs=fps, output="sos")


@lru_cache(maxsize=64)
def frames_needed(cutoff_hz: float, fps: float, order: int) -> int:
    """Frames a run needs to be filtered at ``cutoff_hz`` (`zero_phase_lowpass` filters it rather than
    taking its mean): ``MIN_PERIODS`` periods of the cut-off and more than the edge padding."""
    sos = lowpass_sos(float(cutoff_hz), float(fps), int(order))
    pad = filtfilt_padlen(sos) if sos is not None else 0
    return max(int(np.ceil(MIN_PERIODS * fps / cutoff_hz - 1e-9)), pad + 1)


@lru_cache(maxsize=64)
def band_power_share(band: str, fps: float, drift_cutoff_hz: float, jitter_cutoff_hz: float, order: int) -> float:
    """The mean power response of a band's zero-phase filter over 0 … Nyquist, mean |H(f)|² (the
    share of a white noise's power and of its degrees of freedom the band holds): H = 1 - |B_j|²
    ("high") or |B_j|² - |B_d|² ("mid"), B the Butterworth low-passes at the jitter and drift cut-offs
    (filtfilt: forward and backward, so the squared magnitude)."""
    from scipy.signal import sosfreqz

    f = np.linspace(0.0, 0.5 * fps, 4097)

    def passes(cutoff):
        sos = lowpass_sos(float(cutoff), float(fps), int(order))
        return np.ones_like(f) if sos is None else np.abs(sosfreqz(sos, worN=f, fs=fps)[1]) ** 2

    h = 1.0 - passes(jitter_cutoff_hz) if band == "high" else passes(jitter_cutoff_hz) - passes(drift_cutoff_hz)
    return float(np.mean(h**2))


@lru_cache(maxsize=64)
def _steady_state(cutoff_hz: float, fps: float, order: int) -> np.ndarray:
    """float[S, 2]: sosfilt_zi of the low-pass (the state of a filter at rest on a unit step)."""
    return sosfilt_zi(lowpass_sos(cutoff_hz, fps, order))


def _filtfilt(sos: np.ndarray, zi: np.ndarray, x: np.ndarray, padlen: int) -> np.ndarray:
    """``scipy.signal.sosfiltfilt(sos, x, axis=0, padtype="odd", padlen=padlen)``, with the
    steady-state ``zi`` precomputed: sosfiltfilt recomputes it on every call, which dominated
    the cost for clips split into many valid runs. Same algorithm, same result (tested)."""
    if padlen > 0:  # odd extension about both end points
        head = 2 * x[:1] - x[padlen:0:-1]
        tail = 2 * x[-1:] - x[-2 : -padlen - 2 : -1]
        ext = np.concatenate([head, x, tail], axis=0)
    else:
        ext = x
    shape = (zi.shape[0], 2) + (1,) * (x.ndim - 1)
    zi = zi.reshape(shape)
    y, _ = sosfilt(sos, ext, axis=0, zi=zi * ext[:1])
    y, _ = sosfilt(sos, y[::-1], axis=0, zi=zi * y[-1:])
    y = y[::-1]
    return y[padlen : y.shape[0] - padlen] if padlen > 0 else y


def zero_phase_lowpass(
    signal: np.ndarray, cutoff_hz: float, fps: float, order: int, short_runs: str = "mean"
) -> np.ndarray:
    """Zero-phase Butterworth low-pass along axis 0 (``sosfiltfilt``'s algorithm: odd edge padding,
    steady-state initial conditions, forward then backward).

    Runs too short for the cut-off (see the module notes) return their mean with
    ``short_runs="mean"`` (band powers need it); ``"filter"`` filters them anyway with the
    padding shrunk to ``n - 1`` (and returns runs under 3 samples unchanged), for smoothing.
    signal: float[n, ...] sampled at ``fps``. Returns float[n, ...]. Cut-offs at or above
    Nyquist come back unchanged (nothing to remove).
    """
    key = (float(cutoff_hz), float(fps), int(order))
    sos = lowpass_sos(*key)
    n = signal.shape[0]
    if sos is None:
        return signal.copy()
    if short_runs == "filter":  # smoothing only (foot-slide): shrink the padding, keep filtering
        if n < 3:
            return signal.copy()
        return _filtfilt(sos, _steady_state(*key), signal, min(filtfilt_padlen(sos), n - 1))
    if n <= filtfilt_padlen(sos) or n < MIN_PERIODS * fps / cutoff_hz:
        # Too short to resolve the cut-off: filtfilt's edge transients would dominate (and make
        # band powers negative). The only part of the signal surely below the cut-off is its mean.
        return np.broadcast_to(signal.mean(axis=0, keepdims=True), signal.shape).copy()
    return _filtfilt(sos, _steady_state(*key), signal, filtfilt_padlen(sos))


def band_signals(
    error: np.ndarray, fps: float, drift_cutoff_hz: float = 1.0, jitter_cutoff_hz: float = 6.0, order: int = 6
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(low, mid, high) float[n, ...] band signals of error[n, ...] (one run of consecutive
    frames at ``fps``); ``low + mid + high == error``."""
    low = zero_phase_lowpass(error, drift_cutoff_hz, fps, order)
    below_jitter = zero_phase_lowpass(error, jitter_cutoff_hz, fps, order)
    return low, below_jitter - low, error - below_jitter


def band_powers(
    error: np.ndarray, fps: float, drift_cutoff_hz: float = 1.0, jitter_cutoff_hz: float = 6.0, order: int = 6
) -> np.ndarray:
    """float[4, ...]: (drift, wobble, jitter, total) power of error[n, ..., 3], summed over
    frames and the last (xyz) axis, m² for an error in m; rows 0-2 add up to row 3 exactly."""
    low, mid, high = band_signals(error, fps, drift_cutoff_hz, jitter_cutoff_hz, order)
    return np.stack([np.einsum("n...i,n...i->...", error, band) for band in (low, mid, high, error)])


def _filtfilt_batched(sos: np.ndarray, zi: np.ndarray, segments: list[np.ndarray], padlen: int) -> list[np.ndarray]:
    """`_filtfilt` of many segments (each float[n_i, ...], equal trailing shape) in few ``sosfilt`` calls.

    Segments of similar length share one call: each becomes a column of a zero-padded
    [max length, G, ...] array, left-aligned for the forward pass and re-reversed per column for
    the backward pass. ``sosfilt`` is causal along axis 0 and independent per column, so the
    padding never reaches a segment's samples: the result equals `_filtfilt` segment by segment.
    """
    out: list[np.ndarray | None] = [None] * len(segments)
    order = sorted(range(len(segments)), key=lambda i: segments[i].shape[0])
    groups, current = [], []
    for i in order:  # greedy buckets: padded length at most 1.5x the shortest member's
        if current and segments[i].shape[0] + 2 * padlen > 1.5 * (segments[current[0]].shape[0] + 2 * padlen):
            groups.append(current)
            current = []
        current.append(i)
    if current:
        groups.append(current)
    shape = (zi.shape[0], 2, 1) + (1,) * (segments[0].ndim - 1)
    zi = zi.reshape(shape)
    for group in groups:
        exts = []
        for i in group:
            x = segments[i]
            if padlen > 0:
                exts.append(np.concatenate([2 * x[:1] - x[padlen:0:-1], x, 2 * x[-1:] - x[-2 : -padlen - 2 : -1]]))
            else:
                exts.append(x)
        length = max(e.shape[0] for e in exts)
        buf = np.zeros((length, len(group)) + exts[0].shape[1:])
        for g, e in enumerate(exts):
            buf[: e.shape[0], g] = e
        y, _ = sosfilt(sos, buf, axis=0, zi=zi * buf[:1])
        for g, e in enumerate(exts):  # reverse each column within its own length
            buf[: e.shape[0], g] = y[e.shape[0] - 1 :: -1, g]
        y, _ = sosfilt(sos, buf, axis=0, zi=zi * buf[:1])
        for g, (i, e) in enumerate(zip(group, exts)):
            n = e.shape[0]
            out[i] = y[n - 1 - padlen : padlen - 1 if padlen > 0 else None : -1, g] if padlen > 0 else y[n - 1 :: -1, g]
    return out


def lowpass_runs(
    signal: np.ndarray, runs: list[tuple[int, int]], cutoff_hz: float, fps: float, order: int, short_runs: str = "mean"
) -> list[np.ndarray]:
    """`zero_phase_lowpass` of ``signal[start:stop]`` for every (start, stop) in ``runs``, the runs
    that need filtering batched (`_filtfilt_batched`). signal: float[F, ...]. Returns one
    float[stop - start, ...] per run (same values as calling `zero_phase_lowpass` on each)."""
    key = (float(cutoff_hz), float(fps), int(order))
    sos = lowpass_sos(*key)
    out: list[np.ndarray | None] = [None] * len(runs)
    todo, segs = [], []
    for r, (start, stop) in enumerate(runs):
        x = signal[start:stop]
        n = stop - start
        if sos is None:
            out[r] = x.copy()
        elif short_runs == "filter":
            if n < 3:
                out[r] = x.copy()
            elif min(filtfilt_padlen(sos), n - 1) < filtfilt_padlen(sos):
                out[r] = _filtfilt(sos, _steady_state(*key), x, n - 1)  # rare: shrunk padding
            else:
                todo.append(r)
                segs.append(x)
        elif n <= filtfilt_padlen(sos) or n < MIN_PERIODS * fps / cutoff_hz:
            out[r] = np.broadcast_to(x.mean(axis=0, keepdims=True), x.shape)
        else:
            todo.append(r)
            segs.append(x)
    if todo:
        for r, y in zip(todo, _filtfilt_batched(sos, _steady_state(*key), segs, filtfilt_padlen(sos))):
            out[r] = y
    return out


# --- many runs at once, time last (the metric suite's paths) ----------------------------------


def _buckets(lengths: np.ndarray, order: np.ndarray, ratio: float, pad: int | np.ndarray) -> list[np.ndarray]:
    """Split ``order`` (run indices sorted by padded length ``lengths + 2 pad``, pad a scalar or
    per run) into consecutive groups whose longest padded length is at most ``ratio`` x the
    shortest's (bounds the zero padding ``sosfilt`` filters)."""
    size = (lengths + 2 * np.asarray(pad)).tolist()
    groups, first = [], 0
    for k in range(1, len(order) + 1):
        if k == len(order) or size[order[k]] > ratio * size[order[first]]:
            groups.append(order[first:k])
            first = k
    return groups


def _filtfilt_reversed(sos: np.ndarray, zi: np.ndarray, ext: np.ndarray, n_ext: np.ndarray) -> np.ndarray:
    """The backward pass of `_filtfilt` for a bucket of odd-extended runs, left in reversed time.

    ext: float[C, G, L] (channels, runs, extended samples; run g occupies ext[:, g, :n_ext[g]],
    the rest is finite filler that a causal filter carries only to later samples). Returns
    float[C, G, L]: out[:, g, t] is the zero-phase output at extended sample ``n_ext[g] - 1 - t``
    (t < n_ext[g]), bitwise what `_filtfilt` computes (``sosfilt`` runs every channel
    independently along the last axis, the time-last layout needs no transposition)."""
    if _sosfilt_kernel is None or ext.dtype != np.float64 or sos.dtype != np.float64:
        zi = zi[:, None, None, :]  # [S, 1, 1, 2]
        y, _ = sosfilt(sos, ext, axis=-1, zi=zi * ext[None, :, :, :1])
        for g, n in enumerate(n_ext.tolist()):  # a loop over runs: reverse each within its own length
            y[:, g, :n] = y[:, g, n - 1 :: -1].copy()
        y, _ = sosfilt(sos, y, axis=-1, zi=zi * y[None, :, :, :1])
        return y
    # the same kernel sosfilt calls, on the same values (zi products identical), without its copies
    y = np.array(ext, dtype=np.float64, order="C")  # [C, G, L] (ext is kept: the other cut-off needs it)
    _filter_inplace(sos, zi, y)
    out = np.empty_like(y)
    for g, n in enumerate(n_ext.tolist()):  # a loop over runs: reverse each within its own length
        out[:, g, :n] = y[:, g, n - 1 :: -1]
        out[:, g, n:] = y[:, g, n:]  # finite filler, carried only to later samples
    _filter_inplace(sos, zi, out)
    return out


def _filter_inplace(sos: np.ndarray, zi: np.ndarray, y: np.ndarray) -> None:
    """``y[:] = sosfilt(sos, y, axis=-1, zi=zi * y[..., :1])[0]`` for C-contiguous float64 y[C, G, L]
    via sosfilt's compiled kernel (bitwise the same values)."""
    c, g, width = y.shape
    state = np.ascontiguousarray((zi[None, None, :, :] * y[:, :, None, :1]).reshape(c * g, zi.shape[0], 2))
    _sosfilt_kernel(np.ascontiguousarray(sos, dtype=np.float64), y.reshape(c * g, width), state)


def smooth_runs(x: np.ndarray, lengths: np.ndarray, cutoff_hz: float, fps: float, order: int) -> np.ndarray:
    """`zero_phase_lowpass` with ``short_runs="filter"`` of every run of x, time last.

    x: float[C, n], the runs' samples concatenated in order; lengths: int[R] run lengths
    (summing to n). Returns float[C, n], each run smoothed on its own (bitwise the values of
    `lowpass_runs`): runs batched by padded length (`_filtfilt_reversed`), each with its own edge
    padding (shrunk to ``n - 1`` for short runs), runs under 3 samples copied."""
    key = (float(cutoff_hz), float(fps), int(order))
    sos = lowpass_sos(*key)
    if sos is None:
        return x.copy()
    zi, pad = _steady_state(*key), filtfilt_padlen(sos)
    lengths = np.asarray(lengths, dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    out = x.copy()  # runs under 3 samples stay as they are
    todo = np.flatnonzero(lengths >= 3)
    pads = np.minimum(pad, lengths - 1)  # the padding shrunk to n - 1 for short runs, per run
    todo = todo[np.argsort((lengths + 2 * pads)[todo], kind="stable")]
    c = x.shape[0]
    for group in _buckets(lengths, todo, 1.15, pads):
        m, p = lengths[group], pads[group]
        n_ext = m + 2 * p
        ext = np.zeros((c, len(group), int(n_ext.max())))
        runs = list(zip(offsets[group].tolist(), m.tolist(), p.tolist()))
        for g, (off, mg, pg) in enumerate(runs):  # a loop over runs
            _odd_extend(x[:, off : off + mg], pg, ext[:, g])
        y = _filtfilt_reversed(sos, zi, ext, n_ext)
        for g, (off, mg, pg) in enumerate(runs):  # back to forward time, without the padding
            out[:, off : off + mg] = y[:, g, pg : pg + mg][:, ::-1]
    return out


def _odd_extend(x: np.ndarray, pad: int, out: np.ndarray) -> None:
    """Write the odd extension of x[C, m] about both end points (``pad`` samples each side, as
    `_filtfilt`) into out[C, >= m + 2 pad]."""
    m = x.shape[1]
    out[:, pad : pad + m] = x
    if pad > 0:
        out[:, :pad] = 2 * x[:, :1] - x[:, pad:0:-1]
        out[:, pad + m : pad + m + pad] = 2 * x[:, -1:] - x[:, -2 : -pad - 2 : -1]


# --- band signals of many runs at once, forward time (the artefact decomposition's path) ---------


def run_lowpasses(
    x: np.ndarray,
    runs: list[tuple[int, int]],
    fps: float,
    drift_cutoff_hz: float,
    jitter_cutoff_hz: float,
    order: int,
    ratio: float = 1.15,
) -> tuple[np.ndarray, np.ndarray]:
    """(low, below) float[C, n]: `zero_phase_lowpass` (``short_runs="mean"``) of every run of x at the
    drift and at the jitter cut-off, in forward time.

    x: float[C, n] channels, time last: the frames of the ``runs`` (start, stop), concatenated in
    order (only the run lengths are used). The band signals of `band_signals` follow as
    ``low``, ``below - low``, ``x - below``, run by run the same values (tested). Runs long
    enough to filter are batched by padded length (`_buckets`), both cut-offs sharing each
    bucket's odd extension, and filtered along the contiguous time axis (`_filtfilt_reversed`);
    runs too short for a cut-off take their mean there; a cut-off at or above Nyquist passes
    everything (the band above it is empty)."""
    c, n = x.shape
    low = np.empty((c, n))
    below = np.empty((c, n))
    sos_lo = lowpass_sos(float(drift_cutoff_hz), float(fps), int(order))
    sos_hi = lowpass_sos(float(jitter_cutoff_hz), float(fps), int(order))
    lengths = np.array([b - a for a, b in runs], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64) if len(runs) else np.zeros(0, np.int64)
    if sos_lo is None or sos_hi is None:  # a cut-off at or above Nyquist (very low fps): per run
        for off, m in zip(offsets.tolist(), lengths.tolist()):
            seg = np.ascontiguousarray(x[:, off : off + m].T)
            low[:, off : off + m] = zero_phase_lowpass(seg, drift_cutoff_hz, fps, order).T
            below[:, off : off + m] = zero_phase_lowpass(seg, jitter_cutoff_hz, fps, order).T
        return low, below
    pad = filtfilt_padlen(sos_lo)
    assert pad == filtfilt_padlen(sos_hi)  # same order: same padding for both cut-offs
    filt_lo = (lengths > pad) & (lengths >= MIN_PERIODS * fps / drift_cutoff_hz)
    filt_hi = (lengths > pad) & (lengths >= MIN_PERIODS * fps / jitter_cutoff_hz)
    for r in np.flatnonzero(~filt_lo).tolist():  # the mean where a run is too short for a cut-off
        off, m = int(offsets[r]), int(lengths[r])
        mean = np.ascontiguousarray(x[:, off : off + m].T).mean(axis=0)  # as zero_phase_lowpass computes it
        low[:, off : off + m] = mean[:, None]
        if not filt_hi[r]:
            below[:, off : off + m] = mean[:, None]
    zi_lo = _steady_state(float(drift_cutoff_hz), float(fps), int(order))
    zi_hi = _steady_state(float(jitter_cutoff_hz), float(fps), int(order))
    todo = np.flatnonzero(filt_hi)
    todo = todo[np.argsort(lengths[todo], kind="stable")]
    groups = [
        g
        for part in (todo[~filt_lo[todo]], todo[filt_lo[todo]])
        for g in _buckets(lengths, part, ratio, pad)
        if len(part)
    ]
    for group in groups:
        m = lengths[group]
        n_ext = m + 2 * pad
        ext = np.zeros((c, len(group), int(n_ext.max())))
        spans = list(zip(offsets[group].tolist(), m.tolist()))
        for g, (off, mg) in enumerate(spans):  # a loop over runs
            _odd_extend(x[:, off : off + mg], pad, ext[:, g])
        targets = [(sos_hi, zi_hi, below)] + ([(sos_lo, zi_lo, low)] if filt_lo[group[0]] else [])
        for sos, zi, out in targets:
            y = _filtfilt_reversed(sos, zi, ext, n_ext)
            for g, (off, mg) in enumerate(spans):  # back to forward time, without the padding
                out[:, off : off + mg] = y[:, g, pad : pad + mg][:, ::-1]
    return low, below
