"""Video in the Task: a method that declares ``needs_frames`` gets each camera's RGB frames (paths, times
and a reader) with the calibration — only what a camera records, never gt.npz or the renderer's depth
and part-id channels — and runs only on rendered cells."""

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import OpenEXR
import pandas as pd
import pytest

from bench.conformance import conformance_task
from bench.plugins import Requirements, get_method, make_task
from bench.render.exr import write_exr
from bench.runner import expand_preset, run
from bench.task_frames import TaskFrames
from bench.taskformat import read_task, write_task


def _synthetic_frames(tmp_path, task):
    """Full renderer-style EXRs (RGB, Z, id, K in the header) for every camera-frame of `task`."""
    rng = np.random.default_rng(0)
    paths, times = [], np.zeros((task.num_cameras, task.num_frames))
    for c, cam in enumerate(task.rig):
        cam_paths = []
        for f in range(task.num_frames):
            times[c, f] = f / task.fps + 0.001 * (c + 1)
            path = tmp_path / "dataset" / "frames" / cam.name / f"{f:06d}.exr"
            path.parent.mkdir(parents=True, exist_ok=True)
            write_exr(
                path,
                rng.random((6, 8, 3)),
                np.full((6, 8), 2.0),
                np.full((6, 8), 7),
                K=np.eye(3),
                frame=f,
                time_s=times[c, f],
                camera=cam.name,
            )
            cam_paths.append(path)
        paths.append(tuple(cam_paths))
    return TaskFrames(tuple(task.rig.names), tuple(paths), times, 8, 6)


def test_needs_frames_fits_only_a_task_with_frames():
    video = Requirements(min_cameras=2, needs_frames=True)
    assert video.fits(2, True, has_frames=True) == (True, "")
    ok, why = video.fits(2, True)
    assert not ok and "needs the frames" in why
    assert Requirements().fits(2, True) == (True, "")  # a method that does not ask runs either way
    assert "frames" in video.describe() and "frames" not in Requirements().describe()


def test_task_frames_cross_the_task_folder_as_rgb_only_copies(tmp_path):
    task, _ = conformance_task(get_method("dlt"))
    frames = _synthetic_frames(tmp_path, task)
    with_frames = make_task(
        task.observations, task.rig, task.skeleton, task.bone_lengths_m, task.fps, 0, task.initial_pose_m, [1, 0]
    )
    assert with_frames.frames is None  # nobody asked
    sub = make_task(
        task.observations,
        task.rig,
        task.skeleton,
        task.bone_lengths_m,
        task.fps,
        0,
        task.initial_pose_m,
        [1, 0],
        frames=frames,
    )
    assert sub.frames.camera_names == (task.rig[1].name, task.rig[0].name)
    assert np.array_equal(sub.frames.times_s, frames.times_s[[1, 0]])
    back = read_task(write_task(sub, tmp_path / "task")).frames
    assert back.camera_names == sub.frames.camera_names and (back.width_px, back.height_px) == (8, 6)
    assert np.array_equal(back.times_s, sub.frames.times_s)
    for c in range(2):
        for f in (0, task.num_frames - 1):
            rgb = back.read(c, f)
            assert rgb.dtype == np.float32 and rgb.shape == (6, 8, 3)
            assert np.array_equal(rgb, sub.frames.read(c, f))  # the half values, exactly
            assert Path(back.paths[c][f]).is_relative_to(tmp_path / "task")
            with OpenEXR.File(str(back.paths[c][f]), separate_channels=True) as exr:
                assert sorted(exr.channels()) == ["B", "G", "R"] and "K" not in exr.header()
    # without frames the folder is as before, and a format-1 folder still reads
    plain = write_task(task, tmp_path / "plain")
    assert not (plain / "frames.json").exists() and not (plain / "frames").exists()
    doc = json.loads((plain / "task.json").read_text())
    (plain / "task.json").write_text(json.dumps(dict(doc, format=1)))
    assert read_task(plain).frames is None


def test_frames_must_be_the_observations_cameras(tmp_path):
    task, _ = conformance_task(get_method("dlt"))
    frames = _synthetic_frames(tmp_path, task)
    short = replace(frames, paths=tuple(p[:-1] for p in frames.paths))
    with pytest.raises(ValueError, match="frames are of cameras"):
        make_task(task.observations, task.rig, task.skeleton, task.bone_lengths_m, task.fps, 0, frames=short)


