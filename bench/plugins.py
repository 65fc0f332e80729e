"""The reconstructor plugin interface: `Task` in, `Prediction` out, one registry.

A method author subclasses `Reconstructor`, sets its class attributes (name,
version, requirements) and implements `reconstruct(task)`. A task holds only
what a real method could know — 2D observations, calibration, the skeleton with
bone lengths, optionally the initial pose (the seed's assumption), fps, a seed.
Ground truth never reaches a method.

Methods are found in one registry, the entry-point group
``mocapbench.reconstructors``: the shipped baselines (`reconstructors/`, listed
in mocapbench's own pyproject.toml) and any installed package's::

    [project.entry-points."mocapbench.reconstructors"]
    my-method = "my_package.module:MyMethod"

Entries load lazily (on first use). A method spec may take arguments:
``lowpass(dlt, 6)`` is the factory ``lowpass`` called with ("dlt", 6); a spec may also
name an unregistered class directly, ``my_package.module:MyMethod``.
"""

from __future__ import annotations

import ast
import importlib
import re
from dataclasses import dataclass, field
from importlib import metadata
from typing import TYPE_CHECKING, Any, Callable, ClassVar

import numpy as np

from .errors import InputError
from .motion.core import Skeleton

if TYPE_CHECKING:  # imported for annotations only: plugins must not pull in later stages
    from .camera import Rig
    from .observe import Observations

ENTRY_POINT_GROUP = "mocapbench.reconstructors"


@dataclass(frozen=True)
class Task:
    """Everything a method may know about one reconstruction problem.

    observations: 2D joint observations, ``uv_px[F, C, J, 2]`` (NaN = not seen),
        ``d_px[F, C, J]`` box half-width (seed eq. 1), ``confidence[F, C, J]``.
    rig: the calibration handed to the method, C cameras aligned with axis C of
        the observations (possibly perturbed, for calibration-error studies).
    skeleton: joint names and parents (the canonical set) with rest offsets.
    bone_lengths_m: float[B] length of each bone of ``skeleton.bones``, metres.
    fps: frame rate of the observations.
    seed: integer seed; a method that draws random numbers must use only this.
    initial_pose_m: float[J, 3] world positions at frame 0, or None.
    task_id: a name for logs (clip/rig/observer), never needed to solve the task.
    """

    observations: "Observations"
    rig: "Rig"
    skeleton: Skeleton
    bone_lengths_m: np.ndarray
    fps: float
    seed: int
    initial_pose_m: np.ndarray | None = None
    task_id: str = ""

    @property
    def num_frames(self) -> int:
        return int(self.observations.uv_px.shape[0])

    @property
    def num_cameras(self) -> int:
        return int(self.observations.uv_px.shape[1])

    @property
    def num_joints(self) -> int:
        return self.skeleton.num_joints


@dataclass
class Prediction:
    """A method's answer: positions_m float[F, J, 3] world (m); a NaN row (all of
    frame f) means the method gave up on that frame. info: free-form diagnostics."""

    positions_m: np.ndarray
    info: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Requirements:
    """What a method needs: camera count range, an initial pose, and whether it
    copes with missing observations (NaN uv)."""

    min_cameras: int = 1
    max_cameras: int | None = None
    needs_initial_pose: bool = False
    supports_missing: bool = True

    def fits(self, num_cameras: int, has_initial_pose: bool) -> tuple[bool, str]:
        """(True, "") when a task with this many cameras and pose can be given to the method."""
        if num_cameras < self.min_cameras:
            return False, f"needs at least {self.min_cameras} cameras, task has {num_cameras}"
        if self.max_cameras is not None and num_cameras > self.max_cameras:
            return False, f"takes at most {self.max_cameras} cameras, task has {num_cameras}"
        if self.needs_initial_pose and not has_initial_pose:
            return False, "needs the initial pose, task has none"
        return True, ""

    def describe(self) -> str:
        cams = f"{self.min_cameras}+" if self.max_cameras is None else (
            str(self.min_cameras) if self.min_cameras == self.max_cameras else f"{self.min_cameras}-{self.max_cameras}")
        bits = [f"cameras {cams}"]
        if self.needs_initial_pose:
            bits.append("initial pose")
        bits.append("missing obs ok" if self.supports_missing else "no missing obs")
        return ", ".join(bits)


