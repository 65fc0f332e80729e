"""Conformance checks: a plugin run on small synthetic tasks against the Prediction contract.

`check_plugin` runs a reconstructor (in this process, or sealed in its own sandboxed worker
under a benchmark run's limits, `bench.sealed`) and returns one `CheckResult` per check; the
``check-plugin`` command prints them. It sits above `bench.plugins` and `bench.sealed`, which
it drives.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .plugins import MIN_COVERAGE_PCT, Prediction, Reconstructor, Task, get_method, task_from_observer, values_problem


@dataclass(frozen=True)
class CheckResult:
    """One conformance verdict: check name, "pass" | "fail" | "skip", and what was seen."""

    check: str
    verdict: str
    detail: str


def synthetic_problem(num_cameras: int, dropout: float, seed: int):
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
    result, motion = synthetic_problem(cams, dropout, seed)
    task = task_from_observer(result, motion, seed=seed, with_initial_pose=True, task_id="conformance/walk")
    return task, result.gt_positions_m


def check_plugin(
    method: Reconstructor | str,
    max_ms_per_frame: float = 200.0,
    min_coverage_pct: float = MIN_COVERAGE_PCT,
    limits=None,
) -> list[CheckResult]:
    """Run a method on small synthetic tasks and check the Prediction contract.

    Checks: it runs; output shape [F, J, 3] and float dtype; values finite or whole
    NaN rows; it answers (gives a finite pose for) at least `min_coverage_pct` % of the
    frames ("coverage"); identical output for the same task and seed; missing observations
    (30 % dropout) handled; bone lengths in metres (not ~1000x or 0.001x the task's, ``values``);
    time per frame within `max_ms_per_frame`. Time is measured twice on the same task: the first
    call (cold: a sealed worker's start, imports, caches warming) and the second (warm, the
    determinism check's call); the limit applies to the warm figure, the cold one is reported.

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
    shape_ok = (
        isinstance(first, Prediction)
        and pos.shape == (task.num_frames, task.num_joints, 3)
        and np.issubdtype(pos.dtype, np.floating)
    )
    results.append(
        CheckResult(
            "shape",
            "pass" if shape_ok else "fail",
            f"positions_m {pos.shape} {pos.dtype}, expected ({task.num_frames}, {task.num_joints}, 3) float",
        )
    )
    if not shape_ok:
        return results
    problem = values_problem(pos, task)
    failed = int(np.isnan(pos).all(axis=(1, 2)).sum())
    err_mm = 1000 * np.nanmean(np.linalg.norm(pos - gt, axis=-1)) if failed < task.num_frames else float("nan")
    results.append(
        CheckResult(
            "values",
            "fail" if problem else "pass",
            problem or f"{failed} failed frame(s); mean joint error {err_mm:.1f} mm",
        )
    )
    answered = 100.0 * float(np.isfinite(pos).all(axis=(1, 2)).mean())
    results.append(
        CheckResult(
            "coverage",
            "pass" if answered >= min_coverage_pct else "fail",
            f"answered {answered:.1f} % of {task.num_frames} frames (at least {min_coverage_pct:g} % required)",
        )
    )
    t0 = time.perf_counter()
    second = call(task).positions_m
    warm_elapsed = time.perf_counter() - t0
    same = np.array_equal(np.asarray(second), pos, equal_nan=True)
    results.append(
        CheckResult(
            "deterministic",
            "pass" if same else "fail",
            "identical output for the same task and seed" if same else "two runs on the same task and seed differ",
        )
    )
    if method.requirements.supports_missing:
        holey, _ = conformance_task(method, dropout=0.3, seed=1)
        try:
            out = np.asarray(call(holey).positions_m)
            ok = out.shape == pos.shape and not values_problem(out, holey)
            detail = (
                f"30 % of observations missing: {int(np.isnan(out).all(axis=(1, 2)).sum())} failed frame(s)"
                if ok
                else f"bad output with missing observations: {out.shape}, {values_problem(out, holey)}"
            )
        except Exception as exc:
            ok, detail = False, f"raised {type(exc).__name__}: {exc}"
        results.append(CheckResult("missing observations", "pass" if ok else "fail", detail))
    else:
        results.append(CheckResult("missing observations", "skip", "method declares supports_missing=False"))
    cold_ms, ms = 1000 * elapsed / task.num_frames, 1000 * warm_elapsed / task.num_frames
    results.append(
        CheckResult(
            "time per frame",
            "pass" if ms <= max_ms_per_frame else "fail",
            f"warm {ms:.2f} ms/frame (limit {max_ms_per_frame:g} ms/frame), cold {cold_ms:.2f} ms/frame (first call)",
        )
    )
    return results
