"""Rendering datasets: a clip filmed by a framed rig through physically rendered cameras.

`build_rendered_dataset` writes, under the cache, a dataset folder (`bench.dataset` layout:
calibration.json, gt.npz, manifest.json) plus ``frames/<cam>/<frame>.exr`` (RGB half linear,
Z camera depth float32 m, id part uint32; K, frame and time in the header), PNG previews
``previews/<cam>/<frame>.png`` and one GIF per camera ``previews/<cam>.gif``.

Per camera the backend loads the scene once and moves the body in place per frame. Frame
i is exposed over ``[i/fps, i/fps + exposure_s]``: with motion blur, K sub-frame poses
(slerped from the clip) at the centres of K equal slices of the exposure, the samples per
pixel split between them; with rolling shutter, sub-frames span the readout too and each
row takes those inside its own exposure. Then lens distortion (the image is rendered on an
undistorted pinhole canvas and resampled, `bench.render.distortion`) and the sensor model
(`bench.render.sensor`, parameters in the rig).

The studio (floor, lights) is centred on the clip: rendering happens in a frame shifted so
that the clip's centre is above the origin and its floor at y = 0; cameras are shifted by
the same offset, so every image is the one the real camera would see.

Resumable and deterministic: frames are rendered into ``<folder>.partial/``, each file
written atomically; a restarted render removes the temporary files a killed one left and
skips the frames that exist; every random stream (path-tracer seed, sensor noise) is derived
from (seed, clip, camera, frame). The folder is renamed into place, with its manifest of
SHA-256 hashes and sizes of the final files, when every frame is there.

Process-safe: a dataset is built under its lock (``<folder>.lock`` beside it), so a second
process asking for it waits, then loads it. A cached dataset that fails `load_dataset`'s
checks is moved back to its partial folder without the files that fail their SHA-256, and
only those frames are rendered again (the same bytes: every frame is deterministic).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__
from ..atomic import (CorruptFileError, atomic_path, atomic_write_text, check_writable_dir, discard_entry, locked,
                      remove_temp_files)
from ..camera import Camera
from ..dataset import (MANIFEST, cache_dir, content_key, dataset_key, load_dataset, manifest_entries,
                       manifest_problems, note_rebuild, read_manifest, write_ground_truth)
from ..motion import positions_at, to_canonical
from ..motion.catalog import ClipRef
from ..motion.contacts import foot_contacts
from ..observe.oracle import bone_radii_m, frame_times_s
from ..rigs import RigSpec, clip_extent, frame_rig
from ..seeding import derive_seed, rng_for
from .errors import RenderError
from .scene import BACKENDS, RenderSettings, SceneSettings, load_scene, render_settings

#: Bump when rendered pixels change for the same inputs (invalidates cached renders).
RENDER_VERSION = "3"


@dataclass(frozen=True)
class RenderRequest:
    """What to render with: scene file, render preset and overrides (RenderSettings keys), seed."""

    scene: str = "studio"
    preset: str | None = "quick"
    overrides: dict = field(default_factory=dict)
    seed: int = 0

    def resolve(self) -> tuple[SceneSettings, RenderSettings]:
        scene = load_scene(self.scene)
        return scene, render_settings(scene, self.preset, **self.overrides)


def sub_frame_times_s(frame_start_s: np.ndarray, camera: Camera, settings: RenderSettings) -> np.ndarray:
    """float[F, K]: the times rendered for each frame (centres of K equal slices).

    Motion blur off on a global shutter: the mid-exposure instant only (K = 1). A rolling
    shutter (on, and the camera's ``readout_s`` > 0) spans ``[start, start + readout_s +
    exposure_s]``; otherwise the slices cover ``[start, start + exposure_s]``.
    """
    rolling = settings.rolling_shutter and camera.readout_s > 0
    if not (settings.motion_blur or rolling) or settings.subframes == 1:
        return (frame_start_s + camera.exposure_s / 2)[:, None]
    span = camera.exposure_s + (camera.readout_s if rolling else 0.0)
    return frame_start_s[:, None] + span * (np.arange(settings.subframes) + 0.5) / settings.subframes


def _make_renderer(settings: RenderSettings, scene: SceneSettings, camera: Camera, body, canvas, focus_m: float):
    K_pin, w, h = canvas
    if settings.backend == "mitsuba":
        from .mitsuba_backend import MitsubaRenderer

        return MitsubaRenderer(camera, body, w, h, K_pin, spp=settings.spp, scene=scene,
                               marker_radiance_scale=scene.markers.radiance_scale,
                               aperture_radius_m=settings.aperture_radius_m if settings.defocus else 0.0,
                               focus_distance_m=focus_m if settings.defocus else None)
    if settings.backend == "raster":
        from .raster_backend import RasterRenderer

        return RasterRenderer(camera, body, w, h, K_pin)
    raise RenderError(None, "backend", f"unknown backend {settings.backend!r} (known: {', '.join(BACKENDS)})")


def _render_one(renderer, settings: RenderSettings, camera: Camera, poses: np.ndarray, times: np.ndarray,
                start_s: float, seeds: list[int]) -> list:
    """One camera frame per seed from sub-frame poses float[K, J, 3] at times float[K]; the
    pose updates are shared by the seeds (`MitsubaRenderer.render_exposure`)."""
    if settings.backend == "raster":  # no path tracing: the mid-exposure pose, sharp, the same for every seed
        return [renderer.render(poses[len(poses) // 2])] * len(seeds)
    if settings.rolling_shutter and camera.readout_s > 0:
        return renderer.render_rolling_shutter(poses, times, start_s, camera.exposure_s, camera.readout_s, seed=seeds)
    if len(poses) == 1:
        return renderer.render(poses[0], seed=seeds)
    return renderer.render_exposure(poses, seed=seeds)


def _to_preview(rgb: np.ndarray) -> np.ndarray:
    """uint8[H, W, 3] sRGB preview of linear radiance (clipped at 1)."""
    x = np.clip(rgb, 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(255 * srgb).astype(np.uint8)


def render_frames(motion, rig, rig_spec: RigSpec, clip: str, folder: Path | list[Path], scene: SceneSettings,
                  settings: RenderSettings, seed: int | list[int], progress: bool = True,
                  shards: list[tuple[int, list[int]]] | None = None, renderers: dict | None = None) -> dict:
    """Render camera-frames of `motion` through `rig` into ``folder/frames``, skipping existing ones.

    folder, seed: one dataset folder and its seed, or lists of them (replicates of one dataset
    that differ only in the seed): each sub-frame pose is then set once for all of them, and
    each folder gets the same bytes as rendering it alone.
    shards: (camera index, frame indices) to render; default every frame of every camera.
    renderers: a dict to keep each camera's loaded renderer in (and reuse) across calls —
    every frame depends on its own pose and seed only, so a reused renderer gives the same bytes.
    Returns timing: camera-frames rendered (over all folders), skipped, seconds spent rendering.
    """
    from PIL import Image

    from .body import BodyModel
    from .distortion import canvas_coordinates, distort_image, pinhole_canvas
    from .exr import write_exr
    from .sensor import SensorModel

    folders = [Path(f) for f in folder] if isinstance(folder, (list, tuple)) else [Path(folder)]
    seeds = list(seed) if isinstance(seed, (list, tuple)) else [int(seed)]
    if len(folders) != len(seeds):
        raise ValueError(f"{len(folders)} folders but {len(seeds)} seeds")
    sensor = SensorModel.from_rig(rig_spec) if settings.sensor else None
    contacts = foot_contacts(motion)
    centre, _ = clip_extent(motion.positions_m)
    offset = np.array([centre[0], contacts.floor_y_m, centre[2]])  # studio frame: clip above the origin, floor y=0
    body = BodyModel(motion.skeleton, bone_radii_m(motion.skeleton),
                     marker_radius_factor=scene.markers.radius_factor)
    if shards is None:
        shards = [(c, list(range(frame_count(motion, cam)))) for c, cam in enumerate(rig)]
    done = skipped = 0
    t_render = 0.0
    for cam_index, frames in shards:
        cam = rig[cam_index]
        # per frame, the replicates (folder index) that still lack it
        missing = {i: [r for r, f in enumerate(folders) if not (f / "frames" / cam.name / f"{i:06d}.exr").exists()]
                   for i in frames}
        todo = [i for i in frames if missing[i]]
        skipped += sum(len(folders) - len(missing[i]) for i in frames)
        if not todo:
            continue
        starts = np.asarray(todo, dtype=np.float64) / cam.fps
        times = sub_frame_times_s(starts, cam, settings)                    # [F, K]
        poses = positions_at(motion, times.reshape(-1)).reshape(times.shape + motion.positions_m.shape[1:])
        poses = poses - offset
        shifted = cam.replaced(t=cam.t + cam.R @ offset)                   # same image, studio frame
        distort = settings.distortion and np.any(cam.dist != 0)
        canvas = pinhole_canvas(cam) if distort else (cam.K, cam.width_px, cam.height_px)
        canvas_uv = canvas_coordinates(cam, canvas[0]) if distort else None
        focus = float(np.linalg.norm(cam.center_m - centre))
        key = (str(folders[0]), cam_index)
        renderer = renderers.get(key) if renderers is not None else None
        if renderer is None:
            renderer = _make_renderer(settings, scene, shifted, body, canvas, focus)
            if renderers is not None:
                renderers[key] = renderer
        for k in _progress(range(len(todo)), f"render {clip} / {cam.name}", progress):
            i = todo[k]
            reps = missing[i]
            t0 = time.perf_counter()
            frame_seeds = [derive_seed(seeds[r], clip, cam.name, "render", str(i)) % (2 ** 31) for r in reps]
            outs = _render_one(renderer, settings, cam, poses[k], times[k], starts[k], frame_seeds)
            depth, part = outs[0].depth_m, outs[0].part_id  # the same pose in every replicate
            if distort:
                depth = distort_image(depth, cam, canvas[0], "nearest", canvas_uv=canvas_uv)
                part = distort_image(part, cam, canvas[0], "nearest", canvas_uv=canvas_uv)
            mid_s = float(starts[k] + cam.exposure_s / 2)
            for r, out in zip(reps, outs):
                rgb = out.rgb
                if distort:
                    rgb = distort_image(rgb, cam, canvas[0], "bilinear", canvas_uv=canvas_uv)
                if sensor is not None:
                    rgb = sensor.apply(rgb, rng_for(seeds[r], clip, cam.name, "sensor", str(i)), camera=cam)
                prev_dir = folders[r] / "previews" / cam.name
                prev_dir.mkdir(parents=True, exist_ok=True)
                with atomic_path(prev_dir / f"{i:06d}.png") as tmp:
                    # Pillow directly: imageio's PNG path was 5x slower for these small previews
                    Image.fromarray(_to_preview(rgb)).save(tmp, format="PNG", compress_level=3)
                write_exr(folders[r] / "frames" / cam.name / f"{i:06d}.exr", rgb, depth, part, K=cam.K, frame=i,
                          time_s=mid_s, camera=cam.name)
                done += 1
            t_render += time.perf_counter() - t0
        if renderers is None and hasattr(renderer, "close"):
            renderer.close()
    return {"rendered": done, "skipped": skipped, "render_s": t_render}


def frame_count(motion, camera: Camera) -> int:
    """Video frames of `camera` whose exposure lies inside the clip."""
    return len(frame_times_s(motion, camera.fps, camera.exposure_s))


def render_shard(clip: ClipRef, rig_spec: RigSpec, request: RenderRequest, folder: str, shards) -> dict:
    """A Dask task: render some (camera, frames) of a dataset whose partial folder holds its
    calibration. Loads the clip and settings itself, so only plain data travels."""
    from ..camera import load_calibration_json

    _limit_threads_to_worker()
    if _WORKER_STATE.get("folder") != folder:  # one dataset at a time per worker: keep what was loaded
        _WORKER_STATE.clear()
        scene, settings = request.resolve()
        _WORKER_STATE.update(folder=folder, scene=scene, settings=settings, motion=to_canonical(clip.load()),
                             rig=load_calibration_json(Path(folder) / "calibration.json"), renderers={})
    w = _WORKER_STATE
    return render_frames(w["motion"], w["rig"], rig_spec, clip.name, Path(folder), w["scene"], w["settings"],
                         request.seed, progress=False, shards=shards, renderers=w["renderers"])


#: What a Dask worker process keeps between render shards of the same dataset folder.
_WORKER_STATE: dict = {}


def _limit_threads_to_worker() -> None:
    """On a Dask worker, let Dr.Jit use the worker's threads only (not every core of the host)."""
    try:
        from distributed import get_worker

        threads = get_worker().state.nthreads
    except (ImportError, ValueError, AttributeError):
        return
    import drjit as dr

    dr.set_thread_count(int(threads))


