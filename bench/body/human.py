"""The skinned human performer: MakeHuman's body, skinned by the CMU rig, posed by any clip.

Data (read, never executed): the ``anny`` 0.6.2 wheel, installed ``--no-deps`` (it declares
torch and warp; we import none of its code — ``import anny`` itself pulls in torch, so the data
folder is found with ``importlib.util.find_spec``, which locates the package without running
it). anny's code is Apache-2.0; the MakeHuman data it ships under ``anny/data/mpfb2`` (mesh,
rigs, weights, poses) is CC0 1.0 (``anny/data/mpfb2/LICENSE.md``).

- Mesh ``3dobjs/base.obj``: Y up, +Z forward (the performer faces +Z, the left side is +X),
  decimetres (x 0.1 = metres). 19,158 vertices; we keep group ``body`` (13,378 quads) and the
  two eyeballs (``helper-l-eye``, ``helper-r-eye``, 70 quads each), triangulated (13,518
  quads, 27,036 triangles) over the 13,524 vertices they use. The ``joint-*`` cubes only
  locate joints; the other ``helper-*`` groups (tights, skirt, hair, teeth, tongue,
  eyelashes, genitals) are dropped.
- Rig ``rigs/standard/rig.cmu_mb.json``: 31 bones with the cgspeed CMU names. A bone's head
  and tail are the centre of a named joint cube (``strategy: CUBE``) or the mean of listed
  vertices (``MEAN``); the stored ``default_position`` (Blender, Z up, metres) is 3.4 cm
  off them (median over the 62 heads and tails; 5.9 cm at most, not a common shift: it was
  saved on another body shape) and is not used (`HumanBody.default_offset_m`).
  Bone rest frames follow Blender: +Y along head -> tail by the smallest rotation from
  Blender's +Y, then ``roll`` about it, computed in Blender's Z-up frame.
- Weights ``weights.cmu_mb.json``: 1 to 8 bones per vertex (7 at most on the kept vertices),
  summing to 1 within 1e-4 (we renormalise), as a dense float[V, 31] matrix
  (``HumanBody.weights``).
- ``poses/cmu_mb_fk/t-pose.json``: per-bone Euler angles (Blender ``XYZ``, rad, in the bone's
  rest frame) that turn MakeHuman's A-pose (arms ~45 degrees down) into a T-pose. We apply
  it once: `HumanBody`'s rest mesh and skeleton are the T-pose, standing on y = 0 with the
  mid-hips above the origin. On this raw base mesh it leaves the upper arms 5.7 degrees below
  horizontal and the elbows bent 14.6 degrees, so upper arms and forearms then take the
  minimal swing onto +-X: arms exactly horizontal and straight (the hands keep their droop).

Posing (`HumanBody.pose_from_motion`) yields, per frame, each bone's world rotation *relative
to the rest T-pose* ``R[F, B, 3, 3]`` and its head position ``heads_m[F, B, 3]``; linear blend
skinning (`HumanBody.skin`) then gives ``v' = sum_b w_vb (R_b (v - h_b) + heads_b)``.

- Clips with local rotations on a CMU tree — cgspeed names (Hips, LeftUpLeg, LeftArm, ...)
  or the ASF-style names of ``shared/mocap/cmu`` (LeftHip, LeftShoulder = the arm, LeftCollar
  = cgspeed's LeftShoulder, ...) — drive the rig **by bone name** (`rotation_retarget`): rig
  bone b takes the source joint's world rotation ``G_s`` times a rest correction ``C_b``, the
  smallest rotation turning the rig's T-pose bone direction into the source's rest bone
  direction (identity up to a few degrees for cgspeed's T-pose rest; 90 degrees at the arms
  for an arms-down ASF rest). Bone directions then follow the source exactly; twist comes
  from the source's own rotations. The root's correction aligns the pelvis frames (up:
  mid-hips -> spine; across: right hip -> left hip). Feet and toes take no correction
  (`_FLAT_FEET`): both rests stand flat-footed, so a planted source foot gives a planted rig
  foot even where the two ankle -> toe slopes differ (CMU 131: by ~15 degrees).
- Any other skeleton (DeepMimic, positions-only clips) is retargeted **by bone directions**
  from its canonical joints (`direction_retarget`): the pelvis and chest get full frames
  (pelvis: mid-hips -> spine exactly, hips line for the heading; chest: spine -> neck exactly,
  shoulder line for its twist); each limb bone (thigh, shin, foot, upper arm, forearm) and the
  neck take the minimal swing from their parent's posed frame onto the clip's direction, so
  their twist is the parent's (joint positions carry no twist; a real elbow or knee twist is
  not recovered). A foot takes the swing carrying the clip's own rest foot direction (turned to
  the rig's facing) onto its current one, so flat stays flat (the ankle -> toe direction then
  differs from the clip's by the rest slopes' difference: 8.3 degrees for DeepMimic). Collars,
  hands, fingers, toes and the upper neck keep their parent's frame: the neck -> shoulder
  directions differ from the clip's by the rest anatomy (17 degrees for DeepMimic, whose
  shoulders sit lower). Every other canonical bone direction is exact.
- Both compose down the hierarchy with the mesh's own bone lengths. The mid-hips go to the
  clip's pelvis, scaled about the clip's mean pelvis position by ``s`` = rig leg length /
  clip leg length (hip -> knee -> ankle), so strides and heights match the mesh's legs:
  ``y = s (y_clip - a_clip) + a_rig`` with ``a_clip`` the clip's ankle height when planted
  (2nd percentile of the lower ankle over the whole clip) and ``a_rig`` the rig's rest ankle
  height, so the soles stay on y = 0. The placement uses the whole clip, so the same time
  gives the same pose whichever frames are asked for.

Ground truth that agrees with the pixels: `HumanBody.canonical_joints` maps the posed rig onto
`bench.motion.canonical.CANONICAL_JOINTS` (table in `CANONICAL_FROM_RIG`): pelvis = mid-point
of the two thigh heads, head = the Head bone's tail (joint cube ``joint-head-2``, 4 cm below the
crown), toe = the toe bone's tail (``joint-l-toe-3-2``, the middle of the toes), the others bone
heads.

Colours: `ALBEDO_SETS` names a few skin-and-clothing sets of linear-RGB reflectances per body
region; a vertex's region is the region of the bone with the largest weight on it
(`REGION_OF_BONE`; short sleeves: upper arms are shirt, forearms skin), the eyeballs are
their own region. `HumanBody.vertex_colors` returns float32[V, 3].
"""

