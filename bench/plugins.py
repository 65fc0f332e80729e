"""The reconstructor plugin interface: `Task` in, `Prediction` out, one registry.

A method author subclasses `Reconstructor`, sets its class attributes (name,
version, requirements) and implements `reconstruct(task)`. A task holds only
what a real method could know — 2D observations, calibration, the skeleton with
bone lengths, optionally the initial pose (the seed's assumption), fps, a seed, and —
for a method that asks (``Requirements(needs_frames=True)``) — the cameras' RGB frames.
Ground truth never reaches a method.

Methods are found in one registry, the entry-point group
``mocapbench.reconstructors``: the shipped baselines (`reconstructors/`, listed
in mocapbench's own pyproject.toml) and any installed package's::

    [project.entry-points."mocapbench.reconstructors"]
    my-method = "my_package.module:MyMethod"

Entries load lazily (on first use), through the one `bench.registry.Registry` (`METHODS`).
A method spec (`bench.spec`) may take arguments: ``lowpass(dlt, 6)`` is the factory ``lowpass``
called with ("dlt", 6), ``lowpass(dlt, hz=6)`` with "dlt" and hz=6; a spec may also name an
unregistered class directly, ``my_package.module:MyMethod``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from .entrypoints import entry_points
from .environments import Environment
from .motion.core import Skeleton
from .registry import PluginLoadError, Registry  # noqa: F401 - PluginLoadError re-exported for callers
from .spec import Spec
from .task_frames import TaskFrames

if TYPE_CHECKING:  # imported for annotations only: plugins must not pull in later stages
    from .camera import Rig
    from .observations import Observations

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
    frames: None unless the method asks (``Requirements(needs_frames=True)``) and the task's
        cell was rendered; then a `bench.task_frames.TaskFrames` of the task's cameras (in task
        order, axis C of the observations): ``camera_names``, ``paths[c][f]`` (the frame files;
        in a sealed run, RGB-only EXRs in the method's task folder), ``times_s[c, f]``
        (mid-exposure, s), ``width_px`` / ``height_px``, and ``read(c, f)`` -> float32[H, W, 3]
        linear RGB. Only what a camera records: never the renderer's depth or part-id channels,
        nor the true intrinsics of the EXR header (``rig`` is the calibration to use).
    """

    observations: Observations
    rig: Rig
    skeleton: Skeleton
    bone_lengths_m: np.ndarray
    fps: float
    seed: int
    initial_pose_m: np.ndarray | None = None
    task_id: str = ""
    frames: TaskFrames | None = None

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
    """What a method needs: camera count range, an initial pose, whether it copes with
    missing observations (NaN uv), and whether it needs the cameras' frames (``Task.frames``:
    an end-to-end video method; it runs only on rendered cells, never on the oracle's), and
    the environment it runs in (``environment``: a `bench.environments.Environment`, its own venv
    built at set-up; None = the project's; docs/environments.md). ``bodies``: for a video method,
    the performers its frames must show for it to see anyone (`bench.body.performer.BODY_MODELS`
    names, the render setting ``body``; a markerless method: ``("human", "human+markers")``); empty:
    any. A video method ignores the observations, so it runs once per render, seed and cameras (on
    the cell of the render's first frame observer, `bench.stages.Build.jobs_of`), not once per
    frame observer."""

    min_cameras: int = 1
    max_cameras: int | None = None
    needs_initial_pose: bool = False
    supports_missing: bool = True
    needs_frames: bool = False
    environment: Environment | None = None
    bodies: tuple[str, ...] = ()

    def fits(
        self, num_cameras: int, has_initial_pose: bool, has_frames: bool = False, body: str | None = None
    ) -> tuple[bool, str]:
        """(True, "") when a task with this many cameras, pose and frames (rendered video, showing
        the performer `body`; None: not known) can be given to the method."""
        if num_cameras < self.min_cameras:
            return False, f"needs at least {self.min_cameras} cameras, task has {num_cameras}"
        if self.max_cameras is not None and num_cameras > self.max_cameras:
            return False, f"takes at most {self.max_cameras} cameras, task has {num_cameras}"
        if self.needs_initial_pose and not has_initial_pose:
            return False, "needs the initial pose, task has none"
        if self.needs_frames and not has_frames:
            return False, "needs the frames, task has none (not a rendered cell)"
        if self.needs_frames and self.bodies and body is not None and body not in self.bodies:
            return False, f"sees only the {', '.join(self.bodies)} performers, the frames show {body}"
        return True, ""

    def describe(self) -> str:
        cams = (
            f"{self.min_cameras}+"
            if self.max_cameras is None
            else (
                str(self.min_cameras)
                if self.min_cameras == self.max_cameras
                else f"{self.min_cameras}-{self.max_cameras}"
            )
        )
        bits = [f"cameras {cams}"]
        if self.needs_initial_pose:
            bits.append("initial pose")
        if self.needs_frames:
            bits.append("frames" + (f" of {'/'.join(self.bodies)}" if self.bodies else ""))
        bits.append("missing obs ok" if self.supports_missing else "no missing obs")
        if self.environment is not None:
            bits.append(f"environment {self.environment.name}")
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
    return entry_points(ENTRY_POINT_GROUP)


