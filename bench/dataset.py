"""Datasets on disk, cache keys and the cache folder.

A dataset is one clip filmed by one framed rig. Its folder holds (DESIGN.md):

- ``calibration.json`` — the true rig (bench.camera JSON schema);
- ``gt.npz`` — ``times_s[F]`` (mid-exposure, s), ``positions_m[F, J, 3]`` canonical joints at those
  times, ``uv_px[F, C, J, 2]`` exact projections, ``visible[F, C, J]`` (in the image and not behind
  the body), ``contacts[F, 4]`` foot contacts (FOOT_JOINTS order), ``offsets_m[J, 3]`` canonical rest
  offsets, ``bone_lengths_m[B]``, ``fps``;
- ``frames/<cam>/<frame>.exr`` — rendered images, once the renderer writes them;
- ``manifest.json`` — the settings, package versions and a SHA-256 per file.

Every dataset lives under the cache (``$MOCAPBENCH_CACHE``, default ``.mocapbench/``) in a folder
named by the content key of its inputs, and is written to a temporary folder renamed into place,
so a dataset folder is either complete or absent.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .atomic import atomic_path, atomic_write_text
from .camera import Rig, load_calibration_json, save_calibration_json
from .motion import CANONICAL_JOINTS, CANONICAL_PARENTS, Skeleton, positions_at, to_canonical
from .motion.catalog import ClipRef
from .motion.contacts import foot_contacts
from .observe.oracle import bone_radii_m, frame_times_s, occluded_by_capsules
from .rigs import RigSpec, frame_rig

ENV_CACHE = "MOCAPBENCH_CACHE"
#: Bump when the dataset contents change for the same inputs (invalidates the cache).
DATASET_VERSION = "1"


def cache_dir(path: str | Path | None = None) -> Path:
    """The cache folder: `path`, else $MOCAPBENCH_CACHE, else ``.mocapbench/``."""
    return Path(path or os.environ.get(ENV_CACHE) or ".mocapbench")


def content_key(*parts) -> str:
    """A short stable key (hex SHA-256 prefix) of JSON-serialisable parts."""
    blob = json.dumps(parts, sort_keys=True, separators=(",", ":"), default=str).encode()
    return hashlib.sha256(blob).hexdigest()[:16]


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class Dataset:
    """A loaded dataset (units in the names; see the module docstring for the files)."""

    path: Path
    key: str
    clip: str
    rig_name: str
    rig: Rig
    fps: float
    times_s: np.ndarray
    positions_m: np.ndarray
    uv_px: np.ndarray
    visible: np.ndarray
    contacts: np.ndarray
    skeleton: Skeleton
    bone_lengths_m: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.times_s.shape[0])


def dataset_key(clip: ClipRef, rig: RigSpec) -> str:
    """Content key of a dataset's inputs: the clip file and window, the rig file and overrides, the code version."""
    parts = ["dataset", DATASET_VERSION, clip.name, clip.source, file_sha256(clip.path),
             rig.name, file_sha256(rig.path), [c.__dict__ for c in rig.cameras]]
    if clip.window_s is not None:  # whole clips keep the keys they had
        parts.append(["window_s", list(clip.window_s)])
    return content_key(*parts)


def _write_atomic_dir(final: Path, fill) -> None:
    """Create `final` by filling a temporary sibling folder and renaming it into place."""
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
    try:
        fill(tmp)
        try:
            os.rename(tmp, final)
        except OSError:  # another process finished the same dataset first: keep theirs
            if not (final / "manifest.json").exists():
                raise
            shutil.rmtree(tmp, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def build_dataset(clip: ClipRef, rig_spec: RigSpec, cache: str | Path | None = None) -> Dataset:
    """The dataset of `clip` filmed by `rig_spec` (auto-framed), from the cache or built into it."""
    key = dataset_key(clip, rig_spec)
    folder = cache_dir(cache) / "datasets" / f"{clip.name}-{rig_spec.name}-{key}"
    if not (folder / "manifest.json").exists():
        motion = to_canonical(clip.load())
        rig = frame_rig(rig_spec, motion)

        def fill(tmp: Path):
            frames = write_ground_truth(tmp, motion, rig)
            manifest = {
                "kind": "dataset", "key": key, "clip": clip.name, "clip_path": str(clip.path),
                "rig": rig_spec.name, "rig_path": str(rig_spec.path), "frames": frames,
                "cameras": list(rig.names), "versions": {"mocapbench": __version__, "dataset": DATASET_VERSION},
                "files": {name: file_sha256(tmp / name) for name in ("calibration.json", "gt.npz")},
            }
            atomic_write_text(tmp / "manifest.json", json.dumps(manifest, indent=2, sort_keys=True) + "\n")

        _write_atomic_dir(folder, fill)
    return load_dataset(folder)


def write_ground_truth(folder: Path, motion, rig: Rig) -> int:
    """Write calibration.json and gt.npz of `motion` (canonical) filmed by `rig` into `folder`,
    atomically; returns the number of frames. Frame i's ground truth is the pose at
    mid-exposure, slerped from the clip; contacts are the clip's at the nearest clip frame."""
    cam0 = rig[0]
    times = frame_times_s(motion, cam0.fps, cam0.exposure_s)
    positions = positions_at(motion, times)
    uv = rig.project(positions).transpose(1, 0, 2, 3)  # [F, C, J, 2]
    in_image = np.stack([cam.in_image(uv[:, c]) for c, cam in enumerate(rig)], axis=1)
    centres = np.stack([cam.center_m for cam in rig])
    hidden = occluded_by_capsules(centres, positions, motion.skeleton, bone_radii_m(motion.skeleton))
    nearest = np.clip(np.round(times * motion.fps).astype(int), 0, motion.num_frames - 1)
    save_calibration_json(rig, folder / "calibration.json")
    save_npz_atomic(folder / "gt.npz", times_s=times, positions_m=positions, uv_px=uv, visible=in_image & ~hidden,
                    contacts=foot_contacts(motion).contact[nearest], offsets_m=motion.skeleton.offsets_m,
                    bone_lengths_m=np.median(motion.bone_lengths_m(), axis=0), fps=np.array(cam0.fps))
    return int(times.shape[0])


def load_dataset(folder: str | Path) -> Dataset:
    """Read a dataset folder written by `build_dataset`."""
    folder = Path(folder)
    manifest = json.loads((folder / "manifest.json").read_text())
    rig = load_calibration_json(folder / "calibration.json")
    with np.load(folder / "gt.npz", allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    skeleton = Skeleton(CANONICAL_JOINTS, CANONICAL_PARENTS, arrays["offsets_m"])
    return Dataset(path=folder, key=manifest["key"], clip=manifest["clip"], rig_name=manifest["rig"], rig=rig,
                   fps=float(arrays["fps"]), times_s=arrays["times_s"], positions_m=arrays["positions_m"],
                   uv_px=arrays["uv_px"], visible=arrays["visible"], contacts=arrays["contacts"],
                   skeleton=skeleton, bone_lengths_m=arrays["bone_lengths_m"])


def save_npz_atomic(path: str | Path, **arrays) -> Path:
    """np.savez_compressed to `path`, atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
    return Path(path)
