"""Blind submissions from a method that is not installed: the manifest (submission.toml) declares it,
index.json says which performer and observer each task is of, and docs/tasks.md's reader runs."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bench.blind import INDEX_FORMAT, SUBMISSION, export_tasks, read_submission, score
from bench.cli import main
from bench.errors import InputError
from bench.results import RUN_KEYS
from conftest import preset_toml

needs_bwrap = pytest.mark.skipif(
    shutil.which("bwrap") is None, reason="bubblewrap (bwrap) is not installed (make installs it as root)"
)

DOC = Path(__file__).resolve().parents[1] / "docs" / "tasks.md"

# a stereo rig, 3 frames at 64x48: one oracle cell (dlt answers it) and one rendered (capsules+markers, the marker
# detector; at 64x48 dlt gives up every frame there)
PRESET = preset_toml(
    description="test: blind submissions, a tiny stereo cell, oracle and rendered",
    rigs=["stereo"],
    clip_windows={"walk": [0.0, 0.1]},
    observer={"noise_px": 0.0, "occlusion": "flag"},
    methods={"monocular": ["seed-constraint-p0"], "multiview": ["dlt"]},
    run={"time_limit_s": 20.0},
    render={"rigs": ["stereo"], "preset": "quick"},
)

MANIFEST = """
method = "outside"
version = "7"
track = "multi-view"
{more}
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """(tmp, preset, cache, export folder): the tasks exported, dlt's predictions written by solve-tasks."""
    tmp = tmp_path_factory.mktemp("blind")
    preset, cache, tasks = tmp / "p.toml", tmp / "cache", tmp / "tasks"
    preset.write_text(PRESET)
    export_tasks(str(preset), tasks, cache)
    if shutil.which("bwrap") is not None:
        assert main(["solve-tasks", str(tasks), "--method", "dlt"]) == 0
    return tmp, preset, cache, tasks


def submission_dir(tmp: Path, tasks: Path, name: str, manifest: str | None, scale: float = 1.0) -> Path:
    """A submission folder: the export's index, its predictions (times `scale`) and a manifest."""
    out = tmp / name
    out.mkdir()
    shutil.copy(tasks / "index.json", out / "index.json")
    (out / "predictions").mkdir()
    for path in (tasks / "predictions").glob("*.npz"):
        with np.load(path) as z:
            np.savez(out / "predictions" / path.name, positions_m=z["positions_m"] * scale)
    if manifest is not None:
        (out / SUBMISSION).write_text(manifest)
    return out


def metrics(df: pd.DataFrame) -> pd.DataFrame:
    """The table without the method's name and version, in a fixed order."""
    keys = [k for k in RUN_KEYS if k != "method"] + ["metric", "joint_group"]
    return df.drop(columns=["method", "version"]).sort_values(keys).reset_index(drop=True)


@pytest.mark.slow
def test_index_says_each_tasks_performer_observer_and_video(exported):
    _, _, _, tasks = exported
    index = json.loads((tasks / "index.json").read_text())
    assert index["format"] == INDEX_FORMAT == 2
    got = sorted((t["track"], t["observer"], t["performer"], t["video"]) for t in index["tasks"])
    assert got == [
        ("monocular", "markers", "capsules+markers", True),
        ("monocular", "oracle", "", False),
        ("multi-view", "markers", "capsules+markers", True),
        ("multi-view", "oracle", "", False),
    ]
    for entry in index["tasks"]:  # video: exactly the tasks that carry frames
        assert (tasks / "tasks" / entry["task_id"] / "frames.json").exists() == entry["video"]


