"""``mocapbench observe``: observe one clip through one rig and save the `Observations`.

The oracle observes the dataset's ground truth (seed eq. 1 boxes); a frame observer (the marker
detector, the markerless detector, a plugin) has the dataset rendered first (cached) and observes
its frames, then prints its quality against the ground-truth projections.
"""

from __future__ import annotations

import json
from pathlib import Path

from ..dataset import cache_dir
from .argtypes import non_negative_float, pixels, probability
from .checks import writable_dir, writable_file

#: The files written beside OUT (``x.npz`` -> ``x.calibration.json``, ...), and what each holds.
COMPANION_FILES = {
    "calibration": (".calibration.json", "the calibration handed to methods (the task rig)"),
    "gt_calibration": (".gt_calibration.json", "the true calibration the observations were made through"),
    "gt": (".gt.npz", "ground truth: positions_m[F, J, 3] m, times_s[F] s, joint_names[J], parents[J], fps"),
}


def companion_paths(out: str | Path) -> dict[str, Path]:
    """The files `observe --out OUT` writes beside OUT: its name without the extension plus each suffix."""
    out = Path(out)
    stem = out.with_suffix("") if out.suffix.lower() == ".npz" else out
    return {key: stem.with_name(stem.name + suffix) for key, (suffix, _) in COMPANION_FILES.items()}


def _cmd_observe(args) -> int:
    import numpy as np

    from ..calibration import save_calibration_json
    from ..config import load_rig
    from ..dataset import build_dataset, save_npz_atomic
    from ..motion.catalog import find_clip
    from ..observe.oracle import OracleConfig, level_label, observe_positions

    writable_file(args.out, "--out")
    extra = companion_paths(args.out)
    for path in extra.values():
        writable_file(path, "--out")
    writable_dir(cache_dir(args.cache), "--cache")
    observer = None
    if args.observer != "oracle":  # a frame observer: its name and settings are checked before any render
        from ..errors import InputError
        from ..observe import get_observer

        observer = get_observer(args.observer, None, "--observer")
        if observer.needs != "frames":
            raise InputError(None, "--observer", f"{args.observer!r} observes the ground truth, not the frames")
    overrides = {k: v for k, v in (("width_px", args.width), ("height_px", args.height)) if v is not None}
    rig_spec = load_rig(args.rig, overrides=overrides or None)
    clip = find_clip(args.clip)
    clip.load()  # a bad clip file fails now, before anything is written to the cache
    if args.observer == "oracle":
        dataset = build_dataset(clip, rig_spec, args.cache)
        config = OracleConfig(
            box_px=args.box_px, noise_px=args.noise_px, dropout=args.dropout, occlusion=args.occlusion
        )
        result = observe_positions(
            dataset.positions_m, dataset.times_s, dataset.rig, dataset.skeleton, config, args.seed, dataset.clip
        )
        obs, task_rig, true_rig, gt_positions = (
            result.observations,
            result.task_rig,
            result.true_rig,
            result.gt_positions_m,
        )
        label = f"oracle ({level_label(config)})"
    else:
        from ..observe import FrameSource
        from ..render import RenderRequest, build_rendered_dataset

        dataset, _ = build_rendered_dataset(
            clip, rig_spec, RenderRequest(preset=args.render_preset, seed=args.seed), args.cache
        )
        obs = observer.observe(FrameSource.from_folder(dataset.path), args.seed)
        task_rig = true_rig = dataset.rig  # the detector observes through the dataset's own cameras
        gt_positions = dataset.positions_m
        label = observer.label
        quality = observer.quality(obs, dataset) or {}
        print(
            "detector vs ground-truth projections: "
            + json.dumps({k: round(v, 3) for k, v in quality.items() if isinstance(v, float)})
        )
    obs.save_npz(args.out)
    save_calibration_json(task_rig, extra["calibration"])
    save_calibration_json(true_rig, extra["gt_calibration"])
    save_npz_atomic(
        extra["gt"],
        positions_m=np.asarray(gt_positions, dtype=np.float64),
        times_s=np.asarray(obs.times_s, dtype=np.float64),
        joint_names=np.array(dataset.skeleton.joint_names),
        parents=np.asarray(dataset.skeleton.parents, dtype=np.int64),
        fps=np.array(float(dataset.fps)),
    )
    seen = 100.0 * obs.visible.mean()
    print(
        f"{label}: {obs.num_frames} frames x {len(obs.camera_names)} camera(s) x {len(obs.joint_names)} joints, "
        f"{seen:.1f} % reported; wrote {args.out}"
    )
    for key, path in extra.items():
        print(f"wrote {path}: {COMPANION_FILES[key][1]}")
    print(f"dataset folder: {dataset.path}")
    return 0


def register_cli(subparsers) -> None:
    p = subparsers.add_parser(
        "observe",
        help="observe a clip through a rig (oracle boxes or a detector on its frames) into an .npz",
        description="Build (or reuse) the dataset of CLIP filmed by RIG and observe it: the oracle reports the "
        "centre of the pixel box containing each joint's projection (seed eq. 1), with optional Gaussian noise "
        "(px), dropout and self-occlusion; a frame observer (markers: the marker detector; mediapipe: the "
        "markerless detector, with --render-preset quick-human; any registered plugin, with its settings) has "
        "the frames rendered and finds the joints in them. Writes the Observations (uv px, box half-width d px, "
        "confidence) as OUT (.npz) and beside it, for OUT = x.npz: x.calibration.json, the calibration handed "
        "to methods (mocapbench calibration JSON); "
        "x.gt_calibration.json, the true calibration the observations were made through (the same file unless "
        "the calibration is perturbed); x.gt.npz, the ground truth (positions_m[F, J, 3] m at the observation "
        "times, times_s[F] s, joint_names[J], parents[J], fps). Prints every file written and the dataset folder "
        "in the cache. Every file is written atomically.",
    )
    p.add_argument("--clip", required=True, help="clip name or file")
    p.add_argument("--rig", required=True, help="rig name or TOML file")
    p.add_argument(
        "--observer",
        default="oracle",
        help="oracle (default) or a frame observer spec: markers, mediapipe, 'markers(circle_fit=false)', a "
        "plugin (mocapbench observers lists them)",
    )
    p.add_argument(
        "--out",
        required=True,
        help="output .npz; x.calibration.json, x.gt_calibration.json and x.gt.npz are written beside x.npz",
    )
    p.add_argument("--width", type=pixels, help="image width override, px")
    p.add_argument("--height", type=pixels, help="image height override, px")
    p.add_argument(
        "--box-px",
        type=non_negative_float,
        default=1.0,
        help="oracle box side, px (default 1, as in the seed; 0: exact projections)",
    )
    p.add_argument("--noise-px", type=non_negative_float, default=0.0, help="oracle Gaussian noise sigma, px")
    p.add_argument("--dropout", type=probability, default=0.0, help="oracle probability a joint is not reported")
    p.add_argument(
        "--occlusion",
        choices=("missing", "flag", "off"),
        default="missing",
        help="oracle self-occlusion handling (default missing)",
    )
    p.add_argument(
        "--render-preset",
        default="quick",
        help="render preset of scenes/studio.toml for a frame observer (default quick: capsules with markers; "
        "quick-human: the skinned human, for mediapipe)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cache", default=None, help="cache folder (default $MOCAPBENCH_CACHE or .mocapbench)")
    p.set_defaults(func=_cmd_observe)