def _progress(items, label: str, enabled: bool):
    from rich.progress import track

    return track(items, description=label, transient=True, disable=not (enabled and sys.stderr.isatty()))


#: Tries per render shard on Dask (a shard whose worker dies is rescheduled by the scheduler).
RENDER_RETRIES = 3


def _render_on_dask(client, clip, rig_spec, request, partial: Path, motion, rig, shard_frames: int) -> dict:
    from distributed import as_completed as dask_completed

    shards = [[(c, list(range(f0, min(f0 + shard_frames, frame_count(motion, cam)))))]
              for c, cam in enumerate(rig) for f0 in range(0, frame_count(motion, cam), shard_frames)]
    homes = _shard_homes(sorted(client.scheduler_info()["workers"]), len(shards))
    # priority: in shard order (a worker runs its restricted tasks newest first otherwise, which
    # measured 10-20 % slower per frame on one worker)
    futures = [client.submit(render_shard, clip, rig_spec, request, str(partial), shard, retries=RENDER_RETRIES,
                             pure=False, key=f"render-{partial.name}-{n}", priority=len(shards) - n,
                             workers=home, allow_other_workers=home is not None)
               for n, (shard, home) in enumerate(zip(shards, homes))]
    total = {"rendered": 0, "skipped": 0, "render_s": 0.0}
    for fut in dask_completed(futures):
        for k, v in fut.result().items():
            total[k] += v
    return total


