"""Temporal metrics: acceleration error, jerk, the artefact bands (drift; wobble and jitter as
*added* motion, damping as *removed* motion) and pops.

Failed frames hold the last answered pose (`bench.metrics.base`); frames without a finite truth
split the clip into valid runs. Only windows of consecutive valid frames are used: a finite
difference spanning such a gap is dropped, and the band filters run on each run separately.
Error signal e[t, j] = pred[t, j] - gt[t, j] (m).

Bands (`bench.metrics.bands`, zero-phase Butterworth): for a signal x, per run, ``low`` (drift
band, below ``drift_cutoff_hz`` = 1 Hz), ``mid`` (wobble band, 1-6 Hz) and ``high`` (jitter
band, above ``jitter_cutoff_hz`` = 6 Hz), with low + mid + high = x. The filters are linear,
so the error's band signal is the prediction's minus the truth's: e_b = pred_b - gt_b.

Error-band powers (m², per joint-frame): drift_rms² + wobble_error_rms² + jitter_error_rms² =
error_rms², exactly (``P_b = <e, e_b>``; `bench.metrics.bands` shows why), asserted on every
evaluation. These say *where* the error is, not whether motion was added or lost.

Added versus removed, per band b (wobble, jitter), per joint and valid run:

    pred_b = q_b + r_b,    q_b = Σ_k α_k (ĝ_b[t - kΔ] + ĝ_b[t + kΔ])    (k = 0 … K, one term for k = 0)

q_b, the part that *follows the truth*, is the truth's band signal gt_b passed through the
zero-phase kernel α_k that fits pred_b best (least squares over the run's frames and all
three axes); ĝ_b is gt_b extended past the run's ends by odd reflection (as the band filters
and ``filtfilt`` extend a signal), and r_b, orthogonal to every term, is the rest. With K = 0
this is the single gain pred_b = α·gt_b + r_b; K = ``follow_taps`` (4) taps a side, Δ one frame
in the jitter band and 1/16 s in the wobble band (``follow_wobble_tap_hz``), let q_b take the
truth's band motion through any smooth zero-phase filter — a low-pass whose gain falls across
the band, not only a uniform gain — so that over-filtering reads as motion removed, not as
motion added: with a single α, a 10 Hz low-pass of the 30 fps kick put 64 % of the jitter of
5 mm white noise into r_b, with the kernel 1.4 %. One kernel for all three axes (shared, not
per axis): a filter, or a method's smoothing, acts on every axis alike, a shared kernel
keeps the split independent of how the world axes are turned (per-axis gains would change
under a rotation of the frame), and three times the data per coefficient absorbs three
times less of an added noise into q_b. A run too short for the kernel (under 4 K Δ frames)
uses fewer taps, down to the single α.

Then ``‖q_b‖`` against ``‖gt_b‖`` (norms over the run's frames and axes, m):

    added_b²   = ‖r_b‖² + (‖q_b‖ - ‖gt_b‖)₊²     motion the truth does not explain, and any
                                               amplification of the truth's own band motion
    removed_b² = (‖gt_b‖ - ‖q_b‖)₊²             band amplitude the prediction lost
    reshaped_b² = ‖q_b - gt_b‖² - (‖q_b‖ - ‖gt_b‖)²   the truth's motion at its own amplitude, changed
                                               in shape (a spectral tilt at equal energy)

and ``‖e_b‖² = added_b² + removed_b² + reshaped_b²`` exactly (r_b ⟂ q_b - gt_b: q_b is an
orthogonal projection; the reverse triangle inequality makes reshaped_b² >= 0), tested against
an explicit least squares. ‖e_b‖² is the energy of the band-passed error (it equals the band
power P_b inside a band, not at its edges).

- ``jitter_rms``, ``wobble_rms`` (mm): RMS of the added part per joint-frame, sqrt(Σ added_b² /
  (frames x joints)) over the group's joints and the valid runs, b = jitter / wobble band.
- ``damping`` (%), the seed's over-filtering ("a damped look that lacks the crispness"):
  100 x sqrt(Σ removed² / Σ ‖gt_b‖²) in the jitter band, the RMS share of the truth's
  high-band motion the prediction lost (a prediction keeping a uniform share G of it scores
  100 (1 - G)); ``damping_mid`` (%) the same in the wobble band. 0 when the truth has no
  motion in the band (below 1 µm RMS): nothing to lose.
- White noise adds and removes nothing of the truth: r_b takes it (jitter, wobble), damping
  stays near 0 (a finite run's noise correlates with the truth by chance: 2-4 % on clips of
  1.5-8 s with 5 mm noise, 9 % on the 1.3 s walk at 30 fps).
- "Follows" means in phase: the kernel is zero-phase, so a prediction *late* by τ keeps only
  cos(2π f τ) of each band frequency in phase with the truth (the loss counts as removed) and
  its quadrature part counts as added. A method one frame behind the 30 fps kick scores
  damping 48 % and wobble 53 mm: late crispness is not the truth's crispness; pops do not
  flag it (see the pops notes).
"""

