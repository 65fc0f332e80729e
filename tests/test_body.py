"""bench.body (below render and observe) and the scene file as the one source of the backends' scene values."""

from __future__ import annotations

import ast
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from bench.body import BodyModel, bone_radii_m, marker_colors, occluded_by_capsules
from bench.camera import Camera, intrinsics_from_fov
from bench.config import SCENES_DIR, load_scene
from bench.motion import to_canonical
from bench.render.errors import RenderError

BENCH = Path(__file__).resolve().parents[1] / "bench"

STUDIO_MARKER_FACTOR = load_scene().markers.radius_factor  # the scene file's value


def _imports(path: Path) -> set[str]:
    """Absolute names of the bench modules a file imports (top level or inside functions)."""
    package = ".".join(path.relative_to(BENCH.parent).parts[:-1])  # the package the file is in
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{a.name}" for a in node.names)  # `from . import x` may name a module
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {n for n in out if n == "bench" or n.startswith("bench.")}


def test_body_imports_only_lower_modules():
    allowed = ("bench.errors", "bench.atomic", "bench.seeding", "bench.motion", "bench.camera", "bench.body")
    paths = sorted((BENCH / "body").glob("*.py"))
    assert len(paths) >= 2
    for path in paths:
        bad = sorted(n for n in _imports(path) if not any(n == a or n.startswith(a + ".") for a in allowed))
        assert not bad, (path.name, bad)


@pytest.mark.parametrize("path", sorted((BENCH / "render").glob("*.py")) + [BENCH / "dataset.py"], ids=lambda p: p.name)
def test_render_and_dataset_never_import_observe(path):
    assert not [n for n in _imports(path) if n.startswith("bench.observe")], path


def test_capsules_and_mesh_share_radii():
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    walk = to_canonical(read_deepmimic(clip_paths()["walk"]))
    body = BodyModel(walk.skeleton, marker_radius_factor=STUDIO_MARKER_FACTOR)
    np.testing.assert_array_equal(body.radii_m, bone_radii_m(walk.skeleton))
    assert body.marker_rgb.shape == (walk.skeleton.num_joints, 3)
    np.testing.assert_array_equal(body.marker_rgb, marker_colors(walk.skeleton.num_joints))
    cam = np.array([[0.0, 1.0, 4.0]])
    hidden = occluded_by_capsules(cam, walk.positions_m[:3], walk.skeleton, body.radii_m)
    assert hidden.shape == (3, 1, walk.skeleton.num_joints)


# ---- the backends take their scene values from the scene file -----------------------------------


def _scene_copy(tmp_path: Path, old: str, new: str, name: str):
    text = (SCENES_DIR / "studio.toml").read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return load_scene(path)


def _grid_body_and_pose():
    from bench.motion.deepmimic import clip_paths, read_deepmimic

    sk = to_canonical(read_deepmimic(clip_paths()["walk"])).skeleton
    idx = np.arange(sk.num_joints)
    x, ang = (idx % 6 - 2.5) * 0.36, np.radians(25)  # a grid in a plane turned about Y: no overlaps
    pose = np.stack([x * np.cos(ang), 1.2 - (idx // 6 - 1) * 0.36, x * np.sin(ang)], axis=1)
    return BodyModel(sk, radii_m=np.full(len(sk.bones), 0.012), marker_radius_m=0.12), pose


def _interior(part_id: np.ndarray, pid: int) -> np.ndarray:
    """Pixels of part `pid` whose 8 neighbours are that part too (every sample hits it)."""
    from scipy import ndimage

    return ndimage.binary_erosion(part_id == pid, np.ones((3, 3), bool))


def test_mitsuba_marker_radiance_comes_from_the_scene_file(tmp_path):
    from bench.render.mitsuba_backend import MitsubaRenderer

    studio = load_scene("studio")
    half = _scene_copy(tmp_path, "radiance_scale = 0.9 ", "radiance_scale = 0.45", "half")
    assert studio.markers.radiance_scale == 0.9 and half.markers.radiance_scale == 0.45
    body, pose = _grid_body_and_pose()
    cam = Camera.look_at("t", [0.0, 1.2, 3.4], [0.0, 1.2, 0.0], intrinsics_from_fov(55, 64, 48), 64, 48)
    outs = [MitsubaRenderer(cam, body, spp=2, scene=s, positions_m=pose).render(pose, seed=1) for s in (studio, half)]
    checked = 0
    for j, pid in enumerate(body.marker_part_ids):
        inner = _interior(outs[0].part_id, pid)
        if inner.sum() == 0:
            continue
        checked += 1
        for out, scene in zip(outs, (studio, half)):  # a seen emitter: its radiance, exactly
            np.testing.assert_allclose(
                out.rgb[inner],
                np.broadcast_to(scene.markers.radiance_scale * body.marker_rgb[j], (inner.sum(), 3)),
                rtol=1e-5,
                atol=1e-6,
            )
    assert checked >= 10
    np.testing.assert_array_equal(outs[0].part_id, outs[1].part_id)


def test_raster_floor_size_comes_from_the_scene_file(tmp_path):
    try:
        from bench.render.raster_backend import RasterRenderer
    except RenderError as exc:  # pragma: no cover - EGL missing
        pytest.skip(str(exc))
    studio = load_scene("studio")
    tiny = replace(studio, floor=replace(studio.floor, size_m=0.01))
    body, pose = _grid_body_and_pose()
    cam = Camera.look_at("t", [0.0, 1.6, 3.4], [0.0, 0.8, 0.0], intrinsics_from_fov(55, 48, 36), 48, 36)
    try:
        full, none = (RasterRenderer(cam, body, scene=s).render(pose) for s in (studio, tiny))
    except RenderError as exc:  # pragma: no cover - no EGL device
        pytest.skip(str(exc))
    floor = (full.part_id == 0) & np.isfinite(full.depth_m)
    assert floor.sum() > 50  # the studio's 12 m floor fills the lower image
    assert not ((none.part_id == 0) & np.isfinite(none.depth_m)).any()  # a 1 cm floor: nothing there
