"""Render configurations side by side: speed, image quality and the detectors' error
(``mocapbench perf --render-configs``).

Each configuration renders the same window of the walk through mono-front at 320x240 (the
leaderboard's cameras), the sensor off (the levers change the path-traced image; the sensor model
is applied after them alike), with a 1-frame warm-up first (kernel compilation is not a
configuration's price). Against a reference of the same body, pose and sub-frame times traced at
`REFERENCE_SPP` samples per pixel it reports:

- **ms per camera-frame**: the render stage's own time per frame (`render_frames`' ``render_s``:
  posing, tracing, denoising and the EXR and PNG writes; the scene's set-up excluded);
- **PSNR (dB) and SSIM** of the 8-bit sRGB preview (`to_preview`), SSIM on luma with Wang et al.'s
  Gaussian window (sigma 1.5 px, K1 = 0.01, K2 = 0.03);
- **the detector's shift**: the body's own detector (LED markers on the capsules, MediaPipe on the
  human) run on the configuration's frames and on the reference's, the distance between the two
  detections of each keypoint both report (px, median and p95), and its error against the truth
  it is scored on (`TRUTH_ERROR`, the detector table's figures). A detector that moves as little
  as on the old settings sees the same data: that is "equal quality";
- **speed-up** over the body's old setting (64 spp, 4 sub-frames, raw: the standard preset's before
  the levers).

Everything is rendered in a throw-away cache; nothing is kept.
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REFERENCE_SPP = 1024
REFERENCE_SEED = 7  # not the configurations' seed: no sample of theirs is in the reference
FRAMES_S = (0.0, 0.4)  # the walk's first 0.4 s: 12 camera-frames at 30 fps, legs crossing and apart
OLD = "old: 64 spp, 4 sub-frames, raw"


@dataclass(frozen=True)
class RenderConfiguration:
    """One row: a body's render preset of the studio scene with `overrides` (spp, subframes, denoise)."""

    label: str
    body: str  # "capsules" or "human": which render preset and detector
    spp: int
    subframes: int
    denoise: bool

    @property
    def preset(self) -> str:
        return "leaderboard-capsules" if self.body == "capsules" else "leaderboard-human"

    @property
    def detector(self) -> str:
        return "markers" if self.body == "capsules" else "mediapipe"


CONFIGURATIONS = (
    RenderConfiguration(OLD, "capsules", 64, 4, False),
    RenderConfiguration("leaderboard-capsules: 16 spp, 1 sub-frame, raw", "capsules", 16, 1, False),
    RenderConfiguration("16 spp, 1 sub-frame + OIDN (harmful for markers)", "capsules", 16, 1, True),
    RenderConfiguration(OLD, "human", 64, 4, False),
    RenderConfiguration("16 spp, 1 sub-frame, raw", "human", 16, 1, False),
    RenderConfiguration("leaderboard-human: 16 spp, 1 sub-frame + OIDN", "human", 16, 1, True),
    RenderConfiguration("4 spp, 1 sub-frame + OIDN", "human", 4, 1, True),
)


#: The cell every configuration films: the walk's window through mono-front at 320x240.
CELL_PRESET = f"""description = "render configurations (mocapbench perf --render-configs)"
clips = ["walk"]
rigs = ["mono-front"]
[clip_windows]
walk = [{FRAMES_S[0]}, {FRAMES_S[1]}]
[camera]
width_px = 320
height_px = 240
[methods]
monocular = ["taylor"]
[[render]]
rigs = ["mono-front"]
"""


