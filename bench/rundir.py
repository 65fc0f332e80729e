"""A run folder: its run.json (written by `mocapbench run`, the blind ``score`` and read by the
report and the gate) and the tables written beside it.

run.json records (`RunInfo`): the expanded config, the versions, wall time per stage and every
method run (`Job`). The jobs' file paths inside the run folder are written relative to it, so a
folder can be moved or copied and still read (`portable_run_info`, `resolve_run_path`). One
builder (`run_info`) and one writer (`write_run_json`) serve every command that writes a run
folder; `write_tables` writes its tables (`bench.results`, and the curves of `bench.sweeps`).
"""

from __future__ import annotations

import json
import os
import platform
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, ValidationError

from . import __version__
from .atomic import atomic_write_text
from .config import validation_error
from .cores import usable_cores
from .dataset import content_key
from .errors import InputError, read_json_file
from .results import SCHEMA_VERSION, detector_frame, read_results, write_detector, write_results
from .statistics import write_summary


class _Record(BaseModel):
    """A record mocapbench writes and reads back: strict types, no unknown keys, frozen."""

    model_config = ConfigDict(strict=True, extra="forbid", frozen=True)


@dataclass(frozen=True)
class Job:
    """One method run: everything a worker process needs, as plain data (`bench.stages` makes
    them), and one entry of run.json's ``jobs`` as written, checked by `RunInfo` (strict types,
    no unknown keys). There, paths inside the run folder are relative to it; `read_run_info`
    resolves them (`resolve_run_path`)."""

    job_id: str
    track: str
    clip: str
    rig: str
    cameras: tuple[int, ...]
    camera_label: str
    seed: int
    method: str
    dataset_dir: str
    observations_path: str
    task_rig_path: str
    time_limit_s: float
    predictions_path: str
    num_frames: int
    observer: str = "oracle"
    memory_limit_gb: float | None = 8.0
    hidden: tuple[str, ...] = ()  # folders the method's sandbox must not see (cache, run folder)
    # the observer's settings (`SETTING_COLUMNS`; NaN where one does not apply)
    box_px: float = float("nan")
    noise_px: float = float("nan")
    dropout: float = float("nan")
    focal_error_pct: float = float("nan")
    rotation_error_deg: float = float("nan")
    translation_error_mm: float = float("nan")
    sweep: str = ""  # the sweep this run belongs to ("" for the main matrix)
    sweep_value: float = float("nan")  # the swept setting's value (NaN for the main matrix)
    # a rendered cell: dataset_dir holds the frames a video method may see (a run.json from before
    # video methods has no such key)
    has_frames: bool = False
    # who the frames film: the performer (scenes/performers.toml) or the body of a render preset
    # without one (``capsules+markers``, ``human``); "" for an unrendered (oracle) cell
    performer: str = ""


class RunConfigRecord(BaseModel):
    """run.json's ``config``: the expanded preset (`bench.plan.RunConfig`). The fields the
    report and the gate read are typed; the rest of the settings ride along as written (the
    gate compares them all)."""

    model_config = ConfigDict(strict=True, extra="allow", frozen=True)

    preset: str
    clips: tuple[str, ...]
    rigs: tuple[str, ...]
    observers: tuple[dict[str, Any], ...]
    seeds: tuple[int, ...]
    monocular: tuple[str, ...]
    multiview: tuple[str, ...]


class RunInfo(_Record):
    """run.json of a run folder (written by `mocapbench run` and `mocapbench score`)."""

    schema_version: int  # `SCHEMA_VERSION` of the folder's tables and jobs
    preset: str
    config: RunConfigRecord
    config_key: str
    versions: dict[str, str]
    jobs: tuple[Job, ...]
    failures: int
    wall_s: dict[str, float]
    cache: str | None = None
    executor: str | None = None
    submission: str | None = None  # `mocapbench score`: the folder the predictions came from
    camera_frames: dict[str, Any] = {}  # free-form: the runner's frame counts per stage
    methods: dict[str, dict[str, Any]] = {}  # free-form: the runner's timings per method
    machine: dict[str, Any] = {}  # what ran it (`machine`): CPU model, cores, memory (GiB)
    resumed_jobs: int = 0  # method runs whose rows a killed run of this folder had already written


#: Fields of a job that name files; inside the run folder they are written relative to it.
JOB_PATH_FIELDS = ("dataset_dir", "observations_path", "task_rig_path", "predictions_path")


def failure_log_path(job: Job) -> Path:
    """``<run>/failures/<job_id>.log``: a failed run's traceback and worker log, beside the run
    folder's ``predictions/`` (where `Job.predictions_path` lies)."""
    return Path(job.predictions_path).parent.parent / "failures" / f"{job.job_id}.log"


def portable_run_info(info: dict, run_dir: str | Path) -> dict:
    """run.json's document for writing: the jobs' file paths inside the run folder relative to
    it (``predictions/<job>.npz``), the others absolute, so the folder can be moved or copied
    and still be read from anywhere."""
    root = Path(run_dir).resolve()

    def portable(value: str) -> str:
        p = Path(value).resolve()
        return p.relative_to(root).as_posix() if p.is_relative_to(root) else str(p)

    jobs = [
        {**job, **{k: portable(job[k]) for k in JOB_PATH_FIELDS if isinstance(job.get(k), str)}}
        for job in info.get("jobs", [])
    ]
    out = {**info, "jobs": jobs}
    if isinstance(info.get("cache"), str):
        out["cache"] = str(Path(info["cache"]).resolve())
    return out


