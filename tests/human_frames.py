"""Skinned-human frames for the markerless detector's tests (the renderer does not draw the human yet).

`render_human_dataset` poses MakeHuman's body (`bench.body.human`) on the first frames of the
DeepMimic walk, colours it by `HumanBody.vertex_colors`, stands it on a grey floor under a
headlight-style key light plus ambient, and renders it with pyrender (headless EGL) through the
mono-front rig framed on the clip (`bench.rigs.frame_rig`). It writes what a rendered dataset
holds for a frame observer — ``calibration.json`` and ``frames/<cam>/<frame>.exr`` (linear
RGB) — so `bench.observe.base.FrameSource` reads it like any other, and returns the truth: the
skinned rig's canonical joints projected through the camera (and the joint positions).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True, eq=False)
class HumanFrames:
    folder: Path  # a dataset folder: calibration.json, frames/<cam>/*.exr
    rig: object  # bench.camera.Rig
    uv_px: np.ndarray  # float[F, C, 18, 2] the truth's projections, px
    joints_m: np.ndarray  # float[F, 18, 3], m
    times_s: np.ndarray  # float[F] mid-exposure, s
    render_s: float


def render_human_dataset(
    folder: str | Path, width_px: int = 160, height_px: int = 120, num_frames: int = 20, step: int = 2
) -> HumanFrames:
    """Render ``num_frames`` frames (every ``step``-th video frame) of the DeepMimic walk on the
    skinned human into ``folder`` (module docstring)."""
    import time

    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    from bench.body.human import load_human
    from bench.calibration import save_calibration_json
    from bench.config import load_rig
    from bench.motion.canonical import to_canonical
    from bench.motion.deepmimic import clip_paths, read_deepmimic
    from bench.render.exr import write_exr
    from bench.render.raster_backend import DISPLAY_GAMMA, import_pyrender, opencv_to_opengl_pose
    from bench.rigs import frame_rig

    pyrender = import_pyrender()
    import trimesh

    folder = Path(folder)
    walk = read_deepmimic(clip_paths()["walk"])
    body = load_human()
    spec = load_rig("mono-front", overrides={"width_px": width_px, "height_px": height_px})
    rig = frame_rig(spec, to_canonical(walk))
    cam = rig.cameras[0]
    times = (np.arange(num_frames) * step) / cam.fps + cam.exposure_s / 2
    times = times[times <= walk.times_s[-1]]
    verts, joints = body.pose_from_motion(walk, times)

    scene = pyrender.Scene(bg_color=[0.35, 0.38, 0.42, 1.0], ambient_light=[0.15, 0.15, 0.15])
    K = cam.K
    scene.add(
        pyrender.IntrinsicsCamera(fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + 0.5, cy=K[1, 2] + 0.5, znear=0.05, zfar=100.0),
        pose=opencv_to_opengl_pose(cam),
    )
    key = np.eye(4)
    key[:3, :3] = opencv_to_opengl_pose(cam)[:3, :3]  # from the camera, like a headlight
    scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=1.0), pose=key)
    top = np.eye(4)
    top[:3, :3] = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # -z -> -y: from above
    scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=0.6), pose=top)
    centre = joints[:, 0].mean(axis=0)
    half = 6.0
    floor = trimesh.Trimesh(
        vertices=[
            [centre[0] - half, 0.0, centre[2] - half],
            [centre[0] + half, 0.0, centre[2] - half],
            [centre[0] + half, 0.0, centre[2] + half],
            [centre[0] - half, 0.0, centre[2] + half],
        ],
        faces=[[0, 3, 2], [0, 2, 1]],
        process=False,
    )
    floor_mat = pyrender.MetallicRoughnessMaterial(baseColorFactor=[0.5, 0.5, 0.5, 1.0], metallicFactor=0.0)
    scene.add(pyrender.Mesh.from_trimesh(floor, material=floor_mat, smooth=False))
    colours = np.concatenate([body.vertex_colors(), np.ones((body.num_vertices, 1), np.float32)], axis=1)
    skin_mat = pyrender.MetallicRoughnessMaterial(metallicFactor=0.0, roughnessFactor=0.8)
    renderer = pyrender.OffscreenRenderer(width_px, height_px)
    out_dir = folder / "frames" / cam.name
    out_dir.mkdir(parents=True, exist_ok=True)
    save_calibration_json(rig, folder / "calibration.json")
    t0 = time.perf_counter()
    node = None
    try:
        for i, v in enumerate(verts):
            normals = trimesh.Trimesh(vertices=v, faces=body.faces, process=False).vertex_normals
            prim = pyrender.Primitive(
                positions=v.astype(np.float32),
                normals=np.asarray(normals, np.float32),
                indices=body.faces,
                color_0=colours,
                material=skin_mat,
            )
            if node is not None:
                scene.remove_node(node)
            node = scene.add(pyrender.Mesh([prim]))
            colour, depth = renderer.render(scene)
            rgb = (colour[..., :3].astype(np.float32) / 255.0) ** DISPLAY_GAMMA
            write_exr(
                out_dir / f"{i:06d}.exr",
                rgb,
                depth.astype(np.float32),
                np.zeros(depth.shape, np.uint32),
                K=K,
                frame=i,
                time_s=float(times[i]),
                camera=cam.name,
            )
    finally:
        renderer.delete()
    render_s = time.perf_counter() - t0
    uv = np.stack([c.project(joints) for c in rig.cameras], axis=1)
    return HumanFrames(folder, rig, uv, joints, times, render_s)
