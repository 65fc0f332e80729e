"""`mocapbench perf --estimate PRESET`: a preset's wall time on this machine, predicted before it runs.

Two parts, kept apart so the counting is exact and only the prices are measured:

1. **Work** (`count_work`): what the preset will do, counted without doing it. The cells come
   from `bench.plan.plan`; the loop over them follows `bench.stages.Build.jobs` (a dataset per
   (clip, rig) once per run, an oracle observation per oracle cell and seed, one render per
   (render table, clip, rig[, exposure-sweep value]) with all its replicates, a frame observation
   per rendered cell and seed); the method jobs are the real `Build.jobs_of` of each planned
   observation, so the requirement rules are the stages' own. Frame counts come from the clip
   files (`frame_count`), nothing is built.
2. **Costs** (`measure_costs`): each stage's price on this machine from short probes of the
   preset's own settings in a scratch cache: per stage a fixed cost per item plus a cost per
   camera-frame (or per frame, for a method run), fitted through two probe sizes.

Under ``--jobs N`` the probes run as the pool runs: ``min(N, cores)`` copies at once, one per
process, each beside the others' load, and their prices are averaged. Two renders side by side on
2 cores each take about 1.5x as long as one alone (they share the cores, the caches and the memory
bus), so a price measured alone and divided by the processes would predict a run too short.

``predict`` multiplies them. Serial model (``--jobs 1``, the default): the stages run one after
the other in one process, so the wall time is the sum. Pool model (``--jobs N``): the main process
builds the datasets and oracle observations; renders, frame observers and method runs share
``min(N, cores)`` pool processes (each starting its own sealed worker per method), so the wall
time is the larger of the main process's work and the pool's work over its processes.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .cores import usable_cores
from .plan import Cell, RunConfig, plan

#: Probe sizes, in video frames: a dataset or render is probed at two lengths to split its fixed
#: cost (scene set-up, a detector's process start) from its cost per camera-frame.
PROBE_RENDER_FRAMES = (2, 10)
# replicates per render probe, at most: they share one trace per camera-frame (a replicate adds only
# its sensor noise and files), so the probe renders as many as the preset does, up to this
PROBE_REPLICATES = 3
METHOD_PROBE_RUNS = 2  # runs of a method per probe task, their mean kept
WARM_UP_SEED = 2**31 - 1  # the warm-up render's seed: a dataset of its own, apart from the probes'
PROBE_DATASET_FRAMES = 8  # the short oracle probe (the long one is the preset's first clip, whole)
PROBE_LEVELS = 3  # oracle levels a method is probed at (the preset's first ones)


@dataclass(frozen=True)
class PlannedDataset:
    """What `bench.stages.Build.jobs_of` reads of a dataset, known before it is built."""

    path: Path
    key: str
    clip: str
    rig_name: str
    rig: tuple  # the rig's `CameraSpec`s (names, fps, exposure)
    num_frames: int


@dataclass(frozen=True)
class PlannedObservation:
    """What `Build.jobs_of` reads of an observation (`bench.stages.Observation`)."""

    cell: Cell
    seed: int
    dataset: PlannedDataset
    observations_path: Path = Path("planned/observations.npz")
    task_rig_path: Path = Path("planned/task-rig.json")


@dataclass
class Work:
    """The work units of a run, counted (no timing). Camera-frames count every replicate."""

    datasets: list[int] = field(default_factory=list)  # camera-frames of each dataset (clip x rig)
    oracle: list[int] = field(default_factory=list)  # camera-frames of each oracle observation
    renders: dict[int, list[tuple[int, int]]] = field(default_factory=dict)  # table -> (cameras, camera-frames)
    detections: dict[str, list[int]] = field(default_factory=dict)  # observer spec -> camera-frames per observation
    jobs: list = field(default_factory=list)  # the method jobs (`bench.rundir.Job`), none run

    def method_frames(self) -> dict[str, list[int]]:
        """Method spec -> the frames of each of its runs."""
        out: dict[str, list[int]] = {}
        for job in self.jobs:
            out.setdefault(job.method, []).append(job.num_frames)
        return out

    @property
    def rendered_camera_frames(self) -> int:
        return sum(cf for table in self.renders.values() for _, cf in table)


def _frames_of(clip, rig_spec) -> int:
    """Video frames of `clip` (its window applied) through the rig's first camera."""
    from .motion import frame_times_s, to_canonical

    cam = rig_spec.cameras[0]
    return len(frame_times_s(to_canonical(clip.load()), cam.fps, cam.exposure_s))