from __future__ import annotations

import numpy as np

from .bands import _odd_extend, run_lowpasses
from .base import Workspace, group_mean, register
from .position import _norm3

MM = 1000.0


def _windowed_norm_sums(ws: Workspace, x: np.ndarray, order: int, diffed: int = 0) -> tuple[np.ndarray, int]:
    """(per-joint sums [J], window count) of ‖Δ^order x‖ over valid windows, m/frame^order.

    x: float[3, J, n - diffed] on the valid frames in component layout (``diffed`` orders of
    difference already taken); differences along the contiguous frame axis, of which those
    spanning a gap between valid runs are dropped (`Workspace.valid_windows`)."""
    ok = ws.valid_windows(order + 1)
    norms = _norm3(np.diff(x, n=order - diffed, axis=-1))[:, ok]  # [J, windows]
    return norms.sum(axis=1), norms.shape[1]


def _error_steps(ws: Workspace) -> np.ndarray:
    """float[3, J, n - 1]: e[k+1] - e[k] between consecutive valid frames (component layout), m."""
    return ws.memo("error_steps", lambda: np.diff(ws.valid_error_components(), axis=-1))


def _windowed_norms(ws: Workspace, key: str, order: int, use_error: bool) -> tuple[np.ndarray, np.ndarray]:
    """Memoised (per-joint sums [J], window count) of ‖Δ^order x‖ over valid windows, m/frame^order.

    x is the error e (use_error) or pred; pred's and gt's differences are also cached for
    metrics that compare them."""

    def fn():
        if use_error:  # Δ^order e = Δ^(order-1) of the cached first difference (np.diff is iterated)
            return _windowed_norm_sums(ws, _error_steps(ws), order, diffed=1)
        return _windowed_norm_sums(ws, ws.valid_components()[1], order)

    return ws.memo(key, fn)


@register(
    "accel_error_per_frame",
    "mm/frame^2",
    family="temporal",
    needs={"fps"},
    description="mean ‖Δ²pred - Δ²gt‖ (x[t-1] - 2x[t] + x[t+1]) at the evaluation frame rate, mm/frame²",
)
def accel_error_per_frame(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "accel_error", 2, use_error=True)
    return MM * group_mean(sums, n, joints)


@register("accel_error", "m/s^2", family="temporal", needs={"fps"}, description="mean ‖Δ²pred - Δ²gt‖ · fps², m/s²")
def accel_error(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "accel_error", 2, use_error=True)
    return ws.fps**2 * group_mean(sums, n, joints)


@register(
    "jerk",
    "m/s^3",
    family="temporal",
    needs={"fps"},
    description="jerk-based jitter of the prediction: mean ‖x[t+3] - 3x[t+2] + 3x[t+1] - x[t]‖ · fps³, m/s³",
)
def jerk(ws: Workspace, joints: np.ndarray) -> float:
    sums, n = _windowed_norms(ws, "jerk_pred", 3, use_error=False)
    return ws.fps**3 * group_mean(sums, n, joints)