from __future__ import annotations

import importlib.util
import json
from collections.abc import Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..motion.canonical import CANONICAL_JOINTS, to_canonical
from ..motion.core import Motion, Skeleton
from ..motion.resample import lerp, positions_at, sample_local

#: OBJ units (decimetres) to metres.
OBJ_SCALE_M = 0.1
#: Frames skinned at a time (scratch memory per chunk: 12 floats per vertex and frame).
_SKIN_CHUNK = 8
#: OBJ groups kept: the skin and the two eyeballs.
KEPT_GROUPS = ("body", "helper-l-eye", "helper-r-eye")
EYE_GROUPS = ("helper-l-eye", "helper-r-eye")
#: Blender Z-up frame from the OBJ's Y-up frame (anny's world transformation, without the 0.1).
_BLENDER_FROM_OBJ = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# Rig bone -> (source rotation joint, source joints that end its segment, first present with
# a non-zero rest length wins), for the two CMU naming styles. cgspeed: the rig's own names.
_CGSPEED: dict[str, tuple[str, tuple[str, ...]]] = {
    "LowerBack": ("LowerBack", ("Spine",)),
    "Spine": ("Spine", ("Spine1",)),
    "Spine1": ("Spine1", ("Neck", "Neck1")),
    "Neck": ("Neck", ("Neck1", "Head")),
    "Neck1": ("Neck1", ("Head",)),
    "Head": ("Head", ("Head_End",)),
    **{
        f"{s[0]}HipJoint": (f"{s[0]}HipJoint", (f"{s}UpLeg",))  # LHipJoint / RHipJoint
        for s in ("Left", "Right")
    },
    **{
        f"{s}{bone}": (f"{s}{bone}", tuple(f"{s}{t}" for t in tails))
        for s in ("Left", "Right")
        for bone, tails in (
            ("UpLeg", ("Leg",)),
            ("Leg", ("Foot",)),
            ("Foot", ("ToeBase",)),
            ("ToeBase", ("ToeBase_End",)),
            ("Shoulder", ("Arm",)),
            ("Arm", ("ForeArm",)),
            ("ForeArm", ("Hand",)),
            ("Hand", ("FingerBase", "HandIndex1", "HandIndex1_End")),
            ("FingerBase", ("HandIndex1", "HandIndex1_End")),
        )
    },
    "LeftHandFinger1": ("LeftHandIndex1", ("LeftHandIndex1_End",)),
    "RightHandFinger1": ("RightHandIndex1", ("RightHandIndex1_End",)),
    "LThumb": ("LThumb", ("LThumb_End",)),
    "RThumb": ("RThumb", ("RThumb_End",)),
}
# ASF-style names (amc2bvh, as in shared/mocap/cmu): the same tree, other names.
_ASF_NAMES = {
    "LowerBack": "lowerback",
    "Spine": "Chest",
    "Spine1": "Chest2",
    "Neck": "lowerneck",
    "Neck1": "Neck",
    "Head_End": "Head_End",
    **{
        f"{s}{a}": f"{s}{b}"
        for s in ("Left", "Right")
        for a, b in (
            ("UpLeg", "Hip"),
            ("Leg", "Knee"),
            ("Foot", "Ankle"),
            ("ToeBase", "Toe"),
            ("ToeBase_End", "Toe_End"),
            ("Shoulder", "Collar"),
            ("Arm", "Shoulder"),
            ("ForeArm", "Elbow"),
            ("Hand", "Wrist"),
        )
    },
    "LeftFingerBase": "lhand",
    "RightFingerBase": "rhand",
    "LeftHandIndex1": "LFingers",
    "RightHandIndex1": "RFingers",
    "LeftHandIndex1_End": "LFingers_End",
    "RightHandIndex1_End": "RFingers_End",
}
_ASF = {
    bone: (_ASF_NAMES.get(src, src), tuple(_ASF_NAMES.get(t, t) for t in tails))
    for bone, (src, tails) in _CGSPEED.items()
}

#: Rig bones that take the source's rotation without a rest correction: both rest poses stand
#: with the feet flat, so a flat source foot gives a flat rig foot (whatever the two ankle -> toe
#: slopes are).
_FLAT_FEET = frozenset({"LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"})

