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

#: Subcommand -> the module whose ``register_cli`` defines it, in `--help` order.
#: Only the module of the command being run is imported (fast start-up).
COMMANDS = {
    "clips": "bench.motion.catalog",
    "rigs": "bench.rigs",
    "analyze": "bench.analysis",
    "metrics": "bench.metrics",
    "methods": "bench.plugins",
    "check-plugin": "bench.plugins",
    "render": "bench.render",
    "observe": "bench.observe.cli",
    "run": "bench.runner",
    "export-tasks": "bench.blind",
    "solve-tasks": "bench.blind",
    "score": "bench.blind",
    "report": "bench.report",
    "gate": "bench.gate",
    "perf": "bench.perf",
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `command`, only that command's module is imported."""
    parser = argparse.ArgumentParser(
        prog="mocapbench",
        description="A physically-rendered synthetic benchmark for video-based motion capture: real mocap clips "
        "filmed by virtual cameras, reconstructed by pluggable methods, scored on position error and on the "
        "animation artefacts animators see (pops, jitter, wobble, foot-slide). Units: metres, seconds, pixels.",
    )
    parser.add_argument("--version", action="version", version=f"mocapbench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules = [COMMANDS[command]] if command in COMMANDS else list(dict.fromkeys(COMMANDS.values()))
    for name in modules:
        importlib.import_module(name).register_cli(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(argv[0] if argv else None)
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
