"""Method jobs run on one `concurrent.futures.Executor`, whichever it is, into result rows.

Three executors, one path (`execute`): in this process (`SerialExecutor`, ``--jobs 1``), a local
process pool (``--jobs N``; the renders and frame observers run there too, `bench.stages`), or
Dask distributed through ``Client.get_executor()`` — an existing cluster (``--scheduler``) or a
local one (``--workers N``). Every executor gives the same results table.

A job runs its method in the method's sealed worker process (`bench.sealed`, `run_job`) and is
scored there; a method's fault never raises (it becomes failure rows). On Dask a job whose worker
dies is re-run elsewhere by the scheduler, up to `DASK_RETRIES` times; a job failing every try
becomes that job's failure rows, and the run goes on.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text
from .calibration import load_calibration_json
from .cores import pool_context
from .dataset import load_dataset, save_npz_atomic
from .observe import Observations
from .plugins import get_method, make_task, values_problem
from .rundir import Job, failure_log_path
from .scoring import failure_rows, score_prediction, shape_problem

#: Tries per method job on Dask: a job whose worker dies is re-run elsewhere by the scheduler;
#: this bounds re-runs after errors that are not the method's (those become failure rows).
DASK_RETRIES = 3


class SerialExecutor(cf.Executor):
    """Runs each call at once, in this process: the in-process executor (``--jobs 1``)."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001 - raised again by result(), as a pool's future does
            future.set_exception(exc)
        return future


@dataclass
class Executors:
    """Where a run's work goes: method jobs to `jobs`, renders and frame observers to `stages`."""

    jobs: cf.Executor
    stages: cf.Executor = field(default_factory=SerialExecutor)
    label: str = "in-process"  # run.json's ``executor``
    client: object = None  # Dask: renders shard on its cluster
    retries: int | None = None  # Dask: a job that raises after these re-runs becomes failure rows

    @property
    def parallel(self) -> bool:
        """Whether jobs run beside this process (submitted as soon as their inputs exist)."""
        return not isinstance(self.jobs, SerialExecutor)

    @property
    def pooled_stages(self) -> bool:
        """Whether renders and frame observers run in a pool (queued, waited for)."""
        return not isinstance(self.stages, SerialExecutor)


@contextmanager
def open_executors(jobs: int = 1, scheduler: str | None = None, workers: int = 0):
    """The `Executors` of a run: Dask (an existing cluster at `scheduler`, or a local one of
    `workers` processes), a process pool of `jobs` workers, or this process. On leaving, this
    process's sealed method workers stop (pool and Dask workers stop their own)."""
    from .sealed import close_all

    try:
        if scheduler or workers:
            client, cluster = _dask_client(scheduler, workers)
            label = f"dask {scheduler}" if scheduler else f"dask local cluster ({workers} workers)"
            try:
                executor = client.get_executor(retries=DASK_RETRIES, pure=False)
                yield Executors(executor, label=label, client=client, retries=DASK_RETRIES)
            finally:
                client.close()
                if cluster is not None:
                    cluster.close()
        elif jobs > 1:
            with process_pool(jobs) as pool:
                try:
                    yield Executors(pool, pool, label=f"process pool ({jobs} workers)")
                except BaseException:  # Ctrl-C included: running work stops, queued work is dropped
                    pool.interrupt_running()
                    pool.shutdown(wait=True, cancel_futures=True)
                    raise
        else:
            yield Executors(SerialExecutor())
    finally:
        close_all()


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


def process_pool(workers: int) -> cf.ProcessPoolExecutor:
    """A run's local process pool of `workers` processes (`_Pool`, started as `bench.cores.pool_context` says,
    each worker set up by `_pool_worker_setup`)."""
    return _Pool(max_workers=workers, mp_context=pool_context(), initializer=_pool_worker_setup)


