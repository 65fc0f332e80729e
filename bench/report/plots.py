"""The report's figures, as PNG bytes with a caption: trajectories (the seed's Figure 3), the
error spectrum per method, and the artefact metrics per observer with interval error bars.

The trajectory and spectrum plots read each job's prediction (``predictions/<job>.npz`` in the
run folder) and its dataset's ground truth; `bench.rundir.load_run` has resolved those paths
against the run folder, so a moved or copied run folder plots the same."""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..board import PRIMARY_METRIC, condition_label, observer_label
from ..results import TRACKS
from ..rundir import RunInfo
from ..statistics import condition_mask

ARTEFACT_METRICS = (
    ("drift_rms", "drift (mm)"),
    ("wobble_rms", "wobble (mm)"),
    ("jitter_rms", "jitter (mm)"),
    ("damping", "damping (%)"),
    ("pops_per_min", "pops (1/min)"),
    ("foot_slide", "foot-slide (mm/s)"),
    ("accel_error", "accel. error (m/s²)"),
)


@dataclass(frozen=True)
class Figure:
    """One figure of the report: ``figures/<name>.png`` beside the Markdown, embedded in the HTML."""

    name: str
    png: bytes
    caption: str


def _figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _job_frames(info: RunInfo):
    import pandas as pd

    return pd.DataFrame([asdict(job) for job in info.jobs])


@lru_cache(maxsize=32)
def _dataset(folder: str):
    """A dataset loaded once per report (every replicate and method of a cell shares it)."""
    from ..dataset import load_dataset

    return load_dataset(folder)


def load_pair(job: dict):
    """(gt positions [F, J, 3], prediction [F, J, 3], dataset) of one job, or None when its files
    are gone (a failed run has no prediction)."""
    pred_path = Path(job["predictions_path"])
    if not pred_path.exists() or not (Path(job["dataset_dir"]) / "manifest.json").exists():
        return None
    dataset = _dataset(str(job["dataset_dir"]))
    with np.load(pred_path) as z:
        return dataset.positions_m, z["positions_m"], dataset


def figure_trajectories(info: RunInfo) -> tuple[bytes, str] | None:
    """Seed Figure 3: one joint coordinate over time, truth and each monocular method, per box size."""
    import matplotlib.pyplot as plt

    jobs = _job_frames(info)
    if jobs.empty:
        return None
    mono = jobs[jobs["track"] == "monocular"]
    if mono.empty:
        mono = jobs
    clips = list(dict.fromkeys(mono["clip"]))
    clip = "kick" if "kick" in clips else clips[-1]
    sel = mono[
        (mono["clip"] == clip)
        & (mono["rig"] == mono[mono["clip"] == clip]["rig"].iloc[0])
        & (mono["seed"] == mono["seed"].min())
        & (mono["observer"] == "oracle")
        & (mono["sweep"] == "")
        & (mono["noise_px"] == 0)
    ]
    boxes = sorted(set(sel["box_px"]))  # one panel per box size d, noise-free
    if not boxes:
        return None
    fig, axes = plt.subplots(1, len(boxes), figsize=(5.2 * len(boxes), 3.4), sharey=True, squeeze=False)
    caption = ""
    for ax, box in zip(axes[0], boxes):
        rows = sel[sel["box_px"] == box]
        pair = next((p for p in (load_pair(r.to_dict()) for _, r in rows.iterrows()) if p is not None), None)
        if pair is None:
            continue
        gt, _, dataset = pair
        # the joint and axis that move most in this clip
        j, c = np.unravel_index(np.argmax(np.ptp(gt, axis=0)), gt.shape[1:])
        t = dataset.times_s
        ax.plot(t, gt[:, j, c], color="black", lw=2.5, label="truth")
        for _, row in rows.iterrows():
            loaded = load_pair(row.to_dict())
            if loaded is not None:
                ax.plot(t, loaded[1][:, j, c], lw=1.2, label=row["method"])
        ax.set_title(f"{clip} / {rows.iloc[0]['rig']} — {observer_label(rows.iloc[0])}", fontsize=9)
        ax.set_xlabel("time (s)")
        caption = f"{dataset.skeleton.joint_names[j]} {'xyz'[c]} (m)"
        ax.set_ylabel(caption)
    axes[0][-1].legend(fontsize=7, loc="best")
    return _figure_png(fig), (
        f"{caption} over time, truth and each monocular method, one panel per box size d (as the seed's Figure 3)"
    )


