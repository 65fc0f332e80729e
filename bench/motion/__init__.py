"""Skeletons, motions, readers, re-sampling, foot contacts and the clip catalog."""

from .canonical import CANONICAL_JOINTS, CANONICAL_PARENTS, FOOT_JOINTS, JOINT_GROUPS, to_canonical
from .core import ClipError, LocalPose, Motion, Skeleton, forward_kinematics
from .resample import frame_times_s, positions_at, resample

__all__ = [
    "CANONICAL_JOINTS",
    "CANONICAL_PARENTS",
    "FOOT_JOINTS",
    "JOINT_GROUPS",
    "ClipError",
    "LocalPose",
    "Motion",
    "Skeleton",
    "forward_kinematics",
    "frame_times_s",
    "positions_at",
    "resample",
    "to_canonical",
]
