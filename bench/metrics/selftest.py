"""Proof by injection: each artefact of the seed (section 2.1) moves its own metric.

A real clip's ground truth, shipped with the package — the DeepMimic ``spin`` (4.4 s, the
longest embedded clip; bench.motion.catalog.find_clip), re-sampled to 120 fps — is
corrupted one artefact at a time:

==========  ==============================================================  ===============
artefact    injection (`Injection` defaults)                                 own metric
==========  ==============================================================  ===============
pop         right wrist displaced for one frame (mid-clip) by twice the      pops_per_min
            smallest error jump that pops (2 x 3 cm)
jitter      white noise, 2.5 mm standard deviation per axis, every joint     jitter_rms
wobble      3 Hz sinusoid of 90 mm amplitude (sideways, x) on both knees,    wobble_rms
            faded in and out over 0.25 s
foot_slide  left ankle and toe slide 0.3 m/s along x for the central 0.2 s   foot_slide
            of each ground-truth contact, easing back in between
offset      constant 100 mm along x, every joint                             drift_rms
lowpass     the truth low-passed at 3 Hz (2nd-order Butterworth, zero        damping
            phase: scipy filtfilt), the seed's over-filtering
==========  ==============================================================  ===============

Response = metric(corrupted) - metric(ground truth itself), group "all". The normalised
matrix divides each own-metric column by its own artefact's response, so a row reads
"how much this artefact moves that metric, in units of the artefact the metric is for".
Asserted: every off-diagonal entry of the normalised matrix is at most 1 / DOMINANCE
(each artefact moves its own metric at least DOMINANCE = 5 times more than any other
artefact moves it: one threshold, on every clip) — except where the seed says one artefact
causes another (`CAUSES`: over-filtering causes foot-slide, "the all-too-well-known foot-slide
problem"; a 3 Hz low-pass moves foot_slide by about half the slide artefact on the spin, 0.87
of it on CMU walking), which is reported and required to show instead; the offset leaves every temporal metric,
root-aligned and Procrustes error at zero, the low-pass leaves pops at zero (a smooth motion
never pops, however far it lags), and the largest pop is reported at the popped frame and
joint. A clip must span three periods of the drift cut-off (3 s at 1 Hz): a shorter one has
no resolved drift band, so band metrics cannot be told apart on it (ValueError).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.signal import butter, filtfilt

from bench.motion import Motion, resample, to_canonical

from .bands import MIN_PERIODS
from .base import MetricContext, evaluate

DOMINANCE = 5.0
OWN_METRIC = {
    "pop": "pops_per_min",
    "jitter": "jitter_rms",
    "wobble": "wobble_rms",
    "foot_slide": "foot_slide",
    "offset": "drift_rms",
    "lowpass": "damping",
}
#: (artefact, metric) pairs where the seed says the artefact *causes* the metric's artefact: reported and
#: required to show (the metric must see it), not held to the dominance bound.
CAUSES = {
    ("lowpass", "foot_slide"): 'over-filtering causes foot-slide, as the seed says ("Over-filtering also '
    "causes other problems, such as destroying the relationships between the "
    'character and its environment (the all-too-well-known foot-slide problem)")'
}
#: The selftest's clip: an embedded (shipped) clip, and the rate it is re-sampled to.
SELFTEST_CLIP = "spin"
SELFTEST_FPS = 120.0
#: Metrics a constant offset must leave at zero (to this fraction of the offset in mm: the
#: band filters' DC gain is 1 only to rounding, and a band RMS is a square root of it).
OFFSET_BLIND = (
    "mpjpe_root",
    "pa_mpjpe",
    "n_mpjpe",
    "accel_error",
    "jerk_excess",
    "wobble_rms",
    "jitter_rms",
    "damping",
    "damping_mid",
    "wobble_error_rms",
    "jitter_error_rms",
    "pops_per_min",
    "foot_slide",
    "bone_length_error",
)
OFFSET_TOLERANCE = 1e-4


@dataclass(frozen=True)
class Injection:
    """Artefact sizes (SI units) and where they go."""

    pop_joint: str = "right_wrist"
    pop_direction: tuple[float, float, float] = (0.8, 0.6, 0.0)
    pop_jump_factor: float = 2.0  # displacement = this x the pop threshold's jump at the clip's fps
    jitter_std_m: float = 0.0025
    wobble_hz: float = 3.0
    wobble_amplitude_m: float = 0.09
    wobble_ramp_s: float = 0.25  # half-cosine fade in and out, so the burst starts and ends at rest
    wobble_joints: tuple[str, ...] = ("left_knee", "right_knee")
    slide_speed_m_s: float = 0.3
    slide_duration_s: float = 0.2
    slide_joints: tuple[str, ...] = ("left_ankle", "left_toe")
    slide_min_gap_s: float = 0.25  # contact gaps shorter than this are label flicker: bridged
    offset_m: float = 0.1
    lowpass_hz: float = 3.0  # over-filtering: the truth low-passed at this cut-off...
    lowpass_order: int = 2  # ...by a Butterworth of this order, forward and backward (scipy filtfilt)
    seed: int = 0


def selftest_clip() -> Motion:
    """The selftest's ground truth: the embedded DeepMimic ``SELFTEST_CLIP`` (spin, 4.4 s) re-sampled to
    ``SELFTEST_FPS`` (120 fps), on the canonical skeleton — data the package ships, so the selftest
    and its threshold are the same on every machine."""
    from bench.motion.catalog import find_clip

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return to_canonical(resample(find_clip(SELFTEST_CLIP).load(), SELFTEST_FPS))


def _segments(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, stops) of the True runs of bool[N] (half-open)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def slide_displacement(
    contact: np.ndarray, fps: float, speed_m_s: float, duration_s: float, min_gap_s: float
) -> np.ndarray:
    """float[N]: a foot-slide displacement along one axis, metres.

    Within each contact (gaps under ``min_gap_s`` bridged) the foot moves at ``speed_m_s``
    for the central ``duration_s`` (centred on zero, so the slide adds no offset); between
    contacts it eases back with a half-cosine, slowly enough to stay far below a pop.
    """
    n = contact.shape[0]
    starts, stops = _segments(contact)
    if starts.size == 0:
        return np.zeros(n)
    real_gap = (starts[1:] - stops[:-1]) >= min_gap_s * fps  # shorter gaps are label flicker: bridged
    starts = np.concatenate([starts[:1], starts[1:][real_gap]])
    stops = np.concatenate([stops[:-1][real_gap], stops[-1:]])
    t = np.arange(n) / fps
    # Key points (time, displacement): slide from -h to +h around each contact's centre.
    half = 0.5 * np.minimum((stops - 1 - starts) / fps, duration_s)
    mid = 0.5 * (starts + stops - 1) / fps
    key_t = np.stack([starts / fps, mid - half, mid + half, (stops - 1) / fps], axis=1).ravel()
    key_d = np.stack([-half, -half, half, half], axis=1).ravel() * speed_m_s
    key_t = np.concatenate([[0.0], key_t, [t[-1]]])
    key_d = np.concatenate([[0.0], key_d, [0.0]])
    d = np.interp(t, key_t, key_d)
    # Ease the returns (between contacts and at the ends) with a half-cosine instead of a ramp.
    seg = np.clip(np.searchsorted(key_t, t, side="right") - 1, 0, key_t.size - 2)
    in_return = seg % 4 == 0  # intervals [0 → first start], [stop_k → start_k+1], [last stop → end]
    span = np.maximum(key_t[seg + 1] - key_t[seg], 1e-12)
    u = (t - key_t[seg]) / span
    eased = key_d[seg] + (key_d[seg + 1] - key_d[seg]) * 0.5 * (1 - np.cos(np.pi * u))
    return np.where(in_return, eased, d)


def pop_displacement_m(settings: Injection, pop_min_jump_m: float) -> np.ndarray:
    """float[3]: the pop's displacement, metres: ``pop_jump_factor`` times the smallest error jump
    that pops (a physical size: the pop is equally obvious at any frame rate)."""
    direction = np.asarray(settings.pop_direction, dtype=np.float64)
    return direction / np.linalg.norm(direction) * settings.pop_jump_factor * pop_min_jump_m


def inject(
    gt: Motion, contact_feet: np.ndarray, settings: Injection = Injection(), pop_min_jump_m: float = 0.03
) -> dict[str, np.ndarray]:
    """One corrupted copy of gt.positions_m (float[N, J, 3], m) per artefact.

    contact_feet: bool[N, 2] ground-truth (left, right) foot contacts."""
    g = gt.positions_m
    n = g.shape[0]
    t = np.arange(n) / gt.fps
    ix = gt.skeleton.index
    out = {}

    pop = g.copy()
    pop[n // 2, ix(settings.pop_joint)] += pop_displacement_m(settings, pop_min_jump_m)
    out["pop"] = pop

    rng = np.random.default_rng(settings.seed)
    out["jitter"] = g + rng.normal(0.0, settings.jitter_std_m, g.shape)

    wobble = g.copy()
    knees = [ix(j) for j in settings.wobble_joints]
    fade = np.clip(np.minimum(t, t[-1] - t) / settings.wobble_ramp_s, 0.0, 1.0)
    envelope = 0.5 * (1 - np.cos(np.pi * fade))
    wave = settings.wobble_amplitude_m * envelope * np.sin(2 * np.pi * settings.wobble_hz * t)
    wobble[:, knees, 0] += wave[:, None]
    out["wobble"] = wobble

    side = 0 if settings.slide_joints[0].startswith("left") else 1
    slide = g.copy()
    d = slide_displacement(
        contact_feet[:, side], gt.fps, settings.slide_speed_m_s, settings.slide_duration_s, settings.slide_min_gap_s
    )
    slide[:, [ix(j) for j in settings.slide_joints], 0] += d[:, None]
    out["foot_slide"] = slide

    out["offset"] = g + np.array([settings.offset_m, 0.0, 0.0])

    b, a = butter(settings.lowpass_order, settings.lowpass_hz, btype="low", fs=gt.fps)
    out["lowpass"] = filtfilt(b, a, g, axis=0)
    return out


@dataclass
class SelftestResult:
    """response: DataFrame artefact x metric (group "all"), in each metric's unit;
    normalised: artefact x own metric, each column divided by its own artefact's response;
    checks: (description, passed) per assertion; clip: what was used."""

    response: pd.DataFrame
    normalised: pd.DataFrame
    checks: list[tuple[str, bool]]
    units: dict[str, str]
    clip: str
    dominance: float

    @property
    def passed(self) -> bool:
        return all(ok for _, ok in self.checks)


def selftest_result(gt: Motion | None = None, settings: Injection = Injection()) -> SelftestResult:
    """Run the injections on ``gt`` (default `selftest_clip`) and evaluate every check."""
    from bench.motion.contacts import foot_contacts

    gt = gt if gt is not None else selftest_clip()
    context = MetricContext.for_motion(gt, contacts=foot_contacts(gt).contact)
    shortest = MIN_PERIODS / context.settings.drift_cutoff_hz
    if gt.duration_s < shortest:
        raise ValueError(
            f"selftest clip {gt.name} spans {gt.duration_s:.2f} s; the band metrics need at least "
            f"{shortest:g} s (three periods of the {context.settings.drift_cutoff_hz:g} Hz drift cut-off)"
        )
    contacts = foot_contacts(gt)
    g = gt.positions_m
    baseline = {s.metric: s for s in evaluate(g, g, context) if s.group == "all"}
    units = {name: s.unit for name, s in baseline.items()}
    rows, pop_detail = {}, {}
    for artefact, corrupted in inject(gt, contacts.feet, settings, context.settings.pop_min_jump_m).items():
        scores = {s.metric: s for s in evaluate(g, corrupted, context) if s.group == "all"}
        rows[artefact] = {name: scores[name].value - baseline[name].value for name in baseline}
        if artefact == "pop":
            pop_detail = scores["pop_max_jump"].detail
    response = pd.DataFrame(rows).T.reindex(columns=list(baseline))
    own_cols = list(OWN_METRIC.values())
    diagonal = np.array([response.loc[a, m] for a, m in OWN_METRIC.items()])
    normalised = response.loc[list(OWN_METRIC), own_cols] / diagonal

    checks = []
    dominance = DOMINANCE
    for artefact, metric in OWN_METRIC.items():
        own = response.loc[artefact, metric]
        checks.append((f"{artefact} moves {metric} ({own:.3g} {units[metric]})", bool(own > 0)))
        bounded = [a for a in normalised.index if a != artefact and (a, metric) not in CAUSES]
        others = normalised.loc[bounded, metric].abs().fillna(np.inf)  # 0/0: blind
        worst = others.idxmax()
        exempt = [a for a in normalised.index if (a, metric) in CAUSES]
        checks.append(
            (
                f"{metric}: {artefact} moves it >= {dominance:g}x more than any other artefact "
                f"(next: {worst}, {others.max():.3f} of it"
                + (f"; {', '.join(exempt)} exempt, below)" if exempt else ")"),
                bool(others.max() <= 1.0 / dominance),
            )
        )
    for (artefact, metric), why in CAUSES.items():
        share = normalised.loc[artefact, metric]
        checks.append(
            (
                f"{artefact} moves {metric} too ({response.loc[artefact, metric]:.3g} {units[metric]}, "
                f"{share:.3f} of {metric}'s own artefact): {why}",
                bool(share > 0),
            )
        )
    tolerance = OFFSET_TOLERANCE * settings.offset_m * 1000
    moved = [m for m in OFFSET_BLIND if abs(response.loc["offset", m]) > tolerance]
    checks.append(
        (f"offset leaves {', '.join(OFFSET_BLIND)} at zero" + (f" (moved: {moved})" if moved else ""), not moved)
    )
    lowpass_pops = response.loc["lowpass", "pops_per_min"]
    checks.append((f"lowpass leaves pops at zero ({lowpass_pops:g} /min)", bool(lowpass_pops == 0.0)))
    drift = response.loc["offset", "drift_rms"]
    checks.append(
        (
            f"offset drift_rms = injected offset ({drift:.3f} mm vs {settings.offset_m * 1000:g} mm)",
            bool(abs(drift - settings.offset_m * 1000) < 1e-6),
        )
    )
    expected_frame = g.shape[0] // 2
    found = (pop_detail.get("frame"), pop_detail.get("joint"))
    checks.append(
        (
            f"largest pop found at frame {found[0]}, joint {found[1]} "
            f"(injected: frame {expected_frame}, {settings.pop_joint})",
            found == (expected_frame, settings.pop_joint),
        )
    )
    jump = response.loc["pop", "pop_max_jump"]
    size = float(np.linalg.norm(pop_displacement_m(settings, context.settings.pop_min_jump_m))) * 1000
    checks.append(
        (f"largest pop jump = injected displacement ({jump:.3f} mm vs {size:.3f} mm)", bool(abs(jump - size) < 1e-6))
    )
    clip = f"{gt.name} ({gt.num_frames} frames at {gt.fps:g} fps, {gt.duration_s:.1f} s)"
    return SelftestResult(response, normalised, checks, units, clip, dominance)


def format_result(result: SelftestResult, console=None) -> None:
    """Print the response matrix, the normalised own-metric matrix and the checks (rich)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    console.print(f"[bold]metrics selftest[/bold] on {result.clip}")
    table = Table(title="response matrix: metric(corrupted) - metric(ground truth), group 'all'")
    table.add_column("metric")
    table.add_column("unit")
    for artefact in result.response.index:
        table.add_column(artefact, justify="right")
    own = set(OWN_METRIC.values())
    for metric in result.response.columns:
        name = f"[bold]{metric}[/bold]" if metric in own else metric
        table.add_row(name, result.units[metric], *(f"{v:.3f}" for v in result.response[metric]))
    console.print(table)
    norm = Table(
        title=f"normalised (column / its own artefact's response); off-diagonal must be <= {1 / result.dominance:g}"
    )
    norm.add_column("artefact")
    for metric in result.normalised.columns:
        norm.add_column(metric, justify="right")
    for artefact, row in result.normalised.iterrows():
        norm.add_row(artefact, *(f"{v:.3f}" for v in row))
    console.print(norm)
    for text, ok in result.checks:
        console.print(f"  {'[green]PASS[/green]' if ok else '[red]FAIL[/red]'}  {text}")
    console.print("[green]selftest passed[/green]" if result.passed else "[red]selftest FAILED[/red]")


