"""The report's figures, as PNG bytes with a caption: trajectories (the seed's Figure 3), the
error spectrum per method, and the artefact metrics per observer with interval error bars.

Every figure is drawn to be read on the HTML page at its natural width (at most ~1250 px, the
page's column at a 1400 px window): fonts of `FONT_PT` at `DPI` (12-17 px), one legend per figure
(a heat map: its colour bar), a caption that states its panel count. `make_figure` records those
counts and the smallest font with the PNG (`Figure`), and the page carries them as ``data-``
attributes, so the browser test checks them against what the browser shows.

The trajectory and spectrum plots read each job's prediction (``predictions/<job>.npz`` in the
run folder) and its dataset's ground truth; `bench.rundir.load_run` has resolved those paths
against the run folder, so a moved or copied run folder plots the same."""

from __future__ import annotations

import io
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..board import PRIMARY_METRIC, condition_label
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


#: Resolution of every figure (dots per inch): a figure's pixels are its inches x DPI, and a font of
#: s pt is s x DPI / 72 px tall at the figure's natural size.
DPI = 110
#: Font sizes (pt) of the figures' text: at `DPI`, 10 pt is 15 px, the page's body text is 16 px, and
#: the smallest (`FONT_PT["note"]`, the heat map's cell labels) is 12 px where a figure is shown at
#: its natural width (every figure here is at most ~1250 px wide: the page's column at 1400 px).
FONT_PT = {"title": 11, "label": 11, "tick": 10, "legend": 10, "note": 9}
#: The colours and line styles of the methods: each method keeps its own across panels and figures.
LINE_STYLES = ("-", "--", ":", "-.", (0, (5, 1, 1, 1, 1, 1)), (0, (8, 2)))
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*")


@dataclass(frozen=True)
class Figure:
    """One figure of the report: ``figures/<name>.png`` beside the Markdown, embedded in the HTML,
    with what a reader of the page can check without looking at the image (the HTML carries them
    as ``data-`` attributes of the ``<figure>``)."""

    name: str
    png: bytes
    caption: str
    panels: int  # plotting panels (axes that are shown, colour bars not counted)
    legends: int  # legends (the figure's own and every panel's)
    colorbars: int  # colour bars (a heat map's key)
    min_font_px: float  # the smallest text in the image, px, at its natural size
    width_px: int  # the PNG's natural size, px
    height_px: int