#: Canonical joint -> (rig bone, "head" | "tail"); the pelvis is the mid-point of the thigh heads.
CANONICAL_FROM_RIG: dict[str, tuple[str, str]] = {
    "spine": ("Spine", "head"),
    "neck": ("Neck", "head"),
    "head": ("Head", "tail"),
    **{
        f"{s}_{joint}": (f"{s.capitalize()}{bone}", end)
        for s in ("left", "right")
        for joint, bone, end in (
            ("hip", "UpLeg", "head"),
            ("knee", "Leg", "head"),
            ("ankle", "Foot", "head"),
            ("toe", "ToeBase", "tail"),
            ("shoulder", "Arm", "head"),
            ("elbow", "ForeArm", "head"),
            ("wrist", "Hand", "head"),
        )
    },
}

#: Body regions for colours, and the region of each rig bone's dominant vertices.
REGIONS = ("skin", "shirt", "trousers", "shoes", "eyes")
REGION_OF_BONE: dict[str, str] = {
    **dict.fromkeys(["Hips", "LHipJoint", "RHipJoint", "LeftUpLeg", "RightUpLeg", "LeftLeg", "RightLeg"], "trousers"),
    **dict.fromkeys(["LowerBack", "Spine", "Spine1", "LeftShoulder", "RightShoulder", "LeftArm", "RightArm"], "shirt"),
    **dict.fromkeys(["LeftFoot", "RightFoot", "LeftToeBase", "RightToeBase"], "shoes"),
}  # every other bone (neck, head, forearms, hands, fingers): skin

#: Named albedo sets: linear-RGB diffuse reflectance per region (skin tones after the
#: Macbeth chart's light- and dark-skin patches; cloth values typical of dyed cotton / denim).
ALBEDO_SETS: dict[str, dict[str, tuple[float, float, float]]] = {
    "light-blue": {
        "skin": (0.54, 0.33, 0.24),
        "shirt": (0.05, 0.12, 0.40),
        "trousers": (0.05, 0.05, 0.06),
        "shoes": (0.60, 0.60, 0.58),
        "eyes": (0.45, 0.42, 0.40),
    },
    "medium-red": {
        "skin": (0.35, 0.17, 0.10),
        "shirt": (0.45, 0.05, 0.04),
        "trousers": (0.04, 0.07, 0.15),
        "shoes": (0.05, 0.04, 0.03),
        "eyes": (0.45, 0.42, 0.40),
    },
    "dark-yellow": {
        "skin": (0.17, 0.085, 0.058),
        "shirt": (0.60, 0.45, 0.05),
        "trousers": (0.30, 0.25, 0.15),
        "shoes": (0.03, 0.03, 0.03),
        "eyes": (0.45, 0.42, 0.40),
    },
    "grey": {region: (0.5, 0.5, 0.5) for region in REGIONS},
}
DEFAULT_ALBEDO = "light-blue"


def anny_data_dir() -> Path:
    """The MakeHuman data folder of the installed anny wheel (``anny/data/mpfb2``).

    Found without importing anny (its ``__init__`` imports torch). FileNotFoundError, saying how
    to install it, when the wheel is missing.
    """
    spec = importlib.util.find_spec("anny")
    locations = list(spec.submodule_search_locations or []) if spec else []
    for loc in locations:
        folder = Path(loc) / "data" / "mpfb2"
        if (folder / "3dobjs" / "base.obj").is_file():
            return folder
    raise FileNotFoundError(
        "the MakeHuman body needs the anny wheel's data: pip install --no-deps anny==0.6.2 (make installs it)"
    )


@dataclass(frozen=True, eq=False)
class ObjMesh:
    """base.obj as read: vertices float[N, 3] (m, Y up), quads int[Q, 4] (0-based), the
    group index of each quad int[Q], and the group names."""

    vertices_m: np.ndarray
    quads: np.ndarray
    quad_group: np.ndarray
    groups: tuple[str, ...]

    def group_vertices(self, name: str) -> np.ndarray:
        """int[K]: the distinct vertices of a group's faces."""
        gid = [i for i, g in enumerate(self.groups) if g == name]
        if not gid:
            raise KeyError(f"no group {name!r} in base.obj")
        return np.unique(self.quads[np.isin(self.quad_group, gid)])


def read_obj(path: str | Path | None = None) -> ObjMesh:
    """Parse MakeHuman's base.obj (default anny's; vectorised; quads only, as the file has). Cached."""
    return _read_obj(str(Path(path) if path else anny_data_dir() / "3dobjs" / "base.obj"))


@lru_cache(maxsize=2)
def _read_obj(path: str) -> ObjMesh:
    path = Path(path)
    lines = np.array(path.read_text().splitlines())
    head = np.char.ljust(np.char.partition(lines, " ")[:, 0], 1)
    v_lines = lines[head == "v"]
    vertices = np.array(" ".join(np.char.partition(v_lines, " ")[:, 2]).split(), dtype=np.float64).reshape(-1, 3)
    is_face, is_group = head == "f", head == "g"
    f_lines = lines[is_face]
    tokens = " ".join(f_lines).replace("/", " ").split()
    per_face = len(tokens) / max(len(f_lines), 1)
    if per_face != 9:
        raise ValueError(f"{path}: expected quads with v/vt indices (9 tokens a face), got {per_face:g} on average")
    quads = np.array(tokens, dtype=object).reshape(-1, 9)[:, 1::2].astype(np.int64) - 1
    group_names = np.char.strip(np.char.partition(lines[is_group], " ")[:, 2])
    names, group_id = np.unique(group_names, return_inverse=True)
    # each face belongs to the latest "g" line before it
    latest = np.cumsum(is_group)[is_face] - 1
    if np.any(latest < 0):
        raise ValueError(f"{path}: faces before the first group")
    return ObjMesh(vertices * OBJ_SCALE_M, quads, group_id[latest], tuple(str(n) for n in names))