@pytest.mark.slow
def test_the_template_parses_and_names_this_exports_performers(exported):
    _, _, _, tasks = exported
    text = (tasks / SUBMISSION).read_text()
    sub = read_submission(tasks / SUBMISSION)
    assert (sub.method, sub.version, sub.track, sub.video, sub.units) == ("my-method", "1", "multi-view", False, "m")
    assert sub.bodies == () and sub.observers == ()
    assert "capsules+markers" in text and "predictions/<task_id>.npz" in text and "positions_m" in text
    # a second export keeps the author's filled-in manifest
    (tasks / SUBMISSION).write_text(MANIFEST.format(more=""))
    try:
        export_tasks(str(exported[1]), tasks, exported[2])
        assert read_submission(tasks / SUBMISSION).method == "outside"
    finally:
        (tasks / SUBMISSION).write_text(text)


@pytest.mark.slow
@needs_bwrap
def test_a_declared_method_scores_as_the_installed_one_labelled_with_its_name(exported):
    tmp, preset, cache, tasks = exported
    sub = submission_dir(tmp, tasks, "declared", MANIFEST.format(more=""))
    score(tasks, str(preset), "dlt", tmp / "as-dlt", cache)
    installed = pd.read_parquet(tmp / "as-dlt" / "results.parquet")
    args = ["score", str(sub), "--preset", str(preset), "--out", str(tmp / "as-outside"), "--cache", str(cache)]
    assert main(args) == 0  # the manifest: DIR/submission.toml, the method not installed
    declared = pd.read_parquet(tmp / "as-outside" / "results.parquet")
    assert set(declared.method) == {"outside"} and set(declared.version) == {"7"}
    assert set(declared.track) == {"multi-view"} and set(declared.observer) == {"oracle", "markers"}
    pd.testing.assert_frame_equal(metrics(declared), metrics(installed))
    assert (declared.status == "ok").all()
    coverage = declared[declared.metric == "coverage"].set_index("observer").value
    assert coverage["oracle"] == 100.0 and coverage["markers"] == 0.0  # real answers, and a given-up one
    run = json.loads((tmp / "as-outside" / "run.json").read_text())
    assert run["config"]["multiview"] == ["outside"] and run["config"]["monocular"] == []
    assert {j["method"] for j in run["jobs"]} == {"outside"}
    # the same declaration by flags
    args = ["score", str(sub), "--preset", str(preset), "--cache", str(cache), "--out", str(tmp / "flags")]
    assert main(args + ["--method", "outside", "--version", "7", "--track", "multi-view"]) == 0
    flags = pd.read_parquet(tmp / "flags" / "results.parquet")
    pd.testing.assert_frame_equal(flags, declared)


@pytest.mark.slow
@needs_bwrap
def test_filters_leave_tasks_out_and_a_kept_task_without_prediction_fails(exported):
    tmp, preset, cache, tasks = exported
    index = {t["task_id"]: t for t in json.loads((tasks / "index.json").read_text())["tasks"]}
    for more, observers in (
        ('bodies = ["capsules+markers"]', {"markers"}),  # the rendered performer: no oracle task
        ('observers = ["oracle"]', {"oracle"}),
        ("video = true", {"markers"}),  # only the tasks with frames
    ):
        name = more.split()[0]
        sub = submission_dir(tmp, tasks, f"filter-{name}", MANIFEST.format(more=more))
        df = score(sub, str(preset), None, tmp / f"scored-{name}", cache)
        assert set(df.observer) == observers and (df.status == "ok").all(), more
    # a kept task without a prediction: that run's failure row, the other scores
    sub = submission_dir(tmp, tasks, "missing", MANIFEST.format(more=""))
    oracle = next(t for t, e in index.items() if e["observer"] == "oracle" and e["track"] == "multi-view")
    (sub / "predictions" / f"{oracle}.npz").unlink()
    df = score(sub, str(preset), None, tmp / "scored-missing", cache)
    failed = df[df.status == "failed"]
    assert set(failed.observer) == {"oracle"} and len(failed) == 1
    assert failed.reason.iloc[0] == f"no prediction submitted ({oracle}.npz)"
    assert (df[df.observer == "markers"].status == "ok").all()
    # a filter that leaves nothing is an error naming the manifest's field
    sub = submission_dir(tmp, tasks, "nothing", MANIFEST.format(more='bodies = ["human"]'))
    with pytest.raises(InputError) as exc:
        score(sub, str(preset), None, tmp / "scored-nothing", cache)
    assert exc.value.path == str(sub / SUBMISSION) and exc.value.field == "bodies"


