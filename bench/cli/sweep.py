"""``mocapbench sweep``: one factor swept on a preset's cells, into degradation curves."""

from __future__ import annotations

import re

from ..config import SWEEP_FACTORS
from ..cores import default_jobs
from ..dataset import cache_dir
from ..errors import InputError
from .argtypes import method_spec, non_negative_float, positive_int
from .checks import writable_dir

#: The flag a sweep table's field comes from, for errors that name what the user typed.
FLAG_OF_FIELD = {
    "factor": "--factor",
    "values": "--values",
    "name": "--name",
    "clips": "--clip",
    "rigs": "--rig",
    "methods": "--method",
}


def _cmd_sweep(args) -> int:
    from ..config import SweepTable, parse
    from ..plan import expand_preset, one_off_sweep
    from ..runner import run

    table = {
        "factor": args.factor,
        "values": list(args.values),
        "name": args.name or "",
        "clips": list(args.clip or ()),
        "rigs": list(args.rig or ()),
        "methods": list(args.method or ()),
    }
    try:
        sweep = parse(SweepTable, table, None)
    except InputError as exc:  # name the flag the user typed, not the table's field
        key = re.split(r"[.\[]", exc.field or "", maxsplit=1)[0]
        raise InputError(None, FLAG_OF_FIELD.get(key, exc.field), exc.cause) from None
    writable_dir(args.out, "--out")
    writable_dir(cache_dir(args.cache), "--cache")
    config = one_off_sweep(expand_preset(args.preset), sweep)
    df, info = run(config, args.out, args.cache, jobs=args.jobs)
    from ..report import build_report
    from ..report.curves import print_sweeps

    print_sweeps(args.out)
    paths = build_report(args.out, args.out)
    print(
        f"{len(info['jobs'])} method runs ({info['failures']} failed) in {info['wall_s']['total_s']:.1f} s; "
        f"curves in {args.out}/curves.csv, breaking points in {args.out}/sweep_summary.csv, plots in "
        + ", ".join(str(p) for p in paths)
    )
    return 0


def register_cli(subparsers) -> None:
    factors = ", ".join(f"{name} ({unit})" for name, unit in SWEEP_FACTORS.items())
    p = subparsers.add_parser(
        "sweep",
        help="sweep one factor (box size, noise, calibration error, exposure, cameras) into degradation curves",
        description="Run a preset's cells once per value of one factor, everything else at the preset's reference "
        "setting (the first value of each [observer] list, the rig's own exposure, all its cameras), and write "
        "OUT/curves.csv|parquet (each metric's mean and 95 % interval per method and value), "
        "OUT/sweep_summary.csv (per method: the breaking point, where MPJPE exceeds twice its reference value, and "
        "the slope near the reference, mm per unit) and the report with one plot per factor. "
        f"Factors: {factors}. A preset's [[sweeps]] tables do the same inside `mocapbench run`.",
    )
    p.add_argument("--preset", default="quick", help="preset name or TOML path (default: quick)")
    p.add_argument("--factor", required=True, choices=list(SWEEP_FACTORS), help="the factor to sweep")
    p.add_argument(
        "--values",
        required=True,
        nargs="+",
        type=non_negative_float,
        metavar="V",
        help="its values, ascending, in the factor's unit (at least 2), e.g. --values 0 0.5 1 2",
    )
    p.add_argument("--name", default=None, help="the sweep's name in the tables (default: the factor)")
    p.add_argument("--clip", action="append", metavar="CLIP", help="only these of the preset's clips (repeatable)")
    p.add_argument(
        "--rig",
        action="append",
        metavar="RIG",
        help="only these of the preset's rigs (repeatable; num_cameras: exactly one)",
    )
    p.add_argument(
        "--method", action="append", type=method_spec, metavar="SPEC", help="only these of the preset's methods"
    )
    p.add_argument("--out", default=".mocapbench/runs/sweep", help="run folder (default .mocapbench/runs/sweep)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.add_argument(
        "--jobs",
        type=positive_int,
        default=default_jobs(),
        metavar="N",
        help=f"worker processes (default: one per core, {default_jobs()} here; 1: in this process)",
    )
    p.set_defaults(func=_cmd_sweep)
