"""Blind submission, as public leaderboards run it: tasks out without the truth, predictions in.

1. ``mocapbench export-tasks --preset P DIR`` builds the preset's datasets and observations
   (the maintainer's cache keeps the truth) and writes every task a method of the preset
   would get — once per (observations, cameras, seed), whatever the method — into
   ``DIR/tasks/<task_id>/`` in the task-folder format of `bench.taskformat` (``task.json``,
   ``observations.npz``, ``calibration.json``, ``initial_pose.npz``; for a rendered cell also
   its cameras' RGB-only frames, ``frames/`` and ``frames.json``, for video methods), with
   ``DIR/index.json`` listing them (task id, track, cameras, frames, fps, whether it has video, the
   performer the frames show and the observer that made the observations; no truth), and a
   submission manifest template ``DIR/submission.toml`` (`Submission`; the folder: docs/tasks.md).
2. The method author runs their method anywhere and returns ``DIR/predictions/<task_id>.npz``
   holding ``positions_m`` float[F, J, 3] (world, m; a NaN row = a frame given up). With this
   package installed, ``mocapbench solve-tasks DIR --method SPEC`` does exactly that (each task
   in the method's sealed worker).
3. ``mocapbench score DIR --preset P --out RUN`` scores the predictions against the truth into a
   run folder like `mocapbench run`'s (results table, summary, run.json), as the method the
   manifest declares (name, version, track, video or not, which performers and observers it
   answers): a method that need not be installed here. Its jobs are built with a stand-in,
   `Declared`, whose requirements are the declaration's, and its rows carry the declared name and
   version. ``--method NAME`` alone scores as an installed method instead: for a shipped method the
   same table as ``mocapbench run --preset P --method NAME``. A task without a prediction, or with
   a malformed one (the wrong shape, Inf, another unit than metres), becomes that run's failure
   rows; a task the manifest's filters leave out is not scored.
"""

from __future__ import annotations

import errno
import json
import os
import time
import tomllib
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, Field
from pydantic.dataclasses import dataclass

from .atomic import atomic_write_text, check_writable_dir
from .body.performer import BODY_MODELS
from .config.types import _unique
from .dataset import cache_dir, content_key
from .errors import InputError
from .plugins import Prediction, Reconstructor, Requirements
from .spec import parse_spec
from .validation import STRICT_CONFIG, Bool, Name, parse

#: index.json's format: 2 adds each task's ``performer`` and ``observer`` (format 1 still reads).
INDEX_FORMAT = 2
READ_INDEX_FORMATS = (1, 2)
#: The submission manifest, in the export's folder.
SUBMISSION = "submission.toml"
#: The most bytes a submission manifest may take (it is untrusted input).
SUBMISSION_MAX_BYTES = 64 * 1024
TRACKS = ("monocular", "multi-view")