def resolve_run_path(run_dir: str | Path, value: str, *, in_run: str | None = None) -> Path:
    """A path written in run.json, for reading: a relative path is the run folder's (written by
    this version) or the working directory's (older run folders); an absolute one is itself.
    `in_run` names the run sub-folder the file was written into (``predictions``): where an
    older folder was moved, the file is looked for there. The first that exists, else the
    first candidate."""
    run_dir, p = Path(run_dir), Path(value)
    candidates = [p] if p.is_absolute() else [run_dir / p, p]
    if in_run:
        candidates.append(run_dir / in_run / p.name)
    return next((c for c in candidates if c.exists()), candidates[0])


def read_run_info(run_dir: str | Path) -> RunInfo:
    """run.json of a run folder, schema-checked (`RunInfo`), its jobs' paths resolved
    (`resolve_run_path`). InputError naming run.json and the dotted field otherwise."""
    path = Path(run_dir) / "run.json"
    doc = read_json_file(path, f"no run.json (is {run_dir} a run folder written by `mocapbench run`?)")
    check_schema_version(doc, path)
    try:
        info = RunInfo.model_validate_json(path.read_bytes())
    except ValidationError as exc:
        raise validation_error(path, exc, RunInfo, error=InputError) from None
    jobs = tuple(
        replace(
            job,
            **{
                k: str(
                    resolve_run_path(
                        run_dir, getattr(job, k), in_run="predictions" if k == "predictions_path" else None
                    )
                )
                for k in JOB_PATH_FIELDS
            },
        )
        for job in info.jobs
    )
    return info.model_copy(update={"jobs": jobs})


def check_schema_version(doc, path: Path) -> None:
    """InputError (one line, exit 2) when run.json `doc` was written for another `SCHEMA_VERSION`:
    a run.json without one is from an older mocapbench (schema 1)."""
    if not isinstance(doc, dict) or ("schema_version" not in doc and "jobs" not in doc):
        return  # not a run.json at all: the schema check names what is wrong
    version = doc.get("schema_version", 1)
    if version == SCHEMA_VERSION:
        return
    written_by = doc.get("versions", {}).get("mocapbench") if isinstance(doc.get("versions"), dict) else None
    if isinstance(version, int) and not isinstance(version, bool) and version > SCHEMA_VERSION:
        raise InputError(
            path,
            "schema_version",
            f"written by a newer mocapbench{f' ({written_by})' if written_by else ''} (results schema {version}, "
            f"this version reads {SCHEMA_VERSION}): read it with that version",
        )
    raise InputError(
        path,
        "schema_version",
        f"written by an older mocapbench (results schema {version}, this version reads {SCHEMA_VERSION}): "
        f"re-run it, or read it with mocapbench {written_by or 'of that time'}",
    )


def load_run(run_dir: str | Path) -> tuple[object, RunInfo]:
    """(results DataFrame, run.json as a `RunInfo`) of a run folder, both schema-checked."""
    run_dir = Path(run_dir)
    df = read_results(run_dir)
    return df, read_run_info(run_dir)


# --------------------------------------------------------------------------- writing a run folder


def jsonable(value):
    """`json.dumps`'s ``default``: numpy scalars and arrays as Python values, anything else as text."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def versions() -> dict:
    """The versions that decide a run's numbers: mocapbench, Python and the numeric libraries."""
    from importlib import metadata

    out = {"mocapbench": __version__, "python": platform.python_version()}
    for dist in ("numpy", "scipy", "pandas", "pyarrow"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    return out


def machine() -> dict:
    """The machine a run ran on, for reading its wall times: CPU model, the cores this process may
    use and the logical CPUs of the host, memory (GiB), OS and architecture."""
    out: dict = {"platform": platform.platform(), "architecture": platform.machine()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                out["cpu_model"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    out.setdefault("cpu_model", platform.processor() or "unknown")
    out["cpus_usable"] = usable_cores()
    out["cpus_host"] = os.cpu_count()
    try:
        out["memory_gib"] = round(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") / 2**30, 1)
    except (ValueError, OSError, AttributeError):
        pass
    return out


def run_info(config, jobs, df, wall_s: dict[str, float], **extra) -> dict:
    """run.json's document of a run folder (`RunInfo`): `config` (a `bench.plan.RunConfig`, recorded
    whole, with its key), the versions, `wall_s`, the jobs, the failed rows' count of results table
    `df`, and `extra` fields (``cache``, ``executor``, ``submission``, the runner's timings)."""
    record = asdict(config)
    return {
        "schema_version": SCHEMA_VERSION,
        "preset": config.preset,
        "config": record,
        "config_key": content_key(record),
        "versions": versions(),
        "wall_s": wall_s,
        "jobs": [asdict(j) for j in jobs],
        "failures": int((df["status"] == "failed").sum()),
        "machine": machine(),
        **extra,
    }


def write_run_json(run_dir: Path, info: dict) -> Path:
    """Write run.json (`portable_run_info`: the folder can move), atomically."""
    path = Path(run_dir) / "run.json"
    text = json.dumps(portable_run_info(info, run_dir), indent=2, sort_keys=True, default=jsonable)
    atomic_write_text(path, text + "\n")
    return path


def write_tables(run_dir: Path, df, detector_rows: list[dict] | None = None, sweeps=(), references=None) -> None:
    """The run folder's tables: results, summary, the detector table (when `detector_rows` is given:
    a blind score has none) and, for `sweeps`, their curves and breaking points (`bench.sweeps`;
    ``references``: sweep label -> the factor's value at the preset's reference setting)."""
    write_results(df, run_dir)
    if detector_rows is not None:
        write_detector(detector_frame(detector_rows), run_dir)
    write_summary(df, run_dir)
    if sweeps:
        from .sweeps import curves, sweep_summary, write_curves

        table = curves(df, sweeps, references)
        write_curves(table, sweep_summary(table, sweeps, references), run_dir)