def figure_spectrum(info: RunInfo) -> tuple[bytes, str] | None:
    """Error power spectrum per method and track (Welch, mean over joints, axes and runs), mm²/Hz."""
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    jobs = _job_frames(info)
    if jobs.empty:
        return None
    tracks = [t for t in TRACKS if (jobs["track"] == t).any()]
    fig, axes = plt.subplots(1, len(tracks), figsize=(6 * len(tracks), 3.6), squeeze=False)
    for ax, track in zip(axes[0], tracks):
        for method in dict.fromkeys(jobs[jobs["track"] == track]["method"]):
            psds = []
            for _, job in jobs[(jobs["track"] == track) & (jobs["method"] == method)].iterrows():
                pair = load_pair(job.to_dict())
                if pair is None:
                    continue
                gt, pred, dataset = pair
                err = 1000.0 * (pred - gt)  # mm
                if not np.all(np.isfinite(err)) or err.shape[0] < 16:
                    continue
                f, p = welch(err.reshape(err.shape[0], -1), fs=dataset.fps, nperseg=min(32, err.shape[0]), axis=0)
                psds.append((f, p.mean(axis=1)))
            if psds:
                # runs of other lengths and frame rates have other Welch grids: one common grid up to
                # the highest Nyquist frequency, each run's PSD interpolated on it (NaN above its own)
                freqs = np.linspace(0.0, max(f[-1] for f, _ in psds), 65)
                on_grid = np.stack([np.interp(freqs, f, p, right=np.nan) for f, p in psds])
                with np.errstate(invalid="ignore"):
                    ax.semilogy(freqs, np.nanmean(on_grid, axis=0), label=method, lw=1.3)
        ax.axvspan(1.0, 6.0, color="0.9", zorder=0)
        ax.text(3.5, ax.get_ylim()[1] if ax.lines else 1, "wobble band", ha="center", va="top", fontsize=8)
        ax.set_title(f"{track}: error spectrum", fontsize=10)
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("error power (mm²/Hz)")
        if ax.lines:
            ax.legend(fontsize=7)
    return _figure_png(fig), (
        "error power spectral density per method (Welch; mean over joints, axes and runs "
        "with finite frames): low = drift, 1–6 Hz = wobble (shaded), high = jitter"
    )


def figure_artefacts(summary) -> tuple[bytes, str] | None:
    """Bars of the artefact metrics per method, one bar per condition (legend: the observer and
    its settings), with the 95 % interval over cells as error bars; one row of panels per track."""
    import matplotlib.pyplot as plt

    tracks = [t for t in TRACKS if (summary["track"] == t).any()]
    if not tracks:
        return None
    summary = summary.assign(condition=[condition_label(r) for _, r in summary.iterrows()])
    observers = list(dict.fromkeys(summary[summary["track"].isin(tracks)]["condition"]))
    width = 0.8 / len(observers)
    fig, axes = plt.subplots(
        len(tracks), len(ARTEFACT_METRICS), figsize=(3.0 * len(ARTEFACT_METRICS), 3.1 * len(tracks)), squeeze=False
    )
    for r, track in enumerate(tracks):
        sub = summary[(summary["track"] == track) & (summary["joint_group"] == "all")]
        methods = sorted(set(sub["method"]))
        for c, (metric, label) in enumerate(ARTEFACT_METRICS):
            ax = axes[r][c]
            for k, observer in enumerate(observers):
                vals = (
                    sub[(sub["metric"] == metric) & (sub["condition"] == observer)].set_index("method").reindex(methods)
                )
                mean = vals["value"].to_numpy(float)
                err = np.vstack([mean - vals["ci_low"].to_numpy(float), vals["ci_high"].to_numpy(float) - mean])
                ax.bar(
                    np.arange(len(methods)) + (k - (len(observers) - 1) / 2) * width,
                    mean,
                    width,
                    # >= 0: where every value is the same (a detector's cell), the interval's ends and the
                    # mean differ in the last bit, and matplotlib rejects a negative error bar
                    yerr=np.where(np.isfinite(err), np.maximum(err, 0.0), 0.0),
                    capsize=1.5,
                    color=f"C{k}",
                    label=observer,
                    error_kw={"lw": 0.8},
                )
            ax.set_xticks(range(len(methods)), methods, rotation=70, ha="right", fontsize=6)
            ax.set_title(f"{track}: {label}", fontsize=8)
    axes[0][-1].legend(title="condition", fontsize=6, title_fontsize=6)
    fig.tight_layout()
    return _figure_png(fig), (
        "artefact metrics per method, one bar per condition (the oracle's settings; the detectors on the "
        "rendered frames); bar = mean over cells of the replicate means, error bar = 95 % bootstrap interval "
        "over cells (none with fewer than 5 cells)"
    )


