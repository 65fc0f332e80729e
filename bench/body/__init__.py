"""What is filmed: the body the renderer draws and the observers reason about.

Below render and observe (DESIGN.md): imports only bench.errors/atomic/seeding,
bench.motion and bench.camera.

- `bench.body.capsules`: one capsule per bone — radii (`DEFAULT_CAPSULE_RADII_M`,
  `bone_radii_m`), `segment_segment_distance` and the self-occlusion test
  `occluded_by_capsules` (the oracle's and the ground truth's visibility).
- `bench.body.markers`: the LED marker per joint and its colour (`marker_hues_deg`,
  `marker_colors`, `MARKER_HUES_DEG`).
- `bench.body.model`: `BodyModel`, the triangle meshes of those capsules, head, feet and
  markers for a pose (what the render backends draw), and its `Part` list.
- `bench.body.human`: MakeHuman's skinned body on the CMU rig (`load_human`, `build_human`).
- `bench.body.shape`: MakeHuman macro shapes (`MacroShape`) applied to base.obj.
- `bench.body.performers`: the performers of ``scenes/performers.toml`` (`load_performer`,
  `performer_body`, `measured_height_m`).
- `bench.body.keypoints`: COCO-17 keypoints regressed from the skinned mesh (`coco_keypoints_m`).
- `bench.body.performer`: the human as render parts (`HumanModel`, `make_body`) and the joints it
  shows (`filmed_joints`, `filmed_motion`, `filmed_coco_keypoints`).
"""

from .capsules import DEFAULT_CAPSULE_RADII_M, bone_radii_m, occluded_by_capsules, segment_segment_distance
from .markers import MARKER_HUES_DEG, marker_colors, marker_hues_deg
from .model import BodyModel, Part

__all__ = [
    "BodyModel",
    "DEFAULT_CAPSULE_RADII_M",
    "MARKER_HUES_DEG",
    "Part",
    "bone_radii_m",
    "marker_colors",
    "marker_hues_deg",
    "occluded_by_capsules",
    "segment_segment_distance",
]