def run_selftest(
    gt: Motion | None = None, settings: Injection = Injection(), console=None, verbose: bool = False
) -> tuple[pd.DataFrame, bool]:
    """The injection selftest: (response matrix artefact x metric, passed). Prints when verbose
    or a rich console is given."""
    result = selftest_result(gt, settings)
    if verbose or console is not None:
        format_result(result, console)
    return result.response, result.passed


#: The smoothing table's clips (embedded) and predictions: the truth low-passed at these cut-offs
#: (2nd-order Butterworth, zero phase) and the truth plus white noise of this SD per axis.
SMOOTHING_CLIPS = ("kick", "spinkick", "walk")
SMOOTHING_CUTOFFS_HZ = (10.0, 6.0, 3.0)
SMOOTHING_NOISE_M = 0.005
SMOOTHING_METRICS = ("pops_per_min", "jitter_rms", "wobble_rms", "damping", "foot_slide", "mpjpe")


def smoothing_table(motions: list[Motion]) -> pd.DataFrame:
    """What over-filtering and noise score, per clip: the noiseless truth low-passed at each of
    `SMOOTHING_CUTOFFS_HZ`, and the truth with `SMOOTHING_NOISE_M` white noise, through `evaluate`
    (group "all"). Columns: clip, fps, prediction, the `SMOOTHING_METRICS` (their units), and
    jitter_vs_noise_pct (jitter as a share of the noisy prediction's jitter, %)."""
    rows = []
    for motion in motions:
        motion = to_canonical(motion)
        gt = motion.positions_m
        ctx = MetricContext.for_motion(motion)
        preds = {}
        for cutoff in SMOOTHING_CUTOFFS_HZ:
            b, a = butter(2, cutoff, btype="low", fs=motion.fps)
            preds[f"low-pass {cutoff:g} Hz"] = filtfilt(b, a, gt, axis=0)
        preds[f"noise {1000 * SMOOTHING_NOISE_M:g} mm"] = gt + np.random.default_rng(0).normal(
            0.0, SMOOTHING_NOISE_M, gt.shape
        )
        scores = {
            label: {s.metric: s.value for s in evaluate(gt, pred, ctx, list(SMOOTHING_METRICS)) if s.group == "all"}
            for label, pred in preds.items()
        }
        noise_jitter = scores[list(preds)[-1]]["jitter_rms"]
        for label, sc in scores.items():
            rows.append(
                {
                    "clip": motion.name,
                    "fps": motion.fps,
                    "prediction": label,
                    **{m: sc[m] for m in SMOOTHING_METRICS},
                    "jitter_vs_noise_pct": 100.0 * sc["jitter_rms"] / noise_jitter,
                }
            )
    return pd.DataFrame(rows)
