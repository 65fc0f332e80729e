"""Proof by injection: each artefact of the seed (section 2.1) moves its own metric.

The injections, the dominance rule and its one documented exception: docs/metrics.md#self-test-proof-by-injection.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.signal import butter, filtfilt

from bench.motion import Motion, resample, to_canonical
from bench.motion.series import true_runs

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


def slide_displacement(
    contact: np.ndarray, fps: float, speed_m_s: float, duration_s: float, min_gap_s: float
) -> np.ndarray:
    """float[N]: a foot-slide displacement along one axis, metres.

    Within each contact (gaps under ``min_gap_s`` bridged) the foot moves at ``speed_m_s``
    for the central ``duration_s`` (centred on zero, so the slide adds no offset); between
    contacts it eases back with a half-cosine, slowly enough to stay far below a pop.
    """
    n = contact.shape[0]
    starts, stops = true_runs(contact)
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
            f"{shortest:g} s ({MIN_PERIODS:g} periods of the {context.settings.drift_cutoff_hz:g} Hz drift cut-off)"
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


# --- round 2: latency, pops at any frame rate, bands that need time, truth glitches ----------------

#: The artefact cases' clips (embedded) and frame rates; BVH clips are added by the caller.
CASE_CLIPS = ("kick", "walk")
CASE_FPS = (30.0, 120.0)
CASE_NOISE_M = 0.005
CASE_NOISE_DRAWS = 5
CASE_POP_M = 0.05
CASE_POP_PLACEMENTS = 20
CASE_RAMP_M = 0.05
CASE_RAMP_FRAMES = 24
#: Injected truth glitches per second of clip (at least one): about as dense as the worst real mocap
#: (three in the 1.3 s walk, 2.3 a second, put 15 % of 5 mm noise's jitter into its 10 Hz low-pass at 30
#: fps: a 10 Hz filter smears a 30 fps spike past the ±1 frame left out).
CASE_GLITCHES_PER_S = 1.0
CASE_GLITCH_M = 0.04
#: Below this frame rate a truth glitch need not be found (and repairing one may cost): at 30 fps a
#: 4 cm spike is often within a fast joint's own frame-to-frame change (`bench.motion.glitches`).
CASE_GLITCH_MIN_FPS = 60.0
CASE_METRICS = ("lag_ms", "damping", "wobble_rms", "jitter_rms", "pops_per_min", "pop_max_jump")


#: The smoothing table's clips (embedded) and predictions: the truth low-passed at these cut-offs
#: (2nd-order Butterworth, zero phase), the truth plus white noise of this SD per axis, the truth one
#: frame late, a slow ramp on a short window and the clean truth against one with injected glitches,
#: each clip at each of `CASE_FPS`.
SMOOTHING_CLIPS = ("kick", "spinkick", "walk")
SMOOTHING_CUTOFFS_HZ = (10.0, 6.0, 3.0)
SMOOTHING_NOISE_M = 0.005
SMOOTHING_METRICS = ("pops_per_min", "lag_ms", "jitter_rms", "wobble_rms", "damping", "foot_slide", "mpjpe")


def _with_glitches(g: np.ndarray, fps: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(g[F, J, 3] with `CASE_GLITCHES_PER_S` one-frame spikes a second (at least one) of `CASE_GLITCH_M`
    in random directions on random joints, at least 7 frames apart and 3 from either end; their frames int[G])."""
    n, j = g.shape[0], g.shape[1]
    glitchy = g.copy()
    count = max(1, int(CASE_GLITCHES_PER_S * n / fps))
    at = np.sort(rng.choice(np.arange(3, n - 3, 7), size=min(count, max((n - 6) // 7, 1)), replace=False))
    for frame in at.tolist():  # a loop over injected glitches
        direction = rng.normal(size=3)
        glitchy[frame, int(rng.integers(j))] += CASE_GLITCH_M * direction / np.linalg.norm(direction)
    return glitchy, at


def _ramp(g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the first `CASE_RAMP_FRAMES` frames of g[F, J, 3], the same plus a 0 -> `CASE_RAMP_M` ramp along x)."""
    short = g[:CASE_RAMP_FRAMES]
    return short, short + np.linspace(0.0, CASE_RAMP_M, short.shape[0])[:, None, None] * np.array([1.0, 0.0, 0.0])


def smoothing_table(motions: list[Motion], rates: tuple[float, ...] | None = None) -> pd.DataFrame:
    """What over-filtering, noise, latency, a short window and the truth's glitches score, per clip
    and frame rate (each motion re-sampled to each of ``rates``, default `CASE_FPS`): the noiseless
    truth low-passed at each of `SMOOTHING_CUTOFFS_HZ`, the truth with `SMOOTHING_NOISE_M` white
    noise, the truth one frame late, a 0 -> 5 cm ramp on the first 24 frames (scored on those
    frames) and the clean truth against the truth with `CASE_GLITCHES_PER_S` injected one-frame glitches a second
    (a prediction that repairs them), through `evaluate` (group "all"). Columns: clip, fps,
    prediction, the `SMOOTHING_METRICS` (their units), and jitter_vs_noise_pct (jitter as a share
    of the noisy prediction's jitter, %)."""
    rows = []
    for source in motions:
        for fps in rates or CASE_FPS:
            motion = to_canonical(source if abs(source.fps - fps) < 1e-9 else resample(source, fps))
            gt = motion.positions_m
            ctx = MetricContext.for_motion(motion)
            rng = np.random.default_rng(0)
            cases = {}  # label: (truth, prediction, context)
            for cutoff in SMOOTHING_CUTOFFS_HZ:
                b, a = butter(2, cutoff, btype="low", fs=motion.fps)
                cases[f"low-pass {cutoff:g} Hz"] = (gt, filtfilt(b, a, gt, axis=0), ctx)
            noise_label = f"noise {1000 * SMOOTHING_NOISE_M:g} mm"
            cases[noise_label] = (gt, gt + rng.normal(0.0, SMOOTHING_NOISE_M, gt.shape), ctx)
            cases["1-frame delay"] = (gt, np.concatenate([gt[:1], gt[:-1]]), ctx)
            window = replace(motion, positions_m=gt[:CASE_RAMP_FRAMES], local=None)
            ramp_ctx = MetricContext.for_motion(window)
            cases[f"0-{100 * CASE_RAMP_M:g} cm ramp, {CASE_RAMP_FRAMES} frames"] = (*_ramp(gt), ramp_ctx)
            cases["truth glitches repaired"] = (_with_glitches(gt, fps, rng)[0], gt, ctx)
            scores = {
                label: {s.metric: s.value for s in evaluate(g, pred, c, list(SMOOTHING_METRICS)) if s.group == "all"}
                for label, (g, pred, c) in cases.items()
            }
            noise_jitter = scores[noise_label]["jitter_rms"]
            for label, sc in scores.items():
                rows.append(
                    {
                        "clip": motion.name,
                        "fps": motion.fps,
                        "prediction": label,
                        **{m: sc.get(m, float("nan")) for m in SMOOTHING_METRICS},
                        "jitter_vs_noise_pct": 100.0 * sc["jitter_rms"] / noise_jitter,
                    }
                )
    return pd.DataFrame(rows)


def case_motions(bvh_paths=()) -> list[tuple[str, Motion]]:
    """(label, canonical motion) per clip and frame rate of the cases: the embedded `CASE_CLIPS` at
    each of `CASE_FPS` (re-sampled), and per BVH clip its own rate, re-sampled to the others, and
    (120 fps clips) decimated to 30 fps (every fourth frame: no interpolation, its glitches kept)."""
    from bench.motion.bvh import read_bvh
    from bench.motion.catalog import find_clip

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sources = [find_clip(name).load() for name in CASE_CLIPS] + [read_bvh(p) for p in bvh_paths]
        for k, motion in enumerate(sources):
            for fps in CASE_FPS:
                m = motion if abs(motion.fps - fps) < 1e-9 else resample(motion, fps)
                out.append((f"{motion.name} @ {fps:g}", to_canonical(m)))
            if k >= len(CASE_CLIPS) and abs(motion.fps - 120.0) < 1e-9:
                m = to_canonical(motion)
                out.append((f"{motion.name} decimated to 30", _decimated(m, 4)))
    return out


def _decimated(motion: Motion, step: int) -> Motion:
    """Every ``step``-th frame of a canonical motion, at fps / step."""
    return replace(motion, positions_m=motion.positions_m[::step], fps=motion.fps / step, local=None)


def _scores(gt: np.ndarray, pred: np.ndarray, ctx: MetricContext, metrics=CASE_METRICS) -> dict:
    return {s.metric: s for s in evaluate(gt, pred, ctx, list(metrics), threads=1) if s.group == "all"}


def case_row(label: str, motion: Motion, seed: int = 0) -> dict:
    """The round-2 cases on one clip at its rate (units: ms, %, mm, 1/min): a one-frame delay, a
    5 cm one-frame pop at `CASE_POP_PLACEMENTS` random frames and joints, 5 mm white noise
    (`CASE_NOISE_DRAWS` draws), a 0 -> 5 cm ramp over the first 24 frames, the truth low-passed at
    10, 6 and 3 Hz (2nd-order Butterworth, zero phase), and a truth with `CASE_GLITCHES_PER_S` a second injected
    one-frame glitches of `CASE_GLITCH_M`, scored against the clean truth (a prediction that repairs
    them) and against itself low-passed at 10, 6 and 3 Hz."""
    from bench.motion.glitches import glitch_frames

    g = motion.positions_m
    n, j = g.shape[0], g.shape[1]
    fps = motion.fps
    ctx = MetricContext.for_motion(motion)
    rng = np.random.default_rng(seed)
    row = {"clip": label, "fps": fps, "frames": n, "glitches": int(glitch_frames(g).size)}
    late = _scores(g, np.concatenate([g[:1], g[:-1]]), ctx)
    row["delay_lag_ms"] = late["lag_ms"].value
    row["delay_frame_ms"] = 1000.0 / fps
    row["delay_damping"] = late["damping"].value
    row["delay_jitter"] = late["jitter_rms"].value
    row["delay_pops"] = late["pops_per_min"].value
    found = 0
    for _ in range(CASE_POP_PLACEMENTS):
        frame, joint = int(rng.integers(2, n - 2)), int(rng.integers(j))
        direction = rng.normal(size=3)
        pred = g.copy()
        pred[frame, joint] += CASE_POP_M * direction / np.linalg.norm(direction)
        worst = _scores(g, pred, ctx, ("pops_per_min", "pop_max_jump"))["pop_max_jump"]
        found += int(worst.detail.get("frame") == frame and worst.detail.get("joint") == ctx.joint_names[joint])
    row["pop_found"] = found
    noisy = [_scores(g, g + rng.normal(0.0, CASE_NOISE_M, g.shape), ctx) for _ in range(CASE_NOISE_DRAWS)]
    row["noise_pops"] = float(np.mean([s["pops_per_min"].value for s in noisy]))
    row["noise_damping"] = float(np.mean([s["damping"].value for s in noisy]))
    row["noise_jitter"] = float(np.mean([s["jitter_rms"].value for s in noisy]))
    short, ramp = _ramp(g)
    wobble = _scores(short, ramp, MetricContext(fps=fps), ("wobble_rms",))["wobble_rms"]
    row["ramp_wobble"] = wobble.value
    row["ramp_reason"] = wobble.detail.get("reason", "")
    for cutoff in SMOOTHING_CUTOFFS_HZ:
        b, a = butter(2, cutoff, btype="low", fs=fps)
        sc = _scores(g, filtfilt(b, a, g, axis=0), ctx)
        row[f"lp{cutoff:g}_pops"] = sc["pops_per_min"].value
        row[f"lp{cutoff:g}_jitter_pct"] = 100.0 * sc["jitter_rms"].value / row["noise_jitter"]
        row[f"lp{cutoff:g}_damping"] = sc["damping"].value
    # a glitchy truth: CASE_GLITCHES_PER_S one-frame spikes a second of CASE_GLITCH_M injected into it (held-out
    # mocap has them); a prediction that repairs them (the clean truth) and one that low-passes them
    glitchy, at = _with_glitches(g, fps, rng)
    row["glitches_injected"] = int(at.size)
    row["glitches_found"] = int(np.isin(at, glitch_frames(glitchy)).sum())
    fixed = _scores(glitchy, g, ctx)
    row["repair_jitter"] = fixed["jitter_rms"].value
    row["repair_damping"] = fixed["damping"].value
    row["repair_pops"] = fixed["pops_per_min"].value
    for cutoff in SMOOTHING_CUTOFFS_HZ:  # over-filtering a glitchy truth: no pops, no jitter, damping as on a clean one
        b, a = butter(2, cutoff, btype="low", fs=fps)
        smooth = _scores(glitchy, filtfilt(b, a, glitchy, axis=0), ctx)
        row[f"glitchy_lp{cutoff:g}_pops"] = smooth["pops_per_min"].value
        row[f"glitchy_lp{cutoff:g}_jitter_pct"] = 100.0 * smooth["jitter_rms"].value / row["noise_jitter"]
        row[f"glitchy_lp{cutoff:g}_damping"] = smooth["damping"].value
    return row


def case_checks(row: dict) -> list[tuple[str, bool]]:
    """The issue's bounds on one `case_row`."""
    clip = row["clip"]
    lows = [row[f"lp{c:g}_damping"] for c in SMOOTHING_CUTOFFS_HZ]  # 10, 6, 3 Hz
    jitters = ", ".join(f"{row[f'lp{c:g}_jitter_pct']:.1f}" for c in SMOOTHING_CUTOFFS_HZ)
    checks = [
        (
            f"{clip}: a 1-frame delay is latency ({row['delay_lag_ms']:.2f} ms, a frame is "
            f"{row['delay_frame_ms']:.2f} ms), damping {row['delay_damping']:.2f} % < 5 %",
            abs(row["delay_lag_ms"] - row["delay_frame_ms"]) <= 0.25 * row["delay_frame_ms"]
            and row["delay_damping"] < 5.0,
        ),
        (
            f"{clip}: a 5 cm one-frame pop found in {row['pop_found']}/{CASE_POP_PLACEMENTS} placements (>= 18)",
            row["pop_found"] >= 18,
        ),
        (
            f"{clip}: 5 mm white noise scores {row['noise_pops']:.2f} pops/min (<= 1) and damping "
            f"{row['noise_damping']:.2f} % (< 3 %)",
            row["noise_pops"] <= 1.0 and row["noise_damping"] < 3.0,
        ),
        (
            f"{clip}: a 0-5 cm ramp over 24 frames has no wobble value or under 2 mm ({row['ramp_wobble']:.3g})",
            bool(np.isnan(row["ramp_wobble"]) or row["ramp_wobble"] < 2.0),
        ),
        (
            f"{clip}: the truth low-passed at 10/6/3 Hz scores 0 pops, jitter <= 10 % of noise's "
            f"({jitters} %), damping "
            f"growing as the cut-off falls ({', '.join(f'{d:.1f}' for d in lows)} %)",
            all(row[f"lp{c:g}_pops"] == 0.0 and row[f"lp{c:g}_jitter_pct"] <= 10.0 for c in SMOOTHING_CUTOFFS_HZ)
            and bool(np.all(np.diff(lows) > 0)),
        ),
    ]
    glitchy = [row[f"glitchy_lp{c:g}_damping"] for c in SMOOTHING_CUTOFFS_HZ]
    checks.append(
        (
            f"{clip}: the truth with {row['glitches_injected']} injected 4 cm glitches, low-passed at 10/6/3 Hz, "
            f"scores 0 pops, jitter <= 10 % of noise's "
            f"({_per_cutoff(row, 'glitchy_lp{c}_jitter_pct', '.1f')} %), damping "
            f"growing as the cut-off falls ({', '.join(f'{d:.1f}' for d in glitchy)} %)",
            all(
                row[f"glitchy_lp{c:g}_pops"] == 0.0 and row[f"glitchy_lp{c:g}_jitter_pct"] <= 10.0
                for c in SMOOTHING_CUTOFFS_HZ
            )
            and bool(np.all(np.diff(glitchy) > 0)),
        )
    )
    if row["fps"] >= CASE_GLITCH_MIN_FPS:  # below, the table reports them (module `bench.motion.glitches`)
        checks.append(
            (
                f"{clip}: {row['glitches_found']}/{row['glitches_injected']} injected 4 cm truth glitches found; "
                f"repairing them costs jitter {row['repair_jitter']:.3f} mm, damping {row['repair_damping']:.2f} %, "
                f"{row['repair_pops']:.2f} pops/min",
                row["glitches_found"] == row["glitches_injected"]
                and row["repair_jitter"] <= 0.1 * row["noise_jitter"]
                and row["repair_damping"] < 3.0
                and row["repair_pops"] == 0.0,
            )
        )
    return checks


def case_table(bvh_paths=()) -> tuple[pd.DataFrame, list[tuple[str, bool]]]:
    """`case_row` per `case_motions` clip and rate, and every `case_checks` check."""
    rows = [case_row(label, motion) for label, motion in case_motions(bvh_paths)]
    return pd.DataFrame(rows), [check for row in rows for check in case_checks(row)]


def _per_cutoff(r: dict, key: str, fmt: str) -> str:
    return "/".join(format(r[key.format(c=f"{c:g}")], fmt) for c in SMOOTHING_CUTOFFS_HZ)


#: The case table's rows: (label, the cell of one `case_row`).
CASE_ROWS = (
    ("truth glitches found in the clip", lambda r: f"{r['glitches']}"),
    ("1-frame delay: lag ms (a frame)", lambda r: f"{r['delay_lag_ms']:.2f} ({r['delay_frame_ms']:.2f})"),
    ("1-frame delay: damping %", lambda r: f"{r['delay_damping']:.2f}"),
    ("1-frame delay: jitter mm, pops/min", lambda r: f"{r['delay_jitter']:.3f}, {r['delay_pops']:g}"),
    ("5 cm pop: found in placements", lambda r: f"{r['pop_found']}/{CASE_POP_PLACEMENTS}"),
    ("5 mm noise: pops/min", lambda r: f"{r['noise_pops']:.2f}"),
    ("5 mm noise: damping %", lambda r: f"{r['noise_damping']:.2f}"),
    ("5 mm noise: jitter mm", lambda r: f"{r['noise_jitter']:.2f}"),
    ("0-5 cm ramp, 24 frames: wobble mm", lambda r: "—" if np.isnan(r["ramp_wobble"]) else f"{r['ramp_wobble']:.2f}"),
    ("low-pass 10/6/3 Hz: pops/min", lambda r: _per_cutoff(r, "lp{c}_pops", "g")),
    ("low-pass 10/6/3 Hz: jitter % of noise's", lambda r: _per_cutoff(r, "lp{c}_jitter_pct", ".1f")),
    ("low-pass 10/6/3 Hz: damping %", lambda r: _per_cutoff(r, "lp{c}_damping", ".1f")),
    ("injected 4 cm truth glitches: found", lambda r: f"{r['glitches_found']}/{r['glitches_injected']}"),
    ("  repaired: jitter mm, damping %", lambda r: f"{r['repair_jitter']:.3f}, {r['repair_damping']:.2f}"),
    ("  repaired: pops/min", lambda r: f"{r['repair_pops']:g}"),
    ("  low-pass 10/6/3 Hz: pops/min", lambda r: _per_cutoff(r, "glitchy_lp{c}_pops", "g")),
    ("  low-pass 10/6/3 Hz: jitter % of noise's", lambda r: _per_cutoff(r, "glitchy_lp{c}_jitter_pct", ".1f")),
    ("  low-pass 10/6/3 Hz: damping %", lambda r: _per_cutoff(r, "glitchy_lp{c}_damping", ".1f")),
)


def format_cases(table: pd.DataFrame, checks: list[tuple[str, bool]], console=None) -> None:
    """Print the round-2 case table (one column per clip and rate, one row per case: `CASE_ROWS`)
    and its checks (rich)."""
    from rich.console import Console
    from rich.table import Table

    console = console or Console()
    out = Table(
        title="latency, pops at any frame rate, bands that need time, truth glitches "
        f"(5 mm noise: mean of {CASE_NOISE_DRAWS} draws; the pop: {CASE_POP_PLACEMENTS} random frames and joints)"
    )
    records = table.to_dict("records")
    out.add_column("case")
    for r in records:
        out.add_column(r["clip"], justify="right")
    for label, cell in CASE_ROWS:
        out.add_row(label, *(cell(r) for r in records))
    console.print(out)
    notes = {reason for reason in table.ramp_reason if reason}
    for reason in sorted(notes):
        console.print(f"  — wobble: {reason}")
    for text, ok in checks:
        console.print(f"  {'[green]PASS[/green]' if ok else '[red]FAIL[/red]'}  {text}")
