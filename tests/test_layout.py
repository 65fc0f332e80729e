"""The package layering DESIGN.md asks for: "A module never imports a later stage".

Every module under bench/ is parsed with `ast` (nothing is imported): module-level and
function-level imports alike, ``if TYPE_CHECKING:`` imports included (an annotation of a later
stage's type is still a dependency on it), relative imports resolved, ``from pkg import mod``
resolved to the submodule, and ``importlib.import_module("bench.x")`` with a constant name.
Imports are grouped into *units*: a top-level module (``bench.camera``) or a subpackage with
everything in it (``bench.motion``, ``bench.render``, ``bench.cli``). Two checks:

(a) the unit graph has no cycle;
(b) no unit imports a unit of a later stage in `STAGES`.

Imports inside one unit are free. A unit that is missing from `STAGES` fails the test: a new
module must be placed in the pipeline when it is added.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench"

#: The pipeline of DESIGN.md, earliest first; the units of one stage may import each other
#: (check (a) still forbids a cycle between them). Where the order departs from the sketch
#: in the brief, the comment says why.
STAGES: tuple[tuple[str, ...], ...] = (
    # foundations every stage may use: the InputError family, atomic writes, seed splitting, entry points,
    # the one spec grammar of plugins and the one registry serving them, the strict value types and one-line
    # validation errors (bench.validation: camera, calibration, config and the command line check values with
    # the same types), the cores a process may use (bench.cores: the workers' default count)
    (
        "bench",
        "bench.errors",
        "bench.atomic",
        "bench.seeding",
        "bench.entrypoints",
        "bench.spec",
        "bench.registry",
        "bench.validation",
        "bench.cores",
    ),
    # clip -> Motion: the Skeleton / Motion contracts are used by everything (DESIGN's table)
    ("bench.motion",),
    # the camera model's geometry and the Observations contract, in numpy only (a method's own
    # environment reads its task with them)
    ("bench.pinhole", "bench.observations"),
    # the camera model: Camera (the pinhole model, validated) / Rig, projection
    ("bench.camera",),
    # calibration files (mocapbench JSON, anipose TOML) of a Rig
    ("bench.calibration",),
    # what is filmed, "below render and observe" (DESIGN's layout): geometry only, no settings files
    ("bench.body",),
    # typed settings parsed once: the rig is made by "config via bench.camera"; the oracle's
    # settings name the body's segments, so config sits above body
    ("bench.config",),
    # rig presets placed around a performance: cameras + motion
    ("bench.rigs",),
    # the dataset layout, manifest, cache keys and verification: render/ writes a Dataset and the
    # observers and the runner read one, so it sits below render/
    ("bench.dataset",),
    ("bench.render",),
    ("bench.observe",),
    # method environments (their venvs, built at set-up), named in a method's Requirements
    ("bench.environments",),
    # the frames a video method may read (RGB only), part of the Task
    ("bench.task_frames",),
    # the Task / Reconstructor contract (built from observations), the task folder a Task crosses a process
    # boundary as, the sealed process running a method, in its sandbox (bwrap's command line and the
    # process tree's limits), and the light task reader of a method environment's worker
    ("bench.plugins", "bench.taskformat", "bench.sealed", "bench.sandbox", "bench.env_task"),
    # the conformance check drives a plugin, in this process or sealed
    ("bench.conformance", "bench.env_setup"),
    ("bench.metrics",),
    ("bench.results",),
    # summaries, paired comparisons and ranks computed from the results table (and written beside it)
    ("bench.statistics",),
    # boards built from the summaries, and how their values print: read by the report and the gate command
    ("bench.board",),
    # degradation curves from the results table's sweep rows (bench.sweeps)
    ("bench.sweeps",),
    # a run folder: run.json's records (Job, RunInfo) and its one builder, the tables' writers (curves
    # included); below the runner, since the report and the gate read run.json and never the runner
    ("bench.rundir",),
    # the run's steps, in the order `bench.runner.run` calls them but for stages last: plan (the cells),
    # scoring (an answer into rows), execute (the executors and one job; its progress bar is the one the
    # build shows for a pool's renders), stages (the cached builders, cells into jobs)
    ("bench.plan",),
    ("bench.scoring",),
    ("bench.execute",),
    ("bench.stages",),
    # orchestrators: the benchmark matrix and the blind export may import every earlier stage
    ("bench.runner", "bench.blind"),
    # consumers of results (and perf and its estimate, which time every stage)
    ("bench.report", "bench.gate", "bench.analysis", "bench.perf", "bench.perf_render", "bench.estimate"),
    # the command line sits on top of everything
    ("bench.cli",),
)
STAGE_OF = {unit: k for k, units in enumerate(STAGES) for unit in units}


@dataclass(frozen=True)
class Edge:
    source: str  # importing unit
    target: str  # imported unit
    path: Path  # importing file
    line: int
    statement: str

    def __str__(self) -> str:
        return f"{self.source} -> {self.target}: {self.path.relative_to(BENCH.parent)}:{self.line}: {self.statement}"


def module_name(path: Path, root: Path = BENCH.parent) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit_of(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def _is_module(name: str, root: Path = BENCH.parent) -> bool:
    rel = Path(*name.split("."))
    return (root / rel.with_suffix(".py")).is_file() or (root / rel / "__init__.py").is_file()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def imports_of(path: Path, root: Path = BENCH.parent) -> list[tuple[str, int, str]]:
    """(imported bench module, line, statement text) for every import in the file (`root`: the
    folder that holds the bench package)."""
    source = path.read_text()
    tree = ast.parse(source, filename=str(path))
    lines = source.splitlines()
    me = module_name(path, root)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    type_only = {
        id(n)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and _is_type_checking(node.test)
        for stmt in node.body
        for n in ast.walk(stmt)
    }
    out = []
    for node in ast.walk(tree):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            # ``from pkg import mod`` imports the submodule pkg.mod; ``from mod import name`` imports mod
            targets = [f"{mod}.{a.name}" if _is_module(f"{mod}.{a.name}", root) else mod for a in node.names]
        elif (
            isinstance(node, ast.Call)
            and isinstance(node.func, ast.Attribute)
            and node.func.attr == "import_module"
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
        ):
            targets = [node.args[0].value]
        targets = [t for t in dict.fromkeys(targets) if t == "bench" or t.startswith("bench.")]
        if targets:
            text = lines[node.lineno - 1].strip()
            if id(node) in type_only:
                text += "  [TYPE_CHECKING]"
            out += [(t, node.lineno, text) for t in targets]
    return out


def unit_edges() -> list[Edge]:
    """Every import between two different units, one Edge per (file, line, target unit)."""
    edges = []
    for path in sorted(BENCH.rglob("*.py")):
        src = unit_of(module_name(path))
        seen = set()
        for target, line, text in sorted(imports_of(path), key=lambda i: i[1]):
            dst = unit_of(target)
            if dst != src and (dst, line) not in seen:
                seen.add((dst, line))
                edges.append(Edge(src, dst, path, line, text))
    return edges


def strongly_connected(nodes: set[str], edges: list[Edge]) -> list[list[str]]:
    """The unit graph's strongly connected components with more than one unit (Tarjan)."""
    succ: dict[str, set[str]] = {n: set() for n in nodes}
    for e in edges:
        succ[e.source].add(e.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(succ[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return out


@pytest.fixture(scope="module")
def edges() -> list[Edge]:
    return unit_edges()


def test_every_unit_has_a_stage(edges):
    units = {unit_of(module_name(p)) for p in BENCH.rglob("*.py")} | {e.target for e in edges}
    missing = sorted(u for u in units if u not in STAGE_OF and _is_module(u))
    assert not missing, f"units missing from STAGES in {__file__} (place them in the pipeline): {missing}"


def test_the_unit_graph_has_no_cycle(edges):
    nodes = {e.source for e in edges} | {e.target for e in edges}
    cycles = strongly_connected(nodes, edges)
    lines = []
    for comp in cycles:
        lines.append(f"cycle between {', '.join(comp)}:")
        lines += [f"  {e}" for e in edges if e.source in comp and e.target in comp]
    assert not cycles, "\n".join(["import cycles between units:"] + lines)


def test_no_unit_imports_a_later_stage(edges):
    bad = [
        e for e in edges if e.source in STAGE_OF and e.target in STAGE_OF and STAGE_OF[e.target] > STAGE_OF[e.source]
    ]
    assert not bad, "\n".join(
        [
            f"{len(bad)} imports of a later stage (DESIGN.md: a module never imports a later "
            "stage; order in tests/test_layout.py STAGES):"
        ]
        + [f"  {e}" for e in bad]
    )


def test_the_parser_sees_relative_function_level_and_dynamic_imports(tmp_path):
    """The checks above are only as good as `imports_of`: it resolves every form bench/ writes."""
    pkg = tmp_path / "bench"
    (pkg / "render").mkdir(parents=True)
    for name in ("__init__.py", "camera.py", "errors.py", "render/__init__.py", "render/scene.py"):
        (pkg / name).write_text("")
    (pkg / "render" / "scene.py").write_text(
        "from typing import TYPE_CHECKING\n"
        "import numpy as np\n"
        "from . import __init__\n"
        "from .. import camera\n"  # line 4: a submodule through its package
        "from ..errors import InputError\n"  # line 5
        "import bench.camera as cam\n"  # line 6
        "if TYPE_CHECKING:\n"
        "    from bench.dataset import Dataset\n"  # line 8
        "def f():\n"
        "    from ..report import terminal\n"  # line 10: function level
        "    import importlib\n"
        "    return importlib.import_module('bench.cli.run')\n"
    )  # line 12: dynamic
    found = {(t, line) for t, line, _ in imports_of(pkg / "render" / "scene.py", tmp_path)}
    assert {
        ("bench.camera", 4),
        ("bench.errors", 5),
        ("bench.camera", 6),
        ("bench.dataset", 8),
        ("bench.report", 10),
        ("bench.cli.run", 12),
    } <= found
    assert not any(t.startswith("numpy") or t == "typing" for t, _ in found)
    assert "[TYPE_CHECKING]" in next(
        text for t, line, text in imports_of(pkg / "render" / "scene.py", tmp_path) if line == 8
    )
    assert unit_of("bench.motion.core") == "bench.motion" and unit_of("bench.camera") == "bench.camera"
    assert module_name(BENCH / "render" / "__init__.py") == "bench.render"


def test_cycles_are_found():
    e = [Edge(a, b, BENCH / "x.py", 1, "") for a, b in (("a", "b"), ("b", "c"), ("c", "a"), ("c", "d"))]
    assert strongly_connected({"a", "b", "c", "d"}, e) == [["a", "b", "c"]]


if __name__ == "__main__":  # print the unit graph: python tests/test_layout.py
    for edge in unit_edges():
        print(edge)
