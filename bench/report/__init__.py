"""Leaderboard reports from a run folder: Markdown + one self-contained HTML file + plots.

`build_report(run_dir, out_dir)` writes ``leaderboard.md`` (figures beside it in
``figures/``) and ``leaderboard.html`` (the same, images embedded as data URIs):

- one table per track (monocular, multi-view): methods ranked by the primary metric
  (MPJPE, mm, mean over clips, rigs, observer levels and replicates) with its 95 %
  bootstrap interval, ranks as the ranges the intervals allow, every column with its unit
  and interval, the best mean per column marked, and the stability column (median over
  cells of the replicate SD of MPJPE, mm);
- a per-clip breakdown of the primary metric;
- plots: a joint coordinate over time for the truth and each method at several box
  sizes d (as the seed's Figure 3), the error spectrum per method (where jitter and
  wobble live), bar charts of the artefact metrics per observer with interval error bars;
- "worst moments": the largest pops with clip, time and joint.
"""

from __future__ import annotations

import base64
import html
import io
import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..atomic import atomic_path, atomic_write_text
from ..plugins import MIN_COVERAGE_PCT
from ..results import (COLUMN_NOTES, COMPACT_COLUMNS, MARKER_QUALITY, PRIMARY_METRIC, STABILITY_HEADER, TRACKS,
                       detector_quality, format_value, leaderboard, load_run, observer_comparison, summarize)

ARTEFACT_METRICS = (("drift_rms", "drift (mm)"), ("wobble_rms", "wobble (mm)"), ("jitter_rms", "jitter (mm)"),
                    ("damping", "damping (%)"), ("pops_per_min", "pops (1/min)"), ("foot_slide", "foot-slide (mm/s)"),
                    ("accel_error", "accel. error (m/s²)"))


_fmt = format_value


def _best_mask(table, higher_better: dict) -> np.ndarray:
    """bool[rows, cols]: the best value of each column (ties all marked)."""
    vals = table.to_numpy(float)
    mask = np.zeros(vals.shape, dtype=bool)
    for k, metric in enumerate(table.columns):
        col = vals[:, k]
        if not np.isfinite(col).any():
            continue
        best = np.nanmax(col) if higher_better.get(metric, False) else np.nanmin(col)
        mask[:, k] = np.isclose(col, best, rtol=1e-12, atol=0)
    return mask


# --------------------------------------------------------------------------- figures

def _figure_png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return buf.getvalue()


def _job_frames(info: dict):
    import pandas as pd

    return pd.DataFrame(info.get("jobs", []))


@lru_cache(maxsize=32)
def _dataset(folder: str):
    """A dataset loaded once per report (every replicate and method of a cell shares it)."""
    from ..dataset import load_dataset

    return load_dataset(folder)


def _load_pair(job: dict):
    """(gt positions [F, J, 3], prediction [F, J, 3], dataset) of one job, or None when files are gone."""
    pred_path = Path(job["predictions_path"])
    if not pred_path.exists() or not (Path(job["dataset_dir"]) / "manifest.json").exists():
        return None
    dataset = _dataset(str(job["dataset_dir"]))
    with np.load(pred_path) as z:
        return dataset.positions_m, z["positions_m"], dataset


