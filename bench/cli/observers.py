"""``mocapbench observers`` and ``mocapbench check-observer``: the observer registry and its
conformance check."""

from __future__ import annotations

from ..observe.registry import OBSERVERS, get_observer
from ..registry import PluginLoadError
from .argtypes import checkable_spec
from .checks import print_verdicts

_observer_spec = checkable_spec(get_observer, PluginLoadError)


def _cmd_observers(args) -> int:
    from dataclasses import fields

    from rich.console import Console
    from rich.table import Table

    table = Table(title="observers")
    for col in ("name", "version", "needs", "settings", "package"):
        table.add_column(col, no_wrap=col != "settings")
    for name, origin in OBSERVERS.available().items():
        try:
            cls = OBSERVERS.target(name)
        except PluginLoadError as exc:  # a broken plugin: listed with the reason, the others still listed
            table.add_row(name, "", "", exc.cause, origin)
            continue
        settings = ", ".join(f.name for f in fields(cls.Settings)) or "(none)"
        table.add_row(name, str(cls.version), cls.needs, settings, origin)
    Console(width=max(100, Console().width)).print(table)
    return 0


def _cmd_check_observer(args) -> int:
    from ..observe.conformance import check_observer

    try:
        observer = get_observer(args.observer)
    except PluginLoadError as exc:  # installed but broken: the observer fails the check (exit 1)
        print(f"  FAIL  loads  {exc.cause}")
        print("verdict: FAIL")
        return 1
    results = check_observer(observer, seed=args.seed, cache=args.cache)
    return print_verdicts(f"conformance of observer {observer.label} v{observer.version}:", results)


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "observers",
        help="list the observers (oracle, detectors) and their settings",
        description="List every registered observer: the shipped ones and those installed packages expose in the "
        f"entry-point group '{OBSERVERS.group}', with version, what it needs (the ground truth for an oracle, "
        "the rendered frames for a detector) and its settings. A plugin that cannot be loaded is listed as "
        "'cannot load: <reason>'.",
    )
    p.set_defaults(func=_cmd_observers)
    p = subparsers.add_parser(
        "check-observer",
        help="run the conformance check on an observer",
        description="Run an observer on a tiny rendered dataset (the walk, 6 frames, stereo rig, 64x48 px, 4 spp; "
        "rendered once into the cache) and check the Observations contract: it runs, shapes [F, C, J, 2] and "
        "[F, C, J], float dtypes, cameras and canonical joints in order, not seen = NaN (and confidence 0), "
        "d_px >= 0, confidence in [0, 1], mid-exposure times, determinism for a seed, for a frame observer the "
        "same answer with gt.npz removed, and numeric quality figures. Exit code 0 when every check passes, 1 "
        "otherwise (an observer that cannot be loaded fails with the reason).",
    )
    p.add_argument("observer", type=_observer_spec, help="observer spec, e.g. markers or 'markers(circle_fit=false)'")
    p.add_argument("--seed", type=int, default=0, help="the observer's seed (default 0)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench/)")
    p.set_defaults(func=_cmd_check_observer)
