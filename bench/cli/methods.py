"""``mocapbench methods`` and ``mocapbench check-plugin``: the method registry and its conformance kit."""

from __future__ import annotations

from ..conformance import check_plugin
from ..plugins import METHODS, MIN_COVERAGE_PCT, Requirements, get_method
from ..registry import PluginLoadError
from .argtypes import checkable_spec, percent, positive_float
from .checks import print_verdicts

_plugin_spec = checkable_spec(get_method, PluginLoadError)


def _cmd_methods(args) -> int:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="reconstruction methods")
    for col in ("name", "version", "requirements", "package"):
        table.add_column(col, no_wrap=col != "requirements")
    for name, origin in METHODS.available().items():
        try:
            target = METHODS.target(name)
        except PluginLoadError as exc:  # a broken plugin: listed with the reason, the others still listed
            table.add_row(name, "", exc.cause, origin)
            continue
        req = getattr(target, "requirements", None)
        version = getattr(target, "version", "")
        table.add_row(
            name, str(version), req.describe() if isinstance(req, Requirements) else _factory(name, target), origin
        )
    Console(width=max(100, Console().width)).print(table)
    return 0


def _factory(name: str, target) -> str:
    """A factory's row: how it is called (its requirements depend on its arguments)."""
    import inspect

    try:
        params = ", ".join(inspect.signature(target).parameters)
    except (TypeError, ValueError):  # a callable without a signature: nothing more to say
        return "(factory: takes arguments)"
    return f"(factory: {name}({params}))"


def _cmd_check_plugin(args) -> int:
    from ..sealed import Limits

    try:
        method = get_method(args.method)
    except PluginLoadError as exc:  # installed but broken: the plugin fails the kit (exit 1), not the command line
        print(f"verdict: FAIL: method {args.method!r}: {exc.cause}")
        return 1
    results = check_plugin(
        args.method,
        max_ms_per_frame=args.max_ms_per_frame,
        min_coverage_pct=args.min_coverage,
        limits=Limits(args.time_limit_s, args.memory_limit_gb),
    )
    return print_verdicts(f"conformance of {method.label} v{method.version}:", results)


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "methods",
        help="list the reconstruction methods and their requirements",
        description="List every registered reconstruction method: the shipped baselines and "
        f"those installed packages expose in the entry-point group '{METHODS.group}', with version and "
        "requirements. A plugin that cannot be loaded (its module or class missing, its import failing) is listed "
        "as 'cannot load: <reason>'.",
    )
    p.set_defaults(func=_cmd_methods)
    p = subparsers.add_parser(
        "check-plugin",
        help="run the conformance kit on a method",
        description="Run a method on small synthetic tasks (the DeepMimic walk, 1-px oracle boxes) and check the "
        "Prediction contract: it runs, shape [F, J, 3], finite values or whole NaN rows, answers at least "
        f"{MIN_COVERAGE_PCT:g} % of the frames, determinism for a fixed seed, missing observations, time per frame. "
        "The method runs as in a benchmark run: in its own sandboxed process, under the same CPU-time and memory "
        "limits. Exit code 0 when every check passes, 1 otherwise (a plugin that cannot be loaded fails with the "
        "reason).",
    )
    p.add_argument("method", type=_plugin_spec, help="method spec, e.g. dlt or 'lowpass(dlt, 6)'")
    p.add_argument(
        "--max-ms-per-frame",
        type=positive_float,
        default=200.0,
        metavar="MS",
        help="time-per-frame limit, milliseconds (default 200)",
    )
    p.add_argument(
        "--min-coverage",
        type=percent,
        default=MIN_COVERAGE_PCT,
        metavar="PCT",
        help=f"least share of the frames the method must answer, %% (default {MIN_COVERAGE_PCT:g})",
    )
    p.add_argument(
        "--time-limit-s",
        type=positive_float,
        default=60.0,
        metavar="S",
        help="CPU-time limit per task, s, for the method's whole process tree (default 60; a wall-time "
        "backstop of 5x that, enforced from outside, stops a method that sleeps)",
    )
    p.add_argument(
        "--memory-limit-gb",
        type=positive_float,
        default=8.0,
        metavar="GB",
        help="memory limit of the method run, GB: its whole process tree where a cgroup can be made, else "
        "each process's address space (default 8, as a preset's run.memory_limit_gb)",
    )
    p.set_defaults(func=_cmd_check_plugin)
