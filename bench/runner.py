"""The benchmark run: a preset expanded into a matrix, every stage cached, one results table.

Matrix: clips x rigs x observers (the oracle at every combination of the preset's box sizes and
noise levels; on rendered cells, every frame observer of ``[render] observers``, loaded from the
registry `bench.observe.registry`) x seeds x methods. A method runs where its requirements fit: the **monocular**
track gives it one camera of each rig (the first, or each in turn:
``[methods] monocular_cameras``), the **multi-view** track all cameras of each rig with
two or more.

Stages and their cache (``$MOCAPBENCH_CACHE``, default ``.mocapbench/``), keyed by content:
datasets (clip x rig, `bench.dataset`), observations (dataset x observer x seed). A rerun
skips what exists. Method runs are isolated: an exception, a wrong shape, non-finite
garbage or a run past ``time_limit_s`` becomes a failure row with the reason; the run goes on.
A method that declares ``needs_frames`` (an end-to-end video method) runs only on rendered
cells, where its task carries the cameras' RGB frames (`bench.task_frames`).

Output in the run folder: ``results.parquet`` and ``results.csv`` (one row per job x metric x
joint group, sorted, so the same seed and inputs give byte-identical tables; columns in
`bench.results.RESULT_COLUMNS`), ``detector.parquet`` and ``detector.csv`` (each frame
observer's quality per rendered cell and replicate), ``summary.parquet``
and ``summary.csv`` (per track, condition, method, metric and joint group: mean over cells, 95 %
interval over cells, replicate spread, ranks; `bench.results`), ``pairwise.parquet`` and
``pairwise.csv`` (every pair of methods on their common cells), ``run.json``
(expanded config, versions, wall time per stage, the jobs) and ``predictions/<job>.npz``
(per-frame positions, for the report's plots).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from . import __version__
from .atomic import atomic_write_text, check_writable_dir
from .calibration import load_calibration_json, save_calibration_json
from .config import (
    CALIBRATION_PER_UNIT,
    ORACLE_FACTORS,
    CameraPatch,
    OracleConfig,
    RenderRequestTable,
    ReportTable,
    SweepTable,
    load_preset,
)
from .dataset import Dataset, build_dataset, cache_dir, content_key, load_dataset, save_npz_atomic
from .errors import InputError
from .metrics import MetricContext, evaluate
from .motion.catalog import find_clip
from .observe import FrameSource, Observations, OracleObserver, TruthSource, get_observer
from .plugins import get_method, make_task, values_problem
from .results import (
    MARKER_QUALITY,
    SCHEMA_VERSION,
    SETTING_COLUMNS,
    Job,
    detector_frame,
    results_frame,
    settings_of,
    write_detector,
    write_results,
)
from .statistics import write_summary


@dataclass(frozen=True)
class RunConfig:
    """A preset expanded: everything that decides the results (typed settings from `bench.config`)."""

    preset: str
    clips: tuple[str, ...]
    rigs: tuple[str, ...]
    observers: tuple[OracleConfig, ...]  # one oracle observer per level
    seeds: tuple[int, ...]
    monocular: tuple[str, ...]
    multiview: tuple[str, ...]
    monocular_cameras: str = "first"  # "first" | "each"
    time_limit_s: float = 60.0
    memory_limit_gb: float = 8.0  # address space of a method's process (RLIMIT_AS)
    camera: CameraPatch = CameraPatch()  # the preset's overrides of every camera
    renders: tuple[RenderRequestTable, ...] = ()  # which cells are also rendered, how, and their frame observers
    clip_windows: dict = field(default_factory=dict)  # clip -> (start_s, end_s)
    sweeps: tuple[SweepTable, ...] = ()  # degradation curves (bench.sweeps), beside the main matrix
    main: bool = True  # run the main matrix (False: the sweeps only, `mocapbench sweep`)
    report: ReportTable = ReportTable()  # how the boards present it (the reference condition); the gate ignores it

    def render_tables(self, rig: str, clip: str) -> tuple[RenderRequestTable, ...]:
        """The render tables that also render the (clip, rig) cell (none: an oracle-only cell)."""
        return tuple(t for t in self.renders if rig in t.rigs and clip in (t.clips or self.clips))


def expand_preset(
    name_or_path: str, methods: list[str] | None = None, add_methods: list[str] | None = None
) -> RunConfig:
    """Read a preset into a RunConfig; `methods` (specs) replaces both method lists when given;
    `add_methods` (specs, ``--add-method``) adds to them, each on the tracks its requirements fit."""
    preset = load_preset(name_or_path)
    mono, multi = list(preset.methods.monocular), list(preset.methods.multiview)
    if methods and add_methods:
        raise InputError(None, "--add-method", "cannot be combined with --method (which replaces the preset's methods)")
    for spec in add_methods or ():
        if spec in mono or spec in multi:
            raise InputError(None, "--add-method", f"{spec!r} is already listed in preset {preset.name!r}'s methods")
        req = get_method(spec).requirements
        mono += [spec] if req.min_cameras <= 1 else []
        multi += [spec] if req.max_cameras is None or req.max_cameras >= 2 else []
    if methods:  # --method: these specs only, on the preset's tracks for them, else where they fit
        chosen_mono = [m for m in methods if m in mono]
        chosen_multi = [m for m in methods if m in multi]
        for spec in (m for m in methods if m not in mono and m not in multi):
            req = get_method(spec).requirements
            if req.min_cameras <= 1:
                chosen_mono.append(spec)
            if req.max_cameras is None or req.max_cameras >= 2:
                chosen_multi.append(spec)
        mono, multi = chosen_mono, chosen_multi
    if not mono and not multi:
        raise InputError(preset.path, "methods", "no methods (a [methods] table with monocular / multiview lists)")
    for i, clip_name in enumerate(preset.clips):  # an unknown clip fails now, naming the preset's field
        try:
            find_clip(clip_name)
        except InputError as exc:
            raise InputError(preset.path, f"clips[{i}]", exc.cause) from None
    for track, specs in (("monocular", preset.methods.monocular), ("multiview", preset.methods.multiview)):
        for i, spec in enumerate(specs):
            try:
                get_method(spec)  # unknown methods and bad arguments fail now, naming the preset's field
            except InputError as exc:
                raise InputError(preset.path, f"methods.{track}[{i}]", f"{spec!r}: {exc.cause}") from None
    _check_frame_observers(preset)
    return RunConfig(
        preset=preset.name,
        clips=preset.clips,
        rigs=preset.rigs,
        observers=preset.observer.configs(),
        seeds=preset.seeds,
        monocular=tuple(mono),
        multiview=tuple(multi),
        monocular_cameras=preset.methods.monocular_cameras,
        time_limit_s=preset.run.time_limit_s,
        memory_limit_gb=preset.run.memory_limit_gb,
        camera=preset.camera,
        renders=preset.renders,
        clip_windows=dict(preset.clip_windows),
        sweeps=preset.sweeps,
        report=preset.report,
    )


def _check_frame_observers(preset) -> None:
    """Every render table's observers load, watch frames, and film each of its cells once: an
    observer listed twice in a table, or by two tables that render one (clip, rig) cell, would
    make two result rows with one key. InputError naming the preset's field otherwise."""
    filmed: dict[tuple[str, str, str], int] = {}  # (clip, rig, observer label) -> render table
    for t, table in enumerate(preset.renders):
        fld = preset.render_field(t)
        labels: list[str] = []
        for i, spec in enumerate(table.observers):
            observer = get_observer(spec, preset.path, f"{fld}.observers[{i}]")  # unknown names and settings fail now
            labels.append(observer.label)
            if labels[-1] in labels[:-1]:
                raise InputError(
                    preset.path,
                    f"{fld}.observers[{i}]",
                    f"{spec!r} is {labels[-1]!r}, listed twice (with its defaults)",
                )
            if observer.needs != "frames":
                raise InputError(
                    preset.path,
                    f"{fld}.observers[{i}]",
                    f"{spec!r} observes the ground truth, not the frames (oracle levels go in [observer])",
                )
            for clip in table.clips or preset.clips:
                for rig in table.rigs:
                    other = filmed.setdefault((clip, rig, observer.label), t)
                    if other != t:
                        raise InputError(
                            preset.path,
                            f"{fld}.observers[{i}]",
                            f"{observer.label!r} already films {clip} / {rig} in render[{other}] "
                            "(an observer films a cell once)",
                        )


