"""Throughput of the whole metric suite, in joint-frames per second (feeds ``mocapbench perf``).

The workload: docs/metrics.md#throughput.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import numpy as np

from .base import REGISTRY, MetricContext, default_threads, evaluate


@dataclass(frozen=True)
class _Pinhole:
    """Minimal camera (the benchmark's own lives in bench.camera; metrics only need these fields)."""

    R: np.ndarray
    t: np.ndarray
    focal_px: float = 1000.0
    centre_px: tuple[float, float] = (640.0, 360.0)

    def project(self, points_world_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_world_m, dtype=np.float64)
        x, y, z = p[..., 0], p[..., 1], p[..., 2]
        r, t = self.R, self.t
        # x_cam = R p + t by components: long elementwise loops, no [.., 3] @ [3, 3] stack
        depth = r[2, 0] * x + r[2, 1] * y + r[2, 2] * z + t[2]
        uv = np.empty(p.shape[:-1] + (2,))
        uv[..., 0] = self.focal_px * (r[0, 0] * x + r[0, 1] * y + r[0, 2] * z + t[0]) / depth + self.centre_px[0]
        uv[..., 1] = self.focal_px * (r[1, 0] * x + r[1, 1] * y + r[1, 2] * z + t[1]) / depth + self.centre_px[1]
        return uv


def _look_at(eye: np.ndarray, target: np.ndarray) -> _Pinhole:
    z = (target - eye) / np.linalg.norm(target - eye)
    x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)  # y down in OpenCV
    rot = np.stack([x, y, z])
    return _Pinhole(rot, -rot @ eye)


def workload(frames: int = 10000, seed: int = 0):
    """(gt[F, 18, 3], pred[F, 18, 3], context) for the benchmark, metres."""
    from bench.motion import resample, to_canonical
    from bench.motion.contacts import foot_contacts
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        walk = to_canonical(resample(read_deepmimic(clip_paths()["walk"]), 60.0))
    cycle = walk.positions_m[:-1]
    step = walk.positions_m[-1, 0] - walk.positions_m[0, 0]
    step[1] = 0.0
    reps = -(-frames // len(cycle))
    gt = (cycle[None] + (np.arange(reps)[:, None, None, None] * step)).reshape(-1, *cycle.shape[1:])[:frames]
    rng = np.random.default_rng(seed)
    t = np.arange(frames) / walk.fps
    pred = gt + rng.normal(0.0, 0.01, gt.shape) + 0.02 * np.sin(2 * np.pi * 3 * t)[:, None, None]
    pred[rng.random(frames) < 0.01] = np.nan
    from bench.motion.core import Motion

    contacts = foot_contacts(Motion(gt, walk.fps, walk.skeleton)).contact
    centre = gt[:, 0].mean(axis=0)
    cameras = [
        _look_at(centre + np.array([0.0, 1.0, 6.0]), centre),
        _look_at(centre + np.array([6.0, 1.5, 0.0]), centre),
    ]
    uv = np.stack([c.project(gt) for c in cameras], axis=1) + rng.normal(0.0, 1.0, (frames, 2, gt.shape[1], 2))
    uv[rng.random(uv.shape[:3]) < 0.05] = np.nan

    @dataclass(frozen=True)
    class Observations:
        uv_px: np.ndarray
        d_px: np.ndarray
        confidence: np.ndarray

    obs = Observations(uv, np.full(uv.shape[:3], 0.5), np.ones(uv.shape[:3]))
    context = MetricContext(
        fps=walk.fps, bones=walk.skeleton.bones, contacts=contacts, cameras=cameras, observations=obs
    )
    return gt, pred, context


def measure_throughput(frames: int = 10000, repeats: int = 5, threads: int | None = None) -> dict:
    """Time ``evaluate`` (every registered metric, every group) on the workload.

    threads: `evaluate`'s threads (default: its own default, `default_threads`).
    Returns frames, joints, metrics, scores, threads, best and median seconds per evaluation
    (time.perf_counter over ``repeats`` runs after one warm-up) and joint-frames per second
    (frames x joints / best seconds)."""
    threads = default_threads() if threads is None else int(threads)
    gt, pred, context = workload(frames)
    scores = evaluate(gt, pred, context, threads=threads)  # warm-up: filter design caches, imports
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        evaluate(gt, pred, context, threads=threads)
        times.append(time.perf_counter() - start)
    best = min(times)
    joint_frames = gt.shape[0] * gt.shape[1]
    return {
        "frames": gt.shape[0],
        "joints": gt.shape[1],
        "metrics": len({s.metric for s in scores}),
        "registered": len(REGISTRY),
        "scores": len(scores),
        "threads": threads,
        "best_s": best,
        "median_s": float(np.median(times)),
        "joint_frames_per_s": joint_frames / best,
    }


if __name__ == "__main__":
    for n in dict.fromkeys((1, default_threads())):  # one thread, then the default (if different)
        result = measure_throughput(threads=n)
        print(", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in result.items()))
