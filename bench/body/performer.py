"""Body models as data: which performer the renders film, and the joints its ground truth is.

`BODY_MODELS` (the render setting ``body``, `bench.config.RenderSettings`):

- ``capsules+markers`` (the default): `bench.body.model.BodyModel`, capsules, head sphere, foot
  boxes and one emissive LED marker per joint, driven by the clip's canonical joints. Its
  ground truth is the clip's joints (`bench.dataset.write_ground_truth`), as it always was.
- ``human``: MakeHuman's skinned mesh (`bench.body.human`), posed per sub-frame by linear blend
  skinning (`HumanBody.pose_from_motion`), one render part (part id `HUMAN_PART_ID`) with float
  per-vertex albedo from a named set (`bench.body.human.ALBEDO_SETS`, the render setting
  ``albedo``).
- ``human+markers``: the same mesh with an LED marker at each of the skinned rig's 18 canonical
  joints. Marker part ids and colours are those of the capsule body's markers (the marker
  detector and `bench.observe.markers.rendered_marker_visibility` read them unchanged); a
  marker's radius is the scene's ``[markers] radius_factor`` times the mesh's local radius at
  the joint (the median distance from the rest joint to its 50 nearest rest vertices), so it
  shows through the skin as a capsule body's marker shows through its capsule.

Performers (`bench.body.performers`, ``scenes/performers.toml``): `make_body`, `filmed_joints`,
`filmed_motion` and `filmed_coco_keypoints` take ``performer=`` (a name), which picks the shaped
body (MakeHuman macro shape, rig refitted to it) and, in `make_body`, its albedo_rgb; None is the
base.obj body (performer ``base`` gives the same body), as before performers.

For a human body the filmed joints are the skinned rig's (`filmed_motion`, `filmed_joints`):
the rig is framed on them, the studio is centred on them, and gt.npz holds them at the frames'
mid-exposure times, so the ground truth agrees with the pixels. `filmed_coco_keypoints` gives the
COCO-17 surface keypoints of the same skinned mesh (`bench.body.keypoints`), the truth a 2D
detector's COCO-style landmarks should be scored against.

A body's pose is one float[N, 3] point array (`poses_at`), so a renderer can shift it into
the studio frame by subtracting one offset: the joints for the capsule body, the mesh vertices
followed by the 18 joints for the human.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..motion.canonical import CANONICAL_JOINTS, CANONICAL_PARENTS, canonical_skeleton
from ..motion.core import Motion, Skeleton
from .capsules import bone_radii_m
from .human import DEFAULT_ALBEDO, HumanBody, load_human
from .keypoints import coco_keypoints_m
from .markers import marker_colors
from .model import BodyModel, Part, _sphere_template

BODY_MODELS = ("capsules+markers", "human", "human+markers")
DEFAULT_BODY = "capsules+markers"
#: Part id of the human mesh (0 is the background; marker ids follow the capsule body's).
HUMAN_PART_ID = 1
#: Rest vertices nearest a joint whose median distance is the mesh's local radius there.
LOCAL_RADIUS_VERTICES = 50


def is_human(body: str) -> bool:
    """Whether a `BODY_MODELS` name films the skinned human."""
    if body not in BODY_MODELS:
        raise ValueError(f"unknown body {body!r} (known: {', '.join(BODY_MODELS)})")
    return body.startswith("human")


class HumanModel:
    """The skinned human as render parts (module docstring); the backends' counterpart of
    `BodyModel` with the same ``parts`` / ``pose`` contract.

    parts: the mesh (kind ``"skin"``, part id `HUMAN_PART_ID`, faces ``human.faces``), then with
    ``markers`` one sphere per canonical joint (kind ``"marker"``). vertex_rgb: float32[V, 3]
    linear albedo of the mesh. marker_radii_m: float[18], m.
    """

    def __init__(
        self,
        human: HumanBody | None = None,
        albedo: str | Mapping[str, tuple[float, float, float]] = DEFAULT_ALBEDO,
        *,
        markers: bool = False,
        marker_radius_factor: float | None = None,
    ):
        self.human = load_human() if human is None else human
        self.albedo = albedo
        self.vertex_rgb = self.human.vertex_colors(albedo)
        self.num_vertices = self.human.num_vertices
        self.skeleton = canonical_skeleton()
        mean_rgb = tuple(float(c) for c in self.vertex_rgb.mean(axis=0))
        self.parts: list[Part] = [Part("human", HUMAN_PART_ID, "skin", -1, mean_rgb, self.human.faces)]
        self.markers = bool(markers)
        self.marker_radii_m = np.zeros(0)
        if self.markers:
            if not (marker_radius_factor is not None and marker_radius_factor > 0):
                raise ValueError(f"marker_radius_factor must be > 0, got {marker_radius_factor}")
            ids = BodyModel(self.skeleton, marker_radius_m=1.0).marker_part_ids  # the capsule body's marker ids
            self.marker_radii_m = marker_radius_factor * self.local_radii_m()
            self._sph_s, sph_faces = _sphere_template()
            rgb = marker_colors(len(CANONICAL_JOINTS))
            for j, name in enumerate(CANONICAL_JOINTS):
                self.parts.append(
                    Part(f"marker:{name}", int(ids[j]), "marker", j, tuple(float(c) for c in rgb[j]), sph_faces)
                )

    @property
    def num_parts(self) -> int:
        return len(self.parts)

    def local_radii_m(self) -> np.ndarray:
        """float[18], m: the mesh's radius at each rest canonical joint (module docstring)."""
        joints = self.human.rest_canonical_joints()
        d = np.linalg.norm(self.human.rest_vertices_m[None] - joints[:, None], axis=2)
        return np.median(np.sort(d, axis=1)[:, :LOCAL_RADIUS_VERTICES], axis=1)

    def rest_pose(self) -> np.ndarray:
        """float[V + 18, 3], m: the rest T-pose as a `pose` input (a renderer's initial pose)."""
        return np.concatenate([self.human.rest_vertices_m, self.human.rest_canonical_joints()])

    def poses_at(self, motion: Motion, times_s: np.ndarray) -> np.ndarray:
        """float[K, V + 18, 3], m: the skinned vertices then the canonical joints at times_s."""
        vertices, joints = self.human.pose_from_motion(motion, np.atleast_1d(np.asarray(times_s, dtype=np.float64)))
        return np.concatenate([vertices, joints], axis=1)

    def pose(self, points_m: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Vertices and normals per part (aligned with ``parts``) for one `poses_at` pose."""
        p = np.asarray(points_m, dtype=np.float64)
        v_n = self.num_vertices
        if p.shape != (v_n + len(CANONICAL_JOINTS), 3):
            raise ValueError(f"a human pose is float[{v_n + len(CANONICAL_JOINTS)}, 3], got {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("the human pose contains NaN or inf")
        verts = p[:v_n]
        out = [(verts.astype(np.float32), vertex_normals(verts, self.human.faces).astype(np.float32))]
        if self.markers:
            s = self._sph_s
            s32 = s.astype(np.float32)
            joints = p[v_n:]
            out += [((joints[j] + self.marker_radii_m[j] * s).astype(np.float32), s32) for j in range(len(joints))]
        return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """float[V, 3] unit area-weighted vertex normals of a triangle mesh (counter-clockwise outside)."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    fn = np.cross(b - a, c - a)  # length = twice the area: area weighting
    n = np.empty_like(vertices)
    idx = faces.ravel()
    for axis in range(3):
        n[:, axis] = np.bincount(idx, weights=np.repeat(fn[:, axis], 3), minlength=len(vertices))
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.where(length > 1e-20, n / np.maximum(length, 1e-20), np.array([0.0, 1.0, 0.0]))


def _human(performer: str | None) -> HumanBody:
    """The performer's body (`bench.body.performers`); None: the base.obj body (`load_human`)."""
    if performer is None:
        return load_human()
    from .performers import performer_body

    return performer_body(performer)


def make_body(
    body: str,
    skeleton: Skeleton,
    *,
    albedo: str | Mapping[str, tuple[float, float, float]],
    marker_radius_factor: float,
    performer: str | None = None,
):
    """The render parts of a `BODY_MODELS` body for a canonical clip skeleton.

    performer: a human body's performer (`bench.body.performers`): its shaped body and its own
    albedo_rgb (``albedo`` is then not used); None: the base.obj body in the ``albedo`` set.
    The capsule body has no performer (ValueError if one is named).
    """
    if not is_human(body):
        if performer is not None:
            raise ValueError(f"the {body} body has no performer (got {performer!r}); performers film a human body")
        return BodyModel(skeleton, bone_radii_m(skeleton), marker_radius_factor=marker_radius_factor)
    if performer is not None:
        from .performers import load_performer

        albedo = load_performer(performer).albedo
    return HumanModel(
        _human(performer), albedo=albedo, markers=body == "human+markers", marker_radius_factor=marker_radius_factor
    )


def filmed_joints(motion: Motion, body: str, times_s: np.ndarray, performer: str | None = None) -> np.ndarray:
    """float[F, 18, 3], m: the canonical joints the body shows at times_s (human: the skinned
    rig's, exactly `HumanBody.pose_from_motion`'s joints, of the performer's body; capsules: the
    clip's)."""
    from ..motion import positions_at

    times_s = np.atleast_1d(np.asarray(times_s, dtype=np.float64))
    if not is_human(body):
        return positions_at(motion, times_s)
    human = _human(performer)
    return human.canonical_joints(human.pose_bones(motion, times_s))


def filmed_coco_keypoints(motion: Motion, times_s: np.ndarray, performer: str | None = None) -> np.ndarray:
    """float[F, 17, 3], m: the COCO-17 keypoints (`bench.body.keypoints.COCO_KEYPOINTS`) of the
    performer's skinned mesh at times_s: the surface landmarks a 2D detector reports, on the body
    the pixels show (human bodies only)."""
    human = _human(performer)
    vertices, _ = human.pose_from_motion(motion, np.atleast_1d(np.asarray(times_s, dtype=np.float64)))
    return coco_keypoints_m(human, vertices)


def filmed_motion(motion: Motion, body: str, performer: str | None = None) -> Motion:
    """The canonical motion the body shows at the clip's frames: `motion` itself for the capsule
    body; for a human, the performer's skinned rig's joints (skeleton offsets: the rig's rest
    T-pose), to frame the rig, centre the studio and find the contacts on."""
    if not is_human(body):
        return motion
    rest = _human(performer).rest_canonical_joints()
    offsets = rest - np.where(CANONICAL_PARENTS[:, None] >= 0, rest[np.maximum(CANONICAL_PARENTS, 0)], 0.0)
    source = dict(motion.source, body=body)
    if performer is not None:
        source["performer"] = performer
    return Motion(
        positions_m=filmed_joints(motion, body, motion.times_s, performer),
        fps=motion.fps,
        skeleton=Skeleton(CANONICAL_JOINTS, CANONICAL_PARENTS, offsets),
        source=source,
    )