MethodName = Annotated[Name, Field(max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+\-]*$")]
Version = Annotated[Name, Field(max_length=100, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.+\-]*$")]
Bodies = Annotated[tuple[Literal[BODY_MODELS], ...], AfterValidator(_unique)]
Labels = Annotated[tuple[Name, ...], Field(max_length=100), AfterValidator(_unique)]


@dataclass(frozen=True, config=STRICT_CONFIG)
class Submission:
    """A blind submission's manifest (``submission.toml``): which method the predictions are from
    and which tasks it answers.

    method, version: what the result rows are labelled with (a plain name, no spec).
    track: "monocular" (tasks of exactly one camera) or "multi-view" (two or more).
    video: a video method answers only the tasks with frames (rendered cells).
    units: "m", the only unit predictions are in (a millimetre answer is refused, row by row).
    bodies: the performers it answers (`bench.body.performer.BODY_MODELS`; empty: every task,
        the oracle's included; given: only rendered tasks of those bodies).
    observers: the observers whose observations it answers ("oracle", "markers", ...; empty: all).
    """

    method: MethodName
    version: Version
    track: Literal["monocular", "multi-view"]
    video: Bool = False
    units: Literal["m"] = "m"
    bodies: Bodies = ()
    observers: Labels = ()

    def answers(self, performer: str, observer: str) -> bool:
        """Whether a task of this performer ("" unrendered) and observer is one the method answers."""
        return (not self.bodies or performer in self.bodies) and (not self.observers or observer in self.observers)

    @property
    def standin(self) -> str:
        """The spec of the `Declared` stand-in a run's jobs are built with."""
        return str(parse_spec(f'bench.blind:Declared(track="{self.track}", video={str(self.video).lower()})'))


def read_submission(path: str | Path) -> Submission:
    """The manifest in `path`, read as untrusted input (a regular file of bounded size, never through
    a symbolic link); InputError naming the file (and the field) otherwise."""
    from .taskformat import read_regular_file

    path = Path(path)
    try:
        data = read_regular_file(path, SUBMISSION_MAX_BYTES)
    except FileNotFoundError:
        raise InputError(path, None, "no submission manifest (export-tasks writes a template)") from None
    except OSError as exc:
        why = "a symbolic link" if exc.errno == errno.ELOOP else (exc.strerror or str(exc))
        raise InputError(path, None, f"cannot read the submission manifest ({why})") from None
    except ValueError as exc:
        raise InputError(path, None, str(exc)) from None
    try:
        doc = tomllib.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise InputError(path, None, f"not valid TOML: {exc}") from None
    return parse(Submission, doc, path)


def declared_submission(method: str, version: str, track: str, video: bool = False) -> Submission:
    """A `Submission` from the command line's flags; InputError naming the flag."""
    try:
        return parse(Submission, {"method": method, "version": version, "track": track, "video": video}, None)
    except InputError as exc:
        raise InputError(None, f"--{exc.field}", exc.cause) from None


class Declared(Reconstructor):
    """The stand-in of a submitted method that is not installed: its requirements are the
    declaration's (monocular: exactly one camera; multi-view: two or more; video: the frames), so
    the preset's jobs for it are the declared method's. It is scored, never run."""

    name = "declared"

    def __init__(self, track: str, video: bool = False):
        if track not in TRACKS:
            raise TypeError(f"track must be one of {', '.join(TRACKS)}, got {track!r}")
        if not isinstance(video, bool):
            raise TypeError(f"video must be true or false, got {video!r}")
        mono = track == "monocular"
        self.requirements = Requirements(
            min_cameras=1 if mono else 2, max_cameras=1 if mono else None, needs_frames=video
        )

    def reconstruct(self, task) -> Prediction:
        raise RuntimeError("a declared submission is scored from its predictions, never run")


def task_id(job) -> str:
    """The method-independent id of a job's task: its observations, cameras and seed."""
    return content_key("task", Path(job.observations_path).name, list(job.cameras), job.seed)


def _task_of(job, with_frames: bool = False):
    """(dataset, task) of a job, its task id the blind one; with_frames: the task carries a rendered
    cell's frames."""
    from .execute import job_task

    return job_task(job, task_id(job), with_frames)


def _jobs(preset: str, methods: list[str] | None, out: Path, cache):
    """(config, [(job, performer)]): the preset's jobs for `methods` (None: the preset's), each with
    the body its rendered cell films ("" for an oracle cell)."""
    from .execute import Executors, SerialExecutor
    from .plan import plan
    from .runner import expand_preset
    from .stages import Build, render_request

    config = expand_preset(preset, methods)
    cells = {}

    class _Build(Build):  # the cell each job is of
        def jobs_of(self, observation):
            jobs = super().jobs_of(observation)
            cells.update((job.job_id, observation.cell) for job in jobs)
            return jobs

    build = _Build(config, Path(out), cache_dir(cache), Executors(SerialExecutor()))
    jobs = [job for batch in build.jobs(plan(config)) for job in batch]
    bodies: dict[int, str] = {}
    for cell in cells.values():
        if cell.render is not None and cell.render not in bodies:
            bodies[cell.render] = render_request(config.renders[cell.render]).resolve()[1].body
    return config, [(job, bodies.get(cells[job.job_id].render, "")) for job in jobs]


def export_tasks(preset: str, out_dir: str | Path, cache=None) -> dict:
    """Write every task of `preset` (no truth) into out_dir; returns the index document."""
    from .taskformat import write_task

    out = Path(out_dir)
    try:
        check_writable_dir(out / "tasks")
    except OSError as exc:
        raise InputError(out, None, f"folder is not writable ({exc.strerror})") from None
    config, jobs = _jobs(preset, None, out, cache)
    entries: dict[str, dict] = {}
    for job, performer in jobs:
        tid = task_id(job)
        if tid in entries:
            continue
        _, task = _task_of(job, with_frames=True)
        write_task(task, out / "tasks" / tid)
        entries[tid] = {
            "task_id": tid,
            "track": job.track,
            "cameras": len(job.cameras),
            "frames": task.num_frames,
            "fps": task.fps,
            "video": task.frames is not None,
            "performer": performer,
            "observer": job.observer,
        }
    index = {
        "format": INDEX_FORMAT,
        "preset": config.preset,
        "tasks": sorted(entries.values(), key=lambda e: e["task_id"]),
    }
    atomic_write_text(out / "index.json", json.dumps(index, indent=1) + "\n")
    if not os.path.lexists(out / SUBMISSION):  # the author's filled-in manifest is kept
        atomic_write_text(out / SUBMISSION, submission_template(index))
    return index


def submission_template(index: dict) -> str:
    """The commented manifest `export-tasks` writes beside the tasks (it parses as written)."""
    tasks = index["tasks"]
    track = "multi-view" if any(t["track"] == "multi-view" for t in tasks) else "monocular"
    performers = sorted({t.get("performer", "") for t in tasks} - {""})
    observers = sorted({t.get("observer", "") for t in tasks} - {""})
    video = sum(1 for t in tasks if t["video"])
    return f"""# The submission manifest of a blind submission to preset {index["preset"]!r}: edit it and
# return it with predictions/ (docs/tasks.md). `mocapbench score DIR --preset P` reads it.

# The result rows' method name and version (a plain name: letters, digits, _ . + -).
method = "my-method"
version = "1"
# "monocular": the tasks of one camera; "multi-view": the tasks of two or more.
track = "{track}"
# true: a video method, answering only the tasks with frames/ ({video} of {len(tasks)} here).
video = false
# Predictions are in metres, the only unit (a millimetre answer is refused).
units = "m"
# Optional filters: the tasks a method answers; a task they leave out is not scored (a task they
# keep without a prediction is a failure). index.json gives each task's performer and observer.
# bodies: the performers of the rendered tasks (here: {", ".join(performers) or "none"}); given, the
#   oracle's tasks (no render, performer "") are left out.
# bodies = ["human"]
# observers: who made the observations (here: {", ".join(observers)}).
# observers = ["mediapipe"]

# Predictions: predictions/<task_id>.npz (numpy.savez), one per task answered, holding positions_m
# float[F, J, 3] (world, metres, Y up; F frames and J joints as the task's task.json and
# observations.npz; a frame given up is a whole NaN row).
"""


def solve_tasks(task_dir: str | Path, method: str, time_limit_s: float = 60.0, memory_limit_gb: float = 8.0) -> dict:
    """Run `method` on every exported task (sealed), writing ``predictions/<task_id>.npz``;
    returns {task_id: failure reason} for the tasks it did not answer."""
    from .plugins import get_method
    from .sealed import Limits, SealedMethod
    from .taskformat import read_task, write_prediction

    root = Path(task_dir)
    index = _read_index(root)
    requirements = get_method(method).requirements
    tasks = [(entry, read_task(root / "tasks" / str(entry["task_id"]))) for entry in index["tasks"]]  # all read first:
    sealed = SealedMethod(method, Limits(time_limit_s, memory_limit_gb))  # a damaged task folder is named
    failures = {}
    (root / "predictions").mkdir(exist_ok=True)  # before a worker starts or anything is written
    try:
        for entry, task in tasks:
            has = {"has_initial_pose": task.initial_pose_m is not None, "has_frames": task.frames is not None}
            body = entry.get("performer") or None  # index format 2 says what the frames show
            if not requirements.fits(task.num_cameras, **has, body=body)[0]:
                continue
            result = sealed.run(task)
            if result.positions_m is None:
                failures[entry["task_id"]] = result.reason
                continue
            path = write_prediction(root / "predictions", result.positions_m)
            path.replace(root / "predictions" / f"{entry['task_id']}.npz")
    finally:
        sealed.close()
    return failures


#: The most bytes index.json may take: it comes back with a submission (untrusted input).
INDEX_MAX_BYTES = 16 * 1024 * 1024


def _read_index(root: Path) -> dict:
    """index.json, read as untrusted input (a regular file of bounded size, not through a symbolic
    link); InputError naming it otherwise."""
    from .taskformat import read_regular_file

    path = root / "index.json"
    try:
        index = json.loads(read_regular_file(path, INDEX_MAX_BYTES))
    except FileNotFoundError:
        raise InputError(path, None, "no task index (write one with `mocapbench export-tasks`)") from None
    except OSError as exc:
        why = "a symbolic link" if exc.errno == errno.ELOOP else (exc.strerror or str(exc))
        raise InputError(path, None, f"cannot read the task index ({why})") from None
    except (ValueError, UnicodeDecodeError) as exc:  # too big, not a regular file, not JSON
        raise InputError(path, None, f"not a task index ({exc})"[:300]) from None
    if (
        not isinstance(index, dict)
        or index.get("format") not in READ_INDEX_FORMATS
        or not isinstance(index.get("tasks"), list)
    ):
        raise InputError(path, "format", f"not a mocapbench task index (format {INDEX_FORMAT})")
    return index


def score(task_dir: str | Path, preset: str, method: str | Submission | None, run_dir: str | Path, cache=None):
    """Score ``task_dir/predictions`` into run_dir as the preset's jobs of `method`: an installed
    method's spec, or a `Submission` (None: ``task_dir/submission.toml``), whose jobs are built with
    its `Declared` stand-in, filtered by its bodies and observers, and labelled with its name and
    version. Returns the results table."""
    from .dataset import save_npz_atomic
    from .plugins import get_method, values_problem
    from .results import results_frame
    from .rundir import run_info, write_run_json, write_tables
    from .scoring import failure_rows, score_prediction, shape_problem
    from .taskformat import prediction_bytes_bound, read_prediction

    root, run = Path(task_dir), Path(run_dir)
    _read_index(root)
    where = root / SUBMISSION if method is None else None  # the manifest a declaration error names
    if method is None:
        method = read_submission(root / SUBMISSION)
    try:
        check_writable_dir(run)
    except OSError as exc:
        raise InputError(run, None, f"run folder is not writable ({exc.strerror})") from None
    t0 = time.perf_counter()
    if isinstance(method, Submission):
        submission = method
        config, built = _jobs(preset, [submission.standin], run, cache)
        jobs = [
            replace(job, method=submission.method)
            for job, performer in built
            if submission.answers(performer, job.observer)
        ]
        if not jobs:
            raise InputError(
                where,
                "track" if not built else "bodies" if submission.bodies else "observers",
                f"no task of preset {config.preset!r} is one the submission answers "
                f"({submission.track}{', video' if submission.video else ''}"
                + (f", bodies {list(submission.bodies)}" if submission.bodies else "")
                + (f", observers {list(submission.observers)}" if submission.observers else "")
                + ")",
            )
        name = (submission.method,)
        config = replace(
            config,
            monocular=name if submission.track == "monocular" else (),
            multiview=name if submission.track == "multi-view" else (),
        )
        version = submission.version
    else:
        config, built = _jobs(preset, [method], run, cache)
        jobs = [job for job, _ in built]
        version = get_method(method).version
    rows: list[dict] = []
    for job in jobs:
        job = replace(job, predictions_path=str(run / "predictions" / f"{job.job_id}.npz"))
        path = root / "predictions" / f"{task_id(job)}.npz"
        if not os.path.lexists(path):
            rows += failure_rows(job, version, f"no prediction submitted ({path.name})")
            continue
        dataset, task = _task_of(job)
        try:  # a regular file of bounded size only: a submission folder is untrusted input
            pos = read_prediction(path, prediction_bytes_bound(task.num_frames, task.num_joints))
        except ValueError as exc:
            rows += failure_rows(job, version, f"wrong output: {exc}")
            continue
        problem = shape_problem(pos, (task.num_frames, task.num_joints, 3)) or values_problem(pos, task)
        if problem:
            rows += failure_rows(job, version, f"bad submission: {problem}")
            continue
        save_npz_atomic(job.predictions_path, positions_m=pos.astype(np.float64))
        rows += score_prediction(job, version, dataset, task, pos)
    df = results_frame(rows)
    write_tables(run, df)
    write_run_json(run, run_info(config, jobs, df, {"total_s": time.perf_counter() - t0}, submission=str(root)))
    return df