class _Pool(cf.ProcessPoolExecutor):
    """The process pool, whose work can be interrupted: on SIGINT a worker's running call raises
    KeyboardInterrupt (its atomic writes clean up as in this process), and the worker refuses the
    calls it gets after it (those the pool had queued to it already, which shutdown cannot cancel)."""

    def submit(self, fn, /, *args, **kwargs) -> cf.Future:
        return super().submit(_interruptible, fn, *args, **kwargs)

    def interrupt_running(self) -> None:
        """SIGINT to each worker: the running calls stop; the workers then exit at the shutdown."""
        import multiprocessing
        import signal

        for child in multiprocessing.active_children():  # this pool's workers (the only children here)
            try:
                os.kill(child.pid, signal.SIGINT)
            except ProcessLookupError:
                pass  # it exited meanwhile


# In a pool worker: whether a call runs (SIGINT interrupts it then, and only then), and whether a
# SIGINT came (every later call is refused).
_IN_CALL = False
_INTERRUPTED = False


def _interruptible(fn, /, *args, **kwargs):
    global _IN_CALL
    if _INTERRUPTED:
        raise KeyboardInterrupt
    _IN_CALL = True
    try:
        return fn(*args, **kwargs)
    finally:
        _IN_CALL = False


def _interrupt_call(signum, frame) -> None:
    """A pool worker's SIGINT handler: KeyboardInterrupt in a running call, once; an idle worker
    (waiting for work) only notes it, and exits at the pool's shutdown printing no traceback."""
    global _IN_CALL, _INTERRUPTED
    _INTERRUPTED = True
    if _IN_CALL:
        _IN_CALL = False
        raise KeyboardInterrupt


def _pool_worker_setup() -> None:
    """Pool worker initializer: the pool's processes already fill the cores, so each scores on one
    thread; SIGINT stops a running call only (`_interrupt_call`: a terminal's Ctrl-C reaches the whole
    process group, and the main process forwards it too); and the sealed method workers it starts
    are stopped (their folders removed) when it exits (a pool process ends without running atexit
    handlers)."""
    import signal
    from multiprocessing.util import Finalize

    from .metrics.base import THREADS_ENV
    from .sealed import close_all

    os.environ[THREADS_ENV] = "1"
    signal.signal(signal.SIGINT, _interrupt_call)
    Finalize(None, close_all, exitpriority=10)


# --------------------------------------------------------------------------- one job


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
        return failure_rows(job, version, "needs the frames, task has none (not a rendered cell)"), timings
    # only a method that asks gets (and pays for) the video
    dataset, task = job_task(job, job.job_id, with_frames=method.requirements.needs_frames)
    worker = sealed_method(job.method, Limits(job.time_limit_s, job.memory_limit_gb), [Path(h) for h in job.hidden])
    result = worker.run(task)
    timings["reconstruct_s"], timings["isolation_s"] = result.method_s, result.overhead_s
    timings["worker_start_s"] = result.start_s
    if result.positions_m is None:
        return failure_rows(job, version, _with_log(job, result)), timings
    pos = result.positions_m
    problem = shape_problem(pos, (task.num_frames, task.num_joints, 3))
    if problem:
        return failure_rows(job, version, f"wrong output: {problem}"), timings
    problem = values_problem(pos, task)
    if problem:
        return failure_rows(job, version, f"bad values: {problem}"), timings
    save_npz_atomic(job.predictions_path, positions_m=pos.astype(np.float64))
    t1 = time.perf_counter()
    rows = score_prediction(job, version, dataset, task, pos)
    timings["evaluate_s"] = time.perf_counter() - t1
    return rows, timings


def _with_log(job: Job, result) -> str:
    """The failure reason, naming the run folder's ``failures/<job>.log`` where the run's full story
    (`bench.sealed.SealedResult.log`: its traceback and stderr) was written."""
    if not result.log:
        return result.reason
    path = failure_log_path(job)
    path.parent.mkdir(exist_ok=True)
    atomic_write_text(path, result.log)
    return f"{result.reason} (traceback and log: failures/{path.name})"