def figure_pairwise(pairs, track: str, condition: dict, metric: str = PRIMARY_METRIC) -> tuple[bytes, str] | None:
    """Heat map of the paired comparisons of one track and condition (`bench.statistics.pairwise`,
    joint group "all"): cell (row i, column j) = mean over their common cells of (i - j), in the
    metric's unit (green: the row method is better), annotated with the cells won by each and a
    star where the Holm-corrected test separates them."""
    import matplotlib.pyplot as plt

    sub = pairs[(pairs["track"] == track) & (pairs["metric"] == metric) & (pairs["joint_group"] == "all")]
    sub = sub[condition_mask(sub, condition)]
    if sub.empty:
        return None
    methods = sorted(set(sub["method_a"]) | set(sub["method_b"]))
    n = len(methods)
    diff, text = np.full((n, n), np.nan), [["" for _ in range(n)] for _ in range(n)]
    at = {m: k for k, m in enumerate(methods)}
    for r in sub.itertuples():
        i, j = at[r.method_a], at[r.method_b]
        star = "*" if np.isfinite(r.p_holm) and r.p_holm < 0.05 else ""
        diff[i, j], diff[j, i] = r.mean_diff, -r.mean_diff
        text[i][j] = f"{r.mean_diff:+.3g}{star}\n{r.wins_a}:{r.wins_b}"
        text[j][i] = f"{-r.mean_diff:+.3g}{star}\n{r.wins_b}:{r.wins_a}"
    limit = float(np.nanmax(np.abs(diff))) or 1.0
    fig, ax = plt.subplots(figsize=(1.3 * n + 2.5, 1.0 * n + 1.5))
    image = ax.imshow(diff, cmap="RdYlGn_r", vmin=-limit, vmax=limit)  # lower error is better: green below 0
    for i in range(n):
        for j in range(n):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=7)
    ax.set_xticks(range(n), methods, rotation=40, ha="right", fontsize=7)
    ax.set_yticks(range(n), methods, fontsize=7)
    ax.set_title(f"{track}: {condition_label(condition)} — {metric.upper()} row - column (mm)", fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.8)
    fig.tight_layout()
    return _figure_png(fig), (
        f"{track}, {condition_label(condition)}: paired comparison of {metric.upper()} — mean over common cells "
        "of (row - column), mm (green: the row method is better), cells won row:column, * where the sign-flip test "
        "over cells, Holm-corrected over the pairs, separates them at 5 %"
    )


def report_figures(info: RunInfo, summary, pairs=None, reference: dict | None = None) -> list[Figure]:
    """The figures of a run's report (those with something to show); with the pairwise table
    (`bench.statistics.pairwise`) and the reference condition, one paired-comparison heat map per track."""
    _dataset.cache_clear()  # datasets may have been rebuilt since the last report
    made = [
        ("trajectories", figure_trajectories(info)),
        ("spectrum", figure_spectrum(info)),
        ("artefacts", figure_artefacts(summary)),
    ]
    if pairs is not None and reference is not None:
        made += [(f"pairwise-{track}", figure_pairwise(pairs, track, reference)) for track in TRACKS]
    return [Figure(name, png, caption) for name, out in made if out is not None for png, caption in [out]]