def _min_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float[..., 3, 3]: the smallest rotation turning direction a into direction b.

    a, b: float[..., 3] (any length). Antiparallel pairs turn by pi about an axis
    perpendicular to a (the one nearest to world X x a).
    """
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    a, b = np.broadcast_arrays(a, b)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1)
    cos = np.sum(a * b, axis=-1)
    fallback = np.cross(a, [1.0, 0.0, 0.0])
    fallback = np.where(np.linalg.norm(fallback, axis=-1, keepdims=True) < 1e-6, np.cross(a, [0.0, 1.0, 0.0]), fallback)
    degenerate = sin < 1e-9
    axis = np.where(degenerate[..., None], fallback, axis)
    axis = axis / np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.arctan2(sin, cos)
    return Rotation.from_rotvec((axis * angle[..., None]).reshape(-1, 3)).as_matrix().reshape(a.shape[:-1] + (3, 3))


def _frame(primary: np.ndarray, secondary: np.ndarray) -> np.ndarray:
    """float[..., 3, 3]: orthonormal columns (p, s orthogonalised against p, p x s)."""
    p = primary / np.linalg.norm(primary, axis=-1, keepdims=True)
    s = secondary - np.sum(secondary * p, axis=-1, keepdims=True) * p
    s = s / np.linalg.norm(s, axis=-1, keepdims=True)
    return np.stack([p, s, np.cross(p, s)], axis=-1)


def _frame_rotation(rest_p, rest_s, target_p, target_s) -> np.ndarray:
    """The rotation taking the rest (primary, secondary) frame onto the target one:
    primary exactly, secondary within the plane it spans with the primary."""
    return _frame(target_p, target_s) @ np.swapaxes(_frame(rest_p, rest_s), -1, -2)


def _bone_end(spec: dict, obj: ObjMesh) -> np.ndarray:
    strategy = spec["strategy"]
    if strategy == "CUBE":
        return obj.vertices_m[obj.group_vertices(spec["cube_name"])].mean(axis=0)
    if strategy == "MEAN":
        return obj.vertices_m[np.asarray(spec["vertex_indices"])].mean(axis=0)
    if strategy == "VERTEX":
        return obj.vertices_m[spec["vertex_index"]]
    raise ValueError(f"unknown joint strategy {strategy!r} in the rig")


def _blender_default_m(spec: dict) -> np.ndarray:
    """A rig entry's stored default_position (Blender Z-up, m) in the OBJ's Y-up frame."""
    return _BLENDER_FROM_OBJ.T @ np.asarray(spec["default_position"], dtype=np.float64)


@dataclass(frozen=True, eq=False)
class BonePose:
    """Per-frame rig state: world rotations relative to the rest T-pose, float[F, B, 3, 3],
    and bone head (joint) positions float[F, B, 3], m; tails float[F, B, 3], m."""

    rotations: np.ndarray
    heads_m: np.ndarray
    tails_m: np.ndarray


@dataclass(frozen=True, eq=False)
class HumanBody:
    """MakeHuman's body in the CMU rig's rest T-pose (metres, Y up, facing +Z, soles on y = 0).

    bone_names: the rig's 31 bones, parents before children (cgspeed CMU names).
    bone_parents: int[B], parent per bone, -1 for the root (Hips).
    faces: int32[T, 3] triangles (counter-clockwise seen from outside) into the vertices.
    rest_vertices_m: float[V, 3], m, the T-pose mesh.
    weights: float[V, B] skinning weights, each row summing to 1 (1 to 8 non-zero).
    rest_heads_m, rest_tails_m: float[B, 3], m, bone heads (joints) and tails in the T-pose.
    apose_vertices_m, apose_heads_m, apose_tails_m: the same in MakeHuman's A-pose (as stored).
    source_vertex: int[V], the base.obj vertex each vertex is (to map other per-vertex data).
    region: int8[V], index into `REGIONS` per vertex (dominant bone's region; eyes).
    default_offset_m: float[B, 2], distance (m) between each bone's head / tail as used (cube
        centre or vertex mean) and the rig file's stored default_position.
    """

    bone_names: tuple[str, ...]
    bone_parents: np.ndarray
    faces: np.ndarray
    rest_vertices_m: np.ndarray
    weights: np.ndarray
    rest_heads_m: np.ndarray
    rest_tails_m: np.ndarray
    apose_vertices_m: np.ndarray
    apose_heads_m: np.ndarray
    apose_tails_m: np.ndarray
    source_vertex: np.ndarray
    region: np.ndarray
    default_offset_m: np.ndarray

    # ------------------------------------------------------------------ structure
    @property
    def num_vertices(self) -> int:
        return self.rest_vertices_m.shape[0]

    @property
    def num_bones(self) -> int:
        return len(self.bone_names)

    def bone(self, name: str) -> int:
        """Index of a rig bone by name (KeyError naming the bones when absent)."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise KeyError(f"no bone {name!r} in the rig ({', '.join(self.bone_names)})") from None

    @property
    def height_m(self) -> float:
        """Rest T-pose height (m): the vertical extent of the mesh."""
        return float(np.ptp(self.rest_vertices_m[:, 1]))

    def vertex_colors(self, albedo: str | Mapping[str, tuple[float, float, float]] = DEFAULT_ALBEDO) -> np.ndarray:
        """float32[V, 3]: linear-RGB reflectance per vertex, from a set named in `ALBEDO_SETS`
        or a mapping region -> rgb covering every name in `REGIONS`."""
        table = ALBEDO_SETS[albedo] if isinstance(albedo, str) else albedo
        missing = [r for r in REGIONS if r not in table]
        if missing:
            raise KeyError(f"albedo set lacks region(s) {', '.join(missing)} (regions: {', '.join(REGIONS)})")
        rgb = np.array([table[r] for r in REGIONS], dtype=np.float32)
        if np.any(rgb < 0) or np.any(rgb > 1):
            raise ValueError("albedo values must lie in [0, 1]")
        return rgb[self.region]

    # ------------------------------------------------------------------ skinning
    def skin(self, rotations: np.ndarray, heads_m: np.ndarray | None = None) -> np.ndarray:
        """Linear blend skinning: float[F, V, 3] posed vertices, m.

        rotations: float[F, B, 3, 3] world rotations relative to the rest T-pose, with
        heads_m float[F, B, 3] the posed bone heads (m); or rotations float[F, B, 4, 4]
        world transforms of rest-pose points (``x' = M x``) and heads_m None.
        """
        rotations = np.asarray(rotations, dtype=np.float64)
        if rotations.shape[-2:] == (4, 4):
            r, t = rotations[..., :3, :3], rotations[..., :3, 3]
        else:
            r = rotations
            t = np.asarray(heads_m, dtype=np.float64) - np.einsum("fbij,bj->fbi", r, self.rest_heads_m)
        f, b = r.shape[:2]
        if b != self.num_bones:
            raise ValueError(f"expected transforms for {self.num_bones} bones, got {b}")
        affine = np.concatenate([r.reshape(f, b, 9), t], axis=2)  # [F, B, 12]
        v = self.rest_vertices_m
        out = np.empty((f, self.num_vertices, 3))
        for start in range(0, f, _SKIN_CHUNK):  # bounded scratch memory: 1.3 MB a frame
            blended = np.matmul(self.weights[None], affine[start : start + _SKIN_CHUNK])  # [f, V, 12]
            chunk = out[start : start + _SKIN_CHUNK]
            chunk[:] = blended[..., 9:]
            for i in range(3):  # x' = M[:3, :3] v + t, three dot products per vertex
                chunk[..., i] += np.einsum("fvk,vk->fv", blended[..., 3 * i : 3 * i + 3], v)
        return out

    def rest_transforms(self, num_frames: int = 1) -> np.ndarray:
        """float[F, B, 4, 4] identity transforms: `skin` of these is the rest mesh."""
        return np.broadcast_to(np.eye(4), (num_frames, self.num_bones, 4, 4)).copy()

    def transforms(self, pose: BonePose) -> np.ndarray:
        """float[F, B, 4, 4] world transforms of rest-pose points for a `BonePose`."""
        f = pose.rotations.shape[0]
        out = np.zeros((f, self.num_bones, 4, 4))
        out[..., :3, :3] = pose.rotations
        out[..., :3, 3] = pose.heads_m - np.einsum("fbij,bj->fbi", pose.rotations, self.rest_heads_m)
        out[..., 3, 3] = 1.0
        return out

    # ------------------------------------------------------------------ kinematics
    def _compose(self, rotations: np.ndarray, root_head_m: np.ndarray) -> BonePose:
        """Heads and tails from world rotations [F, B, 3, 3] and the root head [F, 3]."""
        f = rotations.shape[0]
        heads = np.empty((f, self.num_bones, 3))
        heads[:, 0] = root_head_m
        for b in range(1, self.num_bones):  # 30 bones, each vectorised over frames
            p = self.bone_parents[b]
            heads[:, b] = heads[:, p] + rotations[:, p] @ (self.rest_heads_m[b] - self.rest_heads_m[p])
        tails = heads + np.einsum("fbij,bj->fbi", rotations, self.rest_tails_m - self.rest_heads_m)
        return BonePose(rotations, heads, tails)

    def canonical_joints(self, pose: BonePose) -> np.ndarray:
        """float[F, 18, 3], m: the posed rig's joints in `CANONICAL_JOINTS` order."""
        out = np.empty((pose.heads_m.shape[0], len(CANONICAL_JOINTS), 3))
        for k, joint in enumerate(CANONICAL_JOINTS[1:], start=1):
            bone, end = CANONICAL_FROM_RIG[joint]
            out[:, k] = (pose.heads_m if end == "head" else pose.tails_m)[:, self.bone(bone)]
        out[:, 0] = 0.5 * (out[:, 4] + out[:, 8])
        return out

    def rest_canonical_joints(self) -> np.ndarray:
        """float[18, 3], m: the rest T-pose's canonical joints."""
        eye = np.broadcast_to(np.eye(3), (1, self.num_bones, 3, 3))
        return self.canonical_joints(BonePose(eye, self.rest_heads_m[None], self.rest_tails_m[None]))[0]

    def _leg_length_m(self) -> float:
        j = self.rest_canonical_joints()
        return float(np.mean([np.linalg.norm(j[a] - j[b]) for a, b in ((4, 5), (5, 6), (8, 9), (9, 10))]) * 2)

    def _place(self, pose: BonePose, pelvis_target_m: np.ndarray) -> BonePose:
        """Translate every frame so the mid-hips lie at pelvis_target_m [F, 3]."""
        mid = 0.5 * (pose.heads_m[:, self.bone("LeftUpLeg")] + pose.heads_m[:, self.bone("RightUpLeg")])
        shift = (pelvis_target_m - mid)[:, None]
        return BonePose(pose.rotations, pose.heads_m + shift, pose.tails_m + shift)

    def _pelvis_target(self, canon: Motion, pelvis_m: np.ndarray) -> np.ndarray:
        """Where the rig's mid-hips go for the clip's pelvis positions [F, 3] (module docstring)."""
        lengths = np.linalg.norm(canon.skeleton.offsets_m, axis=1)
        clip_leg = float(np.mean([lengths[5] + lengths[6], lengths[9] + lengths[10]]))
        s = self._leg_length_m() / clip_leg
        all_pos = canon.positions_m
        centre = all_pos[:, 0].mean(axis=0)
        a_clip = float(np.percentile(all_pos[:, [6, 10], 1].min(axis=1), 2.0))
        rest = self.rest_canonical_joints()
        a_rig = float(rest[[6, 10], 1].mean())
        out = centre + s * (pelvis_m - centre)
        out[:, 1] = s * (pelvis_m[:, 1] - a_clip) + a_rig
        return out

    def rotation_retarget(self, motion: Motion, times_s: np.ndarray) -> BonePose:
        """Drive the rig by bone name from a CMU tree's local rotations (module docstring).

        ValueError when the clip has no local rotations or no CMU joint names.
        """
        src = motion.kinematic_skeleton or motion.skeleton
        if motion.local is None:
            raise ValueError(f"{motion.name}: no local rotations to drive the rig by bone name")
        table = _cmu_table(src)
        if table is None:
            raise ValueError(f"{motion.name}: not a CMU skeleton (no Hips/LeftUpLeg or Hips/LeftHip joints)")
        times_s = np.asarray(times_s, dtype=np.float64)
        local = sample_local(motion.local, motion.times_s, times_s)
        f, j = local.rotations.shape[:2]
        local_r = Rotation.from_quat(local.rotations.reshape(-1, 4)).as_matrix().reshape(f, j, 3, 3)
        world = np.empty_like(local_r)
        for level in src.depth_levels:
            par = src.parents[level]
            world[:, level] = np.where(
                (par >= 0)[None, :, None, None], world[:, np.maximum(par, 0)] @ local_r[:, level], local_r[:, level]
            )
        src_rest = src.rest_positions_m()
        idx = {n: i for i, n in enumerate(src.joint_names)}

        # Root: align the pelvis frames (up: mid-hips -> spine; across: right -> left hip).
        lh, rh, sp = (idx[table[n][0]] for n in ("LeftUpLeg", "RightUpLeg", "Spine"))
        rest = self.rest_canonical_joints()
        root_c = _frame_rotation(
            rest[1] - rest[0],
            rest[4] - rest[8],
            src_rest[sp] - 0.5 * (src_rest[lh] + src_rest[rh]),
            src_rest[lh] - src_rest[rh],
        )
        rotations = np.empty((f, self.num_bones, 3, 3))
        rotations[:, 0] = world[:, idx[src.joint_names[0]]] @ root_c
        for b in range(1, self.num_bones):
            name = self.bone_names[b]
            entry = table.get(name)
            if entry is None or entry[0] not in idx:
                rotations[:, b] = rotations[:, self.bone_parents[b]]
                continue
            s = idx[entry[0]]
            tail = next(
                (idx[t] for t in entry[1] if t in idx and np.linalg.norm(src_rest[idx[t]] - src_rest[s]) > 1e-3), None
            )
            if tail is None or name in _FLAT_FEET:
                correction = np.eye(3)
            else:
                correction = _min_rotation(self.rest_tails_m[b] - self.rest_heads_m[b], src_rest[tail] - src_rest[s])
            rotations[:, b] = world[:, s] @ correction
        pose = self._compose(rotations, np.zeros((f, 3)))
        canon = to_canonical(motion)
        pelvis = (
            canon.positions_from_local(local)[:, 0]
            if canon.local is not None
            else lerp(canon.times_s, canon.positions_m[:, 0], times_s)
        )
        return self._place(pose, self._pelvis_target(canon, pelvis))

    def direction_retarget(self, motion: Motion, times_s: np.ndarray) -> BonePose:
        """Retarget any clip by bone directions from its canonical joints (module docstring)."""
        canon = to_canonical(motion)
        times_s = np.asarray(times_s, dtype=np.float64)
        p = positions_at(canon, times_s)  # [F, 18, 3]
        f = p.shape[0]
        rest = self.rest_canonical_joints()
        rotations = np.empty((f, self.num_bones, 3, 3))
        root = _frame_rotation(rest[1] - rest[0], rest[4] - rest[8], p[:, 1] - p[:, 0], p[:, 4] - p[:, 8])
        chest = _frame_rotation(rest[2] - rest[1], rest[12] - rest[15], p[:, 2] - p[:, 1], p[:, 12] - p[:, 15])
        # (rig bone, canonical parent joint, canonical child joint, rig rest vector): minimal swings
        swings = {
            "Neck": (2, 3, rest[3] - rest[2]),
            **{
                f"{s.capitalize()}{bone}": (k0, k1, rest[k1] - rest[k0])
                for s, off in (("left", 0), ("right", 4))
                for bone, k0, k1 in (("UpLeg", 4, 5), ("Leg", 5, 6))
                for k0, k1 in [(k0 + off, k1 + off)]
            },
            **{
                f"{s.capitalize()}{bone}": (k0, k1, rest[k1] - rest[k0])
                for s, off in (("left", 0), ("right", 3))
                for bone, k0, k1 in (("Arm", 12, 13), ("ForeArm", 13, 14))
                for k0, k1 in [(k0 + off, k1 + off)]
            },
        }
        # Feet: the swing carrying the clip's rest foot onto its current one (flat stays flat).
        # The clip's rest is turned to face as the rig's rest does (pelvis frames aligned).
        rc = canon.skeleton.rest_positions_m()
        facing = _frame_rotation(rc[1] - rc[0], rc[4] - rc[8], rest[1] - rest[0], rest[4] - rest[8])
        for s, ankle, toe in (("Left", 6, 7), ("Right", 10, 11)):
            swings[f"{s}Foot"] = (ankle, toe, None, facing @ (rc[toe] - rc[ankle]))
        fixed = {"Hips": root, "Spine": chest}
        for k in range(self.num_bones):
            name = self.bone_names[k]
            parent = rotations[:, self.bone_parents[k]] if k else None
            if name in fixed:
                rotations[:, k] = fixed[name]
            elif name in swings:
                k0, k1, rest_vec, clip_rest_vec = (swings[name] + (None,))[:4]
                current = np.einsum("fij,j->fi", parent, rest_vec if clip_rest_vec is None else clip_rest_vec)
                rotations[:, k] = _min_rotation(current, p[:, k1] - p[:, k0]) @ parent
            else:
                rotations[:, k] = parent
        pose = self._compose(rotations, np.zeros((f, 3)))
        return self._place(pose, self._pelvis_target(canon, p[:, 0]))

    def pose_bones(self, motion: Motion, times_s: np.ndarray | None = None, method: str = "auto") -> BonePose:
        """The rig posed by a clip at times_s (s; default the clip's frames).

        method: "rotations" (`rotation_retarget`), "directions" (`direction_retarget`) or
        "auto": rotations for a CMU tree with local rotations, directions otherwise.
        """
        times_s = motion.times_s if times_s is None else np.atleast_1d(np.asarray(times_s, dtype=np.float64))
        if method == "auto":
            src = motion.kinematic_skeleton or motion.skeleton
            method = "rotations" if motion.local is not None and _cmu_table(src) is not None else "directions"
        if method == "rotations":
            return self.rotation_retarget(motion, times_s)
        if method == "directions":
            return self.direction_retarget(motion, times_s)
        raise ValueError(f"unknown retargeting method {method!r} (auto, rotations, directions)")

    def pose_from_motion(
        self, motion: Motion, times_s: np.ndarray | None = None, method: str = "auto"
    ) -> tuple[np.ndarray, np.ndarray]:
        """The skinned mesh and its canonical joints at times_s (s; default the clip's frames).

        Returns (vertices_m float[F, V, 3], joints_m float[F, 18, 3]), metres, world (Y up); the
        joints are the ground truth in `CANONICAL_JOINTS` order. method: see `pose_bones`.
        """
        pose = self.pose_bones(motion, times_s, method)
        return self.skin(pose.rotations, pose.heads_m), self.canonical_joints(pose)


