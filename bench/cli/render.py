"""``mocapbench render``: render a clip through a rig into an EXR dataset under the cache."""

from __future__ import annotations

import time

from ..config import BACKENDS
from ..dataset import cache_dir
from ..render import RenderError, RenderRequest, build_rendered_dataset
from .argtypes import pixels
from .checks import writable_dir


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
    from ..config import load_rig
    from ..motion.catalog import find_clip

    settings = _parse_overrides(args.set)
    writable_dir(cache_dir(args.cache), "--cache")
    overrides = {k: v for k, v in (("width_px", args.width), ("height_px", args.height)) if v is not None}
    rig_spec = load_rig(args.rig, overrides=overrides or None)
    if args.backend:
        settings["backend"] = args.backend
    request = RenderRequest(scene=args.scene, preset=args.preset, overrides=settings, seed=args.seed)
    request.resolve()  # a bad scene or setting fails now, naming its file and field
    clip = find_clip(args.clip)
    clip.load()  # a bad clip file fails now, before anything is written to the cache
    t0 = time.perf_counter()
    dataset, timing = build_rendered_dataset(clip, rig_spec, request, args.cache)
    wall = time.perf_counter() - t0
    n = timing["rendered"]
    rate = f"{n / timing['render_s']:.2f} camera-frames/s" if n else "nothing to render (cached)"
    print(f"dataset {dataset.path}")
    print(
        f"  {dataset.num_frames} frames x {len(dataset.rig)} camera(s) ({', '.join(dataset.rig.names)}), "
        f"{dataset.rig[0].width_px}x{dataset.rig[0].height_px} px; rendered {n}, resumed past {timing['skipped']}; "
        f"{rate}; {wall:.1f} s in all"
    )
    print(
        f"  frames: {dataset.path / 'frames'}/<camera>/<frame>.exr   previews: {dataset.path / 'previews'}/<camera>.gif"
    )
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "render",
        help="render a clip through a rig into an EXR dataset (Mitsuba path tracing or raster)",
        description="Render CLIP filmed by RIG (auto-framed) into a dataset under the cache: one EXR per "
        "camera-frame (RGB half linear, camera-z depth in m, part ids), PNG previews and a GIF per camera, "
        "calibration.json, gt.npz and a manifest with SHA-256 hashes. Settings come from the scene file's "
        "[render] table and preset (scenes/studio.toml); --set overrides any key. A killed render resumes "
        "where it stopped; the same seed gives the same bytes.",
    )
    p.add_argument("--clip", required=True, help="clip name (mocapbench clips) or a BVH/DeepMimic file")
    p.add_argument("--rig", required=True, help="rig name (mocapbench rigs) or a rig TOML file")
    p.add_argument("--width", type=pixels, help="image width override, px")
    p.add_argument("--height", type=pixels, help="image height override, px")
    p.add_argument("--scene", default="studio", help="scene file in scenes/ (default studio)")
    p.add_argument("--preset", default="quick", help="render preset of the scene file (default quick)")
    p.add_argument("--backend", choices=BACKENDS, help="mitsuba (path traced) or raster (pyrender)")
    p.add_argument(
        "--set",
        action="append",
        metavar="KEY=VALUE",
        help="override a render setting, e.g. --set spp=16 --set motion_blur=false (repeatable)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the path tracer and sensor noise (default 0)")
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_render)
