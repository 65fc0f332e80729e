import numpy as np
import pytest

from bench.motion import ClipError, to_canonical
from bench.motion.bvh import read_bvh, write_bvh
from bench.motion.contacts import foot_contacts
from bench.motion.deepmimic import clip_paths, read_deepmimic
from test_motion_deepmimic import onsets_alternate

TWO_BONES = """HIERARCHY
ROOT Hips
{{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition {root_order}
  JOINT Knee
  {{
    OFFSET 0 -40 0
    CHANNELS {knee_channels}
    End Site
    {{
      OFFSET 0 -40 0
    }}
  }}
}}
MOTION
Frames: {n}
Frame Time: 0.04
{rows}
"""


def write(tmp_path, text, name="clip.bvh"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_cmu_clips_load(cmu_dir):
    for path in sorted(cmu_dir.glob("*.bvh")):
        motion = read_bvh(path)
        assert motion.fps == 120
        assert motion.source["unit"] == "cmu" and motion.source["unit_scale"] == pytest.approx(0.056444)
        assert not motion.source["tpose_dropped"]
        canon = to_canonical(motion)
        height = np.ptp(canon.skeleton.rest_positions_m()[:, 1])
        assert 1.3 < height < 2.0, path.name
        # limb bones are rigid in the source: constant to 1e-6 m
        lengths = canon.bone_lengths_m()
        for child in ("left_knee", "left_ankle", "right_knee", "left_elbow", "right_wrist"):
            k = canon.skeleton.index(child) - 1
            assert np.ptp(lengths[:, k]) < 1e-6, child


def test_cmu_walk_contacts_alternate(cmu_dir):
    # stance phases (> 0.25 s at walking pace) alternate; shorter touches (heel strikes) are ignored here.
    # 131_02's right foot often takes two stances per left one (a split stance as the walker turns), so it
    # alternates less cleanly than 131_01: measured 1.0 and 0.73 with the default thresholds.
    for name, least in (("131_01", 1.0), ("131_02", 0.7)):
        motion = read_bvh(cmu_dir / f"{name}.bvh")
        feet = foot_contacts(motion).feet
        mid = slice(int(0.2 * motion.num_frames), int(0.8 * motion.num_frames))  # the walking part
        assert onsets_alternate(feet[mid], motion.fps, min_run_s=0.25) >= least, name
        assert 0.3 < feet.mean() < 0.8, name


def test_channel_order_is_per_joint(tmp_path):
    """Z then X intrinsic vs X then Z give different, hand-computable knee-end positions."""
    rows = "0 100 0 0 0 0 90 90 0\n" * 2  # root: no rotation; knee: first channel 90, second 90, third 0
    zx = read_bvh(
        write(
            tmp_path,
            TWO_BONES.format(
                root_order="Zrotation Yrotation Xrotation",
                knee_channels="3 Zrotation Xrotation Yrotation",
                n=2,
                rows=rows,
            ),
        ),
        unit_scale=0.01,
    )
    xz = read_bvh(
        write(
            tmp_path,
            TWO_BONES.format(
                root_order="Zrotation Yrotation Xrotation",
                knee_channels="3 Xrotation Zrotation Yrotation",
                n=2,
                rows=rows,
            ),
            "b.bvh",
        ),
        unit_scale=0.01,
    )
    # R = Rz(90) Rx(90) applied to (0, -0.4, 0): Rx(90) -> (0, 0, -0.4); Rz(90) keeps z -> (0, 0, -0.4)
    np.testing.assert_allclose(zx.joint("Knee_End")[0], [0, 0.6, -0.4], atol=1e-12)
    # R = Rx(90) Rz(90): Rz(90) -> (0.4, 0, 0); Rx keeps x -> (0.4, 0, 0)
    np.testing.assert_allclose(xz.joint("Knee_End")[0], [0.4, 0.6, 0], atol=1e-12)


def test_position_channels_on_a_child_joint_replace_its_offset(tmp_path):
    text = TWO_BONES.format(
        root_order="Zrotation Yrotation Xrotation",
        knee_channels="6 Xposition Yposition Zposition Zrotation Yrotation Xrotation",
        n=2,
        rows="0 100 0 0 0 0 0 -40 0 0 0 0\n0 100 0 0 0 0 5 -30 0 0 0 0",
    )
    motion = read_bvh(write(tmp_path, text), unit_scale="cm")
    np.testing.assert_allclose(motion.joint("Knee"), [[0, 0.6, 0], [0.05, 0.7, 0]], atol=1e-12)
    np.testing.assert_allclose(motion.joint("Knee_End")[1], [0.05, 0.3, 0], atol=1e-12)
    # the writer keeps per-frame translations of that joint
    back = read_bvh(write_bvh(motion, tmp_path / "rt.bvh"))
    np.testing.assert_allclose(back.positions_m, motion.positions_m, atol=1e-6)


def test_unit_detection(tmp_path):
    text = TWO_BONES.format(
        root_order="Zrotation Yrotation Xrotation",
        knee_channels="3 Zrotation Yrotation Xrotation",
        n=2,
        rows="0 170 0 0 0 0 0 0 0\n0 170 0 0 0 0 0 0 0",
    )
    # a 170-unit figure: centimetres make it 1.7 m (inches 4.3 m, CMU units 9.6 m, metres 170 m)
    cm = read_bvh(write(tmp_path, text.replace("OFFSET 0 -40 0", "OFFSET 0 -85 0")))
    assert cm.source["unit"] == "cm"
    np.testing.assert_allclose(cm.joint("Knee_End")[0], [0, 0.0, 0], atol=1e-12)
    # the same file read with an explicit scale
    assert read_bvh(write(tmp_path, text, "m.bvh"), unit_scale=0.01).joint("Knee_End")[0][1] == pytest.approx(0.9)


def test_round_trip_cmu_and_deepmimic(tmp_path, cmu_dir):
    for motion in (read_bvh(cmu_dir / "131_03.bvh"), read_deepmimic(clip_paths()["spinkick"])):
        back = read_bvh(write_bvh(motion, tmp_path / f"{motion.name}.bvh"))
        assert back.fps == motion.fps and back.num_frames == motion.num_frames
        sk = motion.skeleton
        # a leaf joint (DeepMimic's head_top, wrists, toes) is written as an End Site: "<parent>_End"
        leaves = set(range(sk.num_joints)) - set(sk.parents.tolist())
        names = [
            f"{sk.joint_names[sk.parents[j]]}_End" if j in leaves and not n.endswith("_End") else n
            for j, n in enumerate(sk.joint_names)
        ]
        shared = [back.skeleton.index(n) for n in names]
        assert np.abs(back.positions_m[:, shared] - motion.positions_m).max() < 1e-6
        np.testing.assert_allclose(to_canonical(back).positions_m, to_canonical(motion).positions_m, atol=1e-6)


def test_export_has_real_end_sites_and_fixed_notation(tmp_path):
    motion = read_deepmimic(clip_paths()["spinkick"])
    text = write_bvh(motion, tmp_path / "s.bvh").read_text()
    hierarchy = text.split("MOTION")[0]
    # leaves are End Sites with their rest offsets, not joints with always-zero rotation channels
    for leaf in ("head_top", "left_wrist", "right_wrist", "left_toe", "right_toe"):
        assert f"JOINT {leaf}" not in hierarchy
    assert hierarchy.count("End Site") == 5
    lines = hierarchy.splitlines()
    end_offsets = [lines[i + 2].split()[1:] for i, ln in enumerate(lines) if ln.strip() == "End Site"]
    assert all(np.linalg.norm(np.array(o, dtype=float)) > 0.1 for o in end_offsets)
    assert ["0.133500000", "-0.050000000", "0.000000000"] in end_offsets  # the toe tip below the ankle
    # fixed notation only, no negative zero
    tokens = [t for t in text.replace("Frame Time:", "").split() if t[0].isdigit() or t[0] == "-"]
    assert tokens and not [t for t in tokens if "e" in t.lower() or t.strip("-0.") == "" and t[0] == "-"]
    assert text.count("CHANNELS") == motion.skeleton.num_joints - 5


def cgspeed_copy(cmu_dir, tmp_path) -> tuple:
    """131_01 renamed to the cgspeed/MotionBuilder names, with a T-pose frame in front."""
    text = (cmu_dir / "131_01.bvh").read_text()
    for old, new in (
        ("LeftHip", "LeftUpLeg"),
        ("RightHip", "RightUpLeg"),
        ("LeftKnee", "LeftLeg"),
        ("RightKnee", "RightLeg"),
        ("LeftAnkle", "LeftFoot"),
        ("RightAnkle", "RightFoot"),
        ("LeftToe", "LeftToeBase"),
        ("RightToe", "RightToeBase"),
        ("LeftShoulder", "LeftArm"),
        ("RightShoulder", "RightArm"),
        ("LeftCollar", "LeftShoulder"),
        ("RightCollar", "RightShoulder"),
        ("LeftElbow", "LeftForeArm"),
        ("RightElbow", "RightForeArm"),
        ("LeftWrist", "LeftHand"),
        ("RightWrist", "RightHand"),
        ("Chest2", "Spine1"),
        ("Chest", "Spine"),
    ):
        text = text.replace(f" {old}\n", f" {new}\n")
    head, motion = text.split("MOTION\n")
    lines = motion.splitlines()
    n = int(lines[0].split(":")[1])
    tpose = " ".join(["0"] * len(lines[2].split()))
    text = head + "MOTION\n" + f"Frames: {n + 1}\n" + lines[1] + "\n" + tpose + "\n" + "\n".join(lines[2:]) + "\n"
    return write(tmp_path, text, "cgspeed.bvh"), read_bvh(cmu_dir / "131_01.bvh")


def test_cgspeed_naming_and_leading_tpose(cmu_dir, tmp_path):
    path, original = cgspeed_copy(cmu_dir, tmp_path)
    renamed = read_bvh(path)
    assert renamed.source["tpose_dropped"] and renamed.num_frames == original.num_frames
    np.testing.assert_allclose(to_canonical(renamed).positions_m, to_canonical(original).positions_m, atol=1e-9)
    kept = read_bvh(path, keep_tpose=True)
    assert kept.num_frames == original.num_frames + 1 and not kept.source["tpose_dropped"]


BAD = {
    "truncated": ("cut", "truncated: header says 3 frames, file has 2"),
    "wrong count": ("0 100 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0", "expected 9 values, got 8"),
    "non-numeric": ("0 100 0 0 0 0 0 0 0\n0 100 0 0 zero 0 0 0 0\n0 100 0 0 0 0 0 0 0", "non-numeric value 'zero'"),
    "nan": ("0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0\n0 100 0 nan 0 0 0 0 0", "NaN or Inf"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_motion_sections(tmp_path, case):
    rows, cause = BAD[case]
    good = "\n".join(["0 100 0 0 0 0 0 0 0"] * 3)
    text = TWO_BONES.format(
        root_order="Zrotation Yrotation Xrotation",
        knee_channels="3 Zrotation Yrotation Xrotation",
        n=3,
        rows=good if rows == "cut" else rows,
    )
    if rows == "cut":
        text = text.rstrip().rsplit("\n", 1)[0] + "\n"
    path = write(tmp_path, text)
    with pytest.raises(ClipError) as err:
        read_bvh(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}:") and cause in msg
    if case in ("wrong count", "non-numeric", "nan"):
        bad_line = {"wrong count": 19, "non-numeric": 20, "nan": 21}[case]  # first motion row is line 19
        assert err.value.line == bad_line


def test_missing_motion_zero_frames_and_truncated_hierarchy(tmp_path):
    base = TWO_BONES.format(
        root_order="Zrotation Yrotation Xrotation",
        knee_channels="3 Zrotation Yrotation Xrotation",
        n=2,
        rows="0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0",
    )
    cases = {
        "no MOTION section": base.split("MOTION")[0],
        "zero frames": base.replace("Frames: 2", "Frames: 0"),
        "file ends while reading the hierarchy": "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\nMOTION\nFrames: 1\n",
        "expected a number for OFFSET": base.replace("OFFSET 0 -40 0", "OFFSET 0 abc 0", 1),
        "unknown channel": base.replace("Xrotation\n  JOINT", "Wrotation\n  JOINT"),
    }
    for cause, text in cases.items():
        path = write(tmp_path, text, "x.bvh")
        with pytest.raises(ClipError, match=cause) as err:
            read_bvh(path)
        assert str(path) in str(err.value)


# ---- physical ranges: absurd clips fail when read, naming the file (and line) ---------------------------


def two_bones(n=3, rows=None, frame_time="0.04", knee="0 -40 0"):
    """TWO_BONES in cm (a 0.8 m figure), n frames of `rows` (default: standing still)."""
    text = TWO_BONES.format(
        root_order="Zrotation Yrotation Xrotation",
        knee_channels="3 Zrotation Yrotation Xrotation",
        n=n,
        rows=rows or "\n".join(["0 100 0 0 0 0 0 0 0"] * n),
    )
    return text.replace("Frame Time: 0.04", f"Frame Time: {frame_time}").replace("OFFSET 0 -40 0", f"OFFSET {knee}", 1)


PHYSICAL = {
    # case: (text, read_bvh options, cause, line)
    "one frame": (two_bones(n=1), {}, "the clip has 1 frame; at least 2 are needed", 17),
    "frame time too short": (
        two_bones(frame_time="1e-9"),
        {},
        "Frame Time 1e-09 s is outside 0.0001 .. 1 s (1 to 10,000 fps)",
        18,
    ),
    "frame time too long": (two_bones(frame_time="1e7"), {}, "Frame Time 1e+07 s is outside 0.0001 .. 1 s", 18),
    "huge offset": (two_bones(knee="1e300 0 0"), {}, "OFFSET 1e300 is beyond ±1e+07 file units", 8),
    "huge channel value": (
        two_bones(rows="0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 1e300 0"),
        {},
        "value 1e+300 in channel 7 (Knee Yrotation) is beyond ±1e+07",
        21,
    ),
    "huge root position": (
        two_bones(rows="0 100 0 0 0 0 0 0 0\n0 100 0 0 0 0 0 0 0\n0 100 5e6 0 0 0 0 0 0"),
        {"unit_scale": "cm"},
        "a local translation of 5e+04 m is beyond ±10000 m",
        None,
    ),
    "giant (given scale)": (
        two_bones(),
        {"unit_scale": 1.0},
        "the performer is 80 m tall (vertical extent of the rest pose), outside 0.3 .. 3 m",
        None,
    ),
    "dwarf (given unit)": (two_bones(), {"unit_scale": "mm"}, "the performer is 0.08 m tall", None),
    "giant (detected unit)": (two_bones(knee="0 -1e6 0"), {}, "the performer is 1e+03 m tall", None),
    "bad unit scale": (two_bones(), {"unit_scale": -1.0}, "unit_scale must be a positive number", None),
}


@pytest.mark.parametrize("case", sorted(PHYSICAL))
def test_absurd_clips_are_rejected_naming_the_file(tmp_path, case):
    text, options, cause, line = PHYSICAL[case]
    path = write(tmp_path, text, "walk.bvh")
    with pytest.raises(ClipError) as err:
        read_bvh(path, **options)
    assert cause in str(err.value), str(err.value)
    assert str(err.value).startswith(f"{path}:" if line is None else f"{path}:{line}: ")
    assert err.value.path == str(path) and err.value.line == line


def test_physical_range_edges_are_accepted(tmp_path):
    for frame_time, fps in (("0.0001", 10_000), ("1", 1)):
        motion = read_bvh(write(tmp_path, two_bones(n=2, frame_time=frame_time), f"{fps}.bvh"))
        assert motion.fps == fps and motion.num_frames == 2
    # a 0.3 m figure (two 15 cm bones) and a 3 m one, in the units given
    assert read_bvh(write(tmp_path, two_bones(knee="0 -15 0"), "small.bvh"), unit_scale=0.01).num_frames == 3
    assert read_bvh(write(tmp_path, two_bones(knee="0 -260 0"), "tall.bvh"), unit_scale=0.01).num_frames == 3


def test_performer_height_is_the_rest_pose_vertical_extent(cmu_dir):
    from bench.motion.core import performer_height_m

    for path in sorted(cmu_dir.glob("*.bvh")):
        motion = read_bvh(path)
        height = performer_height_m(motion.skeleton, motion.local)
        assert height == pytest.approx(np.ptp(to_canonical(motion).skeleton.rest_positions_m()[:, 1]), abs=0.05)
        assert 1.3 < height < 2.0


def test_clip_shorter_than_one_exposure_names_the_file(tmp_path):
    from bench.motion.resample import frame_times_s

    motion = read_bvh(write(tmp_path, two_bones(n=2, frame_time="0.008"), "short.bvh"), unit_scale="cm")
    assert len(frame_times_s(motion, 30.0, 0.008)) == 1
    with pytest.raises(ClipError) as err:
        frame_times_s(motion, 30.0, 1 / 60)
    msg = str(err.value)
    assert msg.startswith(f"{tmp_path / 'short.bvh'}: ") and "shorter than one 0.0166667 s exposure" in msg
    window = read_bvh(write(tmp_path, two_bones(n=10), "long.bvh"), unit_scale="cm").window(0.0, 0.04)
    with pytest.raises(ClipError, match=r"long\.bvh: .*window \[0, 0\.04\] s lasts 0\.04 s"):
        frame_times_s(window, 30.0, 0.05)
