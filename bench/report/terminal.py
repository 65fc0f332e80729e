"""The leaderboard in the terminal (rich tables): what `mocapbench run` prints."""

from __future__ import annotations

import numpy as np

from ..plugins import MIN_COVERAGE_PCT
from ..results import (
    COMPACT_COLUMNS,
    MARKER_QUALITY,
    STABILITY_HEADER,
    TRACKS,
    detector_quality,
    display_unit,
    format_value,
    leaderboard,
    observer_comparison,
    summarize,
)

BOARD_NOTE = (
    "mean over clips, rigs, observer settings and replicates; MPJPE with its 95 % bootstrap interval, "
    "other columns ± half of theirs; rank: the ranks the intervals allow (a method answering under "
    f"{MIN_COVERAGE_PCT:g} % of the frames ranks last); stability: median over cells of the replicate SD "
    "of MPJPE; —: no value (a band column needs a valid run of two periods of its band's lowest edge: "
    "wobble 2 s, jitter and damping a third of a second; each score's detail says why; a band column no "
    "method has a value in is left out)"
)


def print_leaderboard(df, detector=None) -> None:
    """The boards of a results table (its main matrix) and, given the detector table
    (`bench.results.read_detector`), the detector's quality."""
    from rich.console import Console
    from rich.table import Table

    summary = summarize(df)
    console = Console(width=max(230, Console().width))  # intervals need room; rows never wrap
    headers = dict(COMPACT_COLUMNS)
    for track in TRACKS:
        board = leaderboard(summary, track)
        if board.empty:
            continue
        out = Table(title=f"{track} track — ranked by MPJPE (mm)", caption=BOARD_NOTE)
        out.add_column("rank", justify="right", no_wrap=True)
        out.add_column("method", no_wrap=True)
        for metric in board.mean.columns:
            out.add_column(headers[metric], justify="right", no_wrap=True)
        out.add_column(STABILITY_HEADER, justify="right", no_wrap=True)
        for method in board.methods:
            out.add_row(
                board.rank_label(method),
                method,
                *[board.cell(method, m) for m in board.mean.columns],
                format_value(board.stability_mm[method]),
            )
        console.print(out)
        versus = observer_comparison(df, track)
        if not versus.empty:
            out = Table(
                title=f"{track}: MPJPE (mm) of each method with each observer: the oracle's 1-px boxes and the "
                "detectors on the rendered frames (the same clips and rigs)"
            )
            for col in ("method", *[f"{name} mm" for name in versus.columns]):
                out.add_column(col, justify="left" if col == "method" else "right")
            for method, row in versus.iterrows():
                out.add_row(method, *[format_value(v) for v in row.to_numpy(float)])
            console.print(out)
    quality = detector_quality(detector) if detector is not None else None
    if quality is not None and not quality.empty:
        out = Table(title="detectors vs ground-truth projections (mean over replicates; — = not given)")
        out.add_column("observer · clip / rig")
        for metric in quality.columns:
            out.add_column(
                f"{metric.removeprefix('detection_')} {display_unit(MARKER_QUALITY[metric][1])}", justify="right"
            )
        for (observer, clip, rig), row in quality.iterrows():
            out.add_row(f"{observer} · {clip} / {rig}", *[format_value(v) for v in np.asarray(row, float)])
        console.print(out)