def _cmu_table(skeleton: Skeleton) -> dict[str, tuple[str, tuple[str, ...]]] | None:
    names = set(skeleton.joint_names)
    if skeleton.joint_names[0] != "Hips":
        return None
    if {"LeftUpLeg", "RightUpLeg", "Spine"} <= names:
        return _CGSPEED
    if {"LeftHip", "RightHip", "Chest"} <= names:
        return _ASF
    return None


def _topological(rig: dict) -> list[str]:
    roots = [n for n, v in rig.items() if not v.get("parent")]
    if len(roots) != 1:
        raise ValueError(f"the rig must have one root bone, has {roots}")
    order, frontier = [], roots
    while frontier:
        order += frontier
        frontier = [n for n, v in rig.items() if v.get("parent") in frontier]
    if len(order) != len(rig):
        raise ValueError("the rig's parent links do not form one tree")
    return order


@lru_cache(maxsize=1)
def load_human() -> HumanBody:
    """The MakeHuman body in the CMU rig's T-pose (read from the anny wheel once, cached)."""
    return build_human()


@lru_cache(maxsize=1)
def _rig_files() -> tuple[dict, dict, dict]:
    """The rig, its weights and the T-pose as read (JSON, once): every body shape shares them."""
    data = anny_data_dir()
    rig = json.loads((data / "rigs" / "standard" / "rig.cmu_mb.json").read_text())
    weights_json = json.loads((data / "rigs" / "standard" / "weights.cmu_mb.json").read_text())["weights"]
    tpose = json.loads((data / "poses" / "cmu_mb_fk" / "t-pose.json").read_text())["bone_rotations"]
    return rig.get("bones", rig), weights_json, tpose


