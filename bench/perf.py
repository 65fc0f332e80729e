"""`mocapbench perf`: the project's performance report, measured, never typed in.

1. The quick preset, cold (a fresh cache): wall time and throughput of every stage —
   datasets and observations in camera-frames/s, each method's reconstruction and the
   scoring in frames/s.
2. Method speed on a longer clip (the DeepMimic kick slerped to 300 fps, 460 frames,
   18 joints, 1-px oracle boxes): frames/s per method, and points/s for `dlt`.
3. The metric suite on 10,000 frames x 18 joints (`bench.metrics.perf`): joint-frames/s.
4. With ``--dask-scaling``: the render stage on local Dask clusters of 1 and 2 workers, and
   in-process (Dr.Jit on every core) for reference, in interleaved rounds (`render_scaling`).

Figures are ratios or throughputs, so they compare across machines of one kind; they
depend on load (the machine has 2 cores), so each micro-benchmark takes the best of 3.
"""

from __future__ import annotations

import json
import tempfile
import time
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from .atomic import atomic_write_text


def _quick_preset(preset: str) -> tuple[dict, list[tuple]]:
    from .runner import expand_preset, run

    with tempfile.TemporaryDirectory(prefix="mocapbench-perf-") as tmp:
        t0 = time.perf_counter()
        _, info = run(expand_preset(preset), Path(tmp) / "run", Path(tmp) / "cache")
        wall = time.perf_counter() - t0
    w, frames = info["wall_s"], info["camera_frames"]
    render_s, detect_s = w.get("render_s", 0.0), w.get("detect_s", 0.0)
    rows = [("preset " + preset + ": datasets (framing, GT, contacts, scene set-up)", frames["dataset"], "camera-frames",
             w["dataset_s"] - render_s - detect_s)]
    if frames.get("render"):
        rows.append(("preset " + preset + ": rendering (Mitsuba, EXR, previews)", frames["render"], "camera-frames",
                     render_s))
    if frames.get("detect"):
        rows.append(("preset " + preset + ": marker detector", frames["detect"], "camera-frames", detect_s))
    rows.append(("preset " + preset + ": oracle observations", frames["observe"], "camera-frames", w["observe_s"]))
    for method, m in sorted(info["methods"].items()):
        rows.append((f"preset {preset}: {method} (reconstruct, {m['runs']} runs)", m["frames"], "frames",
                     m["reconstruct_s"]))
    runs = sum(m["runs"] for m in info["methods"].values())
    isolation_s = sum(m.get("isolation_s", 0.0) for m in info["methods"].values())
    started = sum(m.get("workers_started", 0) for m in info["methods"].values())
    rows.append((f"preset {preset}: sealed-run isolation (task I/O + messages, "
                 f"{1000 * isolation_s / max(runs, 1):.1f} ms per run)", runs, "method runs", isolation_s))
    rows.append((f"preset {preset}: sealed worker starts ({started} workers, "
                 f"{sum(m.get('worker_start_s', 0.0) for m in info['methods'].values()) / max(started, 1):.2f} s each)",
                 started, "workers", sum(m.get("worker_start_s", 0.0) for m in info["methods"].values())))
    evaluate_s = sum(m["evaluate_s"] for m in info["methods"].values())
    rows.append((f"preset {preset}: metrics (all runs)", sum(m["frames"] for m in info["methods"].values()),
                 "frames", evaluate_s))
    rows.append((f"preset {preset}: whole run, cold", sum(m["frames"] for m in info["methods"].values()),
                 "method-frames", wall))
    return {"wall_s": wall, "info_wall_s": w}, rows


