import numpy as np
import pytest

from bench.conformance import check_plugin, conformance_task
from bench.errors import InputError
from bench.plugins import Prediction, Reconstructor, Requirements, available_methods, get_method
from plugin_packages import installed


@pytest.fixture(scope="module")
def external_plugin(tmp_path_factory):
    """Install the example package the way a user would (pip), into a folder put on sys.path."""
    with installed("example_plugin", "mocapbench_example", tmp_path_factory.mktemp("site")) as target:
        yield target


def test_external_plugin_is_found_through_its_entry_point(external_plugin):
    methods = available_methods()
    assert "example-fixed-depth" in methods
    assert methods["example-fixed-depth"] == "mocapbench-example-plugin"
    assert methods["dlt"] == "mocapbench"  # shipped methods register the same way
    method = get_method("example-fixed-depth")
    assert type(method).__module__ == "mocapbench_example"
    assert all(r.verdict == "pass" for r in check_plugin(method)), check_plugin(method)


def test_external_plugin_gives_a_real_answer(external_plugin):
    method = get_method("example-fixed-depth")
    task, gt = conformance_task(method)
    pred = method.reconstruct(task).positions_m
    np.testing.assert_allclose(pred[0], gt[0], atol=0.01)  # frame 0: initial depths, 1-px boxes
    assert np.linalg.norm(pred - gt, axis=-1).mean() < 0.2  # fixed depths drift, but stay near the walker


class _Base(Reconstructor):
    requirements = Requirements(min_cameras=2, needs_initial_pose=True)

    def _hold(self, task):
        return np.repeat(task.initial_pose_m[None], task.num_frames, axis=0)


class WrongShape(_Base):
    name = "wrong-shape"

    def reconstruct(self, task):
        return Prediction(self._hold(task)[:, :5])


class Noisy(_Base):
    name = "nondeterministic"

    def reconstruct(self, task):
        return Prediction(
            self._hold(task) + np.random.default_rng().normal(0, 0.01, (task.num_frames, task.num_joints, 3))
        )


class PartlyNaN(_Base):
    name = "partly-nan"

    def reconstruct(self, task):
        pos = self._hold(task)
        pos[3, 2, 1] = np.nan  # one coordinate, not a whole failed frame
        return Prediction(pos)


class Infinite(_Base):
    name = "inf"

    def reconstruct(self, task):
        pos = self._hold(task)
        pos[5] = np.inf
        return Prediction(pos)


class CrashesOnMissing(_Base):
    name = "crashes-on-missing"

    def reconstruct(self, task):
        if np.isnan(task.observations.uv_px).any():
            raise ValueError("cannot handle NaN")
        return Prediction(self._hold(task))


class Slow(_Base):
    name = "slow"

    def reconstruct(self, task):
        import time

        time.sleep(0.02 * task.num_frames)
        return Prediction(self._hold(task))


class AllNaN(_Base):
    name = "all-nan"

    def reconstruct(self, task):
        return Prediction(np.full((task.num_frames, task.num_joints, 3), np.nan))


class FirstFrameOnly(_Base):
    """Answers frame 0 (the initial pose it is given) and gives up on every other frame."""

    name = "first-frame-only"

    def reconstruct(self, task):
        pos = np.full((task.num_frames, task.num_joints, 3), np.nan)
        pos[0] = task.initial_pose_m
        return Prediction(pos)


class GivesUpOn(_Base):
    """Holds the initial pose but gives up on its last `count` frames."""

    name = "gives-up"

    def __init__(self, count):
        self.count = count

    def reconstruct(self, task):
        pos = self._hold(task)
        pos[task.num_frames - self.count :] = np.nan
        return Prediction(pos)


@pytest.mark.parametrize(
    "method, failing",
    [
        (WrongShape(), {"shape"}),
        (Noisy(), {"deterministic"}),
        (PartlyNaN(), {"values", "missing observations"}),
        (Infinite(), {"values", "missing observations"}),
        (CrashesOnMissing(), {"missing observations"}),
        (Slow(), {"time per frame"}),
        (AllNaN(), {"coverage"}),
        (FirstFrameOnly(), {"coverage"}),
        (GivesUpOn(6), {"coverage"}),
    ],
)
def test_conformance_kit_fails_broken_methods(method, failing):
    verdicts = {r.check: r.verdict for r in check_plugin(method, max_ms_per_frame=10)}
    assert {c for c, v in verdicts.items() if v == "fail"} == failing, verdicts


def test_conformance_kit_passes_a_correct_trivial_method():
    class Hold(_Base):
        name = "hold"

        def reconstruct(self, task):
            return Prediction(self._hold(task))

    assert {r.verdict for r in check_plugin(Hold())} == {"pass"}


def test_coverage_check_states_its_share():
    """The task has 38 frames: giving up on 4 (89.5 % answered) fails the 90 % bar, on 3 (92.1 %) passes."""
    task, _ = conformance_task(_Base())
    assert task.num_frames == 38
    verdicts = {r.check: r for r in check_plugin(GivesUpOn(3))}
    assert verdicts["coverage"].verdict == "pass" and "92.1 %" in verdicts["coverage"].detail
    verdicts = {r.check: r for r in check_plugin(GivesUpOn(4))}
    assert verdicts["coverage"].verdict == "fail" and "89.5 %" in verdicts["coverage"].detail
    assert "at least 90 %" in verdicts["coverage"].detail
    relaxed = {r.check: r.verdict for r in check_plugin(GivesUpOn(4), min_coverage_pct=80.0)}
    assert relaxed["coverage"] == "pass"


def test_requirements_decide_where_a_method_runs():
    mono = Requirements(min_cameras=1, max_cameras=1, needs_initial_pose=True)
    assert mono.fits(1, True) == (True, "")
    assert not mono.fits(2, True)[0] and "at most 1" in mono.fits(2, True)[1]
    assert not mono.fits(1, False)[0]
    assert not Requirements(min_cameras=2).fits(1, False)[0]


def test_unknown_method_and_bad_spec_are_user_errors():
    with pytest.raises(InputError, match="method 'nope': unknown method"):
        get_method("nope")
    with pytest.raises(InputError, match="cannot parse"):
        get_method("dlt(")


def test_task_holds_no_ground_truth():
    task, gt = conformance_task(_Base())
    fields = {f for f in vars(task)}
    assert fields == {
        "observations",
        "rig",
        "skeleton",
        "bone_lengths_m",
        "fps",
        "seed",
        "initial_pose_m",
        "task_id",
        "frames",  # RGB only, and only for a method that asks (tests/test_video_task.py)
    }
    assert task.frames is None
    # observations are boxes around the truth, not the truth
    uv_err = np.abs(task.observations.uv_px - np.stack([c.project(gt) for c in task.rig], axis=1))
    assert np.nanmax(uv_err) <= 0.5 + 1e-9 and np.nanmax(uv_err) > 0.1