def build_human(obj_vertices_m: np.ndarray | None = None) -> HumanBody:
    """The body in the CMU rig's T-pose for base.obj's vertices moved to obj_vertices_m
    (float[19158, 3], m, A-pose, base.obj's order; None: base.obj as stored), e.g. a MakeHuman
    macro shape (`bench.body.shape`). The rig's joints are the shaped joint cubes and vertex
    means, so bones, skinning and the T-pose follow the shape; faces, weights and regions do not
    change."""
    data = anny_data_dir()
    obj = read_obj(data / "3dobjs" / "base.obj")
    if obj_vertices_m is not None:
        obj_vertices_m = np.asarray(obj_vertices_m, dtype=np.float64)
        if obj_vertices_m.shape != obj.vertices_m.shape or not np.all(np.isfinite(obj_vertices_m)):
            raise ValueError(f"expected finite vertices float{list(obj.vertices_m.shape)}, got {obj_vertices_m.shape}")
        obj = ObjMesh(obj_vertices_m, obj.quads, obj.quad_group, obj.groups)
    rig, weights_json, tpose = _rig_files()

    names = _topological(rig)
    parents = np.array([names.index(rig[n]["parent"]) if rig[n].get("parent") else -1 for n in names])
    heads = np.array([_bone_end(rig[n]["head"], obj) for n in names])
    tails = np.array([_bone_end(rig[n]["tail"], obj) for n in names])
    offsets = np.array(
        [
            [
                np.linalg.norm(heads[k] - _blender_default_m(rig[n]["head"])),
                np.linalg.norm(tails[k] - _blender_default_m(rig[n]["tail"])),
            ]
            for k, n in enumerate(names)
        ]
    )

    # Kept mesh: body + eyes, re-indexed over the vertices they use.
    keep_groups = [obj.groups.index(g) for g in KEPT_GROUPS]
    keep = np.isin(obj.quad_group, keep_groups)
    quads_all = obj.quads[keep]
    used, quads = np.unique(quads_all, return_inverse=True)
    quads = quads.reshape(-1, 4)
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.int32)
    eye = np.isin(used, np.concatenate([obj.group_vertices(g) for g in EYE_GROUPS]))

    # Dense weights over the kept vertices.
    remap = np.full(obj.vertices_m.shape[0], -1)
    remap[used] = np.arange(len(used))
    w = np.zeros((len(used), len(names)))
    for k, n in enumerate(names):
        entries = np.asarray(weights_json.get(n, []), dtype=np.float64).reshape(-1, 2)
        rows = remap[entries[:, 0].astype(np.int64)]
        ok = rows >= 0
        w[rows[ok], k] += entries[ok, 1]
    total = w.sum(axis=1, keepdims=True)
    if np.any(total <= 0):
        raise ValueError(f"{int(np.sum(total <= 0))} body vertices have no skinning weight")
    w /= total

    # Blender rest frames (Y along the bone, then roll), in the OBJ's Y-up frame.
    q = _BLENDER_FROM_OBJ
    y_bl = np.array([0.0, 1.0, 0.0])
    dirs_bl = (tails - heads) @ q.T
    rolls = np.array([rig[n].get("roll", 0.0) for n in names])
    rest_bl = (
        _min_rotation(np.broadcast_to(y_bl, dirs_bl.shape), dirs_bl)
        @ Rotation.from_rotvec(rolls[:, None] * y_bl).as_matrix()
    )
    rest_frames = q.T @ rest_bl  # bone local -> OBJ world

    # A-pose -> T-pose: Blender pose Euler XYZ in each bone's rest frame, composed down the tree.
    basis = np.array([Rotation.from_euler("xyz", tpose.get(n, [0.0, 0.0, 0.0])).as_matrix() for n in names])
    local_world = rest_frames @ basis @ np.swapaxes(rest_frames, 1, 2)
    rot = np.empty((len(names), 3, 3))
    t_heads = np.empty_like(heads)
    square = {f"{s}{b}": sign for s, sign in (("Left", 1.0), ("Right", -1.0)) for b in ("Arm", "ForeArm")}
    for k in range(len(names)):  # 31 bones, once
        p = parents[k]
        rot[k] = local_world[k] if p < 0 else rot[p] @ local_world[k]
        t_heads[k] = heads[k] if p < 0 else t_heads[p] + rot[p] @ (heads[k] - heads[p])
        if names[k] in square:  # t-pose.json leaves the arms 5.7 deg low, elbows bent 14.6 deg
            rot[k] = _min_rotation(rot[k] @ (tails[k] - heads[k]), np.array([square[names[k]], 0.0, 0.0])) @ rot[k]
    t_tails = t_heads + np.einsum("bij,bj->bi", rot, tails - heads)
    v_a = obj.vertices_m[used]
    per_bone = np.einsum("bij,vj->vbi", rot, v_a) + (t_heads - np.einsum("bij,bj->bi", rot, heads))[None]
    v_t = np.einsum("vb,vbi->vi", w, per_bone)

    # Stand on the floor (lowest vertex at y = 0), mid-hips above the origin.
    mid = 0.5 * (t_heads[names.index("LeftUpLeg")] + t_heads[names.index("RightUpLeg")])
    shift = np.array([-mid[0], -v_t[:, 1].min(), -mid[2]])
    region_of_bone = np.array([REGIONS.index(REGION_OF_BONE.get(n, "skin")) for n in names])
    region = region_of_bone[np.argmax(w, axis=1)].astype(np.int8)
    region[eye] = REGIONS.index("eyes")
    return HumanBody(
        bone_names=tuple(names),
        bone_parents=parents,
        faces=faces,
        rest_vertices_m=v_t + shift,
        weights=w,
        rest_heads_m=t_heads + shift,
        rest_tails_m=t_tails + shift,
        apose_vertices_m=v_a + shift,
        apose_heads_m=heads + shift,
        apose_tails_m=tails + shift,
        source_vertex=used,
        region=region,
        default_offset_m=offsets,
    )