@register(
    "jerk_excess",
    "m/s^3",
    family="temporal",
    needs={"fps"},
    description="jerk of the prediction minus the ground truth's jerk on the same windows, m/s³",
)
def jerk_excess(ws: Workspace, joints: np.ndarray) -> float:
    def gt_jerk():
        return _windowed_norm_sums(ws, ws.valid_components()[0], 3)

    pred_sums, n = _windowed_norms(ws, "jerk_pred", 3, use_error=False)
    gt_sums, _ = ws.memo("jerk_gt", gt_jerk)
    return ws.fps**3 * (group_mean(pred_sums, n, joints) - group_mean(gt_sums, n, joints))


# --- spectral bands --------------------------------------------------------------------------

#: Truth band RMS (m) below which a band has no motion to lose (damping 0).
NO_MOTION_M = 1e-6


def _spacing(ws: Workspace, band: str) -> int:
    """Frames between the follow kernel's taps in a band (module notes)."""
    if band == "high":
        return 1
    return max(1, int(round(ws.fps / ws.settings.follow_wobble_tap_hz)))


def band_decomposition(ws: Workspace) -> dict:
    """Memoised per-joint band quantities, summed over every valid run (m² unless noted):

    ``powers`` float[4, J]: error-band powers (drift, wobble, jitter, total), ``frames``: frames
    in the runs; for band in ("mid", "high"), ``band`` -> float[6, J]: (‖gt_b‖², ‖e_b‖², ‖r_b‖²,
    ‖q_b - gt_b‖², added², removed²) (module notes).

    The truth and the error are filtered together: [2 (error, truth) x 3 x J, n] time-last
    channels through `run_lowpasses` (both cut-offs), then the band signals per run."""

    def fn():
        s = ws.settings
        runs = ws.runs()
        j = ws.gt.shape[1]
        out = {"frames": 0, "powers": np.zeros((4, j)), "mid": np.zeros((6, j)), "high": np.zeros((6, j))}
        if not runs:
            return out
        gt_c, _ = ws.valid_components()
        err = ws.valid_error_components()  # [3, J, n]: the runs' frames, concatenated in order
        n = err.shape[2]
        x = np.concatenate([err.reshape(3 * j, n), gt_c.reshape(3 * j, n)])  # [6 J, n]
        low, below = run_lowpasses(x, runs, ws.fps, s.drift_cutoff_hz, s.jitter_cutoff_hz, s.filter_order)
        low, below, x = low.reshape(2, 3, j, n), below.reshape(2, 3, j, n), x.reshape(2, 3, j, n)
        total = np.einsum("ajn,ajn->j", err, err)
        e_dot_low = np.einsum("ajn,ajn->j", err, low[0])
        e_dot_below = np.einsum("ajn,ajn->j", err, below[0])
        out["powers"] = np.stack([e_dot_low, e_dot_below - e_dot_low, total - e_dot_below, total])
        out["frames"] = n
        high = np.subtract(x, below, out=x)  # the band signals, in place (x, low, below are ours)
        mid = np.subtract(below, low, out=below)
        lengths = np.array([b - a for a, b in runs], dtype=np.int64)
        for band, signal in (("mid", mid), ("high", high)):
            out[band] = follow_split(signal[1], signal[0], lengths, s.follow_taps, _spacing(ws, band))
        return out

    return ws.memo("band_decomposition", fn)


#: Frames per block when `follow_split` accumulates its Gram matrices (bounds the working set).
_BLOCK = 1024