def count_work(config: RunConfig) -> Work:
    """Every work unit of `config`'s run, counted without building anything (see the module)."""
    from .dataset import dataset_key
    from .execute import Executors, SerialExecutor
    from .stages import Build, render_key

    build = Build(config, Path("planned/run"), Path("planned/cache"), Executors(SerialExecutor()))
    work, frames, seen_datasets, seen_renders = Work(), {}, set(), set()

    def planned(cell: Cell) -> PlannedDataset:
        key = (cell.clip.name, cell.rig.name, cell.rig.cameras)
        if key not in frames:
            frames[key] = _frames_of(cell.clip, cell.rig)
        return PlannedDataset(
            path=Path("planned/cache/datasets") / f"{cell.clip.name}-{cell.rig.name}",
            key=dataset_key(cell.clip, cell.rig),
            clip=cell.clip.name,
            rig_name=cell.rig.name,
            rig=tuple(cell.rig.cameras),
            num_frames=frames[key],
        )

    for cell in plan(config):
        dataset = planned(cell)
        camera_frames = dataset.num_frames * len(dataset.rig)
        if cell.rendered:
            key = render_key(cell)
            if key not in seen_renders:  # one render per table, clip, rig: all replicates
                seen_renders.add(key)
                work.renders.setdefault(cell.render, []).append((len(dataset.rig), camera_frames * len(config.seeds)))
            work.detections.setdefault(cell.observer.spec, []).extend([camera_frames] * len(config.seeds))
        else:
            if (cell.clip.name, cell.rig.name) not in seen_datasets:  # built once per run (Build.jobs)
                seen_datasets.add((cell.clip.name, cell.rig.name))
                work.datasets.append(camera_frames)
            work.oracle.extend([camera_frames] * len(config.seeds))
        for seed in config.seeds:
            work.jobs += build.jobs_of(PlannedObservation(cell, seed, dataset))
    return work


# --------------------------------------------------------------------------- measured costs


@dataclass(frozen=True)
class Linear:
    """A stage's price: ``fixed_s`` per item plus ``per_unit_s`` per unit of work in it."""

    fixed_s: float
    per_unit_s: float

    def of(self, units: list[int]) -> float:
        """Seconds for items of these sizes."""
        return self.fixed_s * len(units) + self.per_unit_s * sum(units)


@dataclass
class Costs:
    dataset: Linear | None = None  # per dataset, per camera-frame
    oracle: Linear | None = None  # per observation, per camera-frame
    render: dict[int, Linear] = field(default_factory=dict)  # table -> per camera (set-up), per camera-frame
    detect: dict[str, Linear] = field(default_factory=dict)  # observer spec -> per observation, per camera-frame
    method: dict[str, Linear] = field(default_factory=dict)  # spec -> per run, per frame
    worker_start_s: dict[str, float] = field(default_factory=dict)  # spec -> one sealed worker's start
    one_off_s: dict[str, float] = field(default_factory=dict)  # stage -> its first item's extra (imports, kernels)
    probe_s: float = 0.0  # what measuring took


def _timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def _windowed(clip, frames: int, rig_spec):
    """`clip` cut to about its first `frames` video frames (of the rig's first camera; the window
    snaps to the clip's own frames, so the probes count the frames they got, never this number)."""
    cam = rig_spec.cameras[0]
    start = clip.window_s[0] if clip.window_s is not None else 0.0
    # a window holds at least two of the clip's own frames (a 16-fps clip has one in 1/30 s)
    span = max(frames / cam.fps + cam.exposure_s, 1.0 / clip.load().fps + 1e-6)
    return replace(clip, window_s=(start, start + span))


