"""Render throughput: camera-frames/s of our Mitsuba pipeline vs bare Mitsuba on the same scene.

Run ``python -m bench.render.bench_render [--width 320 --height 240 --spp 16 --subframes 4
--frames 8]``. The scene is the default studio (`MitsubaRenderer` keyword defaults) with the
DeepMimic walk body seen by a 60-degree camera from 4 m.

- **ours**: `MitsubaRenderer.render_exposure` per camera frame: K sub-frame poses of the
  walk (in-place vertex updates), ``spp / K`` samples each, plus the depth/part-id ray cast.
- **bare**: the same loaded scene, ``mi.render(scene, spp=spp)`` once per frame, nothing
  around it (Mitsuba's own cost of the same samples, no motion).
- **bare_subframes**: ``K`` calls of ``mi.render(scene, spp=spp // K)`` per frame, no pose
  updates: what splitting the samples over sub-frames costs by itself.
- **bare_moving**: the same K sub-frames with the same moving body done in bare Mitsuba: the
  vertex buffers precomputed as Dr.Jit arrays before timing, then per sub-frame only
  ``params[...] = buffer; params.update(); mi.render(...)`` — Mitsuba's own cost of the same
  motion-blurred frames (its BVH rebuilds included), nothing of ours.

``overhead_pct = 100 (t_ours / t_bare - 1)``; ``overhead_vs_subframes_pct`` compares with
``bare_subframes``; ``overhead_vs_moving_pct`` with ``bare_moving``: what our pipeline adds
(pose geometry, uploads, depth/part-id rays, outputs) to Mitsuba doing the same work.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _setup(width: int, height: int, spp: int):
    from ..camera import Camera, intrinsics_from_fov
    from ..motion import to_canonical
    from ..motion.deepmimic import clip_paths, read_deepmimic
    from .body import BodyModel
    from .mitsuba_backend import MitsubaRenderer

    motion = to_canonical(read_deepmimic(clip_paths()["walk"]))
    cam = Camera.look_at("bench", [2.5, 1.5, 3.2], [0.0, 0.9, 0.0], intrinsics_from_fov(60, width, height),
                         width, height)
    body = BodyModel(motion.skeleton)
    renderer = MitsubaRenderer(cam, body, spp=spp, positions_m=motion.positions_m[0])
    return motion, renderer


def measure(width: int = 320, height: int = 240, spp: int = 16, subframes: int = 4, frames: int = 8) -> dict:
    """Time both pipelines; returns frames/s, seconds per frame, overheads (%), variant, settings.

    One warm-up frame of each (kernel compilation) is excluded; the three are timed
    interleaved frame by frame.
    """
    import drjit as dr
    import mitsuba as mi

    motion, r = _setup(width, height, spp)
    n = motion.positions_m.shape[0]
    k = int(subframes)

    def sub_poses(i):
        idx = (i * k + np.arange(k)) % n
        return motion.positions_m[idx]

    def sync(img):
        dr.eval(img)
        dr.sync_thread()

    scene, spp_k = r.scene, max(1, spp // k)
    # bare_moving: every sub-frame's vertex buffers as Dr.Jit arrays, made before any timing
    buffers = []
    for i in range(frames):
        for pose in sub_poses(i + 1):
            posed = r.body.pose(pose)
            buffers.append([(key, mi.Float(v.ravel())) for key, (v, _) in zip(r._pos_keys, posed)]
                           + [(key, mi.Float(nv.ravel())) for key, (_, nv) in zip(r._nrm_keys, posed)])
    for arr in buffers:
        dr.eval(*[a for _, a in arr])
    r.render_exposure(sub_poses(0), seed=0)                       # warm-ups (kernel compilation)
    sync(mi.render(scene, spp=spp, seed=0))
    sync(mi.render(scene, spp=spp_k, seed=0))
    t_ours = t_bare = t_sub = t_moving = 0.0
    params = r.params
    for i in range(frames):   # interleaved, so that load from other processes hits all alike
        t0 = time.perf_counter()
        r.render_exposure(sub_poses(i + 1), seed=i + 1)
        t1 = time.perf_counter()
        sync(mi.render(scene, spp=spp, seed=i + 1))
        t2 = time.perf_counter()
        for j in range(k):
            sync(mi.render(scene, spp=spp_k, seed=(i + 1) * k + j))
        t3 = time.perf_counter()
        for j in range(k):
            for key, arr in buffers[i * k + j]:
                params[key] = arr
            params.update()
            sync(mi.render(scene, spp=spp_k, seed=(i + 1) * k + j))
        t4 = time.perf_counter()
        t_ours, t_bare, t_sub, t_moving = t_ours + t1 - t0, t_bare + t2 - t1, t_sub + t3 - t2, t_moving + t4 - t3
    t_ours, t_bare, t_sub, t_moving = t_ours / frames, t_bare / frames, t_sub / frames, t_moving / frames

    return {
        "variant": r.variant, "width": width, "height": height, "spp": spp, "subframes": k, "frames": frames,
        "ours_fps": 1.0 / t_ours, "bare_fps": 1.0 / t_bare, "bare_subframes_fps": 1.0 / t_sub,
        "ours_s_per_frame": t_ours, "bare_s_per_frame": t_bare, "bare_subframes_s_per_frame": t_sub,
        "overhead_pct": 100.0 * (t_ours / t_bare - 1.0),
        "overhead_vs_subframes_pct": 100.0 * (t_ours / t_sub - 1.0),
        "bare_moving_fps": 1.0 / t_moving, "bare_moving_s_per_frame": t_moving,
        "overhead_vs_moving_pct": 100.0 * (t_ours / t_moving - 1.0),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--height", type=int, default=240)
    ap.add_argument("--spp", type=int, default=16)
    ap.add_argument("--subframes", type=int, default=4)
    ap.add_argument("--frames", type=int, default=8)
    a = ap.parse_args(argv)
    res = measure(a.width, a.height, a.spp, a.subframes, a.frames)
    print(f"variant {res['variant']}, {res['width']}x{res['height']}, {res['spp']} spp, K = {res['subframes']}, "
          f"{res['frames']} frames")
    print(f"  ours (render_exposure, in-place updates): {res['ours_fps']:.2f} camera-frames/s "
          f"({1000 * res['ours_s_per_frame']:.0f} ms)")
    print(f"  bare mitsuba (1 x mi.render, {res['spp']} spp):   {res['bare_fps']:.2f} camera-frames/s "
          f"({1000 * res['bare_s_per_frame']:.0f} ms)")
    print(f"  bare mitsuba ({res['subframes']} x mi.render, {max(1, res['spp'] // res['subframes'])} spp): "
          f"{res['bare_subframes_fps']:.2f} camera-frames/s ({1000 * res['bare_subframes_s_per_frame']:.0f} ms)")
    print(f"  bare mitsuba, same moving body ({res['subframes']} x update + mi.render): "
          f"{res['bare_moving_fps']:.2f} camera-frames/s ({1000 * res['bare_moving_s_per_frame']:.0f} ms)")
    print(f"  our overhead: {res['overhead_pct']:+.1f} % vs bare, "
          f"{res['overhead_vs_subframes_pct']:+.1f} % vs bare sub-frames, "
          f"{res['overhead_vs_moving_pct']:+.1f} % vs bare with the same motion")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