def follow_split(g: np.ndarray, e: np.ndarray, lengths: np.ndarray, taps: int, spacing: int) -> np.ndarray:
    """float[6, J]: per joint, summed over runs, (‖g‖², ‖e‖², ‖r‖², ‖q - g‖², added², removed²) m².

    g, e: float[3, J, n] the truth's and the error's band signal on the runs' frames (time
    last, runs of ``lengths`` concatenated). Per run and joint, the prediction's band signal
    p = g + e is split as p = q + r with q = Σ_k α_k u_k the least-squares fit over the
    regressors u_0 = g, u_k[t] = ĝ[t - k spacing] + ĝ[t + k spacing] (ĝ = g odd-extended past
    the run's ends), k = 1 … K, K = min(taps, m // (4 spacing)): the module notes give the
    definitions. Fitted on e (e = p - g, so α - δ_k0 is fitted: no cancellation when p ≈ g),
    from one Gram matrix of [u_0 … u_K, e] per joint and run (batched matrix products over
    blocks of frames: a loop over runs and blocks, not over joints or frames)."""
    j = g.shape[1]
    out = np.zeros((6, j))
    offsets = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    for off, m in zip(offsets.tolist(), np.asarray(lengths).tolist()):  # a loop over runs
        k_run = min(int(taps), m // (4 * spacing))
        pad = k_run * spacing
        gs = g[:, :, off : off + m]
        if pad:
            ext = np.empty((3 * j, m + 2 * pad))
            _odd_extend(gs.reshape(3 * j, m), pad, ext)
            ext = ext.reshape(3, j, m + 2 * pad)
        width = k_run + 2  # the regressors, then e
        gram = np.zeros((j, width, width))
        z = np.empty((j, width, 3, min(m, _BLOCK)))  # [joint, regressors then e, axis, frame]
        for t0 in range(0, m, _BLOCK):  # a loop over blocks of frames
            t1 = min(m, t0 + _BLOCK)
            zb = z[..., : t1 - t0]
            np.copyto(zb[:, 0].transpose(1, 0, 2), gs[:, :, t0:t1])
            for k in range(1, k_run + 1):  # a loop over taps
                d = k * spacing
                np.add(
                    ext[:, :, pad - d + t0 : pad - d + t1],
                    ext[:, :, pad + d + t0 : pad + d + t1],
                    out=zb[:, k].transpose(1, 0, 2),
                )
            np.copyto(zb[:, -1].transpose(1, 0, 2), e[:, :, off + t0 : off + t1])
            flat = (zb if t1 - t0 == z.shape[-1] else np.ascontiguousarray(zb)).reshape(j, width, -1)
            # einsum's own loops, not BLAS: the sums must not depend on the BLAS kernel or its thread
            # count (a Dask worker runs BLAS on one thread; scores are the same bytes everywhere)
            gram += np.einsum("jaf,jbf->jab", flat, flat)
        mat, c, energy = gram[:, :-1, :-1], gram[:, :-1, -1], gram[:, -1, -1]
        # least squares by the pseudo-inverse of M: Uβ is the orthogonal projection of e onto the
        # regressors, so ‖e‖² = ‖r‖² + ‖Uβ‖². Eigen-directions of the regressors below 1e-10 of the
        # strongest (a kernel that cancels the truth: fitting e along it would take a wild kernel and
        # follow noise) or below (1e-12 m)² of energy (a still truth has none) are dropped.
        w, v = np.linalg.eigh(mat)  # [J, K+1], [J, K+1, K+1]
        keep = w > np.maximum(1e-10 * w[:, -1:], 1e-24)
        proj = np.einsum("jkl,jk->jl", v, c)  # vᵢ · c
        inv = np.divide(1.0, w, out=np.zeros_like(w), where=keep)
        beta = np.einsum("jkl,jl->jk", v, proj * inv)
        m_beta = np.einsum("jkl,jl->jk", mat, beta)
        shape = np.minimum(np.einsum("jl,jl->j", proj * proj, inv), energy)  # ‖q - g‖² = ‖Uβ‖² = Σ (vᵢ·c)² / wᵢ
        resid = energy - shape  # ‖r‖² = ‖e - Uβ‖² = ‖e‖² - ‖Uβ‖² (a projection; <= ‖e‖² up to rounding)
        truth = mat[:, 0, 0]
        kept = np.sqrt(np.maximum(truth + 2.0 * m_beta[:, 0] + shape, 0.0))  # ‖q‖ = ‖g + Uβ‖
        gain = kept - np.sqrt(truth)
        out += np.stack([truth, energy, resid, shape, resid + np.maximum(gain, 0.0) ** 2, np.maximum(-gain, 0.0) ** 2])
    return out


def band_mean_squares(ws: Workspace, joints: np.ndarray) -> np.ndarray:
    """float[4]: (drift², wobble-band error², jitter-band error², MSE) of the group, m² per joint-frame.

    Asserts the identity drift² + wobble² + jitter² = MSE within
    ``settings.band_identity_tolerance`` (it is exact by construction up to filter edge
    effects; a band power below zero would be clipped and break it)."""
    dec = band_decomposition(ws)
    powers, frames = dec["powers"], dec["frames"]
    if frames == 0 or len(joints) == 0:
        return np.full(4, np.nan)
    ms = powers[:, joints].sum(axis=1) / (frames * len(joints))
    ms[:3] = np.maximum(ms[:3], 0.0)
    mismatch = abs(ms[:3].sum() - ms[3])
    assert mismatch <= ws.settings.band_identity_tolerance * ms[3] + 1e-18, (
        f"band identity broken: drift²+wobble²+jitter² = {ms[:3].sum():.6g} m² vs MSE {ms[3]:.6g} m²"
    )
    return ms


def band_split(ws: Workspace, joints: np.ndarray, band: str) -> np.ndarray:
    """float[6]: the group's `follow_split` sums in ``band`` ("mid" | "high") per joint-frame, m²
    (NaN when nothing is scored)."""
    dec = band_decomposition(ws)
    if dec["frames"] == 0 or len(joints) == 0:
        return np.full(6, np.nan)
    return dec[band][:, joints].sum(axis=1) / (dec["frames"] * len(joints))


def _damping(ws: Workspace, joints: np.ndarray, band: str) -> float:
    split = band_split(ws, joints, band)
    if not np.isfinite(split[0]):
        return float("nan")
    if split[0] <= NO_MOTION_M**2:
        return 0.0  # the truth has no motion in this band: nothing to lose
    return 100.0 * float(np.sqrt(split[5] / split[0]))


@register(
    "drift_rms", "mm", family="bands", needs={"fps"}, description="RMS of the error below the drift cut-off (1 Hz), mm"
)
def drift_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[0]))