def _first(cells: list[Cell], rendered: bool, render: int | None = None, cameras: int = 1) -> Cell | None:
    """The first main-matrix (or, failing that, any) cell of the kind asked for."""
    fits = [
        c
        for c in cells
        if c.rendered == rendered and (render is None or c.render == render) and len(c.rig.cameras) >= cameras
    ]
    return min(fits, key=lambda c: bool(c.sweep), default=None)


def measure_costs(config: RunConfig, work: Work, scratch: Path) -> Costs:
    """Each stage's price on this machine, from probes of the preset's own settings in `scratch`
    (a throw-away cache): datasets and oracle observations of its first clip and rig (at up to
    `PROBE_LEVELS` of its oracle levels), each render
    table's first (clip, rig) rendered at two lengths with all replicates and watched by the
    table's observers, and every method run on the probe tasks (the mean of `METHOD_PROBE_RUNS`
    runs each) after a warm-up run (its sealed worker's start measured on its own). Each render
    table and frame observer is warmed up first on one frame (imports, kernel compilation), so
    the probes price the steady work; what the warm-up took beyond that price is its one-off."""
    from .dataset import build_dataset, load_dataset
    from .execute import Executors, SerialExecutor, run_job
    from .sealed import close_all
    from .stages import Build, Observation, frame_observations, oracle_observations, render_cell, render_request

    t_probe = time.perf_counter()
    costs = Costs()
    cells = plan(config)
    build = Build(config, scratch / "run", scratch / "cache", Executors(SerialExecutor()))
    cache, seed = scratch / "cache", config.seeds[0]
    method_tasks: dict[str, list[tuple[int, float]]] = {}  # spec -> (frames, s) per probe run

    def probe_jobs(observation, runs):
        for job in build.jobs_of(observation):
            if job.method in runs:  # one probe run per method and observation
                continue
            runs.add(job.method)
            if job.method not in costs.worker_start_s:
                timing = run_job(job)[1]  # warm-up: starts the method's sealed worker
                costs.worker_start_s[job.method] = timing.get("worker_start_s", 0.0)
            # the mean of a few runs: a method run is short, one spike of the machine's other load
            # would otherwise be priced into every one of its runs
            seconds = float(np.mean([_timed(run_job, job)[1] for _ in range(METHOD_PROBE_RUNS)]))
            method_tasks.setdefault(job.method, []).append((job.num_frames, seconds))

    oracle_cell = _first(cells, False, cameras=2) or _first(cells, False)
    if oracle_cell is not None:
        full = _frames_of(oracle_cell.clip, oracle_cell.rig)
        points = {"dataset": [], "oracle": []}
        for n in sorted({min(PROBE_DATASET_FRAMES, full), full}):
            clip = oracle_cell.clip if n == full else _windowed(oracle_cell.clip, n, oracle_cell.rig)
            cell = replace(oracle_cell, clip=clip)
            dataset, t_ds = _timed(build_dataset, cell.clip, cell.rig, cache)
            (obs, rig), t_obs = _timed(oracle_observations, dataset, cell.observer, seed, cache)
            cf = dataset.num_frames * len(dataset.rig)
            points["dataset"].append((cf, t_ds))
            points["oracle"].append((cf, t_obs))
            probe_jobs(Observation(cell, seed, dataset, obs, rig), set())
            # the whole clip also at the other levels: noisier observations cost an iterative method more
            for level in config.observers[1:PROBE_LEVELS] if n == full else ():
                obs, rig = oracle_observations(dataset, level, seed, cache)
                probe_jobs(Observation(replace(cell, observer=level), seed, dataset, obs, rig), set())
        costs.dataset, costs.oracle = (_fit(points[k]) for k in ("dataset", "oracle"))

    for t in work.renders:
        first = _first(cells, True, render=t)
        cameras = len(first.rig.cameras)
        warm_clip = _windowed(first.clip, 1, first.rig)
        warm, warm_s = _timed(
            render_cell,
            warm_clip,
            first.rig,
            [render_request(config.renders[t], WARM_UP_SEED, first.performer)],
            cache,
            False,
        )
        warm_detect_s = {
            spec: _timed(frame_observations, warm[0][0], cache, spec, seed)[1] for spec in config.renders[t].observers
        }
        points, detect_points = [], {}
        for n in PROBE_RENDER_FRAMES:
            clip = _windowed(first.clip, n, first.rig)
            seeds = config.seeds[:PROBE_REPLICATES]
            requests = [render_request(config.renders[t], s, first.performer) for s in seeds]
            built, seconds = _timed(render_cell, clip, first.rig, requests, cache, False)
            rendered = sum(timing["rendered"] for _, timing in built)  # every replicate's camera-frames
            points.append((rendered / cameras, seconds / cameras))  # per camera: set-up + its frames
            folder = built[0][0]
            probe = load_dataset(folder)
            for spec in config.renders[t].observers:
                (obs, rig, quality), seconds = _timed(frame_observations, folder, cache, spec, seed)
                detect_points.setdefault(spec, []).append((probe.num_frames * len(probe.rig), seconds))
                cell = next(
                    c for c in cells if c.render == t and (c.performer, c.observer.spec) == (first.performer, spec)
                )
                cell = replace(cell, clip=clip)
                observation = Observation(cell, seed, probe, obs, rig, quality)
                probe_jobs(observation, set())
        costs.render[t] = _fit(points)
        costs.detect.update({spec: _fit(p) for spec, p in detect_points.items()})
        warm_cf = warm[0][1]["rendered"]
        costs.one_off_s[f"render[{t}]"] = max(0.0, warm_s - costs.render[t].of([warm_cf // cameras] * cameras))
        for spec, seconds in warm_detect_s.items():
            costs.one_off_s[f"detect: {spec}"] = max(0.0, seconds - costs.detect[spec].of([warm_cf]))
    costs.method = {spec: _fit(p) for spec, p in method_tasks.items()}
    close_all()
    costs.probe_s = time.perf_counter() - t_probe
    return costs


def _mean_linear(linears: list[Linear | None]) -> Linear | None:
    if linears[0] is None:
        return None
    return Linear(float(np.mean([x.fixed_s for x in linears])), float(np.mean([x.per_unit_s for x in linears])))


def mean_costs(runs: list[Costs]) -> Costs:
    """The prices of several probe copies (run side by side, `measure_costs_side_by_side`) averaged
    item by item; what measuring took is the longest copy's."""
    first = runs[0]

    def mean_of(name: str, mean):
        return {key: mean([getattr(c, name)[key] for c in runs]) for key in getattr(first, name)}

    return Costs(
        dataset=_mean_linear([c.dataset for c in runs]),
        oracle=_mean_linear([c.oracle for c in runs]),
        render=mean_of("render", _mean_linear),
        detect=mean_of("detect", _mean_linear),
        method=mean_of("method", _mean_linear),
        worker_start_s=mean_of("worker_start_s", lambda v: float(np.mean(v))),
        one_off_s=mean_of("one_off_s", lambda v: float(np.mean(v))),
        probe_s=max(c.probe_s for c in runs),
    )


def measure_costs_side_by_side(config: RunConfig, work: Work, scratch: Path, processes: int) -> Costs:
    """`measure_costs` in `processes` pool processes at once (set up as a run's pool is, each with
    its own scratch cache), the prices averaged: what each stage costs beside the others' load."""
    from .execute import process_pool

    with process_pool(processes) as pool:
        futures = [pool.submit(measure_costs, config, work, scratch / f"process-{i}") for i in range(processes)]
        return mean_costs([f.result() for f in futures])


def _fit(points: list[tuple[float, float]]) -> Linear:
    """The least-squares `Linear` through the probes (units, seconds), slope and intercept kept
    >= 0 (on a loaded machine a longer probe can look cheaper per unit); probes of one size: all
    of it per unit."""
    units, seconds = np.array(points, dtype=float).T
    if np.ptp(units) == 0:
        return Linear(0.0, float(seconds.sum() / max(units.sum(), 1.0)))
    slope, intercept = np.polyfit(units, seconds, 1)
    if intercept < 0:  # through the origin instead
        return Linear(0.0, float(units @ seconds / (units @ units)))
    if slope < 0:
        return Linear(float(seconds.mean()), 0.0)
    return Linear(float(intercept), float(slope))


# --------------------------------------------------------------------------- the prediction


@dataclass(frozen=True)
class Row:
    stage: str
    units: int
    unit: str
    unit_cost_s: float  # per unit, fixed costs spread over the units
    predicted_s: float
    pooled: bool  # runs in the pool under --jobs N (False: in the main process)


def predict_rows(config: RunConfig, work: Work, costs: Costs) -> list[Row]:
    """One row per stage: its work units, price and predicted seconds (serial: summed)."""
    rows = []

    def add(stage, sizes, unit, linear, pooled, items=None):
        if not sizes or linear is None:
            return
        seconds = linear.of(sizes) if items is None else linear.fixed_s * items + linear.per_unit_s * sum(sizes)
        rows.append(Row(stage, int(sum(sizes)), unit, seconds / max(sum(sizes), 1), seconds, pooled))

    add(f"datasets ({len(work.datasets)}: framing, GT, contacts)", work.datasets, "camera-frames", costs.dataset, False)
    add(f"oracle observations ({len(work.oracle)})", work.oracle, "camera-frames", costs.oracle, False)
    for t, renders in sorted(work.renders.items()):
        table = config.renders[t]
        cameras = sum(c for c, _ in renders)
        add(
            f"render[{t}] {table.preset} ({len(renders)} renders x {len(config.seeds)} replicates)",
            [cf for _, cf in renders],
            "camera-frames",
            costs.render.get(t),
            True,
            items=cameras,
        )
    for spec, sizes in sorted(work.detections.items()):
        add(f"detect: {spec} ({len(sizes)} observations)", sizes, "camera-frames", costs.detect.get(spec), True)
    for spec, sizes in sorted(work.method_frames().items()):
        add(f"method {spec} ({len(sizes)} runs)", sizes, "frames", costs.method.get(spec), True)
    starts = {spec: costs.worker_start_s[spec] for spec in work.method_frames() if spec in costs.worker_start_s}
    if costs.one_off_s:
        s = sum(costs.one_off_s.values())
        names = ", ".join(costs.one_off_s)
        rows.append(
            Row(
                f"warm-ups (imports, kernel compilation: {names})",
                len(costs.one_off_s),
                "warm-ups",
                s / len(costs.one_off_s),
                s,
                True,
            )
        )
    if starts:
        s = sum(starts.values())
        rows.append(
            Row(f"sealed worker starts ({len(starts)} methods)", len(starts), "workers", s / len(starts), s, True)
        )
    return rows


def predict_total_s(rows: list[Row], jobs: int = 1) -> float:
    """The run's wall time from the stage rows: their sum in one process (``jobs`` 1); with a pool,
    the main process's work or the pool's work over ``min(jobs, cores)`` processes, whichever is
    longer (each pool process starting its own sealed workers and paying its own warm-ups)."""
    if jobs <= 1:
        return sum(r.predicted_s for r in rows)
    processes = max(1, min(jobs, usable_cores()))
    main = sum(r.predicted_s for r in rows if not r.pooled)
    per_process = ("workers", "warm-ups")  # paid again in every pool process
    pool = sum(r.predicted_s * (processes if r.unit in per_process else 1) for r in rows if r.pooled)
    return max(main, pool / processes)


def estimate(preset: str, jobs: int = 1, scratch: str | Path | None = None) -> tuple[list[Row], float, Work, Costs]:
    """Count `preset`'s work, measure the unit costs in a throw-away cache (under ``jobs`` > 1 in as
    many processes at once, as the pool runs), predict the wall time.
    Returns (rows, predicted total s, work, costs)."""
    from .plan import expand_preset

    config = expand_preset(preset)
    work = count_work(config)
    processes = max(1, min(jobs, usable_cores()))
    with tempfile.TemporaryDirectory(prefix="mocapbench-estimate-", dir=scratch) as tmp:
        if processes == 1:
            costs = measure_costs(config, work, Path(tmp))
        else:  # priced as the pool pays: beside its other processes' load
            costs = measure_costs_side_by_side(config, work, Path(tmp), processes)
    rows = predict_rows(config, work, costs)
    return rows, predict_total_s(rows, jobs), work, costs