@pytest.mark.slow
@needs_bwrap
def test_a_monocular_declaration_scores_the_one_camera_tasks(exported):
    tmp, preset, cache, tasks = exported
    sub = submission_dir(tmp, tasks, "mono", MANIFEST.format(more="").replace("multi-view", "monocular"))
    df = score(sub, str(preset), None, tmp / "scored-mono", cache)
    assert set(df.track) == {"monocular"} and set(df.cameras) == {"left"}
    # dlt answers two cameras only: no monocular prediction was written, every monocular task fails
    assert (df.status == "failed").all() and df.reason.str.startswith("no prediction submitted").all()
    assert df.drop_duplicates(RUN_KEYS).shape[0] == 2  # the oracle's and the marker detector's


@pytest.mark.slow
@needs_bwrap
def test_millimetres_are_refused_naming_the_unit(exported):
    tmp, preset, cache, tasks = exported
    sub = submission_dir(tmp, tasks, "mm", MANIFEST.format(more=""), scale=1000.0)
    df = score(sub, str(preset), None, tmp / "scored-mm", cache)
    answered = df[df.observer == "oracle"]  # dlt answers the oracle's task (on the 64x48 frames it gives up)
    assert (answered.status == "failed").all() and len(answered) == 1
    assert "millimetres" in answered.reason.iloc[0] and answered.reason.iloc[0].startswith("bad submission:")


@pytest.mark.slow
@needs_bwrap
def test_an_index_of_format_1_still_scores(exported):
    tmp, preset, cache, tasks = exported
    sub = submission_dir(tmp, tasks, "format1", MANIFEST.format(more=""))
    index = json.loads((sub / "index.json").read_text())
    index["format"] = 1
    for entry in index["tasks"]:
        del entry["performer"], entry["observer"]
    (sub / "index.json").write_text(json.dumps(index))
    df = score(sub, str(preset), None, tmp / "scored-format1", cache)
    assert set(df.method) == {"outside"} and (df.status == "ok").all()


@pytest.mark.parametrize(
    "manifest, field, cause",
    [
        ('method = "m"\nversion = "1"\ntrack = "multi-view"\nbodys = ["human"]\n', "bodys", "did you mean 'bodies'"),
        ('method = "m"\nversion = "1"\ntrack = "stereo"\n', "track", "'monocular' or 'multi-view'"),
        ('method = "m"\nversion = "1"\ntrack = "monocular"\nunits = "mm"\n', "units", "expected 'm'"),
        ('method = "m"\ntrack = "monocular"\n', "version", ""),
        ('method = "lowpass(dlt, 6)"\nversion = "1"\ntrack = "monocular"\n', "method", ""),
        ('method = "m"\nversion = "1"\ntrack = "monocular"\nbodies = ["humans"]\n', "bodies[0]", "'human'"),
        ('method = "m"\nversion = 1\ntrack = "monocular"\n', "version", ""),
        ('method = "m"\nversion = "1"\ntrack = "monocular"\nobservers = ["oracle", "oracle"]\n', "observers", "twice"),
        ("method = \n", None, "not valid TOML"),
    ],
)
def test_a_bad_manifest_is_one_line_naming_the_file_and_field(manifest, field, cause, tmp_path, capsys):
    path = tmp_path / "sub.toml"
    path.write_text(manifest)
    argv = ["score", str(tmp_path), "--manifest", str(path), "--out", str(tmp_path / "out")]
    assert main(argv) == 2
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"mocapbench score: error: {path}: " + (f"{field}: " if field else "")), err
    assert cause in lines[0], err
    assert not (tmp_path / "out").exists()  # nothing written before the manifest reads