@register(
    "wobble_rms",
    "mm",
    family="bands",
    needs={"fps"},
    description="RMS of the motion the prediction adds in the wobble band (1-6 Hz): the part of its "
    "band signal no smooth zero-phase filter of the truth's explains, mm",
)
def wobble_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_split(ws, joints, "mid")[4]))


@register(
    "jitter_rms",
    "mm",
    family="bands",
    needs={"fps"},
    description="RMS of the motion the prediction adds above the jitter cut-off (6 Hz): the part of its "
    "band signal no smooth zero-phase filter of the truth's explains, mm",
)
def jitter_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_split(ws, joints, "high")[4]))


@register(
    "damping",
    "%",
    family="bands",
    needs={"fps"},
    description="over-filtering: RMS share of the truth's motion above 6 Hz that the prediction lost, %",
)
def damping(ws: Workspace, joints: np.ndarray) -> float:
    return _damping(ws, joints, "high")


@register(
    "damping_mid",
    "%",
    family="bands",
    needs={"fps"},
    description="RMS share of the truth's wobble-band (1-6 Hz) motion that the prediction lost, %",
)
def damping_mid(ws: Workspace, joints: np.ndarray) -> float:
    return _damping(ws, joints, "mid")


@register(
    "wobble_error_rms",
    "mm",
    family="bands",
    needs={"fps"},
    description="RMS of the error in the wobble band (1-6 Hz), mm (drift² + wobble_error² + "
    "jitter_error² = error_rms²)",
)
def wobble_error_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[1]))


@register(
    "jitter_error_rms",
    "mm",
    family="bands",
    needs={"fps"},
    description="RMS of the error above the jitter cut-off (6 Hz), zero-phase Butterworth, mm",
)
def jitter_error_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[2]))


