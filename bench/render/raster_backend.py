"""Fast raster renders with pyrender (headless EGL, Mesa llvmpipe on a CPU machine).

Same body (`BodyModel`), same camera and the same `RenderOutput` as the Mitsuba backend,
for masks, visibility and previews: ``rgb`` float32[H, W, 3] simple shading (one
headlight-style directional light plus ambient, part colours, a grey floor), ``depth_m``
float32[H, W] camera z (m, inf where nothing is hit), ``part_id`` uint32[H, W] from
pyrender's segmentation pass (each part drawn in a flat colour encoding its id, the floor
in colour 0 so that it occludes), 0 = background. Rasterisation samples each pixel at its
centre (single-sample framebuffer, see `_import_pyrender`), like the Mitsuba backend's
id/depth rays; the rgb preview is therefore not antialiased.

Camera conversion (`opencv_to_opengl_pose`): OpenGL cameras look along -z with +y up,
so the camera-to-world pose is ``[R^T diag(1, -1, -1) | C]``. pyrender's
``IntrinsicsCamera`` measures (cx, cy) from the image corner with pixel *edges* at
integers, so our (integer-centre) principal point is passed as ``(cx + 0.5, cy + 0.5)``.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from ..body import BodyModel
from ..camera import Camera
from .errors import RenderError
from .mitsuba_backend import RenderOutput

if TYPE_CHECKING:
    from ..config import SceneSettings

#: The preview's flat floor colour (the raster path draws no checkerboard; linear RGB).
FLOOR_RGB = (0.5, 0.5, 0.5)


def _import_pyrender():
    """Import pyrender for headless EGL rendering.

    pyrender 0.1.45 still uses ``np.infty``, an alias that numpy 2 removed; restore the
    alias (identical to ``np.inf``) here, in this one place, rather than pinning numpy.
    """
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    if not hasattr(np, "infty"):
        np.infty = np.inf
    import pyrender
    import pyrender.renderer as _renderer

    # pyrender always renders into a 4x multisampled framebuffer; resolving it averages the
    # segmentation colours at edges, so edge pixels would decode to wrong part ids. Allocate
    # that buffer with 0 samples instead (plain storage, sampled at pixel centres — the same
    # sampling as the Mitsuba backend's id rays). This affects pyrender renderers in this
    # process only, and only the sample count.
    if not getattr(_renderer, "_mocapbench_single_sample", False):
        from OpenGL import GL

        def _single_sample(target, samples, internal_format, width, height):
            return GL.glRenderbufferStorageMultisample(target, 0, internal_format, width, height)

        _renderer.glRenderbufferStorageMultisample = _single_sample
        _renderer._mocapbench_single_sample = True
    return pyrender


def opencv_to_opengl_pose(camera: Camera) -> np.ndarray:
    """float[4, 4] camera-to-world pose of the OpenGL camera equivalent to ``camera``."""
    pose = np.eye(4)
    pose[:3, :3] = camera.R.T @ np.diag([1.0, -1.0, -1.0])
    pose[:3, 3] = camera.center_m
    return pose


class RasterRenderer:
    """pyrender renders of ``body`` through ``camera`` (module docstring).

    width_px, height_px, K_px: rendered image size and intrinsics (default the camera's);
    scene: the `bench.config.SceneSettings` the floor's size comes from (the square
    floor at y = 0; flat grey, no checkerboard: the raster path is for masks and previews);
    z_near_m, z_far_m: clip distances; light_intensity: directional light strength
    (pyrender units).
    Raises `RenderError` naming the cause when EGL cannot start.
    """

    def __init__(
        self,
        camera: Camera,
        body: BodyModel,
        width_px: int | None = None,
        height_px: int | None = None,
        K_px: np.ndarray | None = None,
        *,
        scene: SceneSettings,
        z_near_m: float = 0.05,
        z_far_m: float = 100.0,
        light_intensity: float = 3.0,
    ):
        pyrender = _import_pyrender()
        import trimesh

        self._pr = pyrender
        self.camera, self.body = camera, body
        self.width_px = int(camera.width_px if width_px is None else width_px)
        self.height_px = int(camera.height_px if height_px is None else height_px)
        K = np.asarray(camera.K if K_px is None else K_px, dtype=np.float64)
        if abs(K[0, 1]) > 1e-12:
            raise RenderError(None, "K", f"pyrender's IntrinsicsCamera has no skew; got s={K[0, 1]}")
        self.K_px = K
        try:
            self._renderer = pyrender.OffscreenRenderer(self.width_px, self.height_px)
        except Exception as exc:  # EGL missing, no device, wrong PYOPENGL_PLATFORM
            raise RenderError(
                None,
                "raster backend",
                f"cannot start headless OpenGL (PYOPENGL_PLATFORM="
                f"{os.environ.get('PYOPENGL_PLATFORM')!r}; needs libEGL and Mesa): "
                f"{type(exc).__name__}: {exc}",
            ) from exc
        self.scene = pyrender.Scene(bg_color=[0.0, 0.0, 0.0, 0.0], ambient_light=[0.35, 0.35, 0.35])
        cam = pyrender.IntrinsicsCamera(
            fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + 0.5, cy=K[1, 2] + 0.5, znear=z_near_m, zfar=z_far_m
        )
        pose = opencv_to_opengl_pose(camera)
        self.scene.add(cam, pose=pose)
        self.scene.add(pyrender.DirectionalLight(color=np.ones(3), intensity=light_intensity), pose=pose)
        self._seg = {}
        floor_size_m = scene.floor.size_m
        if floor_size_m > 0:
            h = floor_size_m / 2
            quad = trimesh.Trimesh(
                vertices=[[-h, 0, -h], [h, 0, -h], [h, 0, h], [-h, 0, h]], faces=[[0, 2, 1], [0, 3, 2]], process=False
            )
            mat = pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[*FLOOR_RGB, 1.0], metallicFactor=0.0, roughnessFactor=1.0, doubleSided=True
            )
            floor = self.scene.add(pyrender.Mesh.from_trimesh(quad, material=mat, smooth=False))
            self._seg[floor] = np.zeros(3, dtype=np.uint8)
        self._materials = [
            pyrender.MetallicRoughnessMaterial(baseColorFactor=[*p.rgb, 1.0], metallicFactor=0.0, roughnessFactor=1.0)
            for p in body.parts
        ]
        self._nodes: list = []

    @staticmethod
    def _id_colour(part_id: int) -> np.ndarray:
        return np.array([part_id & 0xFF, (part_id >> 8) & 0xFF, (part_id >> 16) & 0xFF], dtype=np.uint8)

    def set_pose(self, positions_m: np.ndarray) -> None:
        """Replace the body meshes by the pose ``positions_m`` float[J, 3] (m)."""
        pr = self._pr
        for node in self._nodes:
            self.scene.remove_node(node)
            self._seg.pop(node, None)
        self._nodes = []
        for part, mat, (v, n) in zip(self.body.parts, self._materials, self.body.pose(positions_m)):
            prim = pr.Primitive(positions=v, normals=n, indices=part.faces, material=mat)
            node = self.scene.add(pr.Mesh([prim]))
            self._nodes.append(node)
            self._seg[node] = self._id_colour(part.part_id)

    def render(self, positions_m: np.ndarray) -> RenderOutput:
        """One frame of the pose ``positions_m`` float[J, 3] (m)."""
        pr = self._pr
        self.set_pose(positions_m)
        colour, depth = self._renderer.render(self.scene)
        seg, _ = self._renderer.render(self.scene, flags=pr.RenderFlags.SEG, seg_node_map=self._seg)
        seg = seg.astype(np.uint32)
        part = (seg[..., 0] | (seg[..., 1] << 8) | (seg[..., 2] << 16)).astype(np.uint32)
        rgb = (colour[..., :3].astype(np.float32) / 255.0) ** 2.2  # sRGB-ish 8 bit -> linear
        depth_m = np.where(depth > 0, depth, np.inf).astype(np.float32)
        return RenderOutput(rgb.astype(np.float32), depth_m, part)

    def close(self) -> None:
        self._renderer.delete()
