"""``python -m bench.env_setup build NAME ... | --all`` and ``... list`` (also ``mocapbench env``): the
set-up step that builds the method environments the registered methods declare (`bench.environments`;
``make method-envs``)."""

from __future__ import annotations

import sys

from .environments import Environment, build, locate
from .errors import InputError


def declared_environments() -> dict[str, Environment]:
    """The environments the registered methods declare (``Requirements.environment`` of every
    registered class that loads), by name; ValueError when two declare one name differently."""
    from .plugins import available_methods, method_target

    out: dict[str, Environment] = {}
    for name in available_methods():
        try:
            target = method_target(name)
        except InputError:
            continue  # a broken plugin: `mocapbench methods` reports it
        env = getattr(getattr(target, "requirements", None), "environment", None)
        if isinstance(env, Environment):
            if env.name in out and out[env.name] != env:
                raise ValueError(f"two methods declare environment '{env.name}' with different requirements")
            out[env.name] = env
    return out


def list_environments() -> int:
    """Print each declared environment: name, lock, its folder or "not built"."""
    for name, env in declared_environments().items():
        try:
            state = str(locate(env).folder)
        except InputError:
            state = "not built"
        print(f"{name}  lock {env.lock}  {state}")
    return 0


def build_environments(names: list[str], every: bool = False, force: bool = False) -> int:
    """Build the named (or, `every`, all declared) environments; 0, or 1 when a build failed (said
    on stderr). InputError for a name no registered method declares."""
    declared = declared_environments()
    names = list(declared) if every else list(names)
    if not names:
        raise InputError(None, "environment", f"none named (declared: {', '.join(declared) or 'none'})")
    for name in names:
        if name not in declared:
            raise InputError(None, f"environment '{name}'", f"unknown (declared: {', '.join(declared) or 'none'})")
    for name in names:
        try:
            built = build(declared[name], force=force)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"{name}: {built.python} (lock {declared[name].lock})")
    return 0


def add_arguments(sub) -> None:
    """The ``build`` and ``list`` subcommands on an argparse sub-parsers object."""
    b = sub.add_parser("build", help="build the named environments (once; cached by lock)")
    b.add_argument("names", nargs="*", metavar="NAME")
    b.add_argument("--all", action="store_true", help="every environment a registered method declares")
    b.add_argument("--force", action="store_true", help="rebuild even when built")
    sub.add_parser("list", help="the declared environments, their locks and whether they are built")


def run(args) -> int:
    if args.env_command == "list":
        return list_environments()
    return build_environments(args.names, args.all, args.force)


def main(argv: list[str] | None = None) -> int:
    """``python -m bench.env_setup`` (module docstring); a bad name is one line on stderr, exit 2."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bench.env_setup", description="method environments")
    add_arguments(parser.add_subparsers(dest="env_command", required=True))
    args = parser.parse_args(argv)
    try:
        return run(args)
    except InputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