def config_record(config: RunConfig) -> dict:
    """The config as run.json records it and as its key (``config_key``) is computed: every field."""
    return asdict(config)


def one_off_sweep(config: RunConfig, sweep: SweepTable) -> RunConfig:
    """`config` running only `sweep` (``mocapbench sweep``): its clips, rigs and methods must be the
    preset's; InputError naming the flag otherwise."""
    from .config import load_rig

    for key, flag in (("clips", "--clip"), ("rigs", "--rig")):
        have = getattr(config, key)
        missing = [n for n in getattr(sweep, key) if n not in have]
        if missing:
            raise InputError(None, flag, f"{missing[0]!r} is not one of the preset's {key} ({', '.join(have)})")
    missing = [m for m in sweep.methods if m not in config.monocular + config.multiview]
    if missing:
        raise InputError(None, "--method", f"{missing[0]!r} is not one of the preset's methods")
    if sweep.factor == "exposure_s" and not config.renders:
        raise InputError(None, "--factor", f"an exposure sweep films rendered cells; {config.preset!r} renders none")
    if sweep.factor == "num_cameras":
        have = len(load_rig(sweep.rigs[0]).cameras)
        if max(sweep.values) > have:
            raise InputError(None, "--values", f"rig {sweep.rigs[0]!r} has {have} cameras, got {max(sweep.values):g}")
    return replace(config, sweeps=(sweep,), main=False)


def sweep_reference(config: RunConfig, sweep: SweepTable) -> float:
    """The swept factor's value at the preset's reference setting: the first observer level's
    settings, the calibration error the observer table sets (in levels of ``per_unit``), the rig's
    exposure, all of the rig's cameras."""
    from .config import load_rig

    reference = config.observers[0]
    if sweep.factor in ORACLE_FACTORS:
        return float(getattr(reference, sweep.factor))
    if sweep.factor == "calibration":
        unit = sweep.per_unit
        levels = [getattr(reference, k) / getattr(unit, k) for k in CALIBRATION_PER_UNIT if getattr(unit, k) > 0]
        return float(max(levels, default=0.0))
    rigs = sweep.rigs or (config.renders[0].rigs if sweep.factor == "exposure_s" else config.rigs)
    rig = load_rig(rigs[0], overrides=config.camera)
    if sweep.factor == "exposure_s":
        return float(rig.cameras[0].exposure_s)
    return float(len(rig.cameras))


