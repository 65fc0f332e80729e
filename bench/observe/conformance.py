"""Observer conformance: an observer run on a tiny rendered dataset, checked against the
`Observations` contract (``mocapbench check-observer``), one `ObserverCheck` per check.

The dataset: the DeepMimic walk's first 0.2 s (6 frames) filmed by the stereo rig at 64x48 px,
rendered with the studio scene's quick settings (4 spp), in the cache (rendered once). A frame
observer is also run on a copy of its folder without ``gt.npz``: it must give the same answer,
since it may read only the calibration and the frames.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..errors import InputError
from .base import FrameSource, Observer, TruthSource
from .oracle import Observations

#: The conformance dataset (module docstring).
CLIP, WINDOW_S, RIG, SIZE_PX = "walk", (0.0, 0.2), "stereo", (64, 48)


@dataclass(frozen=True)
class ObserverCheck:
    """One conformance verdict: check name, "pass" | "fail" | "skip", and what was seen."""

    check: str
    verdict: str
    detail: str


def conformance_dataset(cache: str | Path | None = None):
    """The tiny rendered dataset of the checks (a `bench.dataset.Dataset`), from the cache or rendered."""
    from ..config import load_rig
    from ..motion.catalog import find_clip
    from ..render import RenderRequest, build_rendered_dataset

    clip = replace(find_clip(CLIP), window_s=WINDOW_S)
    rig = load_rig(RIG, overrides={"width_px": SIZE_PX[0], "height_px": SIZE_PX[1]})
    dataset, _ = build_rendered_dataset(clip, rig, RenderRequest(preset="quick"), cache, progress=False)
    return dataset


def _source(observer: Observer, folder: Path, dataset):
    return FrameSource.from_folder(folder) if observer.needs == "frames" else TruthSource.from_dataset(dataset)


def _same(a: Observations, b: Observations) -> bool:
    return all(
        np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True) for k in ("uv_px", "d_px", "confidence")
    ) and (a.camera_names, a.joint_names) == (b.camera_names, b.joint_names)


def check_observer(observer: Observer | str, seed: int = 0, cache: str | Path | None = None) -> list[ObserverCheck]:
    """Run `observer` (an instance or a spec) on the conformance dataset and check the contract:
    it runs and returns `Observations`; shapes [F, C, J, 2] / [F, C, J] for the dataset's frames,
    cameras and joints; float dtypes; cameras in calibration order and joints in the canonical
    order; not seen = NaN uv (both coordinates), NaN d and 0 confidence, and no Inf; d_px >= 0
    where seen; confidence in [0, 1]; times_s the frames' mid-exposure times; identical output for
    the same seed; a frame observer gives the same answer without gt.npz; its quality figures are
    numbers. An observer that cannot be loaded is one failed "loads" check."""
    from ..motion import CANONICAL_JOINTS
    from .registry import get_observer

    if isinstance(observer, str):
        try:
            observer = get_observer(observer)
        except InputError as exc:
            return [ObserverCheck("loads", "fail", exc.cause)]
    results = [
        ObserverCheck("loads", "pass", f"{observer.label} v{observer.version}, needs {observer.needs}"),
    ]
    if observer.needs not in ("frames", "truth"):
        return results + [ObserverCheck("needs", "fail", f"needs must be 'frames' or 'truth', got {observer.needs!r}")]
    dataset = conformance_dataset(cache)
    f_n, c_n, j_n = dataset.num_frames, len(dataset.rig), dataset.skeleton.num_joints
    try:
        obs = observer.observe(_source(observer, Path(dataset.path), dataset), seed)
    except Exception as exc:  # the kit reports, it does not crash
        return results + [ObserverCheck("runs", "fail", f"{type(exc).__name__}: {exc}")]
    if not isinstance(obs, Observations):
        return results + [ObserverCheck("runs", "fail", f"returned {type(obs).__name__}, expected Observations")]
    seen = np.isfinite(obs.uv_px[..., 0]) & np.isfinite(obs.uv_px[..., 1])
    results.append(
        ObserverCheck("runs", "pass", f"{f_n} frames x {c_n} cameras x {j_n} joints, {100 * seen.mean():.1f} % seen")
    )

    shape_ok = obs.uv_px.shape == (f_n, c_n, j_n, 2) and all(
        getattr(obs, k).shape == (f_n, c_n, j_n) for k in ("d_px", "confidence")
    )
    results.append(
        ObserverCheck(
            "shape",
            "pass" if shape_ok else "fail",
            f"uv_px {obs.uv_px.shape}, d_px {obs.d_px.shape}, confidence {obs.confidence.shape}; "
            f"expected ({f_n}, {c_n}, {j_n}, 2) and ({f_n}, {c_n}, {j_n})",
        )
    )
    if not shape_ok:
        return results
    floats = all(np.issubdtype(getattr(obs, k).dtype, np.floating) for k in ("uv_px", "d_px", "confidence"))
    results.append(ObserverCheck("dtypes", "pass" if floats else "fail", "uv_px, d_px, confidence float"))
    order_ok = obs.joint_names == tuple(CANONICAL_JOINTS) and obs.camera_names == tuple(dataset.rig.names)
    results.append(
        ObserverCheck(
            "order",
            "pass" if order_ok else "fail",
            "canonical joints, calibration's cameras"
            if order_ok
            else f"joints {obs.joint_names[:3]}..., cameras {obs.camera_names}; expected "
            f"{tuple(CANONICAL_JOINTS)[:3]}..., {tuple(dataset.rig.names)}",
        )
    )
    half = np.isfinite(obs.uv_px[..., 0]) != np.isfinite(obs.uv_px[..., 1])
    problems = []
    if np.isinf(obs.uv_px).any() or np.isinf(obs.d_px).any():
        problems.append("Inf in uv_px or d_px")
    if half.any():
        problems.append(f"{int(half.sum())} point(s) with one coordinate NaN")
    if np.isfinite(obs.d_px[~seen]).any():
        problems.append("a finite d_px where the joint is not seen")
    if (obs.confidence[~seen] != 0).any():
        problems.append("a non-zero confidence where the joint is not seen")
    if np.isnan(obs.d_px[seen]).any():
        problems.append("NaN d_px where the joint is seen")
    results.append(
        ObserverCheck(
            "not seen = NaN",
            "fail" if problems else "pass",
            "; ".join(problems) or "unseen joints: NaN uv and d, confidence 0",
        )
    )
    d_seen = obs.d_px[seen & np.isfinite(obs.d_px)]
    results.append(
        ObserverCheck(
            "d_px >= 0",
            "pass" if (d_seen >= 0).all() else "fail",
            f"min {d_seen.min():.3g} px, median {np.median(d_seen):.3g} px" if d_seen.size else "no joint seen",
        )
    )
    conf = obs.confidence
    conf_ok = bool(np.isfinite(conf).all() and (conf >= 0).all() and (conf <= 1).all())
    results.append(
        ObserverCheck(
            "confidence in [0, 1]",
            "pass" if conf_ok else "fail",
            f"range [{np.nanmin(conf):.3g}, {np.nanmax(conf):.3g}]" + ("" if np.isfinite(conf).all() else ", NaN"),
        )
    )
    times_ok = obs.times_s.shape == (f_n,) and np.allclose(obs.times_s, dataset.times_s, rtol=0, atol=1e-6)
    results.append(
        ObserverCheck(
            "times",
            "pass" if times_ok else "fail",
            "times_s are the frames' mid-exposure times"
            if times_ok
            else f"times_s {obs.times_s[:3]}..., expected {dataset.times_s[:3]}...",
        )
    )
    try:
        again = observer.observe(_source(observer, Path(dataset.path), dataset), seed)
        same = isinstance(again, Observations) and _same(obs, again)
        detail = "identical output for the same seed" if same else "two runs with the same seed differ"
    except Exception as exc:
        same, detail = False, f"second run raised {type(exc).__name__}: {exc}"
    results.append(ObserverCheck("deterministic", "pass" if same else "fail", detail))

    if observer.needs == "frames":
        with tempfile.TemporaryDirectory(prefix="check-observer-") as tmp:
            blind = Path(tmp) / Path(dataset.path).name
            shutil.copytree(dataset.path, blind, ignore=shutil.ignore_patterns("gt.npz"))
            try:
                without = observer.observe(FrameSource.from_folder(blind), seed)
                if not same:  # a second run differs anyway: only running without gt.npz can be checked
                    ok = isinstance(without, Observations)
                    detail = "runs with gt.npz removed (outputs not compared: not deterministic)"
                else:
                    ok = isinstance(without, Observations) and _same(obs, without)
                    detail = (
                        "same output with gt.npz removed: reads only the calibration and the frames"
                        if ok
                        else "different output with gt.npz removed: it reads the ground truth"
                    )
            except Exception as exc:
                ok, detail = False, f"with gt.npz removed it raised {type(exc).__name__}: {exc}"
        results.append(ObserverCheck("no ground truth", "pass" if ok else "fail", detail))
    else:
        results.append(ObserverCheck("no ground truth", "skip", "an oracle observes the ground truth by design"))

    try:
        quality = observer.quality(obs, dataset)
        if quality is None:
            results.append(ObserverCheck("quality", "skip", "reports no quality figures"))
        else:
            bad = [k for k, v in quality.items() if not isinstance(v, (int, float)) or isinstance(v, bool)]
            shown = ", ".join(f"{k} {quality[k]:.3g}" for k in ("median_px", "miss_pct") if k in quality)
            results.append(
                ObserverCheck(
                    "quality",
                    "fail" if bad or not isinstance(quality, dict) else "pass",
                    f"not numbers: {bad}" if bad else shown or f"{len(quality)} figure(s)",
                )
            )
    except Exception as exc:
        results.append(ObserverCheck("quality", "fail", f"raised {type(exc).__name__}: {exc}"))
    return results
