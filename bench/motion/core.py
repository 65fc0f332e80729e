"""The `Skeleton` and `Motion` contracts and forward kinematics.

Conventions (DESIGN.md): world right-handed, Y up, metres, seconds. Local
rotations are unit quaternions in scipy's scalar-last ``(x, y, z, w)`` order.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import InputError


class ClipError(InputError):
    """A clip could not be read or built. The message names the file, the line
    (where there is one) and the cause, e.g. ``walk.bvh:12: expected 96 values, got 95``."""



@dataclass(frozen=True)
class Skeleton:
    """A kinematic tree.

    joint_names: J names, unique.
    parents: int[J], parent index per joint, -1 for the root; topologically
        ordered (``parents[j] < j``), so a single forward pass is forward kinematics.
    offsets_m: float[J, 3], rest offset of each joint from its parent in the
        parent's frame, metres (the root's is its rest position).
    """

    joint_names: tuple[str, ...]
    parents: np.ndarray
    offsets_m: np.ndarray

    def __post_init__(self):
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets_m, dtype=np.float64)
        names = tuple(self.joint_names)
        n = len(names)
        if len(set(names)) != n:
            raise ValueError(f"joint names are not unique: {names}")
        if parents.shape != (n,) or offsets.shape != (n, 3):
            raise ValueError(f"parents {parents.shape} / offsets {offsets.shape} do not match {n} joints")
        if n == 0 or parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ValueError("parents must be topologically ordered with a single root at index 0")
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets_m", offsets)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def index(self, name: str) -> int:
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise KeyError(f"no joint {name!r} in skeleton ({', '.join(self.joint_names)})") from None

    @property
    def bones(self) -> np.ndarray:
        """int[B, 2]: (parent, child) index pairs, one per non-root joint."""
        child = np.arange(1, self.num_joints)
        return np.stack([self.parents[1:], child], axis=1)

    @property
    def depth_levels(self) -> list[np.ndarray]:
        """Joint indices grouped by tree depth (root first): FK runs one level at a time."""
        depth = np.zeros(self.num_joints, dtype=np.int64)
        for j in range(1, self.num_joints):  # one pass at construction, not per frame
            depth[j] = depth[self.parents[j]] + 1
        return [np.flatnonzero(depth == d) for d in range(depth.max() + 1)]

    def rest_positions_m(self) -> np.ndarray:
        """float[J, 3]: joint positions with every local rotation at identity, metres."""
        rot = np.tile([0.0, 0.0, 0.0, 1.0], (1, self.num_joints, 1))
        return forward_kinematics(self, rot, self.offsets_m[None])[0]


@dataclass(frozen=True)
class LocalPose:
    """Per-frame local joint transforms, the input of forward kinematics.

    rotations: float[N, J, 4], local rotation of each joint relative to its
        parent, unit quaternions (x, y, z, w).
    translations_m: float[N, J, 3], local translation of each joint in its
        parent's frame, metres: the skeleton offset, or the per-frame value for
        joints with position channels (the root's is its world position).
    """

    rotations: np.ndarray
    translations_m: np.ndarray


def forward_kinematics(skeleton: Skeleton, rotations: np.ndarray, translations_m: np.ndarray) -> np.ndarray:
    """World joint positions from local transforms.

    rotations: float[N, J, 4] quaternions (x, y, z, w); translations_m: float[N, J, 3]
    (or [1, J, 3], broadcast). Returns float[N, J, 3], metres.
    Vectorised over frames and over all joints of one tree depth.
    """
    n, j = rotations.shape[:2]
    local_rot = Rotation.from_quat(rotations.reshape(-1, 4)).as_matrix().reshape(n, j, 3, 3)
    trans = np.broadcast_to(translations_m, (n, j, 3))
    world_rot = np.empty_like(local_rot)
    world_pos = np.empty((n, j, 3))
    levels = skeleton.depth_levels
    world_rot[:, levels[0]] = local_rot[:, levels[0]]
    world_pos[:, levels[0]] = trans[:, levels[0]]
    for idx in levels[1:]:
        par = skeleton.parents[idx]
        world_rot[:, idx] = world_rot[:, par] @ local_rot[:, idx]
        world_pos[:, idx] = world_pos[:, par] + np.einsum("nkab,nkb->nka", world_rot[:, par], trans[:, idx])
    return world_pos


@dataclass(frozen=True)
class Motion:
    """A performance as world joint positions over time.

    positions_m: float[N, J, 3], world joint positions at times ``i / fps``, metres.
    fps: frames per second of ``positions_m``.
    skeleton: the joints ``positions_m`` refers to.
    local: the local transforms ``positions_m`` was computed from, where the
        source has rotations (needed for rotation-slerp re-sampling); None otherwise.
    source: free-form metadata: ``name``, ``format``, ``path``, reader settings.
    kinematic_skeleton: the tree ``local`` drives, when it is not ``skeleton``
        (a canonical motion keeps its source's tree so it can still be slerped).
    joint_weights: float[J, K], this motion's joints as weighted sums of the K
        joints of ``kinematic_skeleton`` (one-hot rows; the pelvis averages the hips).
    """

    positions_m: np.ndarray
    fps: float
    skeleton: Skeleton
    local: LocalPose | None = None
    source: dict = field(default_factory=dict)
    kinematic_skeleton: Skeleton | None = None
    joint_weights: np.ndarray | None = None

    def __post_init__(self):
        pos = np.asarray(self.positions_m, dtype=np.float64)
        if pos.ndim != 3 or pos.shape[1:] != (self.skeleton.num_joints, 3):
            raise ValueError(f"positions_m has shape {pos.shape}, expected [N, {self.skeleton.num_joints}, 3]")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")
        object.__setattr__(self, "positions_m", pos)

    def positions_from_local(self, local: LocalPose) -> np.ndarray:
        """float[M, J, 3]: this motion's joints for other local transforms of its tree (FK, then weights)."""
        pos = forward_kinematics(self.kinematic_skeleton or self.skeleton, local.rotations, local.translations_m)
        if self.joint_weights is None:
            return pos
        return np.einsum("jk,mkc->mjc", self.joint_weights, pos)

    @property
    def num_frames(self) -> int:
        return self.positions_m.shape[0]

    @property
    def times_s(self) -> np.ndarray:
        """float[N]: time of each frame, seconds from the clip start."""
        return np.arange(self.num_frames) / self.fps

    @property
    def duration_s(self) -> float:
        return (self.num_frames - 1) / self.fps

    @property
    def name(self) -> str:
        return str(self.source.get("name", "clip"))

    def window(self, start_s: float, end_s: float) -> "Motion":
        """The frames with ``start_s <= i / fps <= end_s``, re-timed to start at 0 (rotations kept)."""
        times = self.times_s
        keep = np.flatnonzero((times >= start_s - 1e-9) & (times <= end_s + 1e-9))
        if len(keep) < 2:
            raise ClipError(self.source.get("path"), None, f"window [{start_s:g}, {end_s:g}] s holds {len(keep)} frame(s) "
                                                     f"of {self.num_frames} at {self.fps:g} fps; at least 2 are needed")
        sl = slice(int(keep[0]), int(keep[-1]) + 1)
        local = None
        if self.local is not None:
            trans = self.local.translations_m
            local = LocalPose(rotations=self.local.rotations[sl],
                              translations_m=trans[sl] if trans.shape[0] == self.num_frames else trans)
        return replace(self, positions_m=self.positions_m[sl], local=local,
                       source={**self.source, "window_s": [float(start_s), float(end_s)]})

    def joint(self, name: str) -> np.ndarray:
        """float[N, 3]: one joint's trajectory, metres."""
        return self.positions_m[:, self.skeleton.index(name)]

    def bone_lengths_m(self) -> np.ndarray:
        """float[N, B]: length of each (parent, child) bone per frame, metres."""
        b = self.skeleton.bones
        return np.linalg.norm(self.positions_m[:, b[:, 1]] - self.positions_m[:, b[:, 0]], axis=-1)


def motion_from_local(skeleton: Skeleton, local: LocalPose, fps: float, source: dict) -> Motion:
    """Build a Motion by forward kinematics, rejecting non-finite input."""
    path = source.get("path")
    if local.rotations.shape[0] == 0:
        raise ClipError(path, None, "the clip has zero frames")
    if not (np.all(np.isfinite(local.rotations)) and np.all(np.isfinite(local.translations_m))):
        raise ClipError(path, None, "the clip contains NaN or Inf values")
    positions = forward_kinematics(skeleton, local.rotations, local.translations_m)
    return Motion(positions_m=positions, fps=float(fps), skeleton=skeleton, local=local, source=dict(source))
