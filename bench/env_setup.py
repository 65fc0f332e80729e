"""``python -m bench.env_setup build NAME ... | --all`` and ``... list``: the set-up step that builds
the method environments the registered methods declare (`bench.environments`; ``make method-envs``)."""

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


def main(argv: list[str] | None = None) -> int:
    """The command (module docstring)."""
    import argparse

    parser = argparse.ArgumentParser(prog="python -m bench.env_setup", description="method environments")
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser("build", help="build the named environments (once; cached by lock)")
    b.add_argument("names", nargs="*")
    b.add_argument("--all", action="store_true", help="every environment a registered method declares")
    b.add_argument("--force", action="store_true", help="rebuild even when built")
    sub.add_parser("list", help="the declared environments, their locks and whether they are built")
    args = parser.parse_args(argv)
    declared = declared_environments()
    if args.command == "list":
        for name, env in declared.items():
            try:
                state = str(locate(env).folder)
            except InputError:
                state = "not built"
            print(f"{name}  lock {env.lock}  {state}")
        return 0
    names = list(declared) if args.all else args.names
    unknown = [n for n in names if n not in declared]
    if unknown or not names:
        print(
            f"error: environment {unknown[0] if unknown else '(none given)'}: unknown "
            f"(declared: {', '.join(declared) or 'none'})",
            file=sys.stderr,
        )
        return 2
    for name in names:
        try:
            built = build(declared[name], force=args.force)
        except RuntimeError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"{name}: {built.python} (lock {declared[name].lock})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
