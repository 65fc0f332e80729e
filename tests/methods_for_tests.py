"""Deliberately broken methods for the runner's isolation tests (loaded as ``methods_for_tests:Name``)."""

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
    """Kills the process it runs in when that is a Dask worker: a task that fails on every try."""

    name = "test-kills-worker"

    def reconstruct(self, task):
        import os

        if os.environ.get("MOCAPBENCH_TEST_DASK_WORKER"):  # set by tests/test_dask.py's cluster
            os._exit(1)
        return Prediction(self._hold(task))


class FrameZeroOnly(_Mono):
    """Answers frame 0 with the initial pose it is handed (the truth there) and gives up on every
    other frame: what scored MPJPE 0 mm when failed frames were free."""

    name = "test-frame-zero-only"

    def reconstruct(self, task):
        pos = np.full((task.num_frames, task.num_joints, 3), np.nan)
        pos[0] = task.initial_pose_m
        return Prediction(pos)