#: The methods: `Reconstructor` subclasses and factories returning one (``lowpass``). Entry points are
#: read through the module-level `_entry_points` at each call, so a test can fake an installed plugin.
METHODS: Registry[Reconstructor] = Registry(
    "method", ENTRY_POINT_GROUP, Reconstructor, factories=True, scan=lambda: _entry_points()
)


def available_methods() -> dict[str, str]:
    """Registry name -> the distribution that provides it ("mocapbench" for the shipped ones)."""
    return METHODS.available()


def method_target(name: str) -> Callable[..., Reconstructor] | type[Reconstructor]:
    """The class or factory registered as `name` (or ``package.module:Class``), not called:
    what `mocapbench methods` lists (a factory's requirements depend on its arguments)."""
    return METHODS.target(name)


def get_method(spec: str | Spec) -> Reconstructor:
    """An instance of the method named by `spec` (``dlt``, ``lowpass(dlt, 6)``, ``lowpass(dlt, hz=6)``):
    positional and keyword arguments passed as written, a nested spec as its text. `PluginLoadError`
    for a method that cannot be loaded, `InputError` for any other bad spec."""
    return METHODS.build(spec)


# --------------------------------------------------------------------------- tasks


def make_task(
    observations: Observations,
    rig: Rig,
    skeleton: Skeleton,
    bone_lengths_m: np.ndarray,
    fps: float,
    seed: int,
    initial_pose_m: np.ndarray | None = None,
    cameras: list[int] | None = None,
    task_id: str = "",
    frames: TaskFrames | None = None,
) -> Task:
    """A Task over a subset of cameras (all by default; a monocular track passes one index).

    frames: the frames of every camera of `rig` (`TaskFrames.from_dataset`), subset like the
    observations; None for a task without video.
    Raises ValueError when the observations' joints are not the skeleton's, in order, or the
    frames are not the observations' cameras and frame count.
    """
    from .camera import Rig
    from .observations import Observations

    obs = observations
    if tuple(obs.joint_names) != tuple(skeleton.joint_names):
        raise ValueError(
            f"observations are of joints {obs.joint_names[:4]}..., the skeleton is "
            f"{skeleton.joint_names[:4]}...: observe the canonical motion"
        )
    cams = list(range(len(obs.camera_names))) if cameras is None else list(cameras)
    sub = Observations(
        uv_px=obs.uv_px[:, cams],
        d_px=obs.d_px[:, cams],
        confidence=obs.confidence[:, cams],
        occluded=obs.occluded[:, cams],
        times_s=obs.times_s,
        camera_names=tuple(obs.camera_names[c] for c in cams),
        joint_names=obs.joint_names,
        noise_px=obs.noise_px,
    )
    if frames is not None:
        if tuple(frames.camera_names) != tuple(obs.camera_names) or frames.num_frames != obs.uv_px.shape[0]:
            raise ValueError(
                f"frames are of cameras {frames.camera_names} x {frames.num_frames} frames, the observations "
                f"of {tuple(obs.camera_names)} x {obs.uv_px.shape[0]}"
            )
        frames = TaskFrames(
            tuple(frames.camera_names[c] for c in cams),
            tuple(frames.paths[c] for c in cams),
            np.asarray(frames.times_s)[cams],
            frames.width_px,
            frames.height_px,
        )
    return Task(
        observations=sub,
        rig=Rig(tuple(rig[c] for c in cams)),
        skeleton=skeleton,
        bone_lengths_m=np.asarray(bone_lengths_m, dtype=np.float64),
        fps=float(fps),
        seed=int(seed),
        initial_pose_m=None if initial_pose_m is None else np.array(initial_pose_m, dtype=np.float64),
        task_id=task_id,
        frames=frames,
    )


def task_from_observer(
    result, motion, seed: int, cameras: list[int] | None = None, with_initial_pose: bool = True, task_id: str = ""
) -> Task:
    """The Task for one method run, from an observer's result.

    result: `bench.observe.ObserverResult`; only its observations and the rig it
        hands to methods (``task_rig``) go into the task.
    motion: the canonical ground-truth motion, used only for what the task may
        carry: bone lengths (the performer's skeleton) and the pose at the first
        observed frame (the seed's known initial pose).
    """
    return make_task(
        result.observations,
        result.task_rig,
        motion.skeleton,
        np.median(motion.bone_lengths_m(), axis=0),
        result.true_rig[0].fps,
        seed,
        result.gt_positions_m[0] if with_initial_pose else None,
        cameras,
        task_id,
    )