def _render_request(render: RenderRequestTable, seed: int = 0):
    from .render import RenderRequest

    return RenderRequest(scene=render.scene, preset=render.preset, overrides=render.overrides.items(), seed=seed)


def _base_row(job: Job, version: str) -> dict:
    return {
        "track": job.track,
        "clip_name": job.clip,
        "rig": job.rig,
        "cameras": job.camera_label,
        "observer": job.observer,
        **{c: getattr(job, c) for c in SETTING_COLUMNS},
        "sweep": job.sweep,
        "sweep_value": job.sweep_value,
        "method": job.method,
        "version": version,
        "seed": job.seed,
    }


def _failure(job: Job, version: str, reason: str) -> list[dict]:
    return [
        dict(
            _base_row(job, version),
            metric="failure_rate",
            joint_group="all",
            value=100.0,
            unit="%",
            higher_is_better=False,
            status="failed",
            reason=reason,
            detail="",
        )
    ]


def job_task(job: Job, task_id: str, with_frames: bool = False):
    """(dataset, the `Task` a method gets) of a job: its observations, the calibration it is handed,
    the skeleton with bone lengths, the initial pose, its cameras; with_frames: the rendered cell's
    frames too (`bench.task_frames`; a job without frames gets none)."""
    from .task_frames import TaskFrames

    dataset = load_dataset(job.dataset_dir)
    frames = TaskFrames.from_dataset(job.dataset_dir) if with_frames and job.has_frames else None
    task = make_task(
        Observations.load_npz(job.observations_path),
        load_calibration_json(job.task_rig_path),
        dataset.skeleton,
        dataset.bone_lengths_m,
        dataset.fps,
        job.seed,
        dataset.positions_m[0],
        list(job.cameras),
        task_id=task_id,
        frames=frames,
    )
    return dataset, task


def run_job(job: Job) -> tuple[list[dict], dict]:
    """Run one method on its task in the method's sealed worker process (`bench.sealed`) and
    score it. Returns (result rows, timings in s).

    Never raises for a method's fault: a crash, ``os._exit``, a signal, a run past the time
    limit, a memory error, a wrong shape, Inf or partly-NaN frames become one failure row with
    the reason. A method with ``needs_frames`` gets the task's frames (RGB-only copies of the
    rendered cell's, in its task folder; `bench.task_frames`); no other method does.
    """
    from .sealed import Limits, sealed_method

    timings = {"reconstruct_s": 0.0, "evaluate_s": 0.0, "isolation_s": 0.0, "worker_start_s": 0.0}
    method = get_method(job.method)
    version = method.version
    if method.requirements.needs_frames and not job.has_frames:
        return _failure(job, version, "needs the frames, task has none (not a rendered cell)"), timings
    # only a method that asks gets (and pays for) the video
    dataset, task = job_task(job, job.job_id, with_frames=method.requirements.needs_frames)
    worker = sealed_method(job.method, Limits(job.time_limit_s, job.memory_limit_gb), [Path(h) for h in job.hidden])
    result = worker.run(task)
    timings["reconstruct_s"], timings["isolation_s"] = result.method_s, result.overhead_s
    timings["worker_start_s"] = result.start_s
    if result.positions_m is None:
        return _failure(job, version, result.reason), timings
    pos = result.positions_m
    expected = (task.num_frames, task.num_joints, 3)
    if pos.shape != expected or not np.issubdtype(pos.dtype, np.floating):
        return _failure(
            job, version, f"wrong output: positions_m {pos.shape} {pos.dtype}, expected {expected} float"
        ), timings
    problem = values_problem(pos)
    if problem:
        return _failure(job, version, f"bad values: {problem}"), timings
    save_npz_atomic(job.predictions_path, positions_m=pos.astype(np.float64))
    t1 = time.perf_counter()
    rows = score_prediction(job, version, dataset, task, pos)
    timings["evaluate_s"] = time.perf_counter() - t1
    return rows, timings


def score_prediction(job: Job, version: str, dataset: Dataset, task, positions_m: np.ndarray) -> list[dict]:
    """The result rows of one method run's answer against the dataset's ground truth."""
    ctx = MetricContext(
        fps=dataset.fps,
        joint_names=dataset.skeleton.joint_names,
        bones=dataset.skeleton.bones,
        contacts=dataset.contacts,
        cameras=list(task.rig),
        observations=task.observations,
    )
    scores = evaluate(dataset.positions_m, positions_m, ctx)
    base = _base_row(job, version)
    return [
        dict(
            base,
            metric=s.metric,
            joint_group=s.group,
            value=float(s.value),
            unit=s.unit,
            higher_is_better=bool(s.higher_is_better),
            status="ok",
            reason="",
            detail=json.dumps(s.detail, sort_keys=True, default=_jsonable) if s.detail else "",
        )
        for s in scores
    ]


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _one_metric_thread() -> None:
    """Pool worker initializer: the pool's processes already fill the cores, so each scores on one
    thread; and the sealed method workers it starts are stopped (their folders removed) when it exits
    (a pool process ends without running atexit handlers)."""
    from multiprocessing.util import Finalize

    from .metrics.base import THREADS_ENV
    from .sealed import close_all

    os.environ[THREADS_ENV] = "1"
    Finalize(None, close_all, exitpriority=10)


def _progress(total: int, label: str):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(
        TextColumn(f"[bold]{label}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.description}"),
        transient=False,
        disable=not sys.stderr.isatty(),
    )


