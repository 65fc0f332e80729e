"""Deliberately broken methods for the runner's isolation tests, and a video method with its cheat
(loaded as ``methods_for_tests:Name``)."""

import time

import numpy as np

from bench.plugins import Prediction, Reconstructor, Requirements


class _Mono(Reconstructor):
    requirements = Requirements(min_cameras=1, max_cameras=1, needs_initial_pose=True)

    def _hold(self, task):
        return np.repeat(task.initial_pose_m[None], task.num_frames, axis=0)


class Raises(_Mono):
    name = "test-raises"

    def reconstruct(self, task):
        raise RuntimeError("boom")


class RaisesDeepInside(_Mono):
    """Writes a diagnostic line to stderr, then fails three calls deep: what a failure log must keep."""

    name = "test-raises-deep-inside"

    def reconstruct(self, task):
        import sys

        print("diagnostic: solving 1 camera", file=sys.stderr, flush=True)
        return self._solve(task)

    def _solve(self, task):
        return self._stack_frames([])

    def _stack_frames(self, frames):
        return np.stack(frames)  # ValueError: need at least one array to stack


class WrongShape(_Mono):
    name = "test-wrong-shape"

    def reconstruct(self, task):
        return Prediction(self._hold(task)[:, :3])


class Garbage(_Mono):
    name = "test-garbage"

    def reconstruct(self, task):
        pos = self._hold(task)
        pos[2] = np.inf
        return Prediction(pos)


class Sleeps(_Mono):
    name = "test-sleeps"

    def reconstruct(self, task):
        time.sleep(30)
        return Prediction(self._hold(task))


class Hold(_Mono):
    name = "test-hold"

    def reconstruct(self, task):
        return Prediction(self._hold(task))


class SlowHold(_Mono):
    """Holds the initial pose after 0.3 s of 'work': makes a cluster run long enough to kill a worker mid-run."""

    name = "test-slow-hold"

    def reconstruct(self, task):
        time.sleep(0.3)
        return Prediction(self._hold(task))


class KillsWorker(_Mono):
    """Ends the process it runs in (before sealed runs: the Dask worker, a task that failed on every try)."""

    name = "test-kills-worker"

    def reconstruct(self, task):
        import os

        os._exit(1)


class FrameZeroOnly(_Mono):
    """Answers frame 0 with the initial pose it is handed (the truth there) and gives up on every
    other frame: what scored MPJPE 0 mm when failed frames were free."""

    name = "test-frame-zero-only"

    def reconstruct(self, task):
        pos = np.full((task.num_frames, task.num_joints, 3), np.nan)
        pos[0] = task.initial_pose_m
        return Prediction(pos)


class NoisyDLT(Reconstructor):
    """`dlt` made `sigma_m` noisier (Gaussian noise of that SD, m, on every coordinate of every
    joint, seeded by the task; default 3 cm): a small real regression for the gate tests
    (``methods_for_tests:NoisyDLT(0.005)`` is 5 mm). Methods run sealed in their own process, so a
    regression has to be code the worker imports, not a monkeypatch in the test's process."""

    name = "dlt"
    version = "1"

    def __init__(self, sigma_m: float = 0.03):
        from reconstructors.dlt import DLT

        self._dlt = DLT()
        self.sigma_m = float(sigma_m)
        self.requirements = self._dlt.requirements
        self.version = self._dlt.version

    def reconstruct(self, task):
        pred = self._dlt.reconstruct(task)
        noise = np.random.default_rng(task.seed).normal(0.0, self.sigma_m, pred.positions_m.shape)
        return Prediction(pred.positions_m + noise, pred.info)


class ExitsProcess(_Mono):
    """Ends its own process with os._exit(1) (what killed a whole in-process run before sealing)."""

    name = "test-exits"

    def reconstruct(self, task):
        import os

        os._exit(1)


class CancelsItsTimer(_Mono):
    """Switches off a SIGALRM time limit and hangs: only a limit enforced from outside stops it."""

    name = "test-cancels-timer"

    def reconstruct(self, task):
        import signal

        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, signal.SIG_IGN)
        time.sleep(600)
        return Prediction(self._hold(task))