# --------------------------------------------------------------------------- conformance kit


#: The largest |coordinate| (m) an answer may hold: a studio is metres across, so anything past
#: this is not a position (and values like 1e160 would overflow the metrics' sums).
MAX_ABS_POSITION_M = 1000.0


#: A prediction whose median bone length is this many times the task's (or its inverse) is in
#: another unit: 1000x is millimetres, 100x centimetres, 0.001x kilometres.
UNIT_RATIO = 30.0


def task_bone_lengths_m(task) -> np.ndarray | None:
    """float[B] the bone lengths (m) a task gives for its skeleton's bones: ``bone_lengths_m``, else
    the initial pose's, else the skeleton's rest offsets'; None when none is finite and positive."""
    bones = np.asarray(task.skeleton.bones) if task is not None else np.zeros((0, 2), int)
    candidates = [np.asarray(task.bone_lengths_m, dtype=np.float64)] if task is not None else []
    if task is not None and task.initial_pose_m is not None and len(bones):
        pose = np.asarray(task.initial_pose_m, dtype=np.float64)
        candidates.append(np.linalg.norm(pose[bones[:, 1]] - pose[bones[:, 0]], axis=-1))
    if task is not None:
        candidates.append(np.linalg.norm(np.asarray(task.skeleton.offsets_m, dtype=np.float64), axis=-1)[bones[:, 1]])
    for lengths in candidates:
        good = lengths[np.isfinite(lengths) & (lengths > 0)]
        if good.size:
            return lengths
    return None


def _unit_problem(pos: np.ndarray, task) -> str:
    """Why the prediction's size says it is in another unit than metres ('' when it is not)."""
    reference = task_bone_lengths_m(task)
    if reference is None:
        return ""
    bones = np.asarray(task.skeleton.bones)
    if pos.ndim != 3 or pos.shape[1] != task.num_joints or not len(bones):
        return ""
    lengths = np.linalg.norm(pos[:, bones[:, 1]] - pos[:, bones[:, 0]], axis=-1)  # [F, B]
    ratios = lengths / reference
    ratios = ratios[np.isfinite(ratios) & (ratios > 0)]
    if not ratios.size:
        return ""
    ratio = float(np.median(ratios))
    if ratio > UNIT_RATIO:
        unit = "millimetres" if ratio > 300 else "centimetres"
    elif ratio < 1 / UNIT_RATIO:
        unit = "kilometres" if ratio < 1 / 300 else "some other unit"
    else:
        return ""
    shown = f"{ratio:.0f}" if ratio >= 10 else f"{ratio:.2g}"
    return f"bone lengths are ~{shown}x the task's: {unit}? predictions are in metres"


def values_problem(pos: np.ndarray, task=None) -> str:
    """Why a prediction's values break the contract (Inf, a partly-NaN frame, a coordinate past
    `MAX_ABS_POSITION_M`, and, given its `task`, bone lengths ~1000x or 0.001x the task's, i.e.
    another unit than metres; off by more than `UNIT_RATIO` either way), or ""."""
    if np.isinf(pos).any():
        return "contains Inf"
    nan = np.isnan(pos)
    partial = nan.any(axis=(1, 2)) & ~nan.all(axis=(1, 2))
    if partial.any():
        return f"frame {int(np.argmax(partial))} is partly NaN (a failed frame must be a whole NaN row)"
    far = np.abs(np.where(nan, 0.0, pos)) > MAX_ABS_POSITION_M
    if far.any():
        f, j, _ = np.argwhere(far)[0]
        unit = _unit_problem(pos, task) if task is not None else ""
        return (
            f"frame {f} joint {j} is {float(np.abs(pos[f, j]).max()):.3g} m from the origin, "
            f"past the {MAX_ABS_POSITION_M:g} m bound of any scene" + (f" ({unit})" if unit else "")
        )
    return _unit_problem(pos, task) if task is not None else ""


#: The least share of frames (%) a method must answer to do the job. `check-plugin` fails a method
#: below it on the conformance task (the seed's easy case: every joint seen by every camera through
#: 1-pixel boxes, the initial pose given; NaN for every frame would otherwise pass every other check),
#: and a board ranks a method below it after every method above it, whatever its scores (failed
#: frames are held and scored, but a method can still be worse than standing still: giving up must
#: never be a way up the board).
MIN_COVERAGE_PCT = 90.0
