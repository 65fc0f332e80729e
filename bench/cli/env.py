"""``mocapbench env build NAME ... | --all`` and ``mocapbench env list``: the method environments
(`bench.environments`, docs/environments.md), built at set-up (``make method-envs``)."""

from __future__ import annotations

from ..env_setup import add_arguments, run


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "env",
        help="build or list the method environments (set-up; docs/environments.md)",
        description="Build (once, cached by a hash of the pins) or list the virtual environments registered "
        "methods declare (Requirements.environment), in $MOCAPBENCH_ENVS or the cache's envs/ folder. The only "
        "command that installs packages (uv, from PyPI); a run never does.",
    )
    add_arguments(p.add_subparsers(dest="env_command", required=True, metavar="ACTION"))
    p.set_defaults(func=run)