def _clip_ref(config: RunConfig, clip_name: str):
    clip = find_clip(clip_name)
    if clip_name in config.clip_windows:
        clip = replace(clip, window_s=tuple(config.clip_windows[clip_name]))
    return clip


def prepare(
    config: RunConfig, run_dir: Path, cache: Path, client=None, submit=None, pool=None, verify: bool = False
) -> tuple[list[Job], dict, list[dict]]:
    """Stages 1-2: datasets and observations, both cached; returns the method jobs (in a fixed
    order), stage times and the detector-quality rows.

    Oracle cells come first, then the rendered ones: one rendered dataset per replicate (the
    path tracer's sample seed and the sensor noise are the replicate's; Dask shards when
    `client` is given), each observed by every frame observer of its render table.
    ``submit(jobs)`` is called with each batch of jobs as soon as its inputs exist, so an executor
    runs the oracle cells' methods while the frames render. With a process ``pool`` the renders
    (one pool task per rendered cell, queued first) and the frame observers run there too: the
    renders use both cores while this process builds the oracle cells.
    """
    from .config import load_rig

    submit = submit or (lambda batch: None)
    times = {"dataset_s": 0.0, "observe_s": 0.0}
    frames = {"dataset": 0, "observe": 0}
    jobs: list[Job] = []
    rendered_cells = [  # (render table, clip, rig) of every rendered cell
        (table, _clip_ref(config, clip_name), load_rig(rig_name, overrides=config.camera))
        for clip_name in (config.clips if config.main else ())
        for rig_name in config.rigs
        for table in config.render_tables(rig_name, clip_name)
    ]
    renders = [  # pool tasks, queued before any method job
        pool.submit(_render_cell, clip, rig_spec, [_render_request(table, s) for s in config.seeds], cache, verify)
        for table, clip, rig_spec in (rendered_cells if pool is not None and client is None else ())
    ]
    for clip_name in config.clips if config.main else ():
        clip = _clip_ref(config, clip_name)
        for rig_name in config.rigs:
            t0 = time.perf_counter()
            rig_spec = load_rig(rig_name, overrides=config.camera)
            dataset = build_dataset(
                clip, rig_spec, cache, verify=verify
            )  # ground truth + calibration: the oracle's input
            times["dataset_s"] += time.perf_counter() - t0
            frames["dataset"] += dataset.num_frames * len(dataset.rig)
            for oracle in config.observers:
                for seed in config.seeds:
                    t0 = time.perf_counter()
                    obs_path, rig_path = _observations(dataset, oracle, seed, cache)
                    times["observe_s"] += time.perf_counter() - t0
                    frames["observe"] += dataset.num_frames * len(dataset.rig)
                    batch = _jobs_for(config, dataset, oracle, seed, obs_path, rig_path, run_dir)
                    jobs += batch
                    submit(batch)
    if renders:  # one bar for the pool's renders (each pool task renders one cell's replicates)
        t0 = time.perf_counter()
        with _progress(len(renders), "renders") as bar:
            task = bar.add_task("", total=len(renders))
            for _ in as_completed(renders):
                bar.update(task, advance=1)
        times["dataset_s"] += time.perf_counter() - t0  # the wait: the renders ran beside the oracle cells
    detections = []  # (seed, observer spec, dataset folder, detection result or future)
    for n, (table, clip, rig_spec) in enumerate(rendered_cells):
        t0 = time.perf_counter()
        if renders:
            built = renders[n].result()
        else:
            requests = [_render_request(table, seed) for seed in config.seeds]
            built = _render_cell(clip, rig_spec, requests, cache, verify, client)
        times["dataset_s"] += time.perf_counter() - t0
        for seed, (folder, rendered) in zip(config.seeds, built):
            rendered_ds = load_dataset(folder)
            times["render_s"] = times.get("render_s", 0.0) + rendered["render_s"]
            frames["render"] = frames.get("render", 0) + rendered["rendered"]
            frames["detect"] = frames.get("detect", 0) + rendered_ds.num_frames * len(rendered_ds.rig)
            for spec in table.observers:
                if pool is not None:
                    future = pool.submit(_frame_observations, rendered_ds.path, cache, spec, seed)
                    detections.append((seed, spec, rendered_ds.path, future))
                else:
                    t1 = time.perf_counter()
                    result = _frame_observations(rendered_ds.path, cache, spec, seed)
                    detections.append((seed, spec, rendered_ds.path, result))
                    times["detect_s"] = times.get("detect_s", 0.0) + time.perf_counter() - t1
    quality_rows: list[dict] = []
    t1 = time.perf_counter()
    for seed, spec, folder, result in detections:
        obs_path, rig_path, quality = result.result() if pool is not None else result
        rendered_ds = load_dataset(folder)
        observer = get_observer(spec)
        quality_rows += _quality_rows(rendered_ds, quality, seed, observer)
        batch = _jobs_for(
            config, rendered_ds, None, seed, obs_path, rig_path, run_dir, observer=observer.label, has_frames=True
        )
        jobs += batch
        submit(batch)
    if pool is not None and detections:
        times["detect_wait_s"] = time.perf_counter() - t1  # the detector ran beside the renders
    for sweep in config.sweeps:
        t0 = time.perf_counter()
        batch = _sweep_jobs(config, sweep, run_dir, cache, client, verify)
        times["sweeps_s"] = times.get("sweeps_s", 0.0) + time.perf_counter() - t0
        jobs += batch
        submit(batch)
    return jobs, {"times": times, "camera_frames": frames}, quality_rows


