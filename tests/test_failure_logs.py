"""A failed method run is debuggable: its traceback and its stderr are kept, not only a one-line reason."""

import pytest

from bench.conformance import conformance_task
from bench.plugins import get_method
from bench.sealed import Limits, SealedMethod


def test_a_failed_run_keeps_the_traceback_and_what_the_method_printed():
    task, _ = conformance_task(get_method("dlt"))
    sealed = SealedMethod("methods_for_tests:RaisesDeepInside", Limits(time_s=60))
    try:
        first, second = sealed.run(task), sealed.run(task)
    finally:
        sealed.close()
    assert first.positions_m is None and "ValueError" in first.reason
    log = first.log
    assert log.startswith(f"reason: {first.reason}")
    assert "Traceback" in log and "_stack_frames" in log and "_solve" in log  # the whole stack, not its last line
    assert "diagnostic: solving 1 camera" in log  # the method's stderr during this task
    assert second.log.count("diagnostic: solving 1 camera") == 1  # each task's log holds its own stderr only


def test_a_successful_run_has_no_failure_log():
    task, _ = conformance_task(get_method("dlt"))
    sealed = SealedMethod("dlt", Limits(time_s=60))
    try:
        result = sealed.run(task)
    finally:
        sealed.close()
    assert result.reason == "" and result.log == ""


@pytest.mark.slow
def test_a_run_folder_keeps_each_failed_runs_log_and_its_reason_names_it(tmp_path):
    from bench.runner import expand_preset, run
    from test_runner import write_preset

    config = expand_preset(str(write_preset(tmp_path, ["methods_for_tests:RaisesDeepInside"])))
    df, _ = run(config, tmp_path / "out", tmp_path / "cache")
    failed = df[df.status == "failed"].drop_duplicates("reason")
    assert len(failed) >= 1
    for reason in failed.reason:
        assert reason.endswith(".log)") and "failures/" in reason
        log = tmp_path / "out" / "failures" / reason.rsplit("failures/", 1)[1].rstrip(")")
        text = log.read_text()
        assert "Traceback" in text and "_stack_frames" in text and "diagnostic: solving 1 camera" in text