# --------------------------------------------------------------------------- all of them


@dataclass
class Executed:
    """What running the jobs gave: the jobs in the order they were built, their rows, the time per
    method (s, summed over its runs) and the wall time after the last job was built."""

    jobs: list[Job] = field(default_factory=list)
    rows: list[dict] = field(default_factory=list)
    method_times: dict[str, dict] = field(default_factory=dict)
    methods_s: float = 0.0
    resumed: int = 0  # jobs whose rows a killed run had kept (`execute`'s resume)

    def collect(self, job: Job, rows: list[dict], timing: dict) -> None:
        self.rows.extend(rows)
        acc = self.method_times.setdefault(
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
        for key in ("reconstruct_s", "evaluate_s", "isolation_s", "worker_start_s"):
            acc[key] += timing.get(key, 0.0)
        acc["workers_started"] += int(timing.get("worker_start_s", 0.0) > 0)
        acc["frames"] += job.num_frames
        acc["runs"] += 1


def execute(batches, executors: Executors, resume: bool = False) -> Executed:
    """Run every job of `batches` (lists of jobs, as `bench.stages.Build.jobs` yields them) on
    `executors.jobs`. A parallel executor gets each batch as it comes, so methods run while later
    cells are built; in this process the jobs run after the last is built, under one bar.

    Each finished job's rows are kept in the run folder (``rows/<job>.json``, `saved_rows`);
    `resume` takes a job's kept rows instead of running it again (a killed run, restarted on its
    folder), where they were written by this mocapbench and method version. Without it the rows
    a previous run left are ignored and overwritten."""
    done = Executed()
    futures: dict[cf.Future, Job] = {}
    kept: list[tuple[Job, list[dict], dict]] = []
    for batch in batches:
        done.jobs += batch
        todo = []
        for job in batch:
            saved = saved_rows(job) if resume else None
            if saved is not None:
                kept.append((job, *saved))
            else:
                todo.append(job)
        if executors.parallel:
            futures.update((executors.jobs.submit(run_and_keep, job), job) for job in todo)
    done.resumed = len(kept)
    t0 = time.perf_counter()
    with Progress(len(done.jobs), "methods") as bar:  # after the renders' own bars
        for job, rows, timing in kept:
            done.collect(job, rows, timing)
            bar.advance(f"{job.clip} / {job.rig} / {job.method} (kept)", counts_for_eta=False)
        if executors.parallel:
            finished = ((future, futures[future]) for future in cf.as_completed(futures))
        else:
            kept_ids = {job.job_id for job, _, _ in kept}
            finished = _one_by_one([j for j in done.jobs if j.job_id not in kept_ids], executors.jobs)
        for future, job in finished:
            done.collect(job, *outcome(future, job, executors.retries))
            bar.advance(f"{job.clip} / {job.rig} / {job.method}")
    done.methods_s = time.perf_counter() - t0
    return done


def rows_path(job: Job) -> Path:
    """``<run>/rows/<job_id>.json``: a finished job's rows, beside the run folder's ``predictions/``."""
    return Path(job.predictions_path).parent.parent / "rows" / f"{job.job_id}.json"


def _stamp(job: Job) -> dict:
    """What kept rows must have been written by to be taken again: this mocapbench and method version."""
    from . import __version__

    return {"mocapbench": __version__, "method": get_method(job.method).version, "job_id": job.job_id}


def run_and_keep(job: Job) -> tuple[list[dict], dict]:
    """`run_job`, its rows then kept in the run folder (`rows_path`, atomically) for a resumed run."""
    import json

    from .rundir import jsonable

    rows, timings = run_job(job)
    path = rows_path(job)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_text(path, json.dumps({"stamp": _stamp(job), "rows": rows, "timings": timings}, default=jsonable))
    return rows, timings


def saved_rows(job: Job) -> tuple[list[dict], dict] | None:
    """The rows and timings `run_and_keep` kept for `job`, or None: none kept, unreadable, written by
    another version, or an ok run whose predictions file is gone."""
    import json

    path = rows_path(job)
    try:
        doc = json.loads(path.read_text())
        rows, timings = doc["rows"], doc["timings"]
        if doc["stamp"] != _stamp(job) or not isinstance(rows, list) or not rows:
            return None
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if any(r.get("status") == "ok" for r in rows) and not Path(job.predictions_path).is_file():
        return None
    return rows, timings


def _one_by_one(jobs: list[Job], executor: cf.Executor):
    """(future, job) of each job run in turn."""
    for job in jobs:
        yield executor.submit(run_and_keep, job), job


def outcome(future: cf.Future, job: Job, retries: int | None) -> tuple[list[dict], dict]:
    """A job future's (rows, timings). Where the executor re-runs a failed job (`retries`), an
    error on every try is the job's failure rows (not the method's fault: `run_job` isolates
    those); elsewhere it is raised."""
    try:
        return future.result()
    except Exception as exc:
        if retries is None:
            raise
        reason = f"job failed on every try ({retries + 1}): {type(exc).__name__}: {exc}"[:500]
        return failure_rows(job, get_method(job.method).version, reason), {"reconstruct_s": 0.0, "evaluate_s": 0.0}


# --------------------------------------------------------------------------- progress


class Progress:
    """A count of finished items: a bar with an ETA on a terminal; elsewhere (a CI log) a plain
    line every 10 % of `total` or 30 s, and at the end, so a long run shows it is moving and
    when it should end. The ETA is the remaining items at the mean time per item so far (items
    taken from a resumed run's kept results do not count towards the rate)."""

    LINE_EVERY_S = 30.0  # at the latest, a line this often (s)

    def __init__(self, total: int, label: str, stream=None):
        self.total, self.label, self.done = total, label, 0
        self.stream = stream if stream is not None else sys.stderr
        self._bar = None
        self._t0 = self._rate_t0 = self._last_line_s = time.perf_counter()
        self._last_line_done = 0
        self._timed = 0  # items that took time (not kept from a resumed run)

    def __enter__(self) -> Progress:
        if self.stream.isatty():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(
                TextColumn(f"[bold]{self.label}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("ETA"),
                TimeRemainingColumn(),
                TextColumn("{task.description}"),
                transient=False,
            )
            self._bar.__enter__()
            self._task = self._bar.add_task("", total=self.total)
        return self

    def eta_s(self) -> float | None:
        """Seconds to the last item at the mean rate so far (None before the first timed item)."""
        if not self._timed:
            return None
        return (time.perf_counter() - self._rate_t0) / self._timed * (self.total - self.done)

    def advance(self, description: str = "", counts_for_eta: bool = True) -> None:
        self.done += 1
        if counts_for_eta:
            self._timed += 1
        else:
            self._rate_t0 = time.perf_counter()  # the rate starts after the kept items
        if self._bar is not None:
            self._bar.update(self._task, advance=1, description=description)
            return
        now = time.perf_counter()
        step = max(1, -(-self.total // 10))  # a line per tenth, rounded up
        if (
            self.done == self.total
            or self.done - self._last_line_done >= step
            or now - self._last_line_s >= self.LINE_EVERY_S
        ):
            self._last_line_s, self._last_line_done = now, self.done
            pct = 100.0 * self.done / self.total if self.total else 100.0
            last = f" ({description})" if description else ""
            eta = self.eta_s()
            left = f", ETA {eta:.0f} s" if eta is not None and self.done < self.total else ""
            print(
                f"{self.label}: {self.done}/{self.total} ({pct:.0f} %) in {now - self._t0:.0f} s{left}{last}",
                file=self.stream,
                flush=True,
            )

    def __exit__(self, *exc) -> None:
        if self._bar is not None:
            self._bar.__exit__(*exc)