def figure_trajectories(info: dict) -> tuple[bytes, str] | None:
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
    sel = mono[(mono["clip"] == clip) & (mono["rig"] == mono[mono["clip"] == clip]["rig"].iloc[0])
               & (mono["seed"] == mono["seed"].min()) & mono["level"].str.contains("noise 0px")]
    levels = list(dict.fromkeys(sel["level"]))
    if not levels:
        return None
    fig, axes = plt.subplots(1, len(levels), figsize=(5.2 * len(levels), 3.4), sharey=True, squeeze=False)
    caption = ""
    for ax, level in zip(axes[0], levels):
        rows = sel[sel["level"] == level]
        pair = _load_pair(rows.iloc[0].to_dict())
        if pair is None:
            continue
        gt, _, dataset = pair
        # the joint and axis that move most in this clip
        j, c = np.unravel_index(np.argmax(np.ptp(gt, axis=0)), gt.shape[1:])
        t = dataset.times_s
        ax.plot(t, gt[:, j, c], color="black", lw=2.5, label="truth")
        for _, row in rows.iterrows():
            loaded = _load_pair(row.to_dict())
            if loaded is not None:
                ax.plot(t, loaded[1][:, j, c], lw=1.2, label=row["method"])
        ax.set_title(f"{clip} / {rows.iloc[0]['rig']} — {level}", fontsize=9)
        ax.set_xlabel("time (s)")
        caption = f"{dataset.skeleton.joint_names[j]} {'xyz'[c]} (m)"
        ax.set_ylabel(caption)
    axes[0][-1].legend(fontsize=7, loc="best")
    return _figure_png(fig), (f"{caption} over time, truth and each monocular method, one panel per box size d "
                              f"(as the seed's Figure 3)")


def figure_spectrum(info: dict) -> tuple[bytes, str] | None:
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
                pair = _load_pair(job.to_dict())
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
        ax.legend(fontsize=7)
    return _figure_png(fig), ("error power spectral density per method (Welch; mean over joints, axes and runs "
                              "with finite frames): low = drift, 1–6 Hz = wobble (shaded), high = jitter")


def figure_artefacts(summary) -> tuple[bytes, str] | None:
    """Bars of the artefact metrics per method, one bar per observer (legend), with the 95 %
    interval as error bars; one row of panels per track."""
    import matplotlib.pyplot as plt

    tracks = [t for t in TRACKS if (summary["track"] == t).any()]
    if not tracks:
        return None
    observers = sorted(set(summary[summary["track"].isin(tracks)]["observer"]))
    width = 0.8 / len(observers)
    fig, axes = plt.subplots(len(tracks), len(ARTEFACT_METRICS), figsize=(3.0 * len(ARTEFACT_METRICS),
                                                                          3.1 * len(tracks)), squeeze=False)
    for r, track in enumerate(tracks):
        sub = summary[(summary["track"] == track) & (summary["group"] == "all")]
        methods = sorted(set(sub["method"]))
        for c, (metric, label) in enumerate(ARTEFACT_METRICS):
            ax = axes[r][c]
            for k, observer in enumerate(observers):
                vals = (sub[(sub["metric"] == metric) & (sub["observer"] == observer)]
                        .set_index("method").reindex(methods))
                mean = vals["value"].to_numpy(float)
                err = np.vstack([mean - vals["ci_low"].to_numpy(float), vals["ci_high"].to_numpy(float) - mean])
                ax.bar(np.arange(len(methods)) + (k - (len(observers) - 1) / 2) * width, mean, width,
                       yerr=np.where(np.isfinite(err), err, 0.0), capsize=1.5, color=f"C{k}", label=observer,
                       error_kw={"lw": 0.8})
            ax.set_xticks(range(len(methods)), methods, rotation=70, ha="right", fontsize=6)
            ax.set_title(f"{track}: {label}", fontsize=8)
    axes[0][-1].legend(title="observer", fontsize=6, title_fontsize=6)
    fig.tight_layout()
    return _figure_png(fig), ("artefact metrics per method, one bar per observer (oracle boxes; marker detector on "
                              "rendered frames); bar = mean over clips, rigs, observer levels and replicates, "
                              "error bar = 95 % bootstrap interval")


def worst_moments(df, top: int = 10):
    """The largest pops: one row per run, its largest per-joint jump of the error (mm) with
    clip, rig, observer level, method, time (s) and joint, largest first."""
    pops = df[(df["metric"] == "pop_max_jump") & (df["group"] == "all") & (df["status"] == "ok")]
    pops = pops.sort_values(["value", "method"], ascending=[False, True]).head(top)
    out = []
    for _, row in pops.iterrows():
        detail = json.loads(row["detail"]) if row["detail"] else {}
        out.append({"clip": row["clip"], "rig": row["rig"], "level": row["level"], "method": row["method"],
                    "time_s": detail.get("time_s", float("nan")), "joint": detail.get("joint", "?"),
                    "jump_mm": row["value"]})
    return out


