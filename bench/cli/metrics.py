"""``mocapbench metrics``: list the metrics, prove them by injection, score over-filtering."""

from __future__ import annotations

import warnings

from ..metrics import REGISTRY, run_selftest


def _list_metrics(console) -> None:
    from rich.table import Table

    table = Table(title="registered metrics")
    for col in ("metric", "unit", "better", "needs", "groups", "description"):
        table.add_column(col)
    for m in REGISTRY.values():
        table.add_row(
            m.name,
            m.unit,
            "higher" if m.higher_is_better else "lower",
            ", ".join(sorted(m.needs)) or "-",
            ", ".join(m.groups),
            m.description,
        )
    console.print(table)


def _print_smoothing(console, bvh_paths: list[str]) -> None:
    from rich.table import Table

    from ..board import format_value
    from ..metrics.selftest import SMOOTHING_CLIPS, SMOOTHING_METRICS, SMOOTHING_NOISE_M, smoothing_table
    from ..motion.bvh import read_bvh
    from ..motion.catalog import find_clip

    motions = [find_clip(name).load() for name in SMOOTHING_CLIPS] + [read_bvh(p) for p in bvh_paths]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        table = smoothing_table(motions)
    units = {m.name: m.unit for m in REGISTRY.values()}
    out = Table(
        title="over-filtering vs noise, latency, a short window, the truth's glitches: the truth low-passed "
        f"(2nd-order Butterworth, zero phase), with {1000 * SMOOTHING_NOISE_M:g} mm white noise per axis, one "
        "frame late, a slow ramp on 24 frames, and the clean truth against one with injected one-frame glitches, "
        "at 30 and 120 fps (—: no value, the run is too short for the band)"
    )
    for col in ("clip", "fps", "prediction", *SMOOTHING_METRICS, "jitter_vs_noise_pct"):
        unit = units.get(col, "%" if col == "jitter_vs_noise_pct" else "")
        out.add_column(
            f"{col} {unit}".strip(),
            justify="left" if col in ("clip", "prediction") else "right",
            no_wrap=col == "prediction",
        )
    for r in table.itertuples(index=False):
        out.add_row(
            r.clip,
            f"{r.fps:g}",
            r.prediction,
            *[format_value(getattr(r, m)) for m in SMOOTHING_METRICS],
            f"{r.jitter_vs_noise_pct:.3g}",
        )
    console.print(out)


def cli_main(args) -> int:
    """``mocapbench metrics [--list] [--selftest [BVH ...]] [--smoothing [BVH ...]]``: exit status 0 on
    success, 1 if the selftest fails."""
    from rich.console import Console

    console = Console(width=max(150, Console().width))
    smoothing = args.smoothing is not None
    if args.list or not (args.selftest is not None or smoothing):
        _list_metrics(console)
    if smoothing:
        _print_smoothing(console, args.smoothing)
    if args.selftest is not None:
        from ..metrics.selftest import case_table, format_cases

        _, passed = run_selftest(console=console)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            table, checks = case_table(args.selftest)
        format_cases(table, checks, console)
        passed = passed and all(ok for _, ok in checks)
        console.print("[green]artefact cases passed[/green]" if passed else "[red]artefact cases FAILED[/red]")
        return 0 if passed else 1
    return 0


def register_cli(subparsers) -> None:
    """Add ``metrics`` (``--list``, ``--selftest``) to an argparse subparsers object; sets ``func=cli_main``."""
    parser = subparsers.add_parser("metrics", help="list the metrics or prove them by injection")
    parser.add_argument("--list", action="store_true", help="list registered metrics with units")
    parser.add_argument(
        "--selftest",
        nargs="*",
        metavar="BVH",
        default=None,
        help="inject pops, jitter, wobble, foot-slide, an offset and a 3 Hz low-pass into a "
        "shipped clip and check that each moves its own metric 5x more than any other does; then, on the "
        "kick and the walk (and these BVH files) at 30 and 120 fps, a 1-frame delay, a 5 cm pop, 5 mm noise, "
        "a short ramp, low-passes and truth glitches against their bounds",
    )
    parser.add_argument(
        "--smoothing",
        nargs="*",
        metavar="BVH",
        default=None,
        help="score the truth low-passed at 10, 6 and 3 Hz and with 5 mm noise on the kick, "
        "spinkick and walk (and these BVH files): pops, jitter, wobble, damping, foot-slide",
    )
    parser.set_defaults(func=cli_main)