def _shard_homes(workers: list[str], n_shards: int) -> list[list[str] | None]:
    """A preferred worker per shard: the camera-major shard list cut into one contiguous run per
    worker, so a worker renders few cameras and builds few renderers (a renderer per camera and
    worker). Only a preference (``allow_other_workers``): Dask's work stealing still evens out
    the load, and a shard whose worker dies runs elsewhere."""
    if not workers:
        return [None] * n_shards
    return [[workers[k * len(workers) // n_shards]] for k in range(n_shards)]


def _write_gifs(folder: Path, rig) -> None:
    """One looping GIF per camera from its PNG previews. Each frame gets its own 256-colour
    palette by Pillow's fast octree quantiser (the default median cut took 50x longer)."""
    from PIL import Image

    for cam in rig:
        frames = sorted((folder / "previews" / cam.name).glob("*.png"))
        if frames:
            images = []
            for f in frames:
                with Image.open(f) as im:
                    images.append(im.convert("RGB").quantize(colors=256, method=Image.Quantize.FASTOCTREE))
            with atomic_path(folder / "previews" / f"{cam.name}.gif") as tmp:
                images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                               duration=int(1000 / cam.fps), loop=0)


def rendered_dataset_key(clip: ClipRef, rig: RigSpec, request: RenderRequest) -> str:
    scene, settings = request.resolve()
    return content_key("rendered", RENDER_VERSION, dataset_key(clip, rig), scene.to_dict(), settings.to_dict(),
                       rig.sensor, request.seed)


def build_rendered_dataset(clip: ClipRef, rig_spec: RigSpec, request: RenderRequest = RenderRequest(),
                           cache: str | Path | None = None, progress: bool = True, client=None,
                           shard_frames: int = 8, verify: bool = False) -> tuple[object, dict]:
    """The rendered dataset of `clip` through `rig_spec`: from the cache, or rendered (resuming
    a partial render). Returns (Dataset, timing).

    client: a `distributed.Client` to render shards (camera x `shard_frames` frames) on its
    workers; the cache must be on storage they all see. Shards are independent and each frame
    is deterministic, so the result is the same bytes as rendering in-process.
    verify: check every cached file's SHA-256 (not only its size) before using the cache.
    """
    return build_rendered_datasets(clip, rig_spec, [request], cache, progress, client, shard_frames, verify)[0]


def build_rendered_datasets(clip: ClipRef, rig_spec: RigSpec, requests: list[RenderRequest],
                            cache: str | Path | None = None, progress: bool = True, client=None,
                            shard_frames: int = 8, verify: bool = False) -> list[tuple[object, dict]]:
    """`build_rendered_dataset` for several requests that differ only in the seed (the
    replicates of one cell), rendered together in-process: each sub-frame pose is set once for
    all of them (`render_frames`), and each dataset is the same bytes as rendered alone.
    Returns one (Dataset, timing) per request; the frames' timing is on the first rendered one.

    Holds every requested dataset's lock (in path order, so processes asking for overlapping
    sets never deadlock) while it checks the cache and renders."""
    if len({(r.scene, r.preset, json.dumps(r.overrides, sort_keys=True)) for r in requests}) > 1:
        raise ValueError("build_rendered_datasets: the requests may differ in their seed only")
    scene, settings = requests[0].resolve()
    keys = [rendered_dataset_key(clip, rig_spec, r) for r in requests]
    finals = [cache_dir(cache) / "datasets" / f"{clip.name}-{rig_spec.name}-{settings.backend}-{key}" for key in keys]
    try:
        check_writable_dir(finals[0].parent)
    except OSError as exc:
        raise RenderError(finals[0].parent, None, f"output folder is not writable ({exc.strerror})") from None
    with contextlib.ExitStack() as held:
        for final in sorted(set(finals)):
            try:
                held.enter_context(locked(final))
            except OSError as exc:
                raise RenderError(final.parent, None, f"cannot lock {final.name} ({exc.strerror or exc})") from None
        return _build_rendered_locked(clip, rig_spec, requests, scene, settings, keys, finals, progress, client,
                                      shard_frames, verify)


def _build_rendered_locked(clip, rig_spec, requests, scene, settings, keys, finals, progress, client, shard_frames,
                           verify):
    results: list = [None] * len(requests)
    idle = {"rendered": 0, "skipped": 0, "render_s": 0.0, "frames_wall_s": 0.0}
    todo = []
    for n, final in enumerate(finals):
        partial = final.with_name(final.name + ".partial")
        if final.exists():
            try:
                results[n] = (load_dataset(final, verify=verify), dict(idle))
                continue
            except CorruptFileError as exc:
                note_rebuild(final, exc)
                _reopen_corrupt(final, partial)
        todo.append(n)
    if not todo:
        return results
    partials = [finals[n].with_name(finals[n].name + ".partial") for n in todo]
    for partial in partials:
        try:
            check_writable_dir(partial)
        except OSError as exc:
            raise RenderError(partial, None, f"output folder is not writable ({exc.strerror})") from None
        remove_temp_files(partial)  # what a killed render was writing: rendered again below
    motion = to_canonical(clip.load())
    if not np.all(np.isfinite(motion.positions_m)):
        raise RenderError(clip.path, None, "the clip has NaN or Inf frames")
    rig = frame_rig(rig_spec, motion)
    for cam in rig:
        if not (cam.exposure_s > 0 and cam.exposure_s <= 1.0 / cam.fps):
            raise RenderError(rig_spec.path, "exposure_s", f"camera {cam.name}: exposure {cam.exposure_s} s must be in "
                                                           f"(0, 1/fps = {1.0 / cam.fps:.4g} s]")
    for partial in partials:
        write_ground_truth(partial, motion, rig)
    t_frames = time.perf_counter()
    if client is None:
        timing = render_frames(motion, rig, rig_spec, clip.name, partials, scene, settings,
                               [requests[n].seed for n in todo], progress)
        timings = [dict(timing)] + [dict(idle) for _ in todo[1:]]
    else:
        timings = [_render_on_dask(client, clip, rig_spec, requests[n], partial, motion, rig, shard_frames)
                   for n, partial in zip(todo, partials)]
    timings[0]["frames_wall_s"] = time.perf_counter() - t_frames  # the frame-rendering stage, wall clock
    for n, partial, timing in zip(todo, partials, timings):
        timing.setdefault("frames_wall_s", 0.0)
        results[n] = (_finish_rendered(partial, finals[n], keys[n], clip, rig_spec, rig, motion, scene, settings,
                                       requests[n]), timing)
    return results


def _reopen_corrupt(final: Path, partial: Path) -> None:
    """Turn a corrupt rendered dataset back into its partial folder, keeping the files whose
    SHA-256 matches the manifest: without its manifest and GIFs (rewritten at the end) and
    without every frame whose EXR or PNG preview is missing or differs, so the resumed render
    renders exactly those frames again. A dataset without a readable manifest is discarded."""
    try:
        manifest = read_manifest(final)
    except CorruptFileError:
        discard_entry(final)
        return
    bad = {name for name, _ in manifest_problems(final, manifest, verify=True)}
    listed = set(manifest["files"])
    discard_entry(partial)  # (none under the lock; a stray one would mix two renders)
    os.rename(final, partial)
    (partial / MANIFEST).unlink(missing_ok=True)
    for p in sorted(partial.rglob("*")):
        rel = p.relative_to(partial).as_posix()
        if p.is_file() and (rel not in listed or rel in bad or p.suffix == ".gif"):
            p.unlink()
            if rel.startswith("previews/") and rel.endswith(".png"):  # its frame: rendered again with it
                (partial / "frames" / rel[len("previews/"):]).with_suffix(".exr").unlink(missing_ok=True)


def _finish_rendered(partial: Path, final: Path, key: str, clip: ClipRef, rig_spec: RigSpec, rig, motion, scene: SceneSettings,
                     settings: RenderSettings, request: RenderRequest):
    """GIFs and the manifest of a fully rendered partial folder (its final files only: no
    temporary, hidden or lock file), then rename it into place. Runs under the dataset's lock."""
    _write_gifs(partial, rig)
    remove_temp_files(partial)
    manifest = {
        "kind": "rendered dataset", "key": key, "clip": clip.name,
        "clip_path": str(clip.path), "rig": rig_spec.name,
        "rig_path": str(rig_spec.path), "cameras": list(rig.names), "frames": int(len(frame_times_s(
            motion, rig[0].fps, rig[0].exposure_s))), "scene": scene.to_dict(), "render": settings.to_dict(),
        "sensor": rig_spec.sensor, "seed": request.seed,
        "versions": {"mocapbench": __version__, "render": RENDER_VERSION, "variant": _variant(settings)},
        **manifest_entries(partial),
    }
    atomic_write_text(partial / MANIFEST, json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    discard_entry(final)  # none under the lock, unless a process without locks (an older version) made one
    os.rename(partial, final)
    return load_dataset(final)


def _variant(settings: RenderSettings) -> str:
    if settings.backend != "mitsuba":
        return settings.backend
    from .mitsuba_backend import select_variant

    return select_variant()


# --------------------------------------------------------------------------- CLI

def _parse_overrides(items: list[str] | None) -> dict:
    """KEY=VALUE pairs (RenderSettings keys) with TOML-style values: spp=16, motion_blur=false."""
    import tomllib

    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise RenderError(None, item, "expected KEY=VALUE, e.g. spp=16 or motion_blur=false")
        try:
            out[key.strip()] = tomllib.loads(f"v = {value.strip()}")["v"]
        except tomllib.TOMLDecodeError:
            out[key.strip()] = value.strip()  # a bare word such as raster
    return out


def _cmd_render(args) -> int:
    from ..motion.catalog import find_clip
    from ..rigs import load_rig

    overrides = {k: v for k, v in (("width_px", args.width), ("height_px", args.height)) if v}
    rig_spec = load_rig(args.rig, overrides=overrides or None)
    settings = _parse_overrides(args.set)
    if args.backend:
        settings["backend"] = args.backend
    request = RenderRequest(scene=args.scene, preset=args.preset, overrides=settings, seed=args.seed)
    t0 = time.perf_counter()
    dataset, timing = build_rendered_dataset(find_clip(args.clip), rig_spec, request, args.cache)
    wall = time.perf_counter() - t0
    n = timing["rendered"]
    rate = f"{n / timing['render_s']:.2f} camera-frames/s" if n else "nothing to render (cached)"
    print(f"dataset {dataset.path}")
    print(f"  {dataset.num_frames} frames x {len(dataset.rig)} camera(s) ({', '.join(dataset.rig.names)}), "
          f"{dataset.rig[0].width_px}x{dataset.rig[0].height_px} px; rendered {n}, resumed past {timing['skipped']}; "
          f"{rate}; {wall:.1f} s in all")
    print(f"  frames: {dataset.path / 'frames'}/<camera>/<frame>.exr   previews: {dataset.path / 'previews'}/<camera>.gif")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "render", help="render a clip through a rig into an EXR dataset (Mitsuba path tracing or raster)",
        description="Render CLIP filmed by RIG (auto-framed) into a dataset under the cache: one EXR per "
        "camera-frame (RGB half linear, camera-z depth in m, part ids), PNG previews and a GIF per camera, "
        "calibration.json, gt.npz and a manifest with SHA-256 hashes. Settings come from the scene file's "
        "[render] table and preset (scenes/studio.toml); --set overrides any key. A killed render resumes "
        "where it stopped; the same seed gives the same bytes.")
    p.add_argument("--clip", required=True, help="clip name (mocapbench clips) or a BVH/DeepMimic file")
    p.add_argument("--rig", required=True, help="rig name (mocapbench rigs) or a rig TOML file")
    p.add_argument("--width", type=int, help="image width override, px")
    p.add_argument("--height", type=int, help="image height override, px")
    p.add_argument("--scene", default="studio", help="scene file in scenes/ (default studio)")
    p.add_argument("--preset", default="quick", help="render preset of the scene file (default quick)")
    p.add_argument("--backend", choices=BACKENDS, help="mitsuba (path traced) or raster (pyrender)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE",
                   help="override a render setting, e.g. --set spp=16 --set motion_blur=false (repeatable)")
    p.add_argument("--seed", type=int, default=0, help="seed of the path tracer and sensor noise (default 0)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_render)
