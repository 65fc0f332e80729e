"""``mocapbench analyze``: the seed's §4 ambiguity analysis of a single link."""

from __future__ import annotations

from ..analysis import format_table, save_csv, sweep
from .argtypes import finite, positive_float, positive_int
from .checks import writable_file


def _analyze_command(args) -> int:
    if args.out:
        writable_file(args.out, "--out")
    df = sweep(
        link_m=args.link_m,
        distance_m=args.distance_m,
        focal_px=args.focal_px,
        d_px=tuple(args.d_px),
        elevations_deg=tuple(args.elevations_deg),
        samples=args.samples,
    )
    print(
        f"seed §4 link ambiguity: link {args.link_m} m, A on the optical axis at {args.distance_m} m, "
        f"f = {args.focal_px} px; elevation 0 = fronto-parallel, 90 = along the optical axis; angles in deg"
    )
    print(
        "theta_*: angular diameter of a component; theta_z_*: seed's max-z vs min-z angle; "
        "near/far: component on the camera side / the far side (a single component is reported as near)"
    )
    print(format_table(df))
    if args.out:
        save_csv(df, args.out)
        print(f"wrote {args.out}")
    return 0


def register_cli(subparsers) -> None:
    """Add ``analyze`` to an argparse sub-parser group (``func`` is set; it returns an exit code)."""
    p = subparsers.add_parser(
        "analyze",
        help="seed §4 ambiguity analysis of a single link (components, theta)",
        description="For a link A->B with A known and B observed in a pixel box of half-width d (seed eq. 1), "
        "compute the feasible set of B: number of connected components, the rotation range theta "
        "within each (deg) and the angle between components, swept over the link's orientation "
        "(fronto-parallel .. along the optical axis) and d.",
    )
    p.add_argument("--link-m", type=positive_float, default=0.25, help="link length l, m (default 0.25, a forearm)")
    p.add_argument(
        "--distance-m", type=positive_float, default=1.5, help="distance of A from the camera, m (default 1.5)"
    )
    p.add_argument(
        "--focal-px",
        type=positive_float,
        default=800.0,
        help="focal length, px (default 800: ~48 deg horizontal FOV at 720 px wide, DV-like)",
    )
    p.add_argument(
        "--d-px",
        type=positive_float,
        nargs="+",
        default=[0.5, 1.0, 2.0],
        help="box half-widths d to sweep, px (default 0.5 1 2)",
    )
    p.add_argument(
        "--elevations-deg",
        type=finite,
        nargs="+",
        default=[0, 5, 10, 20, 30, 45, 60, 75, 85, 90],
        help="link elevations out of the image plane, deg (0 fronto-parallel, 90 along the axis)",
    )
    p.add_argument("--samples", type=positive_int, default=400, help="boundary samples per box edge (default 400)")
    p.add_argument("--out", metavar="CSV", default=None, help="also write the table to this CSV file (atomically)")
    p.set_defaults(func=_analyze_command)