class Reconstructor:
    """Base class of every method: set the class attributes, implement `reconstruct`.

    name: the registry name; version: bump it when results change (it is part
    of the result rows); requirements: see `Requirements`.
    """

    name: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    requirements: ClassVar[Requirements] = Requirements()

    @property
    def label(self) -> str:
        """The name shown in reports (parameterised wrappers override it)."""
        return self.name

    def reconstruct(self, task: Task) -> Prediction:  # pragma: no cover - interface
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.label} v{self.version}>"


# --------------------------------------------------------------------------- registry

def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def available_methods() -> dict[str, str]:
    """Registry name -> the distribution that provides it ("mocapbench" for the shipped ones)."""
    return {name: (ep.dist.name if ep.dist else ep.value) for name, ep in sorted(_entry_points().items())}


def _load_target(name: str) -> Callable[..., Reconstructor] | type[Reconstructor]:
    eps = _entry_points()
    if name in eps:
        return eps[name].load()
    if ":" in name:  # "package.module:Class", for a method not (yet) registered
        module, _, attr = name.partition(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise InputError(None, f"method '{name}'", f"cannot load: {exc}") from None
    raise InputError(None, f"method '{name}'", f"unknown method (available: {', '.join(available_methods())})")


_SPEC = re.compile(r"^\s*([A-Za-z0-9_.:\-]+)\s*(?:\((.*)\))?\s*$")


def _split_args(text: str) -> list[str]:
    """Top-level comma split, so ``lowpass(lowpass(dlt, 6), 3)`` nests."""
    parts, depth, cur = [], 0, ""
    for ch in text:
        depth += (ch == "(") - (ch == ")")
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        parts.append(cur)
    return [p.strip() for p in parts]


def _arg(text: str) -> Any:
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text  # a bare method name such as dlt or seed-constraint-p1


def get_method(spec: str) -> Reconstructor:
    """An instance of the method named by `spec` (``dlt``, ``lowpass(dlt, 6)``)."""
    match = _SPEC.match(spec)
    if not match:
        raise InputError(None, f"method '{spec}'", "cannot parse the spec (expected NAME or NAME(ARG, ...))")
    name, args = match.group(1), match.group(2)
    target = _load_target(name)
    params = [_arg(a) for a in _split_args(args)] if args is not None else []
    try:
        method = target(*params)
    except TypeError as exc:
        raise InputError(None, f"method '{spec}'", str(exc)) from exc
    if not isinstance(method, Reconstructor):
        raise InputError(None, f"method '{name}'", f"not a Reconstructor (got {type(method).__name__})")
    return method


# --------------------------------------------------------------------------- tasks

def make_task(observations: "Observations", rig: "Rig", skeleton: Skeleton, bone_lengths_m: np.ndarray,
              fps: float, seed: int, initial_pose_m: np.ndarray | None = None, cameras: list[int] | None = None,
              task_id: str = "") -> Task:
    """A Task over a subset of cameras (all by default; a monocular track passes one index).

    Raises ValueError when the observations' joints are not the skeleton's, in order.
    """
    from .camera import Rig
    from .observe import Observations

    obs = observations
    if tuple(obs.joint_names) != tuple(skeleton.joint_names):
        raise ValueError(f"observations are of joints {obs.joint_names[:4]}..., the skeleton is "
                         f"{skeleton.joint_names[:4]}...: observe the canonical motion")
    cams = list(range(len(obs.camera_names))) if cameras is None else list(cameras)
    sub = Observations(
        uv_px=obs.uv_px[:, cams], d_px=obs.d_px[:, cams], confidence=obs.confidence[:, cams],
        occluded=obs.occluded[:, cams], times_s=obs.times_s,
        camera_names=tuple(obs.camera_names[c] for c in cams), joint_names=obs.joint_names, noise_px=obs.noise_px,
    )
    return Task(observations=sub, rig=Rig(tuple(rig[c] for c in cams)), skeleton=skeleton,
                bone_lengths_m=np.asarray(bone_lengths_m, dtype=np.float64), fps=float(fps), seed=int(seed),
                initial_pose_m=None if initial_pose_m is None else np.array(initial_pose_m, dtype=np.float64),
                task_id=task_id)


def task_from_observer(result, motion, seed: int, cameras: list[int] | None = None,
                       with_initial_pose: bool = True, task_id: str = "") -> Task:
    """The Task for one method run, from an observer's result.

    result: `bench.observe.ObserverResult`; only its observations and the rig it
        hands to methods (``task_rig``) go into the task.
    motion: the canonical ground-truth motion, used only for what the task may
        carry: bone lengths (the performer's skeleton) and the pose at the first
        observed frame (the seed's known initial pose).
    """
    return make_task(result.observations, result.task_rig, motion.skeleton,
                     np.median(motion.bone_lengths_m(), axis=0), result.true_rig[0].fps, seed,
                     result.gt_positions_m[0] if with_initial_pose else None, cameras, task_id)


# --------------------------------------------------------------------------- conformance kit

@dataclass(frozen=True)
class CheckResult:
    """One conformance verdict: check name, "pass" | "fail" | "skip", and what was seen."""

    check: str
    verdict: str
    detail: str


def _synthetic_problem(num_cameras: int, dropout: float, seed: int):
    """A small real problem: the DeepMimic walk (39 frames at 30 fps, 18 joints) filmed by
    `num_cameras` 320x240 cameras in a ring 4 m around the performer, 1-px oracle boxes."""
    from .camera import Camera, Rig, intrinsics_from_fov
    from .motion import to_canonical
    from .motion.deepmimic import clip_paths, read_deepmimic
    from .observe.oracle import OracleConfig, observe_oracle

    source = read_deepmimic(clip_paths()["walk"])
    motion = to_canonical(source)
    centre = motion.positions_m.reshape(-1, 3).mean(axis=0)
    K = intrinsics_from_fov(60.0, 320, 240)
    cams = []
    for k in range(num_cameras):
        a = 2 * np.pi * k / num_cameras + 0.3
        eye = centre + np.array([4.0 * np.sin(a), 0.3, 4.0 * np.cos(a)])
        cams.append(Camera.look_at(f"cam{k}", eye, centre, K, 320, 240, fps=motion.fps, exposure_s=1e-3))
    config = OracleConfig(box_px=1.0, dropout=dropout, occlusion="off")
    result = observe_oracle(motion, Rig(tuple(cams)), config, seed=seed)
    return result, motion


def conformance_task(method: Reconstructor, dropout: float = 0.0, seed: int = 0) -> tuple[Task, np.ndarray]:
    """A synthetic task sized to the method's requirements, and its ground truth float[F, J, 3]
    (kept by the kit, never given to the method)."""
    req = method.requirements
    cams = max(req.min_cameras, 1 if req.max_cameras == 1 else 2)
    result, motion = _synthetic_problem(cams, dropout, seed)
    task = task_from_observer(result, motion, seed=seed, with_initial_pose=True, task_id="conformance/walk")
    return task, result.gt_positions_m


def values_problem(pos: np.ndarray) -> str:
    """Why a prediction's values break the contract (Inf, a partly-NaN frame), or ""."""
    if np.isinf(pos).any():
        return "contains Inf"
    nan = np.isnan(pos)
    partial = nan.any(axis=(1, 2)) & ~nan.all(axis=(1, 2))
    if partial.any():
        return f"frame {int(np.argmax(partial))} is partly NaN (a failed frame must be a whole NaN row)"
    return ""


#: The least share of frames (%) a method must answer to do the job. `check-plugin` fails a method
#: below it on the conformance task (the seed's easy case: every joint seen by every camera through
#: 1-pixel boxes, the initial pose given; NaN for every frame would otherwise pass every other check),
#: and a board ranks a method below it after every method above it, whatever its scores (failed
#: frames are held and scored, but a method can still be worse than standing still: giving up must
#: never be a way up the board).
MIN_COVERAGE_PCT = 90.0


def check_plugin(method: Reconstructor | str, max_ms_per_frame: float = 200.0,
                 min_coverage_pct: float = MIN_COVERAGE_PCT, limits=None) -> list[CheckResult]:
    """Run a method on small synthetic tasks and check the Prediction contract.

    Checks: it runs; output shape [F, J, 3] and float dtype; values finite or whole
    NaN rows; it answers (gives a finite pose for) at least `min_coverage_pct` % of the
    frames ("coverage"); identical output for the same task and seed; missing observations
    (30 % dropout) handled; time per frame within `max_ms_per_frame`.

    limits: a `bench.sealed.Limits` to run the method as a benchmark run does — in its own
    sandboxed process under those wall-time and memory limits (needs a method spec, not an
    instance); None runs it in this process.
    """
    sealed = None
    if limits is not None:
        from .sealed import SealedMethod

        if not isinstance(method, str):
            raise TypeError("check_plugin with limits takes a method spec (it runs in its own process)")
        sealed = SealedMethod(method, limits)
    if isinstance(method, str):
        method = get_method(method)

    def call(t: Task):
        """The method's answer to t (a Prediction in this process, positions from a sealed run)."""
        if sealed is None:
            return method.reconstruct(t)
        result = sealed.run(t)
        if result.positions_m is None:
            raise RuntimeError(result.reason)
        return Prediction(result.positions_m)

    try:
        return _checks(method, call, max_ms_per_frame, min_coverage_pct)
    finally:
        if sealed is not None:
            sealed.close()


def _checks(method: Reconstructor, call, max_ms_per_frame: float, min_coverage_pct: float) -> list[CheckResult]:
    import time

    results: list[CheckResult] = []
    task, gt = conformance_task(method)
    try:
        t0 = time.perf_counter()
        first = call(task)
        elapsed = time.perf_counter() - t0
    except Exception as exc:  # the kit reports, it does not crash
        return [CheckResult("runs", "fail", f"{type(exc).__name__}: {exc}")]
    results.append(CheckResult("runs", "pass", f"{task.num_frames} frames, {task.num_cameras} camera(s)"))
    pos = np.asarray(getattr(first, "positions_m", None))
    shape_ok = isinstance(first, Prediction) and pos.shape == (task.num_frames, task.num_joints, 3) \
        and np.issubdtype(pos.dtype, np.floating)
    results.append(CheckResult("shape", "pass" if shape_ok else "fail",
                               f"positions_m {pos.shape} {pos.dtype}, expected "
                               f"({task.num_frames}, {task.num_joints}, 3) float"))
    if not shape_ok:
        return results
    problem = values_problem(pos)
    failed = int(np.isnan(pos).all(axis=(1, 2)).sum())
    err_mm = 1000 * np.nanmean(np.linalg.norm(pos - gt, axis=-1)) if failed < task.num_frames else float("nan")
    results.append(CheckResult("values", "fail" if problem else "pass",
                               problem or f"{failed} failed frame(s); mean joint error {err_mm:.1f} mm"))
    answered = 100.0 * float(np.isfinite(pos).all(axis=(1, 2)).mean())
    results.append(CheckResult("coverage", "pass" if answered >= min_coverage_pct else "fail",
                               f"answered {answered:.1f} % of {task.num_frames} frames (at least "
                               f"{min_coverage_pct:g} % required)"))
    second = call(task).positions_m
    same = np.array_equal(np.asarray(second), pos, equal_nan=True)
    results.append(CheckResult("deterministic", "pass" if same else "fail",
                               "identical output for the same task and seed" if same else
                               "two runs on the same task and seed differ"))
    if method.requirements.supports_missing:
        holey, _ = conformance_task(method, dropout=0.3, seed=1)
        try:
            out = np.asarray(call(holey).positions_m)
            ok = out.shape == pos.shape and not values_problem(out)
            detail = (f"30 % of observations missing: {int(np.isnan(out).all(axis=(1, 2)).sum())} failed frame(s)"
                      if ok else f"bad output with missing observations: {out.shape}, {values_problem(out)}")
        except Exception as exc:
            ok, detail = False, f"raised {type(exc).__name__}: {exc}"
        results.append(CheckResult("missing observations", "pass" if ok else "fail", detail))
    else:
        results.append(CheckResult("missing observations", "skip", "method declares supports_missing=False"))
    ms = 1000 * elapsed / task.num_frames
    results.append(CheckResult("time per frame", "pass" if ms <= max_ms_per_frame else "fail",
                               f"{ms:.2f} ms/frame (limit {max_ms_per_frame:g} ms/frame)"))
    return results


# --------------------------------------------------------------------------- CLI

def _cmd_methods(args) -> int:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="reconstruction methods")
    for col in ("name", "version", "requirements", "package"):
        table.add_column(col, no_wrap=col != "requirements")
    for name, origin in available_methods().items():
        target = _load_target(name)
        req = getattr(target, "requirements", None)
        version = getattr(target, "version", "")
        table.add_row(name, str(version), req.describe() if isinstance(req, Requirements) else "(factory: takes arguments)",
                      origin)
    Console(width=max(100, Console().width)).print(table)
    return 0