# --------------------------------------------------------------------------- documents

def _html_table(title: str, css: str, header: list[str], rows: list[list[str]], level: int = 3) -> str:
    return (f"<h{level}>{html.escape(title)}</h{level}><table class=\"{css}\"><thead><tr>"
            + "".join(f"<th>{html.escape(h)}</th>" for h in header) + "</tr></thead><tbody>"
            + "".join("<tr>" + "".join((f'<td class="name">{html.escape(c)}</td>' if k == 0 else f"<td>{c}</td>")
                                       for k, c in enumerate(r)) + "</tr>" for r in rows) + "</tbody></table>")


def _tables(df):
    summary = summarize(df)
    higher = dict(zip(summary["metric"], summary["higher_is_better"]))
    return summary, higher


def build_report(run_dir: str | Path, out_dir: str | Path = "reports") -> list[Path]:
    """Write leaderboard.md (+ figures/) and leaderboard.html into out_dir; returns their paths."""
    df, info = load_run(run_dir)
    _dataset.cache_clear()  # datasets may have been rebuilt since the last report
    out = Path(out_dir)
    summary, higher = _tables(df)
    headers = dict(COMPACT_COLUMNS)
    figures = [f for f in (("trajectories", figure_trajectories(info)), ("spectrum", figure_spectrum(info)),
                           ("artefacts", figure_artefacts(summary))) if f[1] is not None]
    for name, (png, _) in figures:
        with atomic_path(out / "figures" / f"{name}.png") as tmp:
            tmp.write_bytes(png)
    title = f"mocapbench leaderboard — preset {info.get('preset', '?')}"
    seeds = info.get("config", {}).get("seeds", [])
    intro = (f"{len(info.get('jobs', []))} method runs over clips {', '.join(info.get('config', {}).get('clips', []))}; "
             f"rigs {', '.join(info.get('config', {}).get('rigs', []))}; oracle observers "
             f"({'; '.join(sorted(set(df['level'])))}); {len(seeds)} replicates (seeds {seeds}) per cell. "
             f"Ranked by {PRIMARY_METRIC.upper()} (mm, world coordinates, lower is better). Every value is the mean "
             f"over clips, rigs, observer levels and replicates of the successful runs, with its 95 % bootstrap "
             f"interval (MPJPE as [low, high], the other columns as ± half its width). A rank is the range of ranks "
             f"the intervals allow: methods whose intervals overlap share ranks, and a method that answers fewer than "
             f"{MIN_COVERAGE_PCT:g} % of the frames ranks after every method that answers more. Stability is the median over cells "
             f"of the replicate standard deviation of MPJPE (mm): how far an answer moves when only the noise draw "
             f"or a sub-pixel placement changes. **Bold** marks the best mean per column.")
    md = [f"# {title}", "", intro, ""]
    body = [f"<h1>{html.escape(title)}</h1>", f"<p>{html.escape(intro).replace('**Bold**', '<b>Bold</b>')}</p>"]
    notes = [(headers[m], COLUMN_NOTES[m]) for m, _ in COMPACT_COLUMNS if m in COLUMN_NOTES]
    notes.append((STABILITY_HEADER, "median over cells of the replicate standard deviation of MPJPE, mm"))
    md += ["Columns:", ""] + [f"- **{h}**: {text}" for h, text in notes] + [""]
    body.append('<ul class="columns">' + "".join(f"<li><b>{html.escape(h)}</b>: {html.escape(text)}</li>"
                                                for h, text in notes) + "</ul>")
    for track in TRACKS:
        board = leaderboard(summary, track)
        if board.empty:
            continue
        table = board.mean
        best = _best_mask(table, higher)
        cols = [headers[m] for m in table.columns] + [STABILITY_HEADER]
        md += [f"## {track} track", "", "| rank | method | " + " | ".join(cols) + " |",
               "|---|---|" + "---|" * len(cols)]
        rows_html = []
        for k, method in enumerate(board.methods):
            cells = [board.cell(method, m) for m in table.columns]
            stability = _fmt(board.stability_mm[method])
            rank = board.rank_label(method)
            md.append(f"| {rank} | {method} | " + " | ".join(f"**{c}**" if b else c for c, b in zip(cells, best[k]))
                      + f" | {stability} |")
            tds = "".join(f'<td class="{"best" if b else ""}">{"<b>" + c + "</b>" if b else c}</td>'
                          for c, b in zip(cells, best[k]))
            rows_html.append(f'<tr class="method-row" data-method="{html.escape(method)}"><td>{rank}</td>'
                             f'<td class="name">{html.escape(method)}</td>{tds}<td>{stability}</td></tr>')
        md.append("")
        body.append(f'<h2>{track} track</h2><table class="leaderboard" data-track="{track}"><thead><tr><th>rank</th>'
                    f"<th>method</th>" + "".join(f"<th>{html.escape(c)}</th>" for c in cols)
                    + "</tr></thead><tbody>" + "".join(rows_html) + "</tbody></table>")
        # per-clip breakdown of the primary metric
        ok = df[(df["track"] == track) & (df["metric"] == PRIMARY_METRIC) & (df["group"] == "all")
                & (df["status"] == "ok")]
        if not ok.empty:
            per_clip = ok.pivot_table(index="method", columns="clip", values="value", aggfunc="mean")
            per_clip = per_clip.reindex(board.methods)
            md += [f"{track}: MPJPE (mm) per clip", "", "| method | " + " | ".join(per_clip.columns) + " |",
                   "|---|" + "---|" * len(per_clip.columns)]
            md += [f"| {m} | " + " | ".join(_fmt(v) for v in r.to_numpy(float)) + " |" for m, r in per_clip.iterrows()]
            md.append("")
            body.append(f"<h3>{track}: MPJPE (mm) per clip</h3><table class=\"per-clip\"><thead><tr><th>method</th>"
                        + "".join(f"<th>{html.escape(c)}</th>" for c in per_clip.columns) + "</tr></thead><tbody>"
                        + "".join(f'<tr><td class="name">{html.escape(m)}</td>' + "".join(f"<td>{_fmt(v)}</td>" for v in
                                                                           r.to_numpy(float)) + "</tr>"
                                  for m, r in per_clip.iterrows()) + "</tbody></table>")
        versus = observer_comparison(df, track)
        if not versus.empty:
            title_v = f"{track}: MPJPE (mm), oracle 1-px boxes vs the marker detector on rendered frames"
            cols_v = ["oracle mm", "detector mm", "cost mm"]
            md += [title_v, "", "| method | " + " | ".join(cols_v) + " |", "|---|" + "---|" * len(cols_v)]
            md += [f"| {m} | " + " | ".join(_fmt(v) for v in r.to_numpy(float)) + " |" for m, r in versus.iterrows()]
            md.append("")
            body.append(_html_table(title_v, "observers", ["method"] + cols_v,
                                    [[m] + [_fmt(v) for v in r.to_numpy(float)] for m, r in versus.iterrows()]))
    quality = detector_quality(df)
    if not quality.empty:
        cols_q = [f"{m.removeprefix('detection_').replace('_', ' ')} ({MARKER_QUALITY[m][1]})" for m in quality.columns]
        md += ["## Marker detector vs ground-truth projections", "", "| clip / rig | " + " | ".join(cols_q) + " |",
               "|---|" + "---|" * len(cols_q)]
        md += [f"| {c} / {r} | " + " | ".join(_fmt(v) for v in row.to_numpy(float)) + " |"
               for (c, r), row in quality.iterrows()]
        md.append("")
        body.append(_html_table("Marker detector vs ground-truth projections", "detector", ["clip / rig"] + cols_q,
                                [[f"{c} / {r}"] + [_fmt(v) for v in row.to_numpy(float)]
                                 for (c, r), row in quality.iterrows()], level=2))
    failed = df[df["status"] == "failed"]
    if not failed.empty:
        md += ["## Failed runs", "", "| method | clip | rig | level | reason |", "|---|---|---|---|---|"]
        md += [f"| {r.method} | {r.clip} | {r.rig} | {r.level} | {r.reason} |" for r in failed.itertuples()]
        md.append("")
        body.append("<h2>Failed runs</h2><table><tr><th>method</th><th>clip</th><th>rig</th><th>level</th>"
                    "<th>reason</th></tr>" + "".join(
                        f"<tr><td>{html.escape(r.method)}</td><td>{r.clip}</td><td>{r.rig}</td><td>{r.level}</td>"
                        f"<td>{html.escape(r.reason)}</td></tr>" for r in failed.itertuples()) + "</table>")
    moments = worst_moments(df)
    if moments:
        md += ["## Worst moments (largest pops)", "", "| jump (mm) | method | clip | rig | observer | time (s) | joint |",
               "|---|---|---|---|---|---|---|"]
        md += [f"| {m['jump_mm']:.0f} | {m['method']} | {m['clip']} | {m['rig']} | {m['level']} | {m['time_s']:.2f} | "
               f"{m['joint']} |" for m in moments]
        md.append("")
        body.append("<h2>Worst moments (largest pops)</h2><table><tr><th>jump (mm)</th><th>method</th><th>clip</th>"
                    "<th>rig</th><th>observer</th><th>time (s)</th><th>joint</th></tr>" + "".join(
                        f"<tr><td>{m['jump_mm']:.0f}</td><td>{html.escape(m['method'])}</td><td>{m['clip']}</td>"
                        f"<td>{m['rig']}</td><td>{m['level']}</td><td>{m['time_s']:.2f}</td><td>{m['joint']}</td></tr>"
                        for m in moments) + "</table>")
    for name, (png, caption) in figures:
        md += [f"![{caption}](figures/{name}.png)", "", f"*{caption}*", ""]
        body.append(f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,'
                    f'{base64.b64encode(png).decode()}"><figcaption>{html.escape(caption)}</figcaption></figure>')
    versions = ", ".join(f"{k} {v}" for k, v in info.get("versions", {}).items())
    md += [f"Versions: {versions}."]
    body.append(f"<p class=\"meta\">Versions: {html.escape(versions)}.</p>")
    page = ("<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>" + html.escape(title) + "</title><style>"
            "body{font-family:sans-serif;margin:2em;max-width:1400px;color:#222;background:#fff}"
            "table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #ccc;padding:4px 8px;text-align:right}"
            "td.name{text-align:left}td.best{background:#e3f4e1}"
            "figure img{max-width:100%}figcaption{font-style:italic;font-size:90%}.meta{color:#777;font-size:85%}"
            "</style></head><body>" + "".join(body) + "</body></html>")
    md_path, html_path = out / "leaderboard.md", out / "leaderboard.html"
    atomic_write_text(md_path, "\n".join(md) + "\n")
    atomic_write_text(html_path, page)
    return [md_path, html_path]


def _cmd_report(args) -> int:
    paths = build_report(args.run, args.out)
    print(Path(paths[0]).read_text())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "report", help="write the leaderboard (Markdown + self-contained HTML + plots) for a run",
        description="Read RUN/results.parquet and RUN/run.json (from `mocapbench run`) and write OUT/leaderboard.md "
        "(figures in OUT/figures/) and OUT/leaderboard.html (one file, images embedded): a table per track ranked "
        "by MPJPE (mm) with every column's unit and the best value marked, a per-clip breakdown, trajectory and "
        "error-spectrum plots, artefact bar charts and the worst moments (largest pops).")
    p.add_argument("run", help="run folder written by `mocapbench run`")
    p.add_argument("--out", default="reports", help="output folder (default: reports)")
    p.set_defaults(func=_cmd_report)
