"""The camera sensor after rendering: exposure, vignetting, shot and read noise, quantisation.

Stages, in order, each switchable on its own (the rig's ``[sensor]`` table, see `bench.rigs`):

1. **exposure**: ``s = exposure_gain * L`` — linear radiance L to the sensor value s
   (1.0 = a full well). Off: gain 1.
2. **vignetting**: ``s *= 1 - strength * (1 - cos^4 theta)`` with theta the angle between a
   pixel's viewing ray (through K^-1, pixel centres at integer coordinates) and the optical
   axis: ``cos theta = 1 / sqrt(1 + x^2 + y^2)`` for normalised coords (x, y). Needs the camera.
3. **shot noise**: electrons ``e ~ Poisson(s * full_well_e)`` (s clipped at 0 first).
4. **read noise**: ``e += Normal(0, read_noise_e^2)``.
   The value is ``e / full_well_e`` again.
5. **quantisation**: clip to [0, 1], round to ``2^bits - 1`` levels: ``round(v (2^bits-1)) / (2^bits-1)``.

Noise model (heteroscedastic, output units, before quantisation): for a noise-free signal
s >= 0 (after stages 1–2)::

    variance(s) = s / full_well_e                  (shot, if on)
                + (read_noise_e / full_well_e)^2   (read, if on)

Quantisation adds about ``step^2 / 12`` with ``step = 1 / (2^bits - 1)`` and clips; `variance`
leaves it out. Randomness comes only from the ``rng`` passed to `SensorModel.apply`, so a
seeded generator (``bench.seeding.rng_for(seed, clip, camera, "sensor")``) gives the same bytes.
"""

from __future__ import annotations

from dataclasses import asdict, fields
from typing import Any

import numpy as np
from pydantic.dataclasses import dataclass

from ..config import _CONFIG, RigSpec, SensorSettings


@dataclass(frozen=True, config=_CONFIG)
class SensorModel(SensorSettings):
    """The sensor model: a rig's `bench.config.SensorSettings` (validated there, defaults there;
    units in the module docstring) and what they do to an image."""

    @classmethod
    def from_rig(cls, rig: RigSpec) -> SensorModel:
        """The rig's ``[sensor]`` table (already validated by `bench.config.load_rig`)."""
        return cls(**asdict(rig.sensor))

    @classmethod
    def disabled(cls) -> SensorModel:
        """Every stage off: `apply` returns its input (as float32)."""
        return cls(exposure=False, vignetting=False, shot_noise=False, read_noise=False, quantization=False)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    # ---- the model -------------------------------------------------------------------------

    @property
    def levels(self) -> int:
        """Largest quantised code, ``2^bits - 1``."""
        return 2**self.bits - 1

    def variance(self, signal: float | np.ndarray) -> float | np.ndarray:
        """Predicted per-pixel noise variance in output units for noise-free sensor value(s)
        ``signal`` (after exposure and vignetting), before quantisation."""
        s = np.maximum(np.asarray(signal, dtype=np.float64), 0.0)
        var = np.zeros_like(s)
        if self.shot_noise:
            var = var + s / self.full_well_e
        if self.read_noise:
            var = var + (self.read_noise_e / self.full_well_e) ** 2
        return float(var) if var.ndim == 0 else var

    def vignetting_factor(self, camera) -> np.ndarray:
        """float32[H, W] relative illumination ``1 - strength (1 - cos^4 theta)`` from camera.K."""
        v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(np.float64)
        xy = camera.pixels_to_normalized(np.stack([u, v], axis=-1))
        cos2 = 1.0 / (1.0 + (xy**2).sum(axis=-1))
        return (1.0 - self.vignetting_strength * (1.0 - cos2 * cos2)).astype(np.float32)

    def apply(self, rgb_linear: np.ndarray, rng: np.random.Generator, camera=None) -> np.ndarray:
        """float32[H, W, 3] linear radiance -> float32[H, W, 3] sensor values (see the module docstring).

        ``camera`` (a `bench.camera.Camera` of size W x H) is needed only with vignetting on.
        """
        img = np.asarray(rgb_linear, dtype=np.float64)
        if img.ndim != 3 or img.shape[-1] != 3:
            raise ValueError(f"rgb_linear must be [H, W, 3], got shape {img.shape}")
        if self.exposure:
            img = img * self.exposure_gain
        if self.vignetting:
            if camera is None:
                raise ValueError("vignetting needs the camera (its K)")
            if (camera.height_px, camera.width_px) != img.shape[:2]:
                raise ValueError(
                    f"camera {camera.name!r} is {camera.width_px}x{camera.height_px} px, "
                    f"the image is {img.shape[1]}x{img.shape[0]}"
                )
            img = img * self.vignetting_factor(camera)[..., None]
        if self.shot_noise or self.read_noise:
            electrons = np.maximum(img, 0.0) * self.full_well_e if self.shot_noise else img * self.full_well_e
            if self.shot_noise:
                electrons = rng.poisson(electrons).astype(np.float64)
            if self.read_noise:
                electrons = electrons + rng.normal(0.0, self.read_noise_e, size=electrons.shape)
            img = electrons / self.full_well_e
        if self.quantization:
            img = np.round(np.clip(img, 0.0, 1.0) * self.levels) / self.levels
        return img.astype(np.float32)