def _best_of(fn, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def _method_speed() -> list[tuple]:
    from .camera import Camera, Rig, intrinsics_from_fov
    from .motion import resample, to_canonical
    from .motion.deepmimic import clip_paths, read_deepmimic
    from .observe.oracle import OracleConfig, observe_oracle
    from .plugins import get_method, task_from_observer

    motion = to_canonical(resample(read_deepmimic(clip_paths()["kick"]), 300))
    centre = motion.positions_m.reshape(-1, 3).mean(axis=0)
    K = intrinsics_from_fov(60.0, 640, 480)

    def rig(n):
        return Rig(tuple(Camera.look_at(f"c{k}", centre + [4 * np.sin(2 * np.pi * k / n + 0.3), 0.3,
                                                           4 * np.cos(2 * np.pi * k / n + 0.3)], centre, K, 640, 480,
                                        fps=300, exposure_s=1e-4) for k in range(n)))

    rows = []
    for n, methods in ((3, ("dlt", "skeleton-fit")),
                       (1, ("seed-constraint-p0", "seed-constraint-p1", "seed-constraint-limits", "taylor"))):
        result = observe_oracle(motion, rig(n), OracleConfig(box_px=1.0, occlusion="off"), seed=0)
        task = task_from_observer(result, motion, seed=0)
        for spec in methods:
            method = get_method(spec)
            best = _best_of(lambda: method.reconstruct(task))
            rows.append((f"kick @300 fps, {n} camera(s): {spec}", task.num_frames, "frames", best))
            if spec == "dlt":
                rows.append((f"kick @300 fps, {n} cameras: dlt", task.num_frames * task.num_joints, "points", best))
    return rows


def _metrics_speed() -> list[tuple]:
    from .metrics.base import default_threads
    from .metrics.perf import measure_throughput

    rows = []
    for threads in dict.fromkeys((1, default_threads())):
        m = measure_throughput(frames=10000, repeats=3, threads=threads)
        rows.append((f"metric suite, 10,000 frames x {m['joints']} joints ({m['metrics']} metrics), "
                     f"{threads} thread{'s' if threads > 1 else ''}", 10000 * m["joints"], "joint-frames", m["best_s"]))
    return rows


def _warm_worker() -> str:
    """Run on every worker before the clock starts: import Mitsuba and select its variant (a
    long-lived cluster has done this once; it is not part of rendering a dataset)."""
    from .render.mitsuba_backend import select_variant

    return select_variant()


def render_scaling(workers: tuple[int, ...] = (1, 2), clip: str = "kick", rig: str = "stereo",
                   width: int = 160, height: int = 120, repeats: int = 3, preset: str = "quick",
                   overrides: dict | None = None) -> list[tuple]:
    """The render stage on local Dask clusters of 1 and 2 single-threaded workers: camera-frames/s
    and the speed-up over one worker.

    One started cluster per size (`runner.local_cluster`; each worker has imported Mitsuba),
    then ``repeats`` rounds, each rendering the same dataset once on every cluster into a fresh
    cache (all frames rendered, scene and renderers built again on every worker). The figure is
    the best repeat per size (the machine's other load only ever slows a repeat down); the rows
    also give the median over rounds of the per-round speed-up."""
    from distributed import Client

    from .motion.catalog import find_clip
    from .render import RenderRequest, build_rendered_dataset
    from .rigs import load_rig
    from .runner import local_cluster

    spec = load_rig(rig, overrides={"width_px": width, "height_px": height})
    request = RenderRequest(preset=preset, overrides=dict(overrides or {}))
    sizes = (0,) + tuple(workers)  # 0: in-process, no Dask (the reference a cluster has to beat)
    frames_s: dict[int, list[float]] = {n: [] for n in sizes}
    whole_s: dict[int, list[float]] = {n: [] for n in sizes}
    count = 0
    with ExitStack() as stack:
        clients = {0: None}
        for n in workers:  # every cluster started (and warmed) before any clock starts
            clients[n] = stack.enter_context(Client(stack.enter_context(local_cluster(n))))
            clients[n].run(_warm_worker)
        for _ in range(repeats):  # interleaved rounds: a slow spell of the machine hits every size alike
            for n in sizes:
                with tempfile.TemporaryDirectory(prefix="mocapbench-scaling-") as tmp:
                    t0 = time.perf_counter()
                    _, timing = build_rendered_dataset(find_clip(clip), spec, request, tmp, progress=False,
                                                       client=clients[n])
                    whole_s[n].append(time.perf_counter() - t0)
                    frames_s[n].append(timing["frames_wall_s"])
                    count = timing["rendered"]
    rows = []
    label = f"render {clip}/{rig} {width}x{height} {preset}"
    n1 = workers[0]
    for n in sizes:
        if n == 0:
            rows.append((f"{label}, in-process (no Dask; Dr.Jit on every core): frame rendering, best of {repeats}",
                         count, "camera-frames", min(frames_s[0])))
            continue
        speedup = {ref: (min(frames_s[ref]) / min(frames_s[n]),
                         float(np.median(np.divide(frames_s[ref], frames_s[n])))) for ref in (n1, 0)}
        rows.append((f"{label}, dask {n} worker(s): frame rendering, best of {repeats} (speed-up over 1 worker "
                     f"{speedup[n1][0]:.2f}x, median of the rounds {speedup[n1][1]:.2f}x; over in-process "
                     f"{speedup[0][0]:.2f}x, {speedup[0][1]:.2f}x)", count, "camera-frames", min(frames_s[n])))
        rows.append((f"{label}, dask {n} worker(s): whole dataset incl. GT, GIFs, hashes (speed-up over 1 worker "
                     f"{min(whole_s[n1]) / min(whole_s[n]):.2f}x)", count, "camera-frames", min(whole_s[n])))
    return rows


def perf_report(preset: str = "quick", scaling: bool = False) -> list[dict]:
    """Every measured row: stage, work, unit, seconds, throughput per second."""
    _, rows = _quick_preset(preset)
    rows += _method_speed() + _metrics_speed()
    if scaling:
        rows += render_scaling()
    return [{"stage": s, "work": int(n), "unit": u, "seconds": float(t), "per_second": float(n / t) if t > 0 else None}
            for s, n, u, t in rows]


def _cmd_perf(args) -> int:
    from rich.console import Console
    from rich.table import Table

    rows = perf_report(args.preset, scaling=args.dask_scaling)
    table = Table(title="mocapbench perf (this machine; best of 3 for the micro-benchmarks)")
    for col, justify in (("stage", "left"), ("work", "right"), ("time (s)", "right"), ("throughput", "right")):
        table.add_column(col, justify=justify)
    for r in rows:
        rate = "—" if r["per_second"] is None else f"{r['per_second']:,.0f} {r['unit']}/s"
        table.add_row(r["stage"], f"{r['work']:,} {r['unit']}", f"{r['seconds']:.3f}", rate)
    Console(width=max(120, Console().width)).print(table)
    if args.json:
        atomic_write_text(args.json, json.dumps(rows, indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "perf", help="time every stage and print throughput (the performance report)",
        description="Run the preset cold (fresh cache) and time each stage: datasets and observations "
        "(camera-frames/s), each method's reconstruction and the scoring (frames/s); then method speed on a "
        "460-frame clip (frames/s; dlt also in points/s) and the metric suite on 10,000 frames (joint-frames/s) "
        "on one thread and on the default thread count.")
    p.add_argument("--preset", default="quick", help="preset to time (default quick)")
    p.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    p.add_argument("--dask-scaling", action="store_true",
                   help="also time the render stage (kick, stereo, 160x120, quick render preset) on started local "
                   "Dask clusters of 1 and 2 workers and in-process, 3 interleaved rounds: best time and speed-ups "
                   "(adds about 2 minutes)")
    p.set_defaults(func=_cmd_perf)