@register(
    "error_rms",
    "mm",
    family="bands",
    needs={"fps"},
    description="RMS error over the valid runs (error_rms² = drift² + wobble_error² + jitter_error²), mm",
)
def error_rms(ws: Workspace, joints: np.ndarray) -> float:
    return MM * float(np.sqrt(band_mean_squares(ws, joints)[3]))


# --- pops ------------------------------------------------------------------------------------
#
# A pop (the seed: "a body part moves impossibly far in a single frame") is a frame step t -> t+1
# of a joint whose displacement ‖Δpred‖ exceeds
#   - the truth's displacement ‖Δgt‖: the largest of the truth's steps among the five frame steps
#     of the run nearest to t (centred where the run allows; a run of fewer steps repeats its
#     last) — it moved further than the body does around then (a prediction one or two frames
#     late, whose fastest step comes one or two steps after the truth's, does not pop), and
#   - the prediction's own local motion: the median ‖Δpred‖ of the same five steps,
# both by more than ``pop_threshold_m_s / fps`` (m). The median ignores up to two outlying steps,
# so a step (one outlying step) or a one-frame spike or fork flip and back (two) stand out from it,
# while a smooth motion — however fast, and however far it lags a fast truth — has its own speed
# as its median and never pops. Step lengths are compared, not directions: a jump across the path
# of a fast-moving joint counts by how much it lengthens the step (12 cm across a joint moving
# 13 cm a frame lengthens it by 5 cm). Consecutive popping steps of a group are one pop event.


#: Frame steps in the local background of a pop test (the median ignores (width - 1) / 2 outliers).
POP_WINDOW = 5  # `_median5` takes exactly five


