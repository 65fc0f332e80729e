"""The `Observations` contract (docs/design.md): what a tracker reports, per frame, camera and joint.
numpy only, so the worker of a method's own environment (`bench.env_task`) reads the same class.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .atomic import atomic_path


@dataclass(frozen=True, eq=False)
class Observations:
    """What a tracker reports: the `Observations` contract of DESIGN.md.

    uv_px: float[F, C, J, 2] reported joint positions, px; NaN = not seen.
    d_px: float[F, C, J] half-width of the uncertainty box (seed eq. 1), px; NaN where not seen.
    confidence: float[F, C, J] in [0, 1]; 0 where not seen.
    occluded: bool[F, C, J] the joint is self-occluded in that view (reported or not, per mode).
    times_s: float[F] time of each frame's observation (mid-exposure), s.
    camera_names: C names (the rig's order); joint_names: J names.
    noise_px: standard deviation of the Gaussian noise added before boxing, px (0 = eq. 1 holds exactly).
    """

    uv_px: np.ndarray
    d_px: np.ndarray
    confidence: np.ndarray
    occluded: np.ndarray
    times_s: np.ndarray
    camera_names: tuple[str, ...]
    joint_names: tuple[str, ...]
    noise_px: float = 0.0

    def __post_init__(self):
        uv = np.asarray(self.uv_px, dtype=np.float64)
        if uv.ndim != 4 or uv.shape[-1] != 2:
            raise ValueError(f"uv_px must be [F, C, J, 2], got {uv.shape}")
        f, c, j = uv.shape[:3]
        for name, dtype in (("d_px", np.float64), ("confidence", np.float64), ("occluded", bool)):
            arr = np.asarray(getattr(self, name), dtype=dtype)
            if arr.shape != (f, c, j):
                raise ValueError(f"{name} must be [{f}, {c}, {j}], got {arr.shape}")
            object.__setattr__(self, name, arr)
        times = np.asarray(self.times_s, dtype=np.float64)
        if times.shape != (f,):
            raise ValueError(f"times_s must be [{f}], got {times.shape}")
        if len(self.camera_names) != c or len(self.joint_names) != j:
            raise ValueError(
                f"{len(self.camera_names)} camera / {len(self.joint_names)} joint names for {c} cameras / {j} joints"
            )
        object.__setattr__(self, "uv_px", uv)
        object.__setattr__(self, "times_s", times)
        object.__setattr__(self, "camera_names", tuple(self.camera_names))
        object.__setattr__(self, "joint_names", tuple(self.joint_names))

    @property
    def visible(self) -> np.ndarray:
        """bool[F, C, J]: the joint was reported (uv is finite)."""
        return np.isfinite(self.uv_px[..., 0])

    @property
    def num_frames(self) -> int:
        return self.uv_px.shape[0]

    def save_npz(self, path: str | Path, compressed: bool = True) -> Path:
        """Write as an .npz (compressed unless told: a task folder, read once right away, is not),
        atomically."""
        path = Path(path)
        save = np.savez_compressed if compressed else np.savez
        with atomic_path(path) as tmp:
            with open(tmp, "wb") as fh:
                save(
                    fh,
                    uv_px=self.uv_px,
                    d_px=self.d_px,
                    confidence=self.confidence,
                    occluded=self.occluded,
                    times_s=self.times_s,
                    camera_names=np.array(self.camera_names),
                    joint_names=np.array(self.joint_names),
                    noise_px=np.array(self.noise_px),
                )
        return path

    @classmethod
    def load_npz(cls, path: str | Path) -> Observations:
        """Read a file `save_npz` wrote. A truncated, unreadable or incomplete file raises
        `bench.atomic.CorruptFileError` (an `InputError`) naming it; a missing one FileNotFoundError."""
        import zipfile
        import zlib

        from .atomic import CorruptFileError

        try:
            with np.load(path, allow_pickle=False) as z:
                return cls(
                    uv_px=z["uv_px"],
                    d_px=z["d_px"],
                    confidence=z["confidence"],
                    occluded=z["occluded"],
                    times_s=z["times_s"],
                    camera_names=tuple(str(s) for s in z["camera_names"]),
                    joint_names=tuple(str(s) for s in z["joint_names"]),
                    noise_px=float(z["noise_px"]),
                )
        except FileNotFoundError:
            raise
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise CorruptFileError(path, None, f"unreadable observations ({type(exc).__name__}: {exc})") from None