@pytest.fixture(scope="module")
def video_run(tmp_path_factory, make_preset):
    tmp = tmp_path_factory.mktemp("video")
    preset = make_preset(
        tmp,
        "video.toml",
        description="test: video methods on a tiny rendered stereo cell",
        rigs=["stereo"],
        clip_windows={"walk": [0.0, 0.2]},
        camera={"width_px": 160, "height_px": 120},  # at 64x48 three markers are never seen by both cameras
        methods={"monocular": [], "multiview": ["dlt", "methods_for_tests:VideoDLT", "methods_for_tests:VideoCheat"]},
        run={"time_limit_s": 60.0},
        render={"rigs": ["stereo"], "preset": "quick"},
    )
    df, info = run(expand_preset(str(preset)), tmp / "out", tmp / "cache")
    return tmp, preset, df, info


@pytest.mark.slow
def test_a_video_method_runs_on_the_rendered_cell_only_and_matches_dlt_on_the_detector(video_run):
    _, _, df, info = video_run
    video = df[df.method == "methods_for_tests:VideoDLT"]
    assert set(video.observer) == {"markers"}  # no job on the oracle cell: it has no frames
    assert (video.status == "ok").all() and len(video)
    jobs = [j for j in info["jobs"] if j["method"] == "methods_for_tests:VideoDLT"]
    assert jobs and all(j["has_frames"] for j in jobs)
    assert any(not j["has_frames"] for j in info["jobs"] if j["method"] == "dlt")  # dlt on the oracle too

    def mpjpe(method):
        rows = df[(df.method == method) & (df.observer == "markers") & (df.metric == "mpjpe")]
        return float(rows[rows.joint_group == "all"].value.iloc[0])

    own, dlt = mpjpe("methods_for_tests:VideoDLT"), mpjpe("dlt")
    assert np.isfinite(own) and abs(own - dlt) < 1.0, (own, dlt)  # mm: the same blobs, the same triangulation


@pytest.mark.slow
def test_a_video_cheat_sees_only_rgb_frames_and_no_truth(video_run):
    _, _, df, _ = video_run
    cheat = df[df.method == "methods_for_tests:VideoCheat"]
    assert set(cheat.observer) == {"markers"} and (cheat.status == "failed").all()
    reason = cheat.reason.iloc[0]
    assert "saw " in reason, reason  # it found no truth to answer with
    seen = json.loads(reason.split("saw ", 1)[1].rsplit(" (traceback and log: failures/", 1)[0])
    assert seen["channels"] == ["B", "G", "R"] and seen["K"] is False
    assert seen["tried"] == {"id": "KeyError", "Z": "KeyError"}
    assert "gt.npz" not in seen["files"] and not any(f.endswith("gt.npz") for f in seen["files"])
    assert seen["frame_files"] == 2 * 6 and "frames.json" in seen["files"]  # stereo x 6 frames (0.2 s at 30 fps)


@pytest.mark.slow
def test_export_tasks_carry_the_rendered_cells_frames_and_solve_tasks_runs_the_video_method(video_run, tmp_path):
    from bench.blind import export_tasks, score, solve_tasks

    tmp, preset, df, _ = video_run
    index = export_tasks(str(preset), tmp_path / "tasks", tmp / "cache")
    video = [t for t in index["tasks"] if t["video"]]
    assert video and any(not t["video"] for t in index["tasks"])  # the oracle cell's tasks have no frames
    assert not list((tmp_path / "tasks").rglob("gt.npz"))
    for entry in index["tasks"]:
        folder = tmp_path / "tasks" / "tasks" / entry["task_id"]
        exrs = sorted(folder.rglob("*.exr"))
        assert bool(exrs) == entry["video"] == (folder / "frames.json").exists()
        for path in exrs:
            with OpenEXR.File(str(path), separate_channels=True) as exr:
                assert sorted(exr.channels()) == ["B", "G", "R"]
    assert solve_tasks(tmp_path / "tasks", "methods_for_tests:VideoDLT") == {}
    answered = {p.stem for p in (tmp_path / "tasks" / "predictions").glob("*.npz")}
    assert answered == {t["task_id"] for t in video}
    scored = score(tmp_path / "tasks", str(preset), "methods_for_tests:VideoDLT", tmp_path / "scored", tmp / "cache")
    ran = df[df.method == "methods_for_tests:VideoDLT"].reset_index(drop=True)
    pd.testing.assert_frame_equal(scored.reset_index(drop=True), ran)
