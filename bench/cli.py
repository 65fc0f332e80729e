"""The `mocapbench` command line.

Each stage module contributes its subcommands through ``register_cli``;
user errors (`bench.errors.InputError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from . import __version__
from .errors import InputError

#: Modules that add subcommands, in the order `--help` lists them.
COMMAND_MODULES = (
    "bench.motion.catalog",
    "bench.rigs",
    "bench.analysis",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocapbench",
        description="A physically-rendered synthetic benchmark for video-based motion capture: real mocap clips "
        "filmed by virtual cameras, reconstructed by pluggable methods, scored on position error and on the "
        "animation artefacts animators see (pops, jitter, wobble, foot-slide). Units: metres, seconds, pixels.",
    )
    parser.add_argument("--version", action="version", version=f"mocapbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"mocapbench {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
