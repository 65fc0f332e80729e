"""The `mocapbench` command line: one module per command in this package.

Each module ``bench.cli.<name>`` defines its subcommands through ``register_cli(subparsers)``
and the command functions; the stage modules (`bench.rigs`, `bench.runner`, ...) keep the
library code they call. Only the module of the command being run is imported (fast start-up).

Errors, in one place (`main`): a user error (`bench.errors.InputError`, a bad flag, an
unwritable file) prints one line ``mocapbench <command>: error: <message>`` and exits 2; a
closed pipe (``mocapbench rigs | head -1``) exits 0 quietly; Ctrl-C prints "interrupted" and
exits 130. Anything else is a bug in mocapbench and keeps its traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

from .. import __version__
from ..errors import InputError

#: Subcommand -> the module whose ``register_cli`` defines it, in `--help` order.
COMMANDS = {
    "clips": "bench.cli.clips",
    "rigs": "bench.cli.rigs",
    "analyze": "bench.cli.analyze",
    "metrics": "bench.cli.metrics",
    "methods": "bench.cli.methods",
    "check-plugin": "bench.cli.methods",
    "observers": "bench.cli.observers",
    "check-observer": "bench.cli.observers",
    "render": "bench.cli.render",
    "observe": "bench.cli.observe",
    "run": "bench.cli.run",
    "sweep": "bench.cli.sweep",
    "export-tasks": "bench.cli.blind",
    "solve-tasks": "bench.cli.blind",
    "score": "bench.cli.blind",
    "report": "bench.cli.report",
    "gate": "bench.cli.gate",
    "perf": "bench.cli.perf",
    "performers": "bench.cli.performers",
    "env": "bench.cli.env",
}

#: OS errors that name a file the user can fix (reported in one line, exit 2).
_FILE_ERRORS = (PermissionError, IsADirectoryError, NotADirectoryError)


class ArgumentParser(argparse.ArgumentParser):
    """Reports a bad command line as one line ``<prog>: error: <message>`` (no usage), exit 2.
    Sub-parsers are of the same class (argparse's default ``parser_class``)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser(command: str | None = None) -> ArgumentParser:
    """The parser; with `command`, only that command's module is imported."""
    parser = ArgumentParser(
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
    parser.set_defaults(_commands=sub.choices)  # each command's parser, to report its own stray arguments
    return parser


def _error(command: str | None, message: str) -> int:
    print(f"mocapbench{' ' + command if command else ''}: error: {message}", file=sys.stderr)
    return 2


def _quiet_stdout() -> None:
    """After a closed pipe: point stdout at os.devnull, so the interpreter's flush at exit
    does not raise again (the Python docs' recipe for SIGPIPE)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, ValueError, OSError):  # not a real file (a test's capture): nothing left to flush
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, fd)
    os.close(devnull)


def main(argv: list[str] | None = None) -> int:
    """Run one command; returns its exit status (0 ok, 1 the command's own failure verdict,
    2 a user error, 130 interrupted)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = argv[0] if argv and argv[0] in COMMANDS else None
    try:
        parser = build_parser(argv[0] if argv else None)
        try:
            args, extras = parser.parse_known_args(argv)
            if extras:  # named by the command they were given to: "mocapbench run: error: unrecognized ..."
                parser_of = args._commands.get(args.command, parser) if args.command else parser
                parser_of.error(f"unrecognized arguments: {' '.join(extras)}")
        except SystemExit as exc:  # --help, --version, or a bad flag (already reported in one line)
            return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        command = args.command
        code = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's flush at exit
        return code
    except InputError as exc:
        return _error(command, str(exc))
    except BrokenPipeError:
        _quiet_stdout()
        return 0
    except _FILE_ERRORS as exc:
        if exc.filename is None:
            raise
        return _error(command, f"{exc.filename}: {exc.strerror or exc}")
    except OSError as exc:
        from ..atomic import is_disk_full

        if not is_disk_full(exc):
            raise
        where = exc.filename or "a file it was writing"
        return _error(
            command,
            f"{where}: no space left on the device (ENOSPC); nothing half-written was kept: free space and run "
            "again (what was finished is reused)",
        )
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
