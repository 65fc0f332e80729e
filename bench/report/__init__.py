"""Leaderboard reports from a run folder: Markdown + one self-contained HTML file + plots.

`build_report(run_dir, out_dir)` writes ``leaderboard.md`` (figures beside it in
``figures/``) and ``leaderboard.html`` (the same, images embedded as data URIs):

- one headline table per track (monocular, multi-view) for the preset's reference condition
  (`bench.board.reference_condition`): methods ranked by the primary metric (MPJPE, mm,
  the mean over cells of the replicate means) with its 95 % interval from a bootstrap over
  the cells (the per-cell values where there are too few cells), ranks as the ranges the
  paired comparisons allow, every column with its unit and interval, the best mean per
  column marked, and the stability column (median over cells of the replicate SD of MPJPE, mm);
- a per-cell breakdown of the primary metric, and a condition x method matrix of it (every
  other observer setting and frame observer, each the number of its own board);
- per track and render, the rendered-cells board (`bench.board.rendered_boards`): the pipelines
  on that render's video (video methods, and each 2D method fed by each frame observer), ranked
  on the same cells and seeds with the headline board's statistics;
- a heat map per track of the paired comparisons of the primary metric (`pairwise`);
- plots: a joint coordinate over time for the truth and each method at several box
  sizes d (as the seed's Figure 3), the error spectrum per method (where jitter and
  wobble live), bar charts of the artefact metrics per observer with interval error bars;
- "worst moments": the largest pops with clip, time and joint;
- sweeps (a preset's ``[[sweeps]]``, `bench.sweeps`): one figure per swept factor (each metric
  against the factor, one line per method, interval bands) and per method its breaking point
  and slope near the reference.

Modules by output: `sections` (the report as data), `markdown`, `html`, `plots` (figures),
`terminal` (the boards `mocapbench run` prints). The report reads a run folder through
`bench.results` only (never the runner): a moved or copied run folder reports the same.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from ..atomic import atomic_path, atomic_write_text
from ..board import reference_condition
from ..results import read_detector
from ..rundir import load_run
from ..statistics import cell_means, pairwise, summarize
from .curves import read_sweep_tables, sweep_tables
from .html import render_html
from .markdown import render_markdown
from .plots import (
    ARTEFACT_METRICS,
    Figure,
    figure_artefacts,
    figure_spectrum,
    figure_trajectories,
    report_figures,
)
from .sections import Report, Table, report_content, worst_moments

__all__ = [
    "ARTEFACT_METRICS",
    "Figure",
    "Report",
    "Table",
    "build_report",
    "figure_artefacts",
    "figure_spectrum",
    "figure_trajectories",
    "render_html",
    "render_markdown",
    "report_content",
    "worst_moments",
]


#: The run folder's files a report carries beside its pages, so a published board (reports/leaderboard/)
#: holds the numbers it shows: the summary (per condition: means, intervals over cells, ranks), the
#: paired comparisons, the detector table and run.json (config, machine, stage times).
REPORT_DATA = ("summary.csv", "pairwise.csv", "detector.csv", "run.json")


def build_report(run_dir: str | Path, out_dir: str | Path = "reports") -> list[Path]:
    """Write leaderboard.md (+ figures/) and leaderboard.html into out_dir, with the run's
    `REPORT_DATA` files copied beside them; returns the pages' paths."""
    df, info = load_run(run_dir)
    out = Path(out_dir)
    cells = cell_means(df)
    pairs = pairwise(df, cells=cells)
    summary = summarize(df, pairs=pairs, cells=cells)
    curve_table, sweep_summary = read_sweep_tables(run_dir)  # the sweeps' curves and breaking points
    figures = report_figures(info, summary, pairs, reference_condition(info.config), curve_table)
    for fig in figures:
        with atomic_path(out / "figures" / f"{fig.name}.png") as tmp:
            tmp.write_bytes(fig.png)
    report = report_content(df, info, summary, figures, read_detector(run_dir), cells)
    if sweep_summary is not None:
        report = replace(report, tables=report.tables + tuple(sweep_tables(sweep_summary)))
    md_path, html_path = out / "leaderboard.md", out / "leaderboard.html"
    atomic_write_text(md_path, render_markdown(report))
    atomic_write_text(html_path, render_html(report))
    for name in REPORT_DATA:
        src = Path(run_dir) / name
        if src.is_file() and src.resolve() != (out / name).resolve():
            with atomic_path(out / name) as tmp:
                tmp.write_bytes(src.read_bytes())
    return [md_path, html_path]
