import subprocess
import sys

import numpy as np
import pytest

from bench.cli import main
from bench.motion.bvh import read_bvh
from bench.motion.deepmimic import clip_paths, read_deepmimic


def test_clips_lists_embedded_and_folder_clips(capsys, cmu_dir):
    assert main(["clips", "--clips", str(cmu_dir)]) == 0
    out = capsys.readouterr().out
    for name in list(clip_paths()) + ["131_01", "131_02", "131_03"]:
        assert name in out
    assert "18 clips" in out and "mocap.cs.cmu.edu" in out


def test_clips_reads_folders_from_the_environment(capsys, cmu_dir, monkeypatch):
    monkeypatch.setenv("MOCAPBENCH_CLIPS", str(cmu_dir))
    assert main(["clips"]) == 0
    assert "131_03" in capsys.readouterr().out


def test_export_writes_a_readable_bvh(tmp_path, capsys):
    out = tmp_path / "kick.bvh"
    assert main(["clips", "--export", "kick", str(out)]) == 0
    back, original = read_bvh(out), read_deepmimic(clip_paths()["kick"])
    sk = original.skeleton
    leaves = set(range(sk.num_joints)) - set(sk.parents.tolist())  # head_top, wrists, toes: End Sites
    names = [f"{sk.joint_names[sk.parents[j]]}_End" if j in leaves else n for j, n in enumerate(sk.joint_names)]
    idx = [back.skeleton.index(n) for n in names]
    assert np.abs(back.positions_m[:, idx] - original.positions_m).max() < 1e-6
    assert "JOINT head_top" not in out.read_text() and out.read_text().count("End Site") == 5


@pytest.mark.slow
def test_bad_input_prints_one_line_and_exits_2(tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    for args, cause in (
        (["--clips", str(empty)], "no clips (*.bvh) in this folder"),
        (["--clips", str(bad)], "broken.bvh: no MOTION section"),
        (["--export", "nope", str(tmp_path / "x.bvh")], "unknown clip 'nope'"),
    ):
        proc = subprocess.run([sys.executable, "-m", "bench.cli", "clips", *args], capture_output=True, text=True)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and cause in lines[0], proc.stderr
    assert not (tmp_path / "x.bvh").exists()


def test_clips_check_reports_the_truths_one_frame_glitches(capsys):
    """The embedded roll has two one-frame glitches (the pelvis chain at frame 51, the head at 60):
    a count column and one line each, with the frames the temporal metrics leave out."""
    assert main(["clips", "--check"]) == 0
    out = capsys.readouterr().out
    assert "glitches" in out
    assert "roll: glitch at frame 51" in out and "roll: glitch at frame 60" in out and "(frames 59-61)" in out
    assert "walk: glitch" not in out and "kick: glitch" not in out


def test_a_datasets_manifest_lists_the_truths_glitches(tmp_path):
    import json
    from dataclasses import replace

    from bench.config import load_rig
    from bench.dataset import build_dataset
    from bench.motion.catalog import find_clip

    clip = replace(find_clip("roll"), window_s=(0.7, 1.1))  # frames 42-66 of the 60 fps roll
    ds = build_dataset(clip, load_rig("mono-front", overrides={"width_px": 32, "height_px": 24}), tmp_path)
    manifest = json.loads((ds.path / "manifest.json").read_text())
    assert [g["frame"] for g in manifest["truth_glitches"]] == [9, 18]  # 51 and 60 of the whole clip