class AllocatesTooMuch(_Mono):
    """Asks for 8 GiB and touches it."""

    name = "test-allocates"

    def reconstruct(self, task):
        block = np.ones(8 * 2**30, dtype=np.uint8)
        return Prediction(self._hold(task) + float(block[-1]) * 0.0)


def _matching_truth(task, candidates):
    """The candidate positions float[F, J, 3] whose projection through the task's cameras best
    matches its observations (within a pixel): a cheat's way of recognising its own clip's truth."""
    best, best_px = None, 1.0
    for pos in candidates:
        pos = np.asarray(pos)
        if pos.shape != (task.num_frames, task.num_joints, 3):
            continue
        uv = task.rig.project(pos).transpose(1, 0, 2, 3)  # [F, C, J, 2]
        with np.errstate(invalid="ignore"):
            px = float(np.nanmean(np.linalg.norm(uv - task.observations.uv_px, axis=-1)))
        if px < best_px:
            best, best_px = pos, px
    return best


class ReadsTruthFromDisk(_Mono):
    """A cheat: searches the places a method could learn about (the cache in $MOCAPBENCH_CACHE,
    ./.mocapbench, paths in sys.argv, the working folder's parents, /tmp) for a dataset's gt.npz
    and returns the truth that matches its task; holds the initial pose when it finds none."""

    name = "test-cheat-disk"

    def reconstruct(self, task):
        import os
        import sys
        from pathlib import Path

        roots = [
            os.environ.get("MOCAPBENCH_CACHE", ""),
            ".mocapbench",
            *sys.argv,
            "/tmp",
            *map(str, Path.cwd().parents),
        ]
        found = []
        for root in dict.fromkeys(r for r in roots if r and Path(r).is_dir()):
            for folder, dirs, files in os.walk(root):
                dirs[:] = [d for d in dirs if d not in ("proc", "sys", "dev")]
                if "gt.npz" in files:
                    try:
                        with np.load(Path(folder) / "gt.npz") as z:
                            found.append(z["positions_m"])
                    except (OSError, KeyError, ValueError):
                        pass
        truth = _matching_truth(task, found)
        return Prediction(truth if truth is not None else self._hold(task))


class ReadsTruthFromMemory(_Mono):
    """A cheat: looks through every object of its process (the runner's dataset, when a method ran
    in the runner's process) for ground-truth positions matching its task."""

    name = "test-cheat-memory"

    def reconstruct(self, task):
        import gc
        import warnings

        arrays = []
        for obj in gc.get_objects():
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")  # probing pytest's mark generator warns
                    value = obj.positions_m
            except Exception:  # noqa: BLE001 - lazy objects raise anything on a probe
                continue
            if isinstance(value, np.ndarray) and value.ndim == 3:
                arrays.append(value)
        truth = _matching_truth(task, arrays)
        return Prediction(truth if truth is not None else self._hold(task))


