"""Fast raster renders with pyrender (headless EGL, Mesa llvmpipe on a CPU machine).

Same body (`BodyModel`), same camera, the same studio (`bench.config.SceneSettings`) and
the same `RenderOutput` as the Mitsuba backend, for masks, visibility and previews:
``rgb`` float32[H, W, 3] linear radiance in the Mitsuba backend's units (8-bit, clipped
at 1), ``depth_m`` float32[H, W] camera z (m, inf where nothing is hit), ``part_id``
uint32[H, W] from pyrender's segmentation pass (each part drawn in a flat colour
encoding its id, the floor in colour 0 so that it occludes), 0 = background.
Rasterisation samples each pixel at its centre (single-sample framebuffer, see
`import_pyrender`), like the Mitsuba backend's id/depth rays; the rgb preview is
therefore not antialiased.

The studio, approximated for a rasteriser (`_studio_lights`, `_checker_floor`):

- floor: the square ``floor.size_m`` at y = 0 with the ``checker_rgb_a`` / ``checker_rgb_b``
  checkerboard of ``checker_square_m`` squares, in the same phase as the Mitsuba
  backend's ``checkerboard`` texture (a 2x2 texel texture repeated, nearest sampling);
- environment: ``environment.radiance_rgb`` as ambient light (a diffuse surface under a
  constant, unoccluded environment of radiance L reflects exactly ``albedo * L``) and as
  the background colour;
- lights: each soft box becomes a spot light at ``centre_m`` aimed at ``target_m`` with
  intensity ``radiance_rgb * width * height`` (W/sr along its normal: a small Lambertian
  emitter) and a cos^2 fall-off to 90 degrees (pyrender's cone; a Lambertian one is cos);
  no shadows, no inter-reflection;
- body: ``body.diffuse_rgb`` (the skinned human: its float per-vertex albedo as pyrender's
  ``COLOR_0``, which multiplies the linear shaded colour); markers emit ``markers.radiance_scale`` x their colour as
  in the Mitsuba backend (diffuse in their colour when the scale is 0).

Camera conversion (`opencv_to_opengl_pose`): OpenGL cameras look along -z with +y up,
so the camera-to-world pose is ``[R^T diag(1, -1, -1) | C]``. pyrender's
``IntrinsicsCamera`` measures (cx, cy) from the image corner with pixel *edges* at
integers, so our (integer-centre) principal point is passed as ``(cx + 0.5, cy + 0.5)``.
pyrender's shader writes ``colour ** (1 / 2.2)`` (decoded here with ``** 2.2``), decodes
base-colour textures as sRGB, squares ``emissiveFactor`` and clears to ``bg_color``
without encoding; the values passed to it are pre-compensated for each.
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

#: pyrender's output encoding: it writes ``linear ** (1 / DISPLAY_GAMMA)`` in 8 bits.
DISPLAY_GAMMA = 2.2


def import_pyrender():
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


def _srgb_encode_u8(linear) -> np.ndarray:
    """uint8 sRGB codes whose decoding (pyrender's ``srgb_to_linear``) is nearest ``linear``."""
    x = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    srgb = np.where(x <= 0.0031308, 12.92 * x, 1.055 * x ** (1 / 2.4) - 0.055)
    return np.round(srgb * 255.0).astype(np.uint8)


def _look_at_pose(centre, target) -> np.ndarray:
    """float[4, 4] pose whose -z axis points from ``centre`` to ``target`` (pyrender lights)."""
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    back = centre - target
    back /= np.linalg.norm(back)
    up = np.array([0.0, 1.0, 0.0]) if abs(back[1]) < 1 - 1e-6 else np.array([1.0, 0.0, 0.0])
    right = np.cross(up, back)
    right /= np.linalg.norm(right)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([right, np.cross(back, right), back], axis=1)
    pose[:3, 3] = centre
    return pose


def _studio_lights(pyrender, scene: SceneSettings) -> list[tuple[object, np.ndarray]]:
    """(spot light, pose) per area light of ``scene`` (module docstring)."""
    out = []
    for light in scene.lights:
        radiance = np.asarray(light.radiance_rgb, dtype=np.float64)
        peak = float(radiance.max())
        if peak <= 0:
            continue
        intensity = peak * light.size_m[0] * light.size_m[1]  # W/sr along the normal
        spot = pyrender.SpotLight(
            color=radiance / peak, intensity=intensity, innerConeAngle=0.0, outerConeAngle=np.pi / 2
        )
        out.append((spot, _look_at_pose(light.centre_m, light.target_m)))
    return out


def _checker_floor(pyrender, trimesh, scene: SceneSettings):
    """The floor mesh: ``floor.size_m`` square at y = 0 with the scene's checkerboard.

    Texture coordinates are Mitsuba's for its floor rectangle scaled by ``to_uv``:
    ``u = (x + h) / (2 s)``, ``v = (h - z) / (2 s)`` (h half the size, s one square), so one
    2x2 texel texture repeated gives one square per texel. A square is ``checker_rgb_a``
    where ``floor((x + h) / s) + floor((h - z) / s)`` is even, as in the Mitsuba render
    (checked pixel by pixel in tests/test_render_backends.py). pyrender uploads rows
    bottom-up (row 0 of the array is v in [0.5, 1)).
    """
    from OpenGL.GL import GL_NEAREST

    fl = scene.floor
    h, s = fl.size_m / 2, fl.checker_square_m
    corners = np.array([[-h, 0, -h], [h, 0, -h], [h, 0, h], [-h, 0, h]], dtype=np.float64)
    uv = np.stack([(corners[:, 0] + h) / (2 * s), (h - corners[:, 2]) / (2 * s)], axis=1)
    # RGBA: 4-byte texels keep each row 4-byte aligned (OpenGL's default unpack alignment)
    a, b = (np.append(_srgb_encode_u8(c), 255) for c in (fl.checker_rgb_a, fl.checker_rgb_b))
    texels = np.array([[b, a], [a, b]], dtype=np.uint8)  # [row (v high, v low), column (u low, u high)]
    sampler = pyrender.Sampler(magFilter=GL_NEAREST, minFilter=GL_NEAREST)
    texture = pyrender.Texture(source=texels, source_channels="RGBA", sampler=sampler)
    mat = pyrender.MetallicRoughnessMaterial(
        baseColorFactor=[1.0, 1.0, 1.0, 1.0],
        baseColorTexture=texture,
        metallicFactor=0.0,
        roughnessFactor=float(np.sqrt(max(fl.roughness, 1e-3))),  # pyrender squares it; Mitsuba's alpha
        doubleSided=True,
    )
    quad = trimesh.Trimesh(vertices=corners, faces=[[0, 2, 1], [0, 3, 2]], process=False)
    prim = pyrender.Primitive(
        positions=quad.vertices.astype(np.float32),
        normals=np.tile(np.float32([0.0, 1.0, 0.0]), (4, 1)),
        texcoord_0=uv.astype(np.float32),
        indices=quad.faces.astype(np.uint32),
        material=mat,
    )
    return pyrender.Mesh([prim])


class RasterRenderer:
    """pyrender renders of ``body`` through ``camera`` (module docstring).

    width_px, height_px, K_px: rendered image size and intrinsics (default the camera's);
    scene: the `bench.config.SceneSettings` the floor, lights, environment, body and
    marker appearance come from (module docstring); z_near_m, z_far_m: clip distances.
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
    ):
        pyrender = import_pyrender()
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
        env = np.asarray(scene.environment_radiance_rgb, dtype=np.float64)
        bg = np.clip(env, 0.0, 1.0) ** (1.0 / DISPLAY_GAMMA)  # cleared raw, decoded with ** 2.2
        self.scene = pyrender.Scene(bg_color=[*bg, 1.0], ambient_light=env)
        cam = pyrender.IntrinsicsCamera(
            fx=K[0, 0], fy=K[1, 1], cx=K[0, 2] + 0.5, cy=K[1, 2] + 0.5, znear=z_near_m, zfar=z_far_m
        )
        self.scene.add(cam, pose=opencv_to_opengl_pose(camera))
        for light, light_pose in _studio_lights(pyrender, scene):
            self.scene.add(light, pose=light_pose)
        self._seg = {}
        if scene.floor.size_m > 0:
            floor = self.scene.add(_checker_floor(pyrender, trimesh, scene))
            self._seg[floor] = np.zeros(3, dtype=np.uint8)
        marker_scale = scene.markers.radiance_scale

        def material(part):
            if part.kind == "marker" and marker_scale > 0:  # emitted radiance; pyrender squares the factor
                emit = np.sqrt(np.asarray(part.rgb, dtype=np.float64) * marker_scale)
                return pyrender.MetallicRoughnessMaterial(
                    baseColorFactor=[0.0, 0.0, 0.0, 1.0], emissiveFactor=emit, metallicFactor=0.0, roughnessFactor=1.0
                )
            if part.kind == "skin":  # white base: the float vertex albedo (color_0) multiplies the shading
                colour = (1.0, 1.0, 1.0)
            else:
                colour = part.rgb if part.kind == "marker" else scene.body_diffuse_rgb
            return pyrender.MetallicRoughnessMaterial(
                baseColorFactor=[*colour, 1.0], metallicFactor=0.0, roughnessFactor=1.0
            )

        self._materials = [material(p) for p in body.parts]
        self._colors = {
            i: np.concatenate([body.vertex_rgb, np.ones((len(body.vertex_rgb), 1), np.float32)], axis=1)
            for i, p in enumerate(body.parts)
            if p.kind == "skin"
        }  # linear RGBA per vertex (pyrender multiplies the linear shaded colour by it)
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
        for i, (part, mat, (v, n)) in enumerate(zip(self.body.parts, self._materials, self.body.pose(positions_m))):
            prim = pr.Primitive(positions=v, normals=n, indices=part.faces, material=mat, color_0=self._colors.get(i))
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
        rgb = (colour[..., :3].astype(np.float32) / 255.0) ** DISPLAY_GAMMA  # pyrender's 8 bit -> linear
        depth_m = np.where(depth > 0, depth, np.inf).astype(np.float32)
        return RenderOutput(rgb.astype(np.float32), depth_m, part)

    def close(self) -> None:
        self._renderer.delete()