def _cmd_check_plugin(args) -> int:
    from .sealed import Limits

    if not (args.time_limit_s > 0 and args.memory_limit_gb > 0):
        raise InputError(None, "--time-limit-s/--memory-limit-gb", "must be positive")
    method = get_method(args.method)
    results = check_plugin(args.method, max_ms_per_frame=args.max_ms_per_frame, min_coverage_pct=args.min_coverage,
                           limits=Limits(args.time_limit_s, args.memory_limit_gb))
    width = max(len(r.check) for r in results)
    print(f"conformance of {method.label} v{method.version}:")
    for r in results:
        print(f"  {r.verdict.upper():4}  {r.check:<{width}}  {r.detail}")
    failed = [r for r in results if r.verdict == "fail"]
    print("verdict:", "FAIL" if failed else "PASS")
    return 1 if failed else 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser("methods", help="list the reconstruction methods and their requirements",
                              description="List every registered reconstruction method: the shipped baselines and "
                              f"those installed packages expose in the entry-point group '{ENTRY_POINT_GROUP}'.")
    p.set_defaults(func=_cmd_methods)
    p = subparsers.add_parser(
        "check-plugin", help="run the conformance kit on a method",
        description="Run a method on small synthetic tasks (the DeepMimic walk, 1-px oracle boxes) and check the "
        "Prediction contract: it runs, shape [F, J, 3], finite values or whole NaN rows, answers at least "
        f"{MIN_COVERAGE_PCT:g} % of the frames, determinism for a fixed seed, missing observations, time per frame. "
        "The method runs as in a benchmark run: in its own sandboxed process, under the same wall-time and memory "
        "limits. Exit code 0 when every check passes, 1 otherwise.")
    p.add_argument("method", help="method spec, e.g. dlt or 'lowpass(dlt, 6)'")
    p.add_argument("--max-ms-per-frame", type=float, default=200.0, metavar="MS",
                   help="time-per-frame limit, milliseconds (default 200)")
    p.add_argument("--min-coverage", type=float, default=MIN_COVERAGE_PCT, metavar="PCT",
                   help=f"least share of the frames the method must answer, %% (default {MIN_COVERAGE_PCT:g})")
    p.add_argument("--time-limit-s", type=float, default=60.0, metavar="S",
                   help="wall-time limit per task, enforced from outside the method's process (default 60)")
    p.add_argument("--memory-limit-gb", type=float, default=8.0, metavar="GB",
                   help="address-space limit of the method's process, GB (default 8, as a preset's run.memory_limit_gb)")
    p.set_defaults(func=_cmd_check_plugin)