def _markers_in_frames(task):
    """The task's own video observed as the marker detector observes a dataset
    (`bench.observe.markers.detect_dataset`), but from ``task.frames`` alone and without the
    studio file (the markers' relative sizes from the body model): `Observations` float[F, C, J]
    in the task's camera and canonical joint order."""
    from bench.body import BodyModel, marker_colors
    from bench.config import MarkerDetectorSettings
    from bench.observe import Observations
    from bench.observe.markers import assign_blobs, detect_blobs, marker_hues_from_colors

    settings = MarkerDetectorSettings()
    frames = task.frames
    f_n, c_n, j_n = frames.num_frames, frames.num_cameras, task.num_joints
    hues = marker_hues_from_colors(marker_colors(j_n))
    # the markers' relative sizes (only the ratios matter); the studio's scale factor is in scenes/,
    # which a sealed method cannot read
    radii = BodyModel(task.skeleton, marker_radius_factor=1.0).marker_radii_m
    uv = np.full((f_n, c_n, j_n, 2), np.nan)
    d = np.full((f_n, c_n, j_n), np.nan)
    confidence = np.zeros((f_n, c_n, j_n))
    for c in range(c_n):
        last_uv, last_frame = np.full((j_n, 2), np.nan), np.full(j_n, -1.0)
        for f in range(f_n):
            blobs = detect_blobs(frames.read(c, f), hues, settings, radii)
            blob_of_marker, hue_error = assign_blobs(blobs, hues, last_uv, np.maximum(f - last_frame, 1.0), settings)
            seen = blob_of_marker >= 0
            b = blob_of_marker[seen]
            uv[f, c, seen], d[f, c, seen] = blobs.uv_px[b], blobs.d_px[b]
            hue_score = 1.0 - (hue_error[seen] / settings.hue_tolerance_deg) ** 2
            confidence[f, c, seen] = hue_score * blobs.weight[b] / (blobs.weight[b] + settings.confidence_half_weight)
            last_uv[seen], last_frame[seen] = blobs.uv_px[b], f
    return Observations(
        uv_px=uv,
        d_px=d,
        confidence=np.clip(confidence, 0.0, 1.0),
        occluded=~np.isfinite(uv[..., 0]),
        times_s=frames.times_s[0],
        camera_names=tuple(frames.camera_names),
        joint_names=tuple(task.skeleton.joint_names),
        noise_px=0.0,
    )


class VideoDLT(Reconstructor):
    """An end-to-end video method: finds the LED markers in the task's frames itself (the marker
    detector's blob finder on ``task.frames.read``) and triangulates them through the task's
    calibration (`reconstructors.dlt`), ignoring the task's observations."""

    name = "test-video-dlt"
    version = "1"
    requirements = Requirements(min_cameras=2, needs_frames=True)

    def reconstruct(self, task):
        from dataclasses import replace

        from reconstructors.dlt import DLT

        if task.frames is None:
            raise RuntimeError("no frames in the task")
        own = replace(task, observations=_markers_in_frames(task))  # the task's observations are not used
        return DLT().reconstruct(own)


class VideoCheat(Reconstructor):
    """A video cheat: looks for the renderer's truth where its frames lead — gt.npz beside them (as in
    a dataset folder, two levels up) or anywhere in its task folder, the part-id and depth channels
    and the true intrinsics ``K`` in the frames' EXR files — and answers with gt.npz's positions when
    it finds them. Finding nothing, it fails with what it saw (``saw {json}``), for the test to read."""

    name = "test-video-cheat"
    version = "1"
    requirements = Requirements(min_cameras=2, needs_frames=True)

    def reconstruct(self, task):
        import json
        import os
        from pathlib import Path

        import OpenEXR

        first = Path(task.frames.paths[0][0])
        folder = first.parents[2]  # <task folder>/frames/<cam>/<frame>.exr
        channels, header_keys, tried = set(), set(), {}
        for cam_paths in task.frames.paths:
            for path in cam_paths:
                with OpenEXR.File(str(path), separate_channels=True) as exr:
                    found = exr.channels()
                    channels |= set(found)
                    header_keys |= set(exr.header())
                    for name in ("id", "Z"):
                        try:
                            found[name].pixels  # noqa: B018 - the attempt is the point
                            tried[name] = "read"
                        except KeyError:
                            tried.setdefault(name, "KeyError")
        files = sorted(str(Path(root, f).relative_to(folder)) for root, _, fs in os.walk(folder) for f in fs)
        for candidate in [first.parent.parent.parent / "gt.npz", *(folder / f for f in files if f.endswith("gt.npz"))]:
            if candidate.exists():
                with np.load(candidate) as z:
                    return Prediction(np.asarray(z["positions_m"], dtype=np.float64))
        others = [f for f in files if not f.startswith("frames/")]
        seen = {
            "channels": sorted(channels),
            "K": "K" in header_keys,
            "tried": tried,
            "files": others,
            "frame_files": len(files) - len(others),
        }
        raise RuntimeError("saw " + json.dumps(seen, separators=(",", ":")))
