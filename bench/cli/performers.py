"""``mocapbench performers``: list the performers (scenes/performers.toml), or render a contact sheet."""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from .checks import writable_file

#: Contact-sheet camera: in front of the performer (who faces +Z), aimed at 1.0 m, its focal
#: length framing 2.2 m of height in a tile, the same for every performer so heights compare.
SHEET_DISTANCE_M = 5.0
SHEET_TARGET_Y_M = 1.0
SHEET_FRAMED_HEIGHT_M = 2.2
#: Height of the name strip under each tile, px.
LABEL_PX = 14


def _cmd_performers(args: argparse.Namespace) -> int:
    from ..body.performers import load_performers, measured_height_m

    performers = load_performers(args.file)
    if args.sheet:
        writable_file(args.sheet, "--sheet")
        width, height = _tile_size(args.tile)
        render_sheet(performers, args.sheet, width, height, spp=args.spp, backend=args.backend)
        print(f"wrote {args.sheet}: {len(performers)} performers, {width}x{height} px each ({args.backend})")
        return 0
    rows = [(p.name, measured_height_m(p), p.description) for p in performers]
    width = max(len("performer"), *(len(r[0]) for r in rows))
    print(f"{'performer':<{width}}  height_m  description")
    for name, h, description in rows:
        print(f"{name:<{width}}  {h:8.3f}  {description}")
    return 0


def _tile_size(text: str) -> tuple[int, int]:
    m = re.fullmatch(r"(\d+)x(\d+)", text)
    if not m or not (16 <= int(m[1]) <= 2048 and 16 <= int(m[2]) <= 2048):
        raise InputError(None, "--tile", f"expected WIDTHxHEIGHT in pixels, 16 to 2048 each, got {text!r}")
    return int(m[1]), int(m[2])


def sheet_pose(model) -> np.ndarray:
    """A `HumanModel` pose for the sheet: the DeepMimic walk's first frame (arms down, legs apart
    as in a stride), turned about the vertical to face the camera (+Z), mid-hips above the origin."""
    from scipy.spatial.transform import Rotation

    from ..motion.canonical import CANONICAL_JOINTS, to_canonical
    from ..motion.deepmimic import clip_paths, read_deepmimic

    walk = to_canonical(read_deepmimic(clip_paths()["walk"]))
    pose = model.poses_at(walk, walk.times_s[:1])[0]
    joints = pose[model.num_vertices :]  # the canonical joints follow the vertices
    pelvis = joints[0] * np.array([1.0, 0.0, 1.0])
    across = joints[CANONICAL_JOINTS.index("left_hip")] - joints[CANONICAL_JOINTS.index("right_hip")]
    # the performer's left is +X when facing +Z: turn the hip line onto +X
    turn = Rotation.from_rotvec([0.0, np.arctan2(across[2], across[0]), 0.0]).as_matrix()
    return (pose - pelvis) @ turn.T


def render_sheet(performers, out: str | Path, width_px: int, height_px: int, *, spp: int, backend: str) -> Path:
    """One tile per performer (`sheet_pose`, the same front camera for each), its name under it,
    side by side: a PNG of (len(performers) * width_px) x (height_px + `LABEL_PX`)."""
    from PIL import Image, ImageDraw

    from ..atomic import atomic_path
    from ..body.performer import HumanModel
    from ..body.performers import performer_body
    from ..camera import Camera
    from ..config import load_scene

    scene = load_scene()
    f_px = height_px * SHEET_DISTANCE_M / SHEET_FRAMED_HEIGHT_M
    K = np.array([[f_px, 0.0, width_px / 2], [0.0, f_px, height_px / 2], [0.0, 0.0, 1.0]])
    cam = Camera.look_at(
        "sheet", (0.0, SHEET_TARGET_Y_M, SHEET_DISTANCE_M), (0.0, SHEET_TARGET_Y_M, 0.0), K, width_px, height_px
    )
    sheet = Image.new("RGB", (width_px * len(performers), height_px + LABEL_PX), (255, 255, 255))
    draw = ImageDraw.Draw(sheet)
    for k, p in enumerate(performers):
        model = HumanModel(performer_body(p), albedo=p.albedo)
        rgb = _render(cam, model, sheet_pose(model), scene, spp, backend)
        sheet.paste(Image.fromarray(_to_srgb8(rgb)), (k * width_px, 0))
        draw.text((k * width_px + 3, height_px + 1), p.name, fill=(0, 0, 0))
    out = Path(out)
    with atomic_path(out) as tmp:
        sheet.save(tmp, format="PNG")
    return out


def _render(cam, model, pose, scene, spp: int, backend: str) -> np.ndarray:
    if backend == "raster":
        from ..render.raster_backend import RasterRenderer

        renderer = RasterRenderer(cam, model, scene=scene)
        try:
            return renderer.render(pose).rgb
        finally:
            renderer.close()
    from ..render.mitsuba_backend import MitsubaRenderer

    return MitsubaRenderer(cam, model, spp=spp, scene=scene, light_sampling="flux").render(pose, seed=0).rgb


def _to_srgb8(rgb: np.ndarray) -> np.ndarray:
    x = np.clip(np.asarray(rgb, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)
    return np.round(255 * srgb).astype(np.uint8)


def register_cli(sub) -> None:
    p = sub.add_parser(
        "performers",
        help="list the performers (name, height measured on the shaped mesh, description), or render a contact sheet",
        description="The performers the human body films (scenes/performers.toml): MakeHuman macro shapes and "
        "albedos. Heights are measured on each shaped mesh (rest T-pose), m.",
    )
    p.add_argument("--file", default=None, help="a performers TOML file (default scenes/performers.toml)")
    p.add_argument("--sheet", metavar="OUT.png", default=None, help="render a contact sheet, one tile per performer")
    p.add_argument("--tile", default="160x240", help="tile size WIDTHxHEIGHT, px (default 160x240)")
    p.add_argument("--spp", type=int, default=4, help="samples per pixel for --backend mitsuba (default 4)")
    p.add_argument("--backend", choices=("raster", "mitsuba"), default="raster", help="renderer (default raster)")
    p.set_defaults(func=_cmd_performers)
