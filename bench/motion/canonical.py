"""The canonical evaluation skeleton and the mapping from each source onto it.

Every metric, observer and method works on these joints, in this order:

====  ==============  ======================================================================
 idx  joint           DeepMimic (pybullet humanoid)   CMU ASF-style BVH    CMU cgspeed BVH
====  ==============  ======================================================================
   0  pelvis          mid-point of the two hips (all sources, so root alignment means the same)
   1  spine           chest (waist joint)             Chest                Spine
   2  neck            neck                            Neck                 Neck
   3  head            head_top *                      Head_End (top)       Head_End
   4  left_hip        left_hip                        LeftHip              LeftUpLeg
   5  left_knee       left_knee                       LeftKnee             LeftLeg
   6  left_ankle      left_ankle                      LeftAnkle            LeftFoot
   7  left_toe        left_toe *                      LeftToe_End (tip)    LeftToeBase_End
   8-11 right_hip .. right_toe: as the left side with Right / right_
  12  left_shoulder   left_shoulder                   LeftShoulder         LeftArm
  13  left_elbow      left_elbow                      LeftElbow            LeftForeArm
  14  left_wrist      left_wrist                      LeftWrist            LeftHand
  15-17 right_shoulder .. right_wrist: as the left side
====  ==============  ======================================================================

``*`` DeepMimic has no toe or head-top joint; the reader derives them from the
body geometry in humanoid.urdf: the toe is the front-bottom centre of the foot
box, the head top the top of the head sphere (see ``bench.motion.deepmimic``).
``X_End`` is the BVH ``End Site`` below joint X: the toe is the tip of the foot
and the head joint is the top of the head in every source. A DeepMimic clip
exported as BVH (`bench.motion.bvh.write_bvh`) has its leaves as End Sites, read
back as ``neck_End`` (head top), ``{s}_elbow_End`` (wrist), ``{s}_ankle_End`` (toe).

Note: the issue text calls this a 17-joint set but lists 18 names (four on the
axis, seven per side); we keep all 18 named joints — toes are needed for
foot-slide and the head top for the head.
"""

from __future__ import annotations

import numpy as np

from .core import ClipError, Motion, Skeleton

CANONICAL_JOINTS: tuple[str, ...] = (
    "pelvis",
    "spine",
    "neck",
    "head",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
)
CANONICAL_PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 6, 0, 8, 9, 10, 2, 12, 13, 2, 15, 16])

#: Joint groups the metrics report on (indices into CANONICAL_JOINTS).
JOINT_GROUPS: dict[str, tuple[int, ...]] = {
    "all": tuple(range(len(CANONICAL_JOINTS))),
    "torso": (0, 1, 2, 3),
    "legs": (4, 5, 6, 7, 8, 9, 10, 11),
    "arms": (12, 13, 14, 15, 16, 17),
}

#: Foot joints for contacts and foot-slide: (left ankle, left toe, right ankle, right toe).
FOOT_JOINTS: tuple[str, ...] = ("left_ankle", "left_toe", "right_ankle", "right_toe")

# Source joint names per canonical joint, first match wins. "{S}" is Left/Right
# (BVH) and "{s}" left/right (DeepMimic).
_ALIASES: dict[str, tuple[str, ...]] = {
    "spine": ("chest", "Chest", "Spine"),
    "neck": ("neck", "Neck"),
    "head": ("head_top", "Head_End", "neck_End"),
    "hip": ("{s}_hip", "{S}Hip", "{S}UpLeg"),
    "knee": ("{s}_knee", "{S}Knee", "{S}Leg"),
    "ankle": ("{s}_ankle", "{S}Ankle", "{S}Foot"),
    "toe": ("{s}_toe", "{S}Toe_End", "{S}ToeBase_End", "{S}Toe", "{s}_ankle_End"),
    "shoulder": ("{s}_shoulder", "{S}Arm", "{S}Shoulder"),  # cgspeed's {S}Shoulder is the collar
    "elbow": ("{s}_elbow", "{S}Elbow", "{S}ForeArm"),
    "wrist": ("{s}_wrist", "{S}Wrist", "{S}Hand", "{s}_elbow_End"),
}


def canonical_source_indices(skeleton: Skeleton, path=None) -> np.ndarray:
    """int[18]: source joint index per canonical joint (pelvis: -1, derived).

    Raises ClipError naming the canonical joint that no source name matches.
    """
    names = {n: i for i, n in enumerate(skeleton.joint_names)}
    out = np.full(len(CANONICAL_JOINTS), -1)
    for k, joint in enumerate(CANONICAL_JOINTS[1:], start=1):
        side, _, part = joint.partition("_") if "_" in joint else ("", "", joint)
        candidates = [a.format(s=side, S=side.capitalize()) for a in _ALIASES[part]]
        hit = next((names[c] for c in candidates if c in names), None)
        if hit is None:
            raise ClipError(path, None, f"no source joint for canonical '{joint}' (looked for {', '.join(candidates)})")
        out[k] = hit
    return out


def canonical_skeleton() -> Skeleton:
    """The canonical tree with zero offsets (a clip's own comes from `to_canonical`)."""
    return Skeleton(CANONICAL_JOINTS, CANONICAL_PARENTS, np.zeros((len(CANONICAL_JOINTS), 3)))


def canonical_weights(skeleton: Skeleton, path=None) -> np.ndarray:
    """float[18, K]: each canonical joint as a weighted sum of the source's K joints
    (one-hot rows; the pelvis is half of each hip)."""
    idx = canonical_source_indices(skeleton, path)
    weights = np.zeros((len(CANONICAL_JOINTS), skeleton.num_joints))
    weights[np.arange(1, len(idx)), idx[1:]] = 1.0
    weights[0, idx[[4, 8]]] = 0.5  # pelvis = mid-hips
    return weights


def to_canonical(motion: Motion) -> Motion:
    """The motion on the canonical 18-joint skeleton.

    The skeleton's rest offsets come from the source's rest pose, so bone
    lengths are the performer's own. Where the source has local rotations the
    result keeps them (with the source tree and the joint weights), so it can
    still be re-sampled by slerp.
    """
    if motion.skeleton.joint_names == CANONICAL_JOINTS:
        return motion
    weights = canonical_weights(motion.skeleton, motion.source.get("path"))
    rest = weights @ motion.skeleton.rest_positions_m()
    offsets = rest - np.where(CANONICAL_PARENTS[:, None] >= 0, rest[np.maximum(CANONICAL_PARENTS, 0)], 0.0)
    skeleton = Skeleton(CANONICAL_JOINTS, CANONICAL_PARENTS, offsets)
    names = motion.skeleton.joint_names
    source = dict(motion.source, canonical_from=["mid-hips"] + [names[int(np.argmax(w))] for w in weights[1:]])
    return Motion(
        positions_m=np.einsum("jk,nkc->njc", weights, motion.positions_m),
        fps=motion.fps,
        skeleton=skeleton,
        local=motion.local,
        source=source,
        kinematic_skeleton=motion.kinematic_skeleton or motion.skeleton,
        joint_weights=weights if motion.joint_weights is None else weights @ motion.joint_weights,
    )