def _request(preset: str, spp: int, subframes: int, denoise: bool, seed: int):
    from .render import RenderRequest

    overrides = {"spp": spp, "subframes": subframes, "denoise": denoise, "sensor": False, "motion_blur": True}
    return RenderRequest(scene="studio", preset=preset, overrides=overrides, seed=seed)


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean SSIM of two uint8[H, W, 3] sRGB images on luma (Rec. 601), Gaussian window sigma 1.5 px."""
    from scipy.ndimage import gaussian_filter

    weights = np.array([0.299, 0.587, 0.114])
    x, y = (np.asarray(img, dtype=np.float64) @ weights for img in (a, b))
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2

    def blur(z):
        return gaussian_filter(z, 1.5, truncate=3.5)

    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    return float(np.mean(((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))))


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    """PSNR (dB) of two uint8 images, peak 255."""
    mse = float(np.mean((np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(255.0**2 / mse)


def _previews(folder: Path) -> list[np.ndarray]:
    from .render.exr import read_exr
    from .render.pipeline import to_preview

    return [to_preview(read_exr(p).rgb) for p in sorted(folder.glob("frames/*/*.exr"))]


#: The detector table's error against the truth each detector is scored on (its own keypoints):
#: the LED-derived joints for the markers, COCO-17 for MediaPipe.
TRUTH_ERROR = {"markers": ("median_px", "p95_px"), "mediapipe": ("coco_median_px", "coco_p95_px")}


def _detections(folder: Path, cache: Path, spec: str) -> tuple[np.ndarray, np.ndarray, dict]:
    """(uv_px float[F, C, J, 2], reported bool[F, C, J], quality figures against the truth) of the
    detector on a rendered folder."""
    from .observations import Observations
    from .stages import frame_observations

    obs_path, _, quality = frame_observations(folder, cache, spec, 0)
    obs = Observations.load_npz(obs_path)
    return obs.uv_px, np.isfinite(obs.uv_px).all(axis=-1), quality


def render_configurations(configs=CONFIGURATIONS, progress=None) -> list[dict]:
    """Render every configuration and its references (`module docstring`); one dict per
    configuration: body, label, spp, subframes, denoise, ms_per_camera_frame, psnr_db, ssim,
    detector, shift_median_px, shift_p95_px, reported (keypoints both detections hold),
    truth_median_px, truth_p95_px (the detector's error against its truth, `TRUTH_ERROR`), speedup
    (over the body's `OLD` row). `progress(text)` is told each render as it starts."""
    from dataclasses import replace

    from .plan import expand_preset, plan
    from .stages import render_cell

    configs = list(configs)
    references = sorted({(c.body, c.subframes) for c in configs})
    renders = [(c.label, c.preset, c.spp, c.subframes, c.denoise) for c in configs]
    for body, k in references:
        preset = next(c.preset for c in configs if c.body == body)
        renders.append((f"{body} reference: {REFERENCE_SPP} spp, {k} sub-frame(s)", preset, REFERENCE_SPP, k, False))
    seeds = [0] * len(configs) + [REFERENCE_SEED] * len(references)  # the reference's noise is its own
    with tempfile.TemporaryDirectory(prefix="mocapbench-render-configs-") as scratch:
        scratch = Path(scratch)
        (scratch / "cell.toml").write_text(CELL_PRESET)
        cell = next(c for c in plan(expand_preset(str(scratch / "cell.toml"))) if c.rendered)
        warm_clip = replace(cell.clip, window_s=(FRAMES_S[0], FRAMES_S[0] + 1.0 / 30.0))
        cache = scratch / "cache"
        folders, seconds, frames = [], [], []
        for n, ((label, *setting), seed) in enumerate(zip(renders, seeds)):
            if progress:
                progress(f"render {n + 1}/{len(renders)}: {label}")
            render_cell(warm_clip, cell.rig, [_request(*setting, seed=seed + 1)], cache, False)  # kernels compiled
            ((folder, timing),) = render_cell(cell.clip, cell.rig, [_request(*setting, seed=seed)], cache, False)
            seconds.append(timing["render_s"])
            frames.append(max(int(timing["rendered"]), 1))
            folders.append(folder)
        ref_of = {ref: len(configs) + i for i, ref in enumerate(references)}
        rows = []
        for t, c in enumerate(configs):
            r = ref_of[c.body, c.subframes]
            mine, theirs = _previews(folders[t]), _previews(folders[r])
            uv, seen, quality = _detections(folders[t], cache, c.detector)
            uv_ref, seen_ref, _ = _detections(folders[r], cache, c.detector)
            median_key, p95_key = TRUTH_ERROR[c.detector]
            both = seen & seen_ref
            shift = np.linalg.norm(uv - uv_ref, axis=-1)[both]
            rows.append(
                {
                    "body": c.body,
                    "label": c.label,
                    "spp": c.spp,
                    "subframes": c.subframes,
                    "denoise": c.denoise,
                    "ms_per_camera_frame": 1000.0 * seconds[t] / frames[t],
                    "psnr_db": float(np.mean([psnr_db(a, b) for a, b in zip(mine, theirs)])),
                    "ssim": float(np.mean([ssim(a, b) for a, b in zip(mine, theirs)])),
                    "detector": c.detector,
                    "shift_median_px": float(np.median(shift)) if shift.size else float("nan"),
                    "shift_p95_px": float(np.percentile(shift, 95)) if shift.size else float("nan"),
                    "reported": int(both.sum()),
                    "truth_median_px": float(quality.get(median_key, float("nan"))),
                    "truth_p95_px": float(quality.get(p95_key, float("nan"))),
                }
            )
    for row in rows:
        old = next((o for o in rows if o["body"] == row["body"] and o["label"] == OLD), None)
        row["speedup"] = old["ms_per_camera_frame"] / row["ms_per_camera_frame"] if old else float("nan")
    return rows