def _step_windows(ok: np.ndarray) -> np.ndarray:
    """int[P, POP_WINDOW]: for each of P frame steps, the POP_WINDOW steps of its run of ``ok``
    steps nearest to it (a run of fewer steps repeats its last; a step outside ``ok`` gets itself)."""
    p = ok.shape[0]
    steps = np.arange(p)
    edges = np.diff(np.concatenate([[0], ok.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    run = np.clip(np.searchsorted(starts, steps, side="right") - 1, 0, max(len(starts) - 1, 0))
    if len(starts) == 0:
        return np.repeat(steps[:, None], POP_WINDOW, axis=1)
    a, b = starts[run], stops[run]
    half = POP_WINDOW // 2
    first = np.clip(steps - half, a, np.maximum(a, b - POP_WINDOW))
    idx = np.minimum(first[:, None] + np.arange(POP_WINDOW), (b - 1)[:, None])
    idx[~ok] = steps[~ok, None]
    return idx


def _median5(x: list[np.ndarray]) -> np.ndarray:
    """Elementwise median of five equal-shape arrays by a min/max network (no sort):
    median3(e, max(min(a, b), min(c, d)), min(max(a, b), max(c, d)))."""
    a, b, c, d, e = x
    lo = np.maximum(np.minimum(a, b), np.minimum(c, d))
    hi = np.minimum(np.maximum(a, b), np.maximum(c, d))
    return np.maximum(np.minimum(e, lo), np.minimum(np.maximum(e, lo), hi))


def pop_steps(ws: Workspace) -> tuple[np.ndarray, np.ndarray]:
    """Memoised (excess, jumps), float[F - 1, J] each, m, per frame step t -> t+1 and joint:

    excess = ‖Δpred‖ - max(largest ‖Δgt‖ nearby, local median ‖Δpred‖) (a pop where > pop_threshold_m_s
    / fps; "nearby" and "local" are the same five steps),
    -inf where the step is not between two valid frames; jumps = the error jump ‖Δe‖ (0 there)."""

    def fn():
        f, j = ws.num_frames, ws.gt.shape[1]
        excess = np.full((max(f - 1, 0), j), -np.inf)
        ok = ws.valid_windows(2)  # [n - 1] steps between valid frames that are consecutive frames
        if ok.any():
            gt_c, pred_c = ws.valid_components()
            moved = _norm3(np.diff(pred_c, axis=-1))  # [J, n - 1] ‖Δpred‖
            truth = _norm3(np.diff(gt_c, axis=-1))
            windows = _step_windows(ok).T  # [5, n - 1]
            local = _median5([moved.take(col, axis=1) for col in windows])
            body = truth.take(windows[0], axis=1)
            for col in windows[1:]:  # the truth's largest step nearby
                np.maximum(body, truth.take(col, axis=1), out=body)
            at = ws.valid_frames()[:-1][ok]
            excess[at] = (moved - np.maximum(body, local))[:, ok].T
        return excess, error_jumps(ws)

    return ws.memo("pop_steps", fn)


def error_jumps(ws: Workspace) -> np.ndarray:
    """float[F - 1, J]: ‖e[t+1] - e[t]‖ per consecutive valid frame pair (0 where a frame is invalid), m."""

    def fn():
        ok = ws.valid_windows(2)  # steps between valid frames that are consecutive frames
        jumps = np.zeros((max(ws.num_frames - 1, 0), ws.gt.shape[1]))
        jumps[ws.valid_frames()[:-1][ok]] = _norm3(_error_steps(ws)[:, :, ok]).T
        return jumps

    return ws.memo("error_jumps", fn)


def popping(ws: Workspace) -> np.ndarray:
    """bool[F - 1, J]: the frame steps that pop, per joint."""
    return ws.memo("popping", lambda: pop_steps(ws)[0] > ws.settings.pop_threshold_m_s / ws.fps)


@register(
    "pops_per_min",
    "1/min",
    family="temporal",
    needs={"fps"},
    description="pop events per minute: a joint moving further in one frame than the truth does around "
    "then and than its own motion around it, by 2 m/s × frame time; consecutive popping frames "
    "count once",
)
def pops_per_min(ws: Workspace, joints: np.ndarray) -> float:
    pairs = int(ws.window_valid(2).sum())
    if pairs == 0:
        return float("nan")
    pops = popping(ws)[:, joints].any(axis=1)
    events = int(np.count_nonzero(pops[1:] & ~pops[:-1]) + (pops[:1].sum() if pops.size else 0))
    minutes = pairs / ws.fps / 60.0  # time spanned by the valid frame pairs
    return events / minutes


def _popped_frame(ws: Workspace, pair: int, joint: int) -> int:
    """The frame a jump between frames ``pair`` and ``pair + 1`` belongs to: the one of the two
    whose error stands out more from its valid neighbours (a one-frame spike is found at the
    spike, not at the frame after it); the later frame on a tie (a step)."""
    err = lambda t: ws.pred[t, joint] - ws.gt[t, joint]  # noqa: E731 - two scalar look-ups

    def deviation(t):
        nbrs = [err(k) for k in (t - 1, t + 1) if 0 <= k < ws.num_frames and ws.valid[k]]
        return float(np.linalg.norm(err(t) - np.mean(nbrs, axis=0))) if nbrs else 0.0

    before, after = deviation(pair), deviation(pair + 1)
    return pair if before > after * (1 + 1e-6) else pair + 1


@register(
    "pop_max_jump",
    "mm",
    family="temporal",
    needs={"fps"},
    description="largest pop: the error jump ‖Δe‖ of the largest popping frame step, mm (0 without a pop; "
    "detail: frame and joint)",
)
def pop_max_jump(ws: Workspace, joints: np.ndarray):
    if not ws.window_valid(2).any():
        return float("nan"), {}
    _, jumps = pop_steps(ws)
    sub = np.where(popping(ws)[:, joints], jumps[:, joints], -1.0)
    if not (sub >= 0).any():
        return 0.0, {}
    pair, col = np.unravel_index(int(np.argmax(sub)), sub.shape)
    joint = int(joints[col])
    frame = _popped_frame(ws, int(pair), joint)
    return MM * float(sub[pair, col]), {
        "frame": frame,
        "joint": ws.ctx.joint_names[joint],
        "time_s": frame / ws.fps,
        "between_frames": (int(pair), int(pair) + 1),
    }
