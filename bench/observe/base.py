"""The observer interface: a dataset in, `Observations` out (DESIGN.md's ``Observer`` row).

An observer author subclasses `Observer`, sets its class attributes and implements `observe`:

- ``name``: the registry name (the ``observer`` column of result rows);
- ``version``: bump it when its observations change for the same input (result and detector rows
  carry it; it keys the observation cache);
- ``needs``: ``"frames"`` for a detector, which sees only what a camera delivers — the dataset
  folder's ``calibration.json`` and its rendered ``frames/<cam>/<frame>.exr`` (a `FrameSource`),
  never ``gt.npz``; ``"truth"`` for an oracle, which observes the ground truth (a `TruthSource`);
- ``Settings``: its settings, a frozen dataclass (`bench.config.settings_dataclass`: unknown keys
  are errors, types strict); an instance is ``observer.settings``.
- ``keypoint_set`` / ``keypoints``: what its 2D points are defined as, so each is scored against
  the truth of the same definition: ``"canonical"`` (the rig's joint centres,
  `bench.motion.CANONICAL_JOINTS`; the oracle), ``"led"`` (the LED marker centres, one per
  canonical joint; the marker detector) or ``"coco17"`` (COCO-17 surface keypoints,
  `bench.body.keypoints.COCO_KEYPOINTS`, e.g. MediaPipe's landmarks: truth from
  `bench.body.performer.filmed_coco_keypoints`). ``keypoints`` lists the names in that set.

``observe(source, seed)`` returns `Observations` in the canonical joint order
(`bench.motion.CANONICAL_JOINTS`) and the calibration's camera order: ``uv_px[F, C, J, 2]`` px,
NaN where a joint is not seen; ``d_px[F, C, J]`` px, the half-width of its uncertainty box (seed
eq. 1), NaN where not seen, >= 0 elsewhere; ``confidence[F, C, J]`` in [0, 1], 0 where not seen.
Randomness comes from ``seed`` only (`bench.seeding.rng_for`): the same input and seed give the
same arrays. ``mocapbench check-observer`` checks all of this.

Two optional hooks: ``task_rig`` (the calibration a method is handed: the true one, unless the
observer models calibration error) and ``quality`` (detector-quality figures against the truth,
computed by the runner, never by ``observe``). Observers are found in the entry-point group
``mocapbench.observers`` (`bench.observe.registry`).
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np

from ..calibration import load_calibration_json
from ..camera import Rig
from ..config import MarkerDetectorSettings, OracleConfig, observer_label, settings_dataclass
from ..errors import InputError
from ..motion.canonical import CANONICAL_JOINTS
from ..motion.core import Skeleton
from .oracle import Observations

if TYPE_CHECKING:
    from ..dataset import Dataset
    from ..render.exr import ExrFrame

Needs = Literal["frames", "truth"]
#: What an observer's 2D points are defined as (module docstring).
KeypointSet = Literal["canonical", "led", "coco17"]


@settings_dataclass
class NoSettings:
    """The settings of an observer that has none."""


@dataclass(frozen=True)
class FrameSource:
    """What a frame observer may read: a rendered dataset's calibration and frames, nothing else.

    folder: the dataset folder; rig: its ``calibration.json`` (cameras in order, the axis C of the
    observations); frame_paths: per camera, its ``frames/<cam>/*.exr`` in frame order (every
    camera has the same count). Each EXR holds linear RGB, depth ``Z`` (m) and the part-id
    channel ``id`` (`bench.render.exr`); a detector modelled on a real camera reads the RGB only.
    """

    folder: Path
    rig: Rig
    frame_paths: tuple[tuple[Path, ...], ...]

    @classmethod
    def from_folder(cls, folder: str | Path) -> FrameSource:
        """The frames and calibration of a rendered dataset folder (InputError naming what is missing)."""
        folder = Path(folder)
        rig = load_calibration_json(folder / "calibration.json")
        paths = tuple(tuple(sorted((folder / "frames" / cam.name).glob("*.exr"))) for cam in rig)
        for cam, cam_paths in zip(rig, paths):
            if not cam_paths:
                raise InputError(folder, f"frames/{cam.name}", "no *.exr frames (not a rendered dataset?)")
        counts = {len(p) for p in paths}
        if len(counts) != 1:
            raise InputError(folder, "frames", f"cameras have different frame counts {[len(p) for p in paths]}")
        return cls(folder, rig, paths)

    @property
    def num_frames(self) -> int:
        return len(self.frame_paths[0])

    @property
    def camera_names(self) -> tuple[str, ...]:
        return tuple(self.rig.names)

    def read(self, camera: int, frame: int) -> ExrFrame:
        """One camera-frame: ``rgb`` float32[H, W, 3] linear, ``depth_m``, ``part_id``, ``header``."""
        from ..render.exr import read_exr

        return read_exr(self.frame_paths[camera][frame])

    def times_s(self) -> np.ndarray:
        """float[F] each frame's mid-exposure time (first camera's EXR headers), s."""
        return np.array([float(np.ravel(self.read(0, f).header["time_s"])[0]) for f in range(self.num_frames)])


@dataclass(frozen=True, eq=False)
class TruthSource:
    """What an oracle observes: the ground truth of a dataset.

    clip: name (seeds the oracle's random streams); rig: the true cameras; skeleton: canonical;
    times_s: float[F] mid-exposure times, s; positions_m: float[F, J, 3] joints at those times, m.
    """

    clip: str
    rig: Rig
    skeleton: Skeleton
    times_s: np.ndarray
    positions_m: np.ndarray

    @classmethod
    def from_dataset(cls, dataset: Dataset) -> TruthSource:
        return cls(dataset.clip, dataset.rig, dataset.skeleton, dataset.times_s, dataset.positions_m)


class Observer:
    """Base class of every observer: set the class attributes, implement `observe` (module docstring)."""

    name: ClassVar[str] = ""
    version: ClassVar[str] = "1"
    needs: ClassVar[Needs] = "frames"
    Settings: ClassVar[type] = NoSettings
    keypoint_set: ClassVar[KeypointSet] = "canonical"
    keypoints: ClassVar[tuple[str, ...]] = CANONICAL_JOINTS

    def __init__(self, settings: Any = None):
        if settings is None:
            settings = self.Settings()
        if not isinstance(settings, self.Settings):
            raise TypeError(
                f"{type(self).__name__} takes {self.Settings.__name__} settings, got {type(settings).__name__}"
            )
        self.settings = settings

    def settings_dict(self) -> dict:
        """Every setting by name (what keys the observation cache)."""
        return {f.name: getattr(self.settings, f.name) for f in fields(self.settings)}

    @property
    def label(self) -> str:
        """The name in result tables: ``name``, or ``name(key=value, ...)`` with the settings that
        differ from the defaults."""
        default = self.Settings()
        changed = {k: v for k, v in self.settings_dict().items() if getattr(default, k) != v}
        return observer_label(self.name, changed)

    def observe(self, source: FrameSource | TruthSource, seed: int) -> Observations:  # pragma: no cover - interface
        raise NotImplementedError

    def task_rig(self, rig: Rig, seed: int, clip: str) -> Rig:
        """The calibration handed to a method (default: the true one)."""
        return rig

    def quality(self, observations: Observations, dataset: Dataset) -> dict | None:
        """Detector-quality figures of `observations` against `dataset`'s truth (the runner calls it,
        after `observe`): by default those of `bench.observe.markers.marker_quality` without its
        marker-specific pixel visibility (per-joint px error, miss and false-report rates against
        the capsule visibility, identity swaps, error along and across the motion). None: no figures."""
        from .markers import marker_quality

        return marker_quality(observations, dataset, pixel_visibility=False)

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.label} v{self.version}>"


# --------------------------------------------------------------------------- the shipped observers


class OracleObserver(Observer):
    """The seed's eq. 1 boxes on the ground truth (`bench.observe.oracle`); its settings are a
    preset's ``[observer]`` levels. It hands methods the calibration perturbed by its settings."""

    name = "oracle"
    version = "1"
    needs = "truth"
    Settings = OracleConfig
    keypoint_set = "canonical"  # the truth's own joints

    def observe(self, source: TruthSource, seed: int) -> Observations:
        from .oracle import observe_positions

        return observe_positions(
            source.positions_m, source.times_s, source.rig, source.skeleton, self.settings, seed, source.clip
        ).observations

    def task_rig(self, rig: Rig, seed: int, clip: str) -> Rig:
        from .oracle import perturb_rig

        return perturb_rig(rig, self.settings, seed, clip)

    def quality(self, observations: Observations, dataset: Dataset) -> dict | None:
        return None  # the truth's own projections, boxed: no detector to judge


class MarkerObserver(Observer):
    """The marker detector (`bench.observe.markers`): the RGB frames' coloured LED markers."""

    name = "markers"
    version = "1"
    needs = "frames"
    Settings = MarkerDetectorSettings
    keypoint_set = "led"  # one LED centred on each canonical joint

    def observe(self, source: FrameSource, seed: int) -> Observations:
        from .markers import detect_dataset

        return detect_dataset(source.folder, self.settings)  # deterministic: no random draws

    def quality(self, observations: Observations, dataset: Dataset) -> dict | None:
        from .markers import marker_quality

        return marker_quality(observations, dataset)  # with the render's own marker visibility