def _render_cell(clip, rig_spec, requests, cache: Path, verify: bool, client=None) -> list[tuple[Path, dict]]:
    """The rendered datasets of one cell, one per request (replicate): (folder, render timing)
    each. Plain data in and out, so it runs as a pool task; there it shows no progress bar of its
    own (`prepare` shows one for all the pool's renders)."""
    from .render import build_rendered_datasets

    built = build_rendered_datasets(
        clip, rig_spec, requests, cache, progress=_in_main_process(), client=client, verify=verify
    )
    return [(dataset.path, timing) for dataset, timing in built]


def _in_main_process() -> bool:
    """Whether this is the process the run started in (not a pool worker)."""
    import multiprocessing

    return multiprocessing.parent_process() is None


def _sweep_oracle(reference: OracleConfig, sweep: SweepTable, value: float) -> OracleConfig:
    """The reference observer with the swept factor set to `value`."""
    if sweep.factor in ORACLE_FACTORS:
        return replace(reference, **{sweep.factor: float(value)})
    if sweep.factor == "calibration":
        return replace(reference, **{k: float(value) * getattr(sweep.per_unit, k) for k in CALIBRATION_PER_UNIT})
    return reference


def camera_subset(n: int, count: int) -> tuple[int, ...]:
    """`n` of a rig's `count` cameras (in rig order, a ring's cameras around it), evenly spaced:
    cameras 0, 2, 4, 6 of 8 for n = 4. A pair is a quarter of the rig apart (0 and 2 of 8): two
    opposite cameras look down one line, and their rays cannot triangulate."""
    if n == 2 and count >= 4:
        return (0, count // 4)
    return tuple(sorted({int(round(k * count / n)) % count for k in range(n)}))


def _sweep_jobs(config: RunConfig, sweep: SweepTable, run_dir: Path, cache: Path, client, verify: bool) -> list[Job]:
    """The method jobs of one sweep: its cells filmed once per value (`bench.sweeps`)."""
    from .config import load_rig

    rendered = sweep.factor == "exposure_s"
    tables = config.renders if rendered else ()
    clips = sweep.clips or (_union(t.clips or config.clips for t in tables) if rendered else config.clips)
    rigs = sweep.rigs or (_union(t.rigs for t in tables) if rendered else config.rigs)
    methods = set(sweep.methods or config.monocular + config.multiview)
    reference = config.observers[0]
    jobs: list[Job] = []
    for clip_name in clips:
        clip = _clip_ref(config, clip_name)
        for rig_name in rigs:
            rig_spec = load_rig(rig_name, overrides=config.camera)
            for value in sweep.values:
                observed = _sweep_observations(config, sweep, value, clip, rig_spec, reference, cache, client, verify)
                for seed, dataset, obs_path, rig_path, oracle, observer in observed:
                    cells = _jobs_for(
                        config,
                        dataset,
                        oracle,
                        seed,
                        obs_path,
                        rig_path,
                        run_dir,
                        observer,
                        sweep.label,
                        value,
                        has_frames=oracle is None,  # a frame observer's: a rendered cell
                    )
                    for job in cells:
                        job = _camera_count_job(job, sweep, value, len(dataset.rig), run_dir)
                        if job is not None and job.method in methods:
                            jobs.append(job)
    return jobs


def _union(groups) -> tuple[str, ...]:
    """The names of several lists, each once, in first-seen order."""
    return tuple(dict.fromkeys(name for group in groups for name in group))


def _sweep_observations(config, sweep, value, clip, rig_spec, reference, cache, client, verify):
    """(seed, dataset, observations, task rig, oracle settings or None for a frame observer, the
    observer's label) per replicate (and frame observer) at one swept value. An exposure sweep
    films its cell through each render table that renders it (every table, for a cell none of
    them renders), seen by that table's observers."""
    if sweep.factor == "exposure_s":  # rendered through cameras with this exposure, seen by the frame observers
        from .render import build_rendered_datasets

        spec = replace(rig_spec, cameras=tuple(replace(c, exposure_s=float(value)) for c in rig_spec.cameras))
        for table in config.render_tables(rig_spec.name, clip.name) or config.renders:
            requests = [_render_request(table, seed) for seed in config.seeds]
            built = build_rendered_datasets(clip, spec, requests, cache, client=client, verify=verify)
            for seed, (dataset, _) in zip(config.seeds, built):
                for observer_spec in table.observers:
                    obs_path, rig_path, _quality = _frame_observations(dataset.path, cache, observer_spec, seed)
                    label = get_observer(observer_spec).label
                    yield seed, load_dataset(dataset.path), obs_path, rig_path, None, label
        return
    dataset = build_dataset(clip, rig_spec, cache, verify=verify)
    oracle = _sweep_oracle(reference, sweep, value)
    for seed in config.seeds:
        obs_path, rig_path = _observations(dataset, oracle, seed, cache)
        yield seed, dataset, obs_path, rig_path, oracle, OracleObserver.name


def _camera_count_job(job: Job, sweep: SweepTable, value: float, num_cameras: int, run_dir: Path) -> Job | None:
    """A camera-count sweep runs the multi-view methods on an evenly spaced subset of the rig (its
    own job id); None where the method's requirements do not fit. Other sweeps keep the job."""
    if sweep.factor != "num_cameras":
        return job
    if job.track != "multi-view":
        return None
    cams = camera_subset(int(value), num_cameras)
    if not get_method(job.method).requirements.fits(len(cams), has_initial_pose=True, has_frames=job.has_frames)[0]:
        return None
    job_id = content_key(job.job_id, "cameras", cams)
    return replace(
        job,
        cameras=cams,
        camera_label=f"{len(cams)} of {num_cameras}",
        job_id=job_id,
        predictions_path=str(run_dir / "predictions" / f"{job_id}.npz"),
    )


def _marker_observations(dataset_dir: Path, cache: Path) -> tuple[Path, Path, dict]:
    """The marker detector's observations of a rendered dataset (`_frame_observations`)."""
    return _frame_observations(dataset_dir, cache, "markers", 0)


def _frame_observations(dataset_dir: Path, cache: Path, spec: str, seed: int) -> tuple[Path, Path, dict]:
    """A frame observer's observations of a rendered dataset (cached by dataset, observer, version,
    settings and seed), the rig a method is handed and the observer's quality figures against the
    truth. The observer sees only the folder's calibration and frames (`FrameSource`); the runner
    scores it against gt.npz afterwards. Takes the dataset's folder and the spec, so a pool worker
    can run it. Built under the entry's lock; cached files that do not read whole or do not fit the
    dataset are observed again. An observer whose observations break the contract's shapes or
    joint order is an `InputError` naming it."""
    from .atomic import CorruptFileError, locked
    from .dataset import note_rebuild
    from .observe.oracle import check_cached_observations

    observer = get_observer(spec)
    dataset = load_dataset(dataset_dir)
    key = content_key("observations", observer.name, observer.version, dataset.key, observer.settings_dict(), seed)
    folder = cache / "observations"
    obs_path = folder / f"{dataset.clip}-{dataset.rig_name}-{observer.name}-{key}.npz"
    rig_path, quality_path = folder / f"{key}-task-rig.json", folder / f"{key}-quality.json"
    with locked(obs_path):  # one process observes, the others wait and read it
        if obs_path.exists() and rig_path.exists() and quality_path.exists():
            try:
                check_cached_observations(obs_path, rig_path, dataset)
                try:
                    quality = json.loads(quality_path.read_text(encoding="utf-8"))
                except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
                    raise CorruptFileError(quality_path, None, f"unreadable ({exc})") from None
                if isinstance(quality, dict):
                    return obs_path, rig_path, quality
                raise CorruptFileError(quality_path, None, "not a table of quality figures")
            except InputError as exc:
                note_rebuild(obs_path, exc)
        obs = observer.observe(FrameSource.from_folder(dataset.path), seed)
        expected = (dataset.num_frames, len(dataset.rig), dataset.skeleton.num_joints)
        if not isinstance(obs, Observations) or obs.uv_px.shape[:3] != expected:
            got = obs.uv_px.shape if isinstance(obs, Observations) else type(obs).__name__
            raise InputError(
                None, f"observer '{observer.label}'", f"observations are {got}, expected {expected} + (2,)"
            )
        if obs.joint_names != dataset.skeleton.joint_names:
            raise InputError(None, f"observer '{observer.label}'", "observations are not in the canonical joint order")
        save_calibration_json(observer.task_rig(dataset.rig, seed, dataset.clip), rig_path)
        quality = observer.quality(obs, dataset) or {}
        atomic_write_text(quality_path, json.dumps(quality, sort_keys=True, default=_jsonable))
        obs.save_npz(obs_path)  # written last: its presence means all three are complete
        return obs_path, rig_path, json.loads(quality_path.read_text())


#: Detector figures that stand in for a `MARKER_QUALITY` figure an observer does not report: the
#: miss and false-report rates against the capsule visibility where the render's own marker
#: visibility (the marker detector's) is not there.
_QUALITY_STAND_INS = {"render_miss_pct": "miss_pct", "render_false_report_pct": "false_report_pct"}


def _quality_rows(
    dataset: Dataset, quality: dict, seed: int, observer=None, sweep: str = "", sweep_value: float = float("nan")
):
    """The detector table's rows (`bench.results.DETECTOR_COLUMNS`) of one detection by `observer`
    (an `Observer`; None: the marker detector)."""
    observer = observer if observer is not None else get_observer("markers")
    base = {
        "clip_name": dataset.clip,
        "rig": dataset.rig_name,
        "cameras": "all",
        "observer": observer.label,
        "version": observer.version,
        "seed": seed,
        "sweep": sweep,
        "sweep_value": sweep_value,
        "joint_group": "all",
    }
    rows = []
    for metric, (key, unit) in MARKER_QUALITY.items():
        key = key if key in quality else _QUALITY_STAND_INS.get(key, key)
        if key in quality:
            rows.append(dict(base, metric=metric, value=float(quality[key]), unit=unit))
    for key, value in quality.items():  # per-joint median error (``median_px_<joint>``), where given
        if key.startswith("median_px_"):
            joint = key.removeprefix("median_px_")
            rows.append(dict(base, metric="detection_median_error", joint_group=joint, value=float(value), unit="px"))
    return rows


def _observations(dataset: Dataset, oracle: OracleConfig, seed: int, cache: Path) -> tuple[Path, Path]:
    """The oracle's observations of `dataset` and the rig a method is handed, cached by dataset,
    observer settings and seed. Built under the entry's lock (one process observes, the others
    wait and then read it); a cached pair that does not read whole (a truncated .npz, a bad
    rig file) or does not fit the dataset is observed again."""
    from .atomic import locked
    from .dataset import note_rebuild
    from .observe.oracle import check_cached_observations

    key = content_key("observations", dataset.key, oracle.as_dict(), seed)
    folder = cache / "observations"
    obs_path, rig_path = folder / f"{dataset.clip}-{dataset.rig_name}-{key}.npz", folder / f"{key}-task-rig.json"
    with locked(obs_path):
        if obs_path.exists() and rig_path.exists():
            try:
                check_cached_observations(obs_path, rig_path, dataset)
                return obs_path, rig_path
            except InputError as exc:
                note_rebuild(obs_path, exc)
        observer = OracleObserver(oracle)
        observations = observer.observe(TruthSource.from_dataset(dataset), seed)
        save_calibration_json(observer.task_rig(dataset.rig, seed, dataset.clip), rig_path)
        observations.save_npz(obs_path)  # written last: its presence means both are complete
    return obs_path, rig_path


def _jobs_for(
    config: RunConfig,
    dataset: Dataset,
    oracle: OracleConfig | None,
    seed: int,
    obs_path: Path,
    rig_path: Path,
    run_dir: Path,
    observer: str = "oracle",
    sweep: str = "",
    sweep_value: float = float("nan"),
    has_frames: bool = False,
) -> list[Job]:
    """The method jobs of one observation of `dataset` by `observer` (its label): `oracle`'s settings
    (None: a frame observer's, which the label names) and `sweep` / `sweep_value` go into every job
    (and so into its result rows). has_frames: `dataset` is a rendered cell's (its folder holds the
    frames); a method that needs the frames gets no job elsewhere."""
    settings = settings_of(oracle)
    observed = oracle.as_dict() if oracle is not None else "detector"  # what the job id is keyed by
    in_sweep = (sweep, sweep_value) if sweep else ()
    n_cams = len(dataset.rig)
    cells: list[tuple[str, tuple[int, ...], str, str]] = []
    mono_cams = [0] if config.monocular_cameras == "first" else list(range(n_cams))
    for spec in config.monocular:
        cells += [("monocular", (c,), dataset.rig[c].name, spec) for c in mono_cams]
    if n_cams >= 2:
        cells += [("multi-view", tuple(range(n_cams)), "all", spec) for spec in config.multiview]
    jobs = []
    for track, cams, label, spec in cells:
        ok, _ = get_method(spec).requirements.fits(len(cams), has_initial_pose=True, has_frames=has_frames)
        if not ok:
            continue
        job_id = content_key(track, dataset.key, observer, observed, seed, cams, spec, *in_sweep)
        jobs.append(
            Job(
                job_id=job_id,
                track=track,
                clip=dataset.clip,
                rig=dataset.rig_name,
                cameras=cams,
                camera_label=label,
                seed=seed,
                method=spec,
                dataset_dir=str(dataset.path),
                observations_path=str(obs_path),
                task_rig_path=str(rig_path),
                time_limit_s=config.time_limit_s,
                predictions_path=str(run_dir / "predictions" / f"{job_id}.npz"),
                num_frames=dataset.num_frames,
                observer=observer,
                memory_limit_gb=config.memory_limit_gb,
                hidden=(str(Path(dataset.path).parents[1].resolve()), str(run_dir.resolve())),
                **settings,
                sweep=sweep,
                sweep_value=float(sweep_value),
                has_frames=has_frames,
            )
        )
    return jobs


def run(
    config: RunConfig,
    run_dir: str | Path,
    cache: str | Path | None = None,
    jobs: int = 1,
    verify: bool = False,
    scheduler: str | None = None,
    workers: int = 0,
) -> tuple[object, dict]:
    """Run the matrix; writes the run folder. Returns (results DataFrame, run.json dict).

    Executor: in-process (jobs=1), a local process pool (jobs=N), or Dask distributed — an
    existing cluster (scheduler="tcp://host:8786") or a local one (workers=N). Every executor
    gives the same results table.
    """
    run_dir = Path(run_dir)
    cache = cache_dir(cache)
    try:
        check_writable_dir(run_dir)
    except OSError as exc:
        raise InputError(run_dir, None, f"run folder is not writable ({exc.strerror})") from None
    wall0 = time.perf_counter()
    client, cluster = _dask_client(scheduler, workers) if (scheduler or workers) else (None, None)
    try:
        df, info = _run_stages(config, run_dir, cache, jobs, client, wall0, verify)
    finally:
        from .sealed import close_all

        close_all()  # this process's method workers (pool and Dask workers stop their own)
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    info["executor"] = (
        f"dask {scheduler}"
        if scheduler
        else f"dask local cluster ({workers} workers)"
        if workers
        else "in-process"
        if jobs <= 1
        else f"process pool ({jobs} workers)"
    )
    from .results import portable_run_info  # paths in the run folder relative to it: the folder can move

    atomic_write_text(
        run_dir / "run.json",
        json.dumps(portable_run_info(info, run_dir), indent=2, sort_keys=True, default=_jsonable) + "\n",
    )
    return df, info


def write_sweeps(df, config: RunConfig, run_dir: Path) -> list[Path]:
    """The sweeps' curve table and breaking points (`bench.sweeps`) into the run folder."""
    from .sweeps import curves, sweep_summary, write_curves

    references = {sweep.label: sweep_reference(config, sweep) for sweep in config.sweeps}
    table = curves(df, config.sweeps, references)
    return write_curves(table, sweep_summary(table, config.sweeps, references), run_dir)


def local_cluster(workers: int):
    """A local Dask cluster of `workers` single-threaded worker processes, set up for batch work:
    no dashboard, and the workers' statistical profiler off (it samples every thread 100 times a
    second, CPU the renders need when every core has a worker)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.worker.profile.enabled": False}):  # the nannies pass it on
        return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)


def _dask_client(scheduler: str | None, workers: int):
    """(Client, LocalCluster or None): an existing cluster, or a local one of `workers` processes."""
    from distributed import Client

    cluster = None
    if scheduler is None:
        cluster = local_cluster(workers)
    return Client(scheduler or cluster), cluster


def _run_stages(config: RunConfig, run_dir: Path, cache: Path, jobs: int, client, wall0: float, verify: bool = False):
    method_times: dict[str, dict] = {}
    rows: list[dict] = []

    def collect(bar, task, job: Job, out: tuple[list[dict], dict]):
        job_rows, timing = out
        rows.extend(job_rows)
        acc = method_times.setdefault(
            job.method,
            {
                "reconstruct_s": 0.0,
                "evaluate_s": 0.0,
                "isolation_s": 0.0,
                "worker_start_s": 0.0,
                "workers_started": 0,
                "frames": 0,
                "runs": 0,
            },
        )
        acc["reconstruct_s"] += timing["reconstruct_s"]
        acc["evaluate_s"] += timing["evaluate_s"]
        acc["isolation_s"] += timing.get("isolation_s", 0.0)
        acc["worker_start_s"] += timing.get("worker_start_s", 0.0)
        acc["workers_started"] += int(timing.get("worker_start_s", 0.0) > 0)
        acc["frames"] += job.num_frames
        acc["runs"] += 1
        bar.update(task, advance=1, description=f"{job.clip} / {job.rig} / {job.method}")

    if client is None and jobs > 1:
        # the pool runs each batch of method jobs (and the marker detector) as soon as its inputs
        # exist, beside the renders in this process
        with ProcessPoolExecutor(max_workers=jobs, initializer=_one_metric_thread) as pool:
            futures: dict = {}

            def submit(batch: list[Job]) -> None:
                futures.update((pool.submit(run_job, job), job) for job in batch)

            try:
                job_list, prep, quality = prepare(config, run_dir, cache, submit=submit, pool=pool, verify=verify)
                t0 = time.perf_counter()
                with _progress(len(futures), "methods") as bar:  # after the renders' own bars
                    task = bar.add_task("", total=len(futures))
                    for fut in as_completed(futures):
                        collect(bar, task, futures[fut], fut.result())
            except BaseException:
                pool.shutdown(wait=False, cancel_futures=True)
                raise
    else:
        job_list, prep, quality = prepare(config, run_dir, cache, client, verify=verify)
        t0 = time.perf_counter()
        with _progress(len(job_list), "methods") as bar:
            task = bar.add_task("", total=len(job_list))
            if client is not None:
                _run_dask(job_list, lambda job, out: collect(bar, task, job, out), client)
            else:
                for job in job_list:
                    collect(bar, task, job, run_job(job))
    methods_s = time.perf_counter() - t0
    df = results_frame(rows)
    write_results(df, run_dir)
    write_detector(detector_frame(quality), run_dir)
    write_summary(df, run_dir)
    if config.sweeps:
        write_sweeps(df, config, run_dir)
    info = {
        "schema_version": SCHEMA_VERSION,
        "preset": config.preset,
        "config": config_record(config),
        "config_key": content_key(config_record(config)),
        "versions": _versions(),
        "cache": str(cache),
        "wall_s": {**prep["times"], "methods_s": methods_s, "total_s": time.perf_counter() - wall0},
        "camera_frames": prep["camera_frames"],
        "methods": method_times,
        "jobs": [asdict(j) for j in job_list],
        "failures": int((df["status"] == "failed").sum()),
    }
    return df, info


#: Tries per method job on Dask: a job whose worker dies is re-run elsewhere by the scheduler;
#: this bounds re-runs after errors that are not the method's (those become failure rows).
DASK_RETRIES = 3


def _run_dask(job_list: list[Job], collect, client) -> None:
    """Run the jobs on Dask distributed, collecting each result once, in completion order.

    Workers read datasets and observations from the cache folder and write predictions into
    the run folder, so both must be on storage every worker sees (a shared file system on a
    cluster). A worker that dies mid-task has its tasks rescheduled on the others; the
    client keeps one future per job, so no row is lost or duplicated.
    """
    from distributed import as_completed as dask_completed

    futures = {
        client.submit(run_job, job, key=f"job-{job.job_id}", retries=DASK_RETRIES, pure=False): job for job in job_list
    }
    for fut in dask_completed(futures):
        job = futures[fut]
        try:
            out = fut.result()
        except Exception as exc:  # failed on every try (not the method's fault: run_job isolates those)
            out = (
                _failure(
                    job,
                    get_method(job.method).version,
                    f"job failed on every try ({DASK_RETRIES + 1}): {type(exc).__name__}: {exc}"[:500],
                ),
                {"reconstruct_s": 0.0, "evaluate_s": 0.0},
            )
        collect(job, out)


def _versions() -> dict:
    from importlib import metadata

    out = {"mocapbench": __version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "pandas", "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out