def _png_size(png: bytes) -> tuple[int, int]:
    """(width, height) px of a PNG, from its IHDR chunk (bytes 16-24, big-endian)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG: its first 8 bytes are not the PNG signature")
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


def make_figure(fig, name: str, caption: str) -> Figure:
    """A matplotlib figure as a `Figure`: its PNG (`DPI`, cropped to what is drawn) and its
    counts: panels, legends, colour bars, and the smallest font of its shown text in px
    (points x `DPI` / 72; cropping does not scale, so this is the size at the PNG's natural width)."""
    import matplotlib.pyplot as plt
    from matplotlib.text import Text

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")  # draws: the texts below are those drawn
    shown = [ax for ax in fig.axes if ax.get_visible()]
    colorbars = sum(ax.get_label() == "<colorbar>" for ax in shown)
    panels = sum(ax.get_label() != "<colorbar>" and ax.axison for ax in shown)
    legends = len(fig.legends) + sum(ax.get_legend() is not None for ax in shown)
    sizes = [
        t.get_fontsize()
        for t in fig.findobj(Text)
        if t.get_visible() and t.get_text().strip() and (t.axes is None or t.axes.get_visible())
    ]
    plt.close(fig)
    png = buf.getvalue()
    width_px, height_px = _png_size(png)
    return Figure(
        name=name,
        png=png,
        caption=caption,
        panels=int(panels),
        legends=int(legends),
        colorbars=int(colorbars),
        min_font_px=float(min(sizes)) * DPI / 72.0 if sizes else float("nan"),
        width_px=width_px,
        height_px=height_px,
    )


def _pyplot():
    """matplotlib.pyplot on the Agg backend (files, no display)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _rc():
    """The figures' font sizes (`FONT_PT`) as a matplotlib rc context."""
    return _pyplot().rc_context(
        {
            "font.size": FONT_PT["label"],
            "axes.titlesize": FONT_PT["title"],
            "axes.labelsize": FONT_PT["label"],
            "xtick.labelsize": FONT_PT["tick"],
            "ytick.labelsize": FONT_PT["tick"],
            "legend.fontsize": FONT_PT["legend"],
            "legend.title_fontsize": FONT_PT["legend"],
            "figure.titlesize": FONT_PT["title"],
        }
    )


def _panels(n: int, what: str) -> str:
    """``3 panels`` / ``1 panel``: the count a caption states (the browser test checks it against the figure)."""
    return f"{n} panel{'s' if n != 1 else ''}, {what}" if what else f"{n} panel{'s' if n != 1 else ''}"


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


def _trajectory_jobs(jobs):
    """The monocular, noise-free oracle runs of one clip, rig and seed the trajectory figure plots:
    those of the main matrix or of the sweep with the most box sizes d (a ``box_px`` sweep, where
    the main matrix has fewer: the quick preset's has d = 1 px only; a tie goes to the main matrix)."""
    mono = jobs[jobs["track"] == "monocular"]
    if mono.empty:
        mono = jobs
    mono = mono[(mono["observer"] == "oracle") & (mono["noise_px"] == 0)]
    groups = [g for _, g in mono.groupby("sweep", sort=True)]
    if not groups:
        return None
    group = max(groups, key=lambda g: (g["box_px"].nunique(), g["sweep"].iloc[0] == ""))
    clips = list(dict.fromkeys(group["clip"]))
    clip = "kick" if "kick" in clips else clips[-1]
    group = group[group["clip"] == clip]
    return group[(group["rig"] == group["rig"].iloc[0]) & (group["seed"] == group["seed"].min())]


def figure_trajectories(info: RunInfo) -> Figure | None:
    """Seed Figure 3: one joint coordinate over time, truth and each monocular method, one panel per
    box size d (`_trajectory_jobs`). Each method keeps its colour, line style and markers in every
    panel, so a curve under another's stays visible; the caption names the methods whose curves lie
    within 1 cm of each other throughout."""
    import matplotlib.pyplot as plt

    jobs = _job_frames(info)
    if jobs.empty:
        return None
    sel = _trajectory_jobs(jobs)
    if sel is None or sel.empty:
        return None
    loaded = [(r, load_pair(r.to_dict())) for _, r in sel.iterrows()]
    loaded = [(r, p) for r, p in loaded if p is not None]
    boxes = sorted({float(r["box_px"]) for r, _ in loaded})
    if not boxes:
        return None
    methods = list(dict.fromkeys(r["method"] for r, _ in loaded))
    gt, _, dataset = loaded[0][1]
    j, c = np.unravel_index(np.argmax(np.ptp(gt, axis=0)), gt.shape[1:])  # the joint and axis that move most
    t = dataset.times_s
    every = max(1, len(t) // 8)
    with _rc():
        fig, axes = plt.subplots(
            1, len(boxes), figsize=(min(11.0, 4.0 * len(boxes) + 1.0), 3.6), sharey=True, squeeze=False
        )
        curves = {}  # (box, method) -> the coordinate over time, m
        for ax, box in zip(axes[0], boxes):
            ax.plot(t, gt[:, j, c], color="black", lw=4.0, alpha=0.35, label="truth")
            for r, (_, pred, _) in loaded:
                if float(r["box_px"]) != box:
                    continue
                k = methods.index(r["method"])
                curves[box, r["method"]] = pred[:, j, c]
                ax.plot(
                    t,
                    pred[:, j, c],
                    color=f"C{k}",
                    lw=1.6,
                    ls=LINE_STYLES[k % len(LINE_STYLES)],
                    marker=MARKERS[k % len(MARKERS)],
                    ms=5,
                    markevery=(k % every, every),  # staggered: coinciding curves still show each marker
                    label=r["method"],
                )
            ax.set_title(f"d = {box:g} px")
            ax.set_xlabel("time (s)")
        coordinate = f"{dataset.skeleton.joint_names[j]} {'xyz'[c]} (m)"
        axes[0][0].set_ylabel(coordinate)
        handles, labels = axes[0][0].get_legend_handles_labels()
        fig.tight_layout()
        fig.legend(handles, labels, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=min(5, len(labels)))
        close = []
        for a in range(len(methods)):
            for b in range(a + 1, len(methods)):
                gaps = [
                    np.nanmax(np.abs(curves[box, methods[a]] - curves[box, methods[b]]))
                    for box in boxes
                    if (box, methods[a]) in curves and (box, methods[b]) in curves
                ]
                if gaps and max(gaps) < 0.01:
                    close.append(f"{methods[a]} and {methods[b]} (at most {1000 * max(gaps):.1f} mm apart)")
        r0 = loaded[0][0]
        source = f"the {r0['sweep']} sweep" if r0["sweep"] else "the main matrix"
        caption = (
            f"{coordinate} over time on {r0['clip']} / {r0['rig']} (camera {r0['camera_label']}, noise 0 px, seed "
            f"{int(r0['seed'])}), truth (thick grey) and each monocular method: "
            f"{_panels(len(boxes), 'one per box size d (' + ', '.join(f'{b:g}' for b in boxes) + ' px, ' + source)}), "
            "as the seed's Figure 3; each method keeps its colour, line style and markers in every panel"
            + (f"; curves that overlap: {'; '.join(close)}" if close else "")
        )
        return make_figure(fig, "trajectories", caption)


def figure_spectrum(info: RunInfo) -> Figure | None:
    """Error power spectrum per method and track (Welch, mean over joints, axes and runs), mm²/Hz:
    one panel per track, one legend for both (a method keeps its colour)."""
    import matplotlib.pyplot as plt
    from scipy.signal import welch

    jobs = _job_frames(info)
    if jobs.empty:
        return None
    tracks = [t for t in TRACKS if (jobs["track"] == t).any()]
    methods = list(dict.fromkeys(jobs["method"]))
    with _rc():
        fig, axes = plt.subplots(1, len(tracks), figsize=(5.4 * len(tracks), 3.8), squeeze=False)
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
                    k = methods.index(method)
                    with np.errstate(invalid="ignore"):
                        ax.semilogy(
                            freqs,
                            np.nanmean(on_grid, axis=0),
                            label=method,
                            lw=1.5,
                            color=f"C{k % 10}",
                            ls=LINE_STYLES[k % len(LINE_STYLES)],
                        )
            ax.axvspan(1.0, 6.0, color="0.9", zorder=0)
            ax.text(3.5, ax.get_ylim()[1] if ax.lines else 1, "wobble band", ha="center", va="top")
            ax.set_title(f"{track}: error spectrum")
            ax.set_xlabel("frequency (Hz)")
            ax.set_ylabel("error power (mm²/Hz)")
        fig.tight_layout()
        handles = {}
        for ax in axes[0]:
            handles.update(zip(*reversed(ax.get_legend_handles_labels())))
        if handles:
            fig.legend(
                list(handles.values()),
                list(handles),
                loc="lower center",
                bbox_to_anchor=(0.5, 1.0),
                ncol=min(4, len(handles)),
            )
        caption = (
            "error power spectral density per method (Welch; mean over joints, axes and runs with finite frames), "
            f"{_panels(len(tracks), 'one per track (' + ', '.join(tracks) + ')')}, one legend for both: "
            "low = drift, 1–6 Hz = wobble (shaded), high = jitter"
        )
        return make_figure(fig, "spectrum", caption)


def figure_artefacts(summary) -> Figure | None:
    """Horizontal bars of the artefact metrics per method, one bar per condition (the observer and its
    settings; one legend for the figure), with the 95 % interval over cells as error bars: one panel per
    (track, metric with a value), each track's panels in rows of up to 4, method names on the left
    of each row, horizontal. A metric no method of a track has a value in is left out (the caption names it)."""
    import matplotlib.pyplot as plt

    tracks = [t for t in TRACKS if (summary["track"] == t).any()]
    if not tracks:
        return None
    summary = summary[summary["joint_group"] == "all"]
    summary = summary.assign(condition=[condition_label(r) for _, r in summary.iterrows()])
    observers = list(dict.fromkeys(summary[summary["track"].isin(tracks)]["condition"]))
    labels = dict(ARTEFACT_METRICS)
    shown, empty = {}, []  # track -> metrics with a value; "track: metric" left out
    for track in tracks:
        sub = summary[summary["track"] == track]
        shown[track] = [
            m for m, _ in ARTEFACT_METRICS if np.isfinite(sub.loc[sub["metric"] == m, "value"].to_numpy(float)).any()
        ]
        empty += [f"{track}: {labels[m]}" for m, _ in ARTEFACT_METRICS if m not in shown[track]]
    tracks = [t for t in tracks if shown[t]]
    if not tracks:
        return None
    most = max(len(shown[t]) for t in tracks)
    cols = int(np.ceil(most / np.ceil(most / 4)))  # up to 4 a row, the rows as even as they go (5: 3 + 2)
    layout = [(t, shown[t][i : i + cols]) for t in tracks for i in range(0, len(shown[t]), cols)]  # figure rows
    per_method_in = 0.42 * max(1.0, len(observers) / 3)  # inches of a method's group of bars
    heights = [per_method_in * summary.loc[summary["track"] == t, "method"].nunique() + 0.9 for t, _ in layout]
    width = 0.8 / len(observers)
    with _rc():
        fig, axes = plt.subplots(
            len(layout),
            cols,
            figsize=(11.0, sum(heights)),
            squeeze=False,
            gridspec_kw={"height_ratios": heights},
        )
        for r, (track, metrics) in enumerate(layout):
            sub = summary[summary["track"] == track]
            methods = sorted(set(sub["method"]))
            y = np.arange(len(methods))
            for c in range(cols):
                ax = axes[r][c]
                if c >= len(metrics):
                    ax.set_visible(False)
                    continue
                metric = metrics[c]
                for k, observer in enumerate(observers):
                    vals = (
                        sub[(sub["metric"] == metric) & (sub["condition"] == observer)]
                        .set_index("method")
                        .reindex(methods)
                    )
                    mean = vals["value"].to_numpy(float)
                    err = np.vstack([mean - vals["ci_low"].to_numpy(float), vals["ci_high"].to_numpy(float) - mean])
                    ax.barh(
                        y + (k - (len(observers) - 1) / 2) * width,
                        mean,  # NaN: no bar (not run in that condition)
                        width,
                        # >= 0: where every value is the same (a detector's cell), the interval's ends and the
                        # mean differ in the last bit, and matplotlib rejects a negative error bar
                        xerr=np.where(np.isfinite(err), np.maximum(err, 0.0), 0.0),
                        capsize=1.5,
                        color=f"C{k}",
                        label=observer,
                        error_kw={"lw": 0.8},
                    )
                    zero = mean == 0  # a bar of length 0 shows nothing: a tick at 0 tells it from "not run"
                    ax.plot(
                        np.zeros(zero.sum()),
                        (y + (k - (len(observers) - 1) / 2) * width)[zero],
                        ls="none",
                        marker="|",
                        ms=9,
                        mew=2.5,
                        color=f"C{k}",
                        label="_zero",
                    )
                ax.set_yticks(y, methods if c == 0 else [""] * len(methods))
                ax.invert_yaxis()  # the first method on top, as in the tables
                ax.use_sticky_edges = False  # a margin left of 0: the ticks of the zeros clear the frame
                ax.margins(x=0.04)
                ax.set_title(f"{track}: {labels[metric]}")
                ax.grid(axis="x", color="0.9")
        fig.tight_layout()
        handles, names = axes[0][0].get_legend_handles_labels()
        fig.legend(
            handles,
            names,
            title="condition (one bar each)",
            loc="lower center",
            bbox_to_anchor=(0.5, 1.0),
            ncol=min(4, len(names)),
        )
        panels = sum(len(m) for _, m in layout)
        caption = (
            f"artefact metrics per method, {_panels(panels, 'one per track and metric')}; one bar per condition "
            "(the oracle's settings; the detectors on the rendered frames; one legend, above): bar = mean over cells "
            "of the replicate means, error bar = 95 % bootstrap interval over cells (none with fewer than 5 cells); "
            "a value of 0 is a short tick at 0; no bar and no tick: the method was not run in that condition"
            + (f"; left out, no method has a value: {', '.join(empty)}" if empty else "")
        )
        return make_figure(fig, "artefacts", caption)


def figure_pairwise(pairs, track: str, condition: dict, metric: str = PRIMARY_METRIC) -> Figure | None:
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
    with _rc():
        fig, ax = plt.subplots(figsize=(1.4 * n + 3.0, 1.1 * n + 1.6))
        image = ax.imshow(diff, cmap="RdYlGn_r", vmin=-limit, vmax=limit)  # lower error is better: green below 0
        for i in range(n):
            for j in range(n):
                ax.text(j, i, text[i][j], ha="center", va="center", fontsize=FONT_PT["note"])
        ax.set_xticks(range(n), methods, rotation=40, ha="right")
        ax.set_yticks(range(n), methods)
        ax.set_title(f"{track}: {condition_label(condition)} — {metric.upper()} row - column (mm)")
        fig.colorbar(image, ax=ax, shrink=0.8)
        fig.tight_layout()
        caption = (
            f"{track}, {condition_label(condition)}: paired comparison of {metric.upper()} ({_panels(1, '')}, its key "
            "the colour bar) — mean over common cells of (row - column), mm (green: the row method is better), cells "
            "won row:column, * where the sign-flip test over cells, Holm-corrected over the pairs, separates them "
            "at 5 %"
        )
        return make_figure(fig, f"pairwise-{track}", caption)


def report_figures(info: RunInfo, summary, pairs=None, reference: dict | None = None, curve_table=None) -> list[Figure]:
    """The figures of a run's report (those with something to show); with the pairwise table
    (`bench.statistics.pairwise`) and the reference condition, one paired-comparison heat map per
    track; with the sweeps' curve table (`bench.sweeps.curves`), one figure per sweep."""
    _dataset.cache_clear()  # datasets may have been rebuilt since the last report
    jobs = [(figure_trajectories, (info,)), (figure_spectrum, (info,)), (figure_artefacts, (summary,))]
    if pairs is not None and reference is not None:
        jobs += [(figure_pairwise, (pairs, track, reference)) for track in TRACKS]
    if curve_table is not None:
        from .curves import sweep_figures

        jobs.append((sweep_figures, (curve_table,)))
    made = []
    for result in _drawn(jobs):
        made += result if isinstance(result, list) else [result]
    return [fig for fig in made if fig is not None]


def _drawn(jobs: list[tuple]) -> list:
    """Each ``(function, args)`` job's result, in order. The figures are independent and matplotlib
    draws on one thread, so where this process may use several cores they are drawn in a pool of
    processes, one per core (the quick run's figures: about 6 s one after another)."""
    import concurrent.futures as cf

    from ..cores import pool_context, usable_cores

    workers = min(usable_cores(), len(jobs))
    if workers < 2:
        return [function(*args) for function, args in jobs]
    _pyplot()  # imported once here: a forked worker starts with it (about 0.5 s each otherwise)
    with cf.ProcessPoolExecutor(workers, mp_context=pool_context()) as pool:
        futures = [pool.submit(function, *args) for function, args in jobs]
        return [future.result() for future in futures]
