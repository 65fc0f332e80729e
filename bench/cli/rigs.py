"""``mocapbench rigs``: list the camera rigs and presets, optionally auto-framed on a clip."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..config import PRESETS_DIR, RIGS_DIR, list_presets, list_rigs, load_preset, load_rig
from ..errors import InputError
from ..rigs import frame_rig
from .checks import writable_file

#: The clip `--export` frames a rig on when no --clip is given.
DEFAULT_EXPORT_CLIP = "walk"
#: Calibration formats `--export` writes, by the file's extension.
EXPORT_FORMATS = {".toml": "anipose TOML", ".json": "mocapbench calibration JSON"}


def _export(name: str, file: str, clip_name: str, preset: str | None = None) -> int:
    """Write rig `name` framed on `clip_name` as the calibration format of `file`'s extension; with
    `preset`, the rig and clip as that preset's cells film them (its camera overrides, its window)."""
    from ..calibration import save_calibration
    from ..motion.canonical import to_canonical
    from ..motion.catalog import find_clip

    path = Path(file)
    if path.suffix.lower() not in EXPORT_FORMATS:
        raise InputError(
            path,
            "--export",
            f"unknown calibration format {path.suffix or '(no extension)'!r} (expected .toml for anipose / "
            "aniposelib, .json for a mocapbench calibration)",
        )
    writable_file(path, "--export")
    if name not in list_rigs() and not Path(name).is_file():
        raise InputError(None, "--export", f"unknown rig {name!r} (have: {', '.join(list_rigs())}; or a rig TOML file)")
    if preset is not None:
        from ..plan import clip_ref, expand_preset

        config = expand_preset(preset)
        for flag, value, have in (("--export", name, config.rigs), ("--clip", clip_name, config.clips)):
            if value not in have:
                raise InputError(None, flag, f"{value!r} is not one of preset {config.preset!r}'s ({', '.join(have)})")
        spec = load_rig(name, overrides=config.camera)
    else:
        spec = load_rig(name)
    try:
        clip = clip_ref(config, clip_name) if preset is not None else find_clip(clip_name)
        motion = to_canonical(clip.load())
    except InputError as exc:
        raise InputError(exc.path, "--clip", exc.cause, line=exc.line) from None
    rig = frame_rig(spec, motion)
    save_calibration(rig, path)
    what = f" as preset {preset!r} films it ({rig[0].width_px}x{rig[0].height_px} px)" if preset else ""
    print(f"wrote {path}: rig {spec.name} framed on clip {clip.name}{what}, {len(rig)} cameras")
    return 0


def rigs_command(args) -> int:
    if args.export:
        return _export(*args.export, args.clip or DEFAULT_EXPORT_CLIP, args.preset)
    if args.clip:
        raise InputError(None, "--clip", "only with --export (to frame every rig for the listing: --frame CLIP)")
    if args.preset:
        raise InputError(None, "--preset", "only with --export (the calibration of a preset's cell)")
    print(f"rigs ({RIGS_DIR})")
    header = (
        f"  {'name':<12} {'cams':>4}  {'resolution':>11}  {'fps':>5}  {'hfov':>5}  {'exposure':>9}  {'readout':>8}"
        "  description"
    )
    print(header)
    for name in list_rigs():
        spec = load_rig(name)
        c = spec.cameras[0]
        uniform = all(
            (x.width_px, x.height_px, x.fps, x.hfov_deg) == (c.width_px, c.height_px, c.fps, c.hfov_deg)
            for x in spec.cameras
        )
        res = f"{c.width_px}x{c.height_px}" + ("" if uniform else "*")
        print(
            f"  {name:<12} {len(spec.cameras):>4}  {res:>11}  {c.fps:>5g}  {c.hfov_deg:>4g}°  "
            f"{c.exposure_s * 1000:>7g}ms  {c.readout_s * 1000:>6g}ms  {spec.description}"
        )
    print(f"\npresets ({PRESETS_DIR})")
    for name in list_presets():
        p = load_preset(name)
        res = ""
        if "width_px" in p.camera_overrides or "height_px" in p.camera_overrides:
            res = f"  images {p.camera_overrides.get('width_px', '-')}x{p.camera_overrides.get('height_px', '-')} px;"
        print(
            f"  {name:<10} {len(p.clips)} clips ({', '.join(p.clips)}); rigs {', '.join(p.rigs)};{res} "
            f"seeds {list(p.seeds)}  {p.description}"
        )
    if args.frame:
        from ..motion.canonical import to_canonical
        from ..motion.deepmimic import clip_paths, read_deepmimic

        paths = clip_paths()
        if args.frame not in paths:
            print(f"no embedded clip {args.frame!r} (have: {', '.join(paths)})")
            return 2
        motion = to_canonical(read_deepmimic(paths[args.frame]))
        print(f"\nframed on clip {args.frame!r}:")
        for name in list_rigs():
            rig = frame_rig(load_rig(name), motion)
            for cam in rig:
                c = cam.center_m
                print(
                    f"  {name:<12} {cam.name:<10} centre ({c[0]:+.2f}, {c[1]:+.2f}, {c[2]:+.2f}) m  "
                    f"distance {np.linalg.norm(c - rig.metadata['clip_centre_m']):.2f} m"
                )
    return 0


def register_cli(subparsers) -> None:
    """Add ``rigs`` to an argparse sub-parser group (``func`` is set; it returns an exit code)."""
    p = subparsers.add_parser(
        "rigs",
        help="list camera rigs and presets",
        description="List the camera rigs in scenes/rigs/ (cameras, resolution in px, fps, horizontal "
        "field of view in degrees, exposure and rolling-shutter readout in ms) and the presets "
        "in scenes/presets/. Rigs are placed around each clip by auto-framing. --export NAME FILE writes one rig, "
        "framed on --clip, as a calibration file (anipose TOML or mocapbench JSON).",
    )
    p.add_argument(
        "--frame",
        metavar="CLIP",
        default=None,
        help="also auto-frame every rig on this embedded clip (e.g. walk) and print camera centres (m)",
    )
    p.add_argument(
        "--export",
        nargs=2,
        metavar=("NAME", "FILE"),
        default=None,
        help="instead of listing, write rig NAME's calibration to FILE: an anipose / aniposelib calibration TOML "
        "(FILE.toml, translations in metres, with our fps / exposure_s / readout_s keys) or a mocapbench "
        "calibration JSON (FILE.json). A rig file places its cameras relative to a clip, so the rig is first "
        "auto-framed on --clip: the file holds the cameras exactly as a dataset of that clip is filmed",
    )
    p.add_argument(
        "--clip",
        metavar="CLIP",
        default=None,
        help=f"with --export: the clip (name or file) to frame the rig on (default: the embedded "
        f"{DEFAULT_EXPORT_CLIP!r})",
    )
    p.add_argument(
        "--preset",
        metavar="P",
        default=None,
        help="with --export: the calibration a cell of preset P films with (its camera overrides: resolution, "
        "exposure ...; the clip's window as the preset cuts it, for the framing); the rig and --clip must be the "
        "preset's. The true rig: an oracle condition with calibration error hands a method a perturbed copy",
    )
    p.set_defaults(func=rigs_command)
