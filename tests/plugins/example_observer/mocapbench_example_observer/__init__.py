"""An external observer: each joint at the centroid of its marker's pixels, plus seeded noise.

It reads the part-id channel (``id``) of every rendered frame (`bench.observe.FrameSource`):
joint j is seen where at least ``min_pixels`` pixels carry its marker's part id, reported at
their centroid plus Gaussian noise of ``sigma_px`` (drawn per seed and camera), with the box
half-width ``d_px`` = the marker's apparent radius plus 3 sigma and a confidence that grows with
the marker's visible area. It never opens gt.npz.
"""

from typing import Annotated

import numpy as np
from pydantic import Field

from bench.body import BodyModel
from bench.config import Int, NonNegative, settings_dataclass
from bench.motion import CANONICAL_JOINTS
from bench.motion.canonical import canonical_skeleton
from bench.observe import Observations, Observer
from bench.seeding import rng_for


@settings_dataclass
class NoisyCentroidSettings:
    sigma_px: NonNegative = 0.5  # noise added to each centroid, px
    min_pixels: Annotated[Int, Field(ge=1)] = 1  # least marker pixels for a joint to be seen


class NoisyCentroid(Observer):
    name = "noisy-centroid"
    version = "1"
    needs = "frames"
    Settings = NoisyCentroidSettings

    def observe(self, source, seed):
        s = self.settings
        body = BodyModel(canonical_skeleton(), marker_radius_factor=1.0)  # the part ids only
        ids = body.marker_part_ids.astype(np.int64)  # [J], in joint order
        f_n, c_n, j_n = source.num_frames, len(source.rig), len(CANONICAL_JOINTS)
        uv = np.full((f_n, c_n, j_n, 2), np.nan)
        d = np.full((f_n, c_n, j_n), np.nan)
        confidence = np.zeros((f_n, c_n, j_n))
        times = np.zeros(f_n)
        for c, cam in enumerate(source.rig):
            rng = rng_for(seed, "noisy-centroid", cam.name)
            for f in range(f_n):
                frame = source.read(c, f)
                if c == 0:
                    times[f] = float(np.ravel(frame.header["time_s"])[0])
                part = frame.part_id.astype(np.int64)
                rows, cols = np.nonzero(np.isin(part, ids))
                which = np.searchsorted(np.sort(ids), part[rows, cols])
                joint = np.argsort(ids)[which]
                count = np.bincount(joint, minlength=j_n)
                seen = count >= s.min_pixels
                n = np.maximum(count, 1)
                centre = np.stack([np.bincount(joint, cols, j_n) / n, np.bincount(joint, rows, j_n) / n], axis=-1)
                noise = rng.normal(scale=s.sigma_px, size=(j_n, 2)) if s.sigma_px > 0 else np.zeros((j_n, 2))
                uv[f, c, seen] = (centre + noise)[seen]
                d[f, c, seen] = np.sqrt(count[seen] / np.pi) + 3 * s.sigma_px
                confidence[f, c, seen] = count[seen] / (count[seen] + 4.0)
        return Observations(
            uv_px=uv,
            d_px=d,
            confidence=confidence,
            occluded=~np.isfinite(uv[..., 0]),
            times_s=times,
            camera_names=tuple(source.rig.names),
            joint_names=tuple(CANONICAL_JOINTS),
            noise_px=s.sigma_px,
        )