def test_a_manifest_that_is_a_symlink_is_not_followed(tmp_path):
    real = tmp_path / "real.toml"
    real.write_text(MANIFEST.format(more=""))
    (tmp_path / SUBMISSION).symlink_to(real)
    with pytest.raises(InputError, match="symbolic link"):
        read_submission(tmp_path / SUBMISSION)


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--track", "monocular"], "--method: a method that is not installed is declared by"),
        (["--method", "x", "--track", "monocular"], "--version:"),
        (["--method", "x(1)", "--version", "1", "--track", "monocular"], "--method:"),
        (["--method", "dlt", "--manifest", "m.toml"], "--manifest:"),
        (["--method", "no-such-method"], "argument --method:"),
    ],
)
def test_declaring_flags_are_checked_before_anything_is_written(flags, needle, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["score", "d", *flags]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err, err
    assert list(tmp_path.iterdir()) == []


def test_help_names_the_frames_the_manifest_and_the_doc(capsys):
    for command in ("export-tasks", "score"):
        assert main([command, "--help"]) == 0
        text = " ".join(capsys.readouterr().out.split())
        for needle in ("frames/", "frames.json", "submission.toml", "docs/tasks.md"):
            assert needle in text, (command, needle)


def doc_snippet() -> str:
    text = DOC.read_text()
    marker = "<!-- tested-snippet: read_tasks.py -->\n```python\n"
    assert text.count(marker) == 1
    return text.split(marker, 1)[1].split("\n```", 1)[0]


@pytest.mark.slow
def test_the_docs_reader_runs_outside_the_project_on_an_export_and_its_answer_scores(exported, tmp_path):
    from bench.observe.pose_detector import to_srgb_u8
    from bench.task_frames import read_rgb

    tmp, preset, cache, tasks = exported
    code = doc_snippet()
    assert "bench" not in code  # numpy, OpenEXR and the standard library only
    script = tmp_path / "read_tasks.py"
    script.write_text(code)
    folder = tmp_path / "export"
    shutil.copytree(tasks, folder, ignore=shutil.ignore_patterns("predictions"))
    done = subprocess.run(
        [sys.executable, "-I", str(script), str(folder)], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    index = json.loads((folder / "index.json").read_text())
    assert len(done.stdout.splitlines()) == len(index["tasks"])
    assert sum("mean sRGB" in line for line in done.stdout.splitlines()) == sum(t["video"] for t in index["tasks"])
    # its reader and sRGB step are the benchmark's
    ns: dict = {}
    exec(compile(code, str(script), "exec"), ns)
    frame = next(folder.rglob("*.exr"))
    np.testing.assert_array_equal(ns["read_frame"](frame), read_rgb(frame))
    np.testing.assert_array_equal(ns["to_srgb_u8"](read_rgb(frame)), to_srgb_u8(read_rgb(frame)))
    ramp = np.linspace(-0.5, 2.0, 300, dtype=np.float32).reshape(-1, 1, 3)
    np.testing.assert_array_equal(ns["to_srgb_u8"](ramp), to_srgb_u8(ramp))
    # its answers (the initial pose held still) are predictions in metres: every task scores
    (folder / SUBMISSION).write_text(MANIFEST.format(more=""))
    df = score(folder, str(preset), None, tmp_path / "scored", cache)
    assert (df.status == "ok").all() and set(df.observer) == {"oracle", "markers"}


def test_an_index_that_is_a_symlink_or_not_json_is_named(tmp_path, capsys):
    real = tmp_path / "real.json"
    real.write_text(json.dumps({"format": 2, "tasks": []}))
    (tmp_path / "linked").mkdir()
    (tmp_path / "linked" / "index.json").symlink_to(real)
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "index.json").write_text("{not json")
    for folder, cause in (("linked", "cannot read the task index (a symbolic link)"), ("broken", "not a task index")):
        argv = ["score", str(tmp_path / folder), "--method", "dlt", "--out", str(tmp_path / "out")]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"{tmp_path / folder / 'index.json'}: {cause}" in err, err
