"""A corpus of malformed inputs, each run through the command line (`bench.cli.main`).

Every case writes one tiny bad input under ``tmp_path`` (a preset, a rig, a scene, a BVH clip,
a task folder's calibration, a run folder, a baseline) or gives one bad flag, and checks the
user-error contract of `bench.errors.InputError`:

* exit status 2, and stderr is exactly one line ``mocapbench <command>: error: ...``;
* the line names the file at fault (its name; with the line number for a BVH clip) and the
  field (the dotted key, e.g. ``camera.width_px``, or the flag, e.g. ``--noise-px``);
* no traceback, and nothing was written: the folder of the case (``--out``, ``--cache`` and
  ``$MOCAPBENCH_CACHE`` all point into it, and it is the working directory) holds exactly the
  inputs the case wrote.

Each case must fail while its inputs are parsed and validated, before any dataset is built,
so the whole corpus runs in seconds. One table per input surface; `test_corpus_size` keeps
the corpus from silently shrinking.
"""

from __future__ import annotations

import dataclasses
import json
import socket
from pathlib import Path

import pytest

from bench.cli import main

REPO = Path(__file__).resolve().parents[1]
STUDIO = (REPO / "scenes" / "studio.toml").read_text()


@dataclasses.dataclass(frozen=True)
class Case:
    """One malformed input: the command line (``{tmp}`` is the case's folder), the files to
    write there first, and what the one-line error must name."""

    id: str
    argv: tuple[str, ...]
    files: dict = dataclasses.field(default_factory=dict)  # name -> text (str) or bytes
    names: str | None = None  # the file the error must name (a name under tmp, or a path)
    field: str | None = None  # the field or flag it must name
    says: str | None = None  # a word the cause must contain (a hint, a range)
    marks: tuple = ()


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def check(case: Case, tmp_path: Path, capsys, monkeypatch) -> None:
    tmp = str(tmp_path)
    for name, content in case.files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            path.write_bytes(content)
        else:
            path.write_text(content.replace("{tmp}", tmp))
    monkeypatch.chdir(tmp_path)  # relative defaults (.mocapbench/..., reports/) land here
    monkeypatch.setenv("MOCAPBENCH_CACHE", str(tmp_path / "cache"))
    before = _snapshot(tmp_path)
    capsys.readouterr()
    code = main([a.replace("{tmp}", tmp) for a in case.argv])
    out, err = capsys.readouterr()
    assert "Traceback" not in err + out
    lines = err.splitlines()
    assert code == 2, f"exit {code}, stderr: {err!r}"
    assert len(lines) == 1 and lines[0].strip(), f"expected one line on stderr, got {err!r}"
    line = lines[0]
    assert line.startswith(f"mocapbench {case.argv[0]}: error: "), line
    if case.names is not None:
        assert case.names.replace("{tmp}", tmp) in line, f"file {case.names!r} not named: {line}"
    if case.field is not None:
        assert case.field in line, f"field {case.field!r} not named: {line}"
    if case.says is not None:
        assert case.says in line, f"{case.says!r} not said: {line}"
    assert _snapshot(tmp_path) == before, f"written before the error: {sorted(_snapshot(tmp_path) - before)}"


def params(cases: list[Case]):
    return [pytest.param(c, id=c.id, marks=c.marks) for c in cases]


RUN = ("run", "--out", "{tmp}/out", "--cache", "{tmp}/cache")


# ---- 1. preset files -----------------------------------------------------------------------------

PRESET_BASE = {
    "": 'clips = ["walk"]\nrigs = ["mono-front"]',
    "methods": 'monocular = ["taylor"]',
}


def preset(**sections: str) -> str:
    """A small valid preset with lines added per section (``top`` = before any table;
    ``render_overrides`` = ``[render.overrides]``); a section given as None is dropped."""
    parts = dict(PRESET_BASE)
    for key, text in sections.items():
        key = "" if key == "top" else key.replace("_", ".") if key in ("render_overrides", "report_reference") else key
        if text is None:
            parts.pop(key, None)
        elif key == "" and "clips" in text and "rigs" in text:
            parts[""] = text
        elif text.split("=")[0].strip() + " =" in parts.get(key, ""):  # the section's key, replaced
            parts[key] = text
        else:
            parts[key] = (parts.get(key, "") + "\n" + text).strip()
    out = [parts.pop("", "")]
    out += [f"[{k}]\n{v}" for k, v in parts.items()]
    return "\n".join(out) + "\n"


def preset_case(id, field, says=None, files=None, names="bad.toml", marks=(), argv_extra=(), **sections) -> Case:
    return Case(
        id,
        RUN + ("--preset", "{tmp}/bad.toml") + tuple(argv_extra),
        {"bad.toml": preset(**sections), **(files or {})},
        names=names,
        field=field,
        says=says,
        marks=marks,
    )


PRESET_CASES = [
    preset_case("unknown-top-level-key", "clipz", top='clipz = ["kick"]'),
    preset_case("typo-run-time_limt_s", "run.time_limt_s", "did you mean", run="time_limt_s = 5.0"),
    preset_case("typo-methods-multivew", "methods.multivew", "did you mean", methods='multivew = ["dlt"]'),
    preset_case("typo-observer-nosie_px", "observer.nosie_px", "did you mean", observer="nosie_px = 1.0"),
    preset_case("typo-camera-widht_px", "camera.widht_px", "did you mean", camera="widht_px = 160"),
    preset_case("typo-render-sceen", "render.sceen", "did you mean", render='sceen = "studio"'),
    preset_case("camera-width-is-a-string", "camera.width_px", camera='width_px = "160"'),
    preset_case("time_limit_s-is-a-word", "run.time_limit_s", run='time_limit_s = "fast"'),
    preset_case("seed-too-large", "run.seeds", run="seeds = [100000000000000000000]"),
    preset_case("zero-replicates", "run.replicates", run="replicates = 0"),
    preset_case("replicates-and-seeds", "run.replicates", run="replicates = 2\nseeds = [0, 1]"),
    preset_case("box_px-empty-list", "observer.box_px", observer="box_px = []"),
    preset_case(
        "report-reference-not-an-observer-level",
        "report.reference.noise_px",
        "not one of the preset's [observer] noise_px",
        observer="noise_px = [0.0, 1.0]",
        report_reference="noise_px = 2.0",
    ),
    preset_case(
        "report-reference-unknown-observer",
        "report.reference.observer",
        "films no cell",
        report_reference='observer = "markerz"',
    ),
    preset_case("clip-listed-twice", "clips", "twice", top='clips = ["walk", "walk"]\nrigs = ["mono-front"]'),
    preset_case("memory-limit-too-small", "run.memory_limit_gb", run="memory_limit_gb = 0.1"),
    preset_case("camera-fps-1e7", "camera.fps", camera="fps = 1e7"),
    preset_case("exposure-longer-than-rig-frame", "camera.exposure_s", "30 fps", camera="exposure_s = 0.5"),
    preset_case("camera-below-floor", "camera.height_m", camera="height_m = -50"),
    preset_case("dropout-above-one", "observer.dropout", observer="dropout = 1.5"),
    preset_case("occlusion-unknown-mode", "observer.occlusion", observer='occlusion = "hidden"'),
    preset_case("unknown-clip", "clips[0]", "nope", top='clips = ["nope"]\nrigs = ["mono-front"]'),
    preset_case("missing-rig", "rigs[0]", "no-such-rig", top='clips = ["walk"]\nrigs = ["no-such-rig"]'),
    preset_case("unknown-method", "methods.monocular[0]", "nope", methods='monocular = ["nope"]'),
    preset_case("method-bad-argument", "methods.monocular[0]", methods='monocular = ["lowpass(taylor, -6)"]'),
    preset_case("no-methods", "methods", methods=None),
    preset_case("monocular_cameras-some", "methods.monocular_cameras", methods='monocular_cameras = "some"'),
    preset_case("window-for-other-clip", "clip_windows.kick", clip_windows="kick = [0.0, 1.0]"),
    preset_case("window-start-after-end", "clip_windows.walk", clip_windows="walk = [0.9, 0.3]"),
    preset_case("window-one-number", "clip_windows.walk", clip_windows="walk = [0.9]"),
    preset_case("render-rig-not-in-preset", "render.rigs", "stereo", render='rigs = ["stereo"]'),
    preset_case("render-unknown-scene", "render.scene", render='rigs = ["mono-front"]\nscene = "nope"'),
    preset_case("render-unknown-preset", "render.preset", render='rigs = ["mono-front"]\npreset = "quik"'),
    preset_case(
        "render-override-bad-key", "render.overrides.spq", render='rigs = ["mono-front"]', render_overrides="spq = 4"
    ),
    preset_case(
        "render-override-bad-value", "render.overrides.spp", render='rigs = ["mono-front"]', render_overrides="spp = 0"
    ),
    Case(
        "not-toml",
        RUN + ("--preset", "{tmp}/bad.toml"),
        {"bad.toml": 'clips = ["walk"\n'},
        names="bad.toml",
        says="not valid TOML",
    ),
    Case("empty-file", RUN + ("--preset", "{tmp}/bad.toml"), {"bad.toml": ""}, names="bad.toml", field="clips"),
    Case("preset-file-missing", RUN + ("--preset", "{tmp}/none.toml"), names="none.toml", says="no such preset"),
    Case("preset-is-a-folder", RUN + ("--preset", "{tmp}/dir.toml"), {"dir.toml/x": ""}, names="dir.toml"),
]


@pytest.mark.parametrize("case", params(PRESET_CASES))
def test_preset_files(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 2. rig files --------------------------------------------------------------------------------

RIG_BASE = """description = "a bad rig (30 fps by default)"
[camera]
{camera}
[[cameras]]
name = "front"
azimuth_deg = 0.0
{cameras}
{more}
"""


def rig(camera="", cameras="", more="") -> str:
    return RIG_BASE.format(camera=camera, cameras=cameras, more=more)


def rig_case(id, field, says=None, via="preset", text=None, **parts) -> Case:
    files = {"bad-rig.toml": text if text is not None else rig(**parts)}
    if via == "preset":
        files["p.toml"] = preset(top='clips = ["walk"]\nrigs = ["{tmp}/bad-rig.toml"]')
        argv = RUN + ("--preset", "{tmp}/p.toml")
    elif via == "observe":
        argv = (
            "observe",
            "--clip",
            "walk",
            "--rig",
            "{tmp}/bad-rig.toml",
            "--out",
            "{tmp}/out/o.npz",
            "--cache",
            "{tmp}/cache",
        )
    else:
        argv = ("render", "--clip", "walk", "--rig", "{tmp}/bad-rig.toml", "--cache", "{tmp}/cache")
    return Case(f"{id}-via-{via}", argv, files, names="bad-rig.toml", field=field, says=says)


RIG_CASES = [
    rig_case("unknown-key-with-hint", "camera.hfvo_deg", "did you mean", camera="hfvo_deg = 60.0"),
    rig_case("unknown-key-with-hint", "camera.hfvo_deg", "did you mean", via="observe", camera="hfvo_deg = 60.0"),
    rig_case("missing-azimuth", "cameras[1].azimuth_deg", more='[[cameras]]\nname = "side"'),
    rig_case("hfov-200", "camera.hfov_deg", camera="hfov_deg = 200.0"),
    rig_case("hfov-200", "camera.hfov_deg", via="render", camera="hfov_deg = 200.0"),
    rig_case("dist-three-values", "cameras[0].dist", cameras="dist = [0.1, 0.0, 0.0]"),
    rig_case("sensor-bits-17", "sensor.bits", more="[sensor]\nbits = 17"),
    rig_case("duplicate-camera-names", "cameras", "unique", more='[[cameras]]\nname = "front"\nazimuth_deg = 90.0'),
    rig_case("fps-zero", "camera.fps", camera="fps = 0"),
    rig_case("exposure-longer-than-frame", "camera.exposure_s", "longer than one frame", camera="exposure_s = 0.05"),
    rig_case("exposure-longer-than-frame", "camera.exposure_s", via="observe", camera="exposure_s = 0.05"),
    rig_case("camera-below-floor", "cameras[0].height_m", cameras="height_m = -1.0"),
    rig_case("no-cameras", "cameras", text='description = "none"\n'),
    rig_case("not-toml", None, "not valid TOML", text="[camera\n"),
]


@pytest.mark.parametrize("case", params(RIG_CASES))
def test_rig_files(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 3. scene files ------------------------------------------------------------------------------


def scene_case(id, field, old, new, says=None, via="preset") -> Case:
    assert old in STUDIO, old
    files = {"bad-scene.toml": STUDIO.replace(old, new, 1)}
    if via == "preset":
        files["p.toml"] = preset(render='rigs = ["mono-front"]\nscene = "{tmp}/bad-scene.toml"')
        argv = RUN + ("--preset", "{tmp}/p.toml")
    else:
        argv = (
            "render",
            "--clip",
            "walk",
            "--rig",
            "mono-front",
            "--scene",
            "{tmp}/bad-scene.toml",
            "--cache",
            "{tmp}/cache",
        )
    return Case(f"{id}-via-{via}", argv, files, names="bad-scene.toml", field=field, says=says)


SCENE_CASES = [
    scene_case("unknown-key", "floor.roughnes", "roughness = 0.6", "roughness = 0.6\nroughnes = 0.5", "did you mean"),
    scene_case("negative-size", "floor.size_m", "size_m = 12.0", "size_m = -12.0"),
    scene_case("negative-size", "floor.size_m", "size_m = 12.0", "size_m = -12.0", via="render"),
    scene_case("nan-roughness", "floor.roughness", "roughness = 0.6", "roughness = nan"),
    scene_case(
        "light-target-is-centre", "lights[0].target_m", "target_m = [0.0, 1.0, 0.0]", "target_m = [3.0, 4.0, 3.0]"
    ),
    scene_case("render-preset-unknown-key", "render.quick.sppp", "spp = 4\n", "sppp = 4\n"),
    scene_case("subframes-above-spp", "subframes", "subframes = 2\n", "subframes = 8\n"),
    scene_case("subframes-above-spp", "subframes", "subframes = 2\n", "subframes = 8\n", via="render"),
    scene_case("no-lights", "lights", "[[lights]]", "[[lightz]]"),
]


@pytest.mark.parametrize("case", params(SCENE_CASES))
def test_scene_files(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 4. clips (BVH) ------------------------------------------------------------------------------

BVH = """HIERARCHY
ROOT Hips
{{
  OFFSET 0.0 0.0 0.0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT Chest
  {{
    OFFSET 0.0 {offset} 0.0
    CHANNELS 3 Zrotation Yrotation Xrotation
    End Site
    {{
      OFFSET 0.0 20.0 0.0
    }}
  }}
}}
MOTION
Frames: {frames}
Frame Time: {frame_time}
{motion}
"""
GOOD_ROWS = [
    "0.0 90.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0",
    "1.0 90.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0",
    "2.0 90.0 0.0 0.0 0.0 0.0 0.0 0.0 0.0",
]


def bvh(offset="10.0", frames=3, frame_time="0.0333333", rows=GOOD_ROWS) -> str:
    return BVH.format(offset=offset, frames=frames, frame_time=frame_time, motion="\n".join(rows))


def clip_case(id, text, says=None, via="clips") -> Case:
    files = {"bad.bvh": text}
    if via == "clips":
        argv = ("clips", "--export", "{tmp}/bad.bvh", "{tmp}/out/clip.bvh")
        files["out/.keep"] = ""
    elif via == "render":
        argv = ("render", "--clip", "{tmp}/bad.bvh", "--rig", "mono-front", "--cache", "{tmp}/cache")
    else:
        argv = (
            "observe",
            "--clip",
            "{tmp}/bad.bvh",
            "--rig",
            "mono-front",
            "--out",
            "{tmp}/out/o.npz",
            "--cache",
            "{tmp}/cache",
        )
    # A clip file has no keys: the line number is the field.
    return Case(f"{id}-via-{via}", argv, files, names="bad.bvh:", says=says)


CLIP_CASES = [
    clip_case("truncated", bvh()[: bvh().index("MOTION") - 20]),
    clip_case("truncated-motion", bvh(frames=5), "truncated"),
    clip_case("one-frame", bvh(frames=1, rows=GOOD_ROWS[:1]), "1 frame"),
    clip_case("frame-time-1e-9", bvh(frame_time="1e-9"), "Frame Time"),
    clip_case("frame-time-1e7", bvh(frame_time="1e7"), "Frame Time"),
    clip_case("offset-1e300", bvh(offset="1e300")),
    clip_case("nan-in-motion", bvh(rows=GOOD_ROWS[:2] + ["2.0 nan 0.0 0.0 0.0 0.0 0.0 0.0 0.0"])),
    clip_case("non-numeric-value", bvh(rows=GOOD_ROWS[:2] + ["2.0 ninety 0.0 0.0 0.0 0.0 0.0 0.0 0.0"]), "non-numeric"),
    clip_case("short-motion-row", bvh(rows=GOOD_ROWS[:2] + ["2.0 90.0"]), "expected 9 values"),
    clip_case("no-motion-section", bvh()[: bvh().index("MOTION")].replace("\nMOTION", "")),
    clip_case("nan-in-motion", bvh(rows=GOOD_ROWS[:2] + ["2.0 nan 0.0 0.0 0.0 0.0 0.0 0.0 0.0"]), via="observe"),
    clip_case("frame-time-1e7", bvh(frame_time="1e7"), "Frame Time", via="observe"),
    clip_case("one-frame", bvh(frames=1, rows=GOOD_ROWS[:1]), "1 frame", via="render"),
]


@pytest.mark.parametrize("case", params(CLIP_CASES))
def test_clip_files(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 5. calibration files -------------------------------------------------------------------------
# No command takes a calibration file as an argument: one is read only from a task folder
# (`solve-tasks DIR`: DIR/tasks/<id>/calibration.json, after task.json and observations.npz).
# These cases fail today (a traceback; DIR/predictions/ is made before any task is read): see
# bench/blind.py:solve_tasks and bench/sealed.py:read_task.

INDEX = json.dumps({"format": 1, "tasks": [{"task_id": "t"}]})
SOLVE = ("solve-tasks", "{tmp}/tasks-dir", "--method", "dlt")

CALIBRATION_CASES = [
    Case(
        "solve-tasks-task-json-not-json",
        SOLVE,
        {"tasks-dir/index.json": INDEX, "tasks-dir/tasks/t/task.json": "{not json"},
        names="task.json",
    ),
    Case(
        "solve-tasks-calibration-not-json",
        SOLVE,
        {"tasks-dir/index.json": INDEX, "tasks-dir/tasks/t/task.json": "{}", "tasks-dir/tasks/t/calibration.json": "{"},
        names="tasks/t/",
    ),
]


@pytest.mark.parametrize("case", params(CALIBRATION_CASES))
def test_calibration_files(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 6. flags ------------------------------------------------------------------------------------

OBSERVE = ("observe", "--clip", "walk", "--rig", "mono-front", "--out", "{tmp}/out/o.npz", "--cache", "{tmp}/cache")


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


FLAG_CASES = [
    Case("observe-dropout-1.5", OBSERVE + ("--dropout", "1.5"), field="--dropout"),
    Case("observe-noise-negative", OBSERVE + ("--noise-px", "-1"), field="--noise-px"),
    Case("observe-noise-nan", OBSERVE + ("--noise-px", "nan"), field="--noise-px"),
    Case("observe-width-height-zero", OBSERVE + ("--width", "0", "--height", "0"), field="--width"),
    Case("observe-unknown-observer", OBSERVE + ("--observer", "eyes"), field="--observer"),
    Case(
        "observe-unknown-clip",
        ("observe", "--clip", "nope", "--rig", "mono-front", "--out", "{tmp}/out/o.npz", "--cache", "{tmp}/cache"),
        says="nope",
    ),
    Case(
        "observe-unknown-rig",
        ("observe", "--clip", "walk", "--rig", "nope", "--out", "{tmp}/out/o.npz", "--cache", "{tmp}/cache"),
        says="nope",
    ),
    Case("run-method-bad-argument", RUN + ("--method", "lowpass(taylor,-6)"), field="--method"),
    Case("run-method-unknown", RUN + ("--method", "nope"), field="--method", says="nope"),
    Case("run-scheduler-closed-port", RUN + ("--scheduler", f"tcp://127.0.0.1:{_closed_port()}"), field="--scheduler"),
    Case("run-scheduler-bad-port", RUN + ("--scheduler", "tcp://127.0.0.1:port"), field="--scheduler"),
    Case("run-jobs-zero", RUN + ("--jobs", "0"), field="--jobs"),
    Case("run-unknown-preset", RUN + ("--preset", "nope"), names="nope.toml"),
    Case("analyze-link-negative", ("analyze", "--link-m", "-1"), field="--link-m"),
    Case("analyze-samples-zero", ("analyze", "--samples", "0"), field="--samples"),
    Case("analyze-focal-not-a-number", ("analyze", "--focal-px", "wide"), field="--focal-px"),
    Case("analyze-elevation-inf", ("analyze", "--elevations-deg", "inf"), field="--elevations-deg"),
    Case(
        "render-set-no-equals",
        ("render", "--clip", "walk", "--rig", "mono-front", "--set", "spp", "--cache", "{tmp}/cache"),
        field="spp",
    ),
    Case(
        "render-set-bad-key",
        ("render", "--clip", "walk", "--rig", "mono-front", "--set", "spq=4", "--cache", "{tmp}/cache"),
        field="spq",
    ),
    Case("unknown-flag", RUN + ("--fast",), says="--fast"),
    Case("check-plugin-coverage-200", ("check-plugin", "dlt", "--min-coverage", "200"), field="--min-coverage"),
]


@pytest.mark.parametrize("case", params(FLAG_CASES))
def test_flags(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 7. run folders and baselines (report, gate) --------------------------------------------------

SCHEMA_XFAIL = (pytest.mark.xfail(strict=True, reason="gate/report schema checks in progress"),)
#: A small valid baseline (format 4; not the committed one, whose format may lag behind).
BASELINE = {
    "format": 4,
    "preset": "quick",
    "config_key": "0123",
    "config": {"preset": "quick", "seeds": [0, 1, 2]},
    "tolerances": {"relative": 0.05, "absolute_by_unit": {"mm": 1.0}, "per_metric": {}, "alpha": 0.05},
    "values": {
        "multi-view | oracle box_px=1 noise_px=0 | dlt | mpjpe | all": {
            "value": 10.9,
            "ci_low": None,
            "ci_high": None,
            "sd": 0.2,
            "n_runs": 3,
            "n_cells": 1,
            "replicates": 3,
            "unit": "mm",
            "higher_is_better": False,
            "resolution": 0.0,
            "cells": {"walk / stereo / all": {"seeds": [0, 1, 2], "values": [10.7, 10.9, 11.1]}},
        }
    },
}


def baseline(**changes) -> str:
    doc = json.loads(json.dumps(BASELINE))
    doc.update(changes)
    return json.dumps(doc)


RUN_JSON = json.dumps({"preset": "quick"})
# An empty results table with every column: the run folder's table reads, so run.json is read next.
from bench.results import RESULT_COLUMNS  # noqa: E402

EMPTY_TABLE = ",".join(RESULT_COLUMNS) + "\n"
REPORT = ("report", "{tmp}/run", "--out", "{tmp}/rep")
GATE = ("gate", "{tmp}/run", "--baseline", "{tmp}/base.json")

FOLDER_CASES = [
    Case("report-no-run-json", REPORT, {"run/results.csv": EMPTY_TABLE}, names="run.json", says="no run.json"),
    Case(
        "report-run-json-not-json",
        REPORT,
        {"run/run.json": "{not json", "run/results.csv": EMPTY_TABLE},
        names="run.json",
        says="not valid JSON",
    ),
    Case("report-run-json-a-list", REPORT, {"run/run.json": "[]", "run/results.csv": EMPTY_TABLE}, names="run.json"),
    Case(
        "report-truncated-parquet",
        REPORT,
        {"run/run.json": RUN_JSON, "run/results.parquet": b"PAR1\x00\x01garbage"},
        names="results.parquet",
        says="unreadable",
    ),
    Case(
        "report-table-missing-column",
        REPORT,
        {"run/run.json": RUN_JSON, "run/results.csv": EMPTY_TABLE.replace(RESULT_COLUMNS[0] + ",", "", 1)},
        names="results.csv",
        field=RESULT_COLUMNS[0],
    ),
    Case("report-empty-folder", REPORT, {"run/.keep": ""}, names="results.parquet"),
    Case("report-run-folder-missing", ("report", "{tmp}/none", "--out", "{tmp}/rep"), names="none"),
    Case("gate-baseline-not-json", GATE, {"base.json": "{", "run/run.json": RUN_JSON}, names="base.json", says="JSON"),
    Case(
        "gate-baseline-empty-values",
        GATE,
        {"base.json": baseline(values={}), "run/run.json": RUN_JSON},
        names="base.json",
        field="values",
    ),
    Case(
        "gate-baseline-alpha-a-word",
        GATE,
        {"base.json": baseline(tolerances={**BASELINE["tolerances"], "alpha": "low"}), "run/run.json": RUN_JSON},
        names="base.json",
        field="tolerances.alpha",
    ),
    Case(
        "gate-baseline-values-a-list",
        GATE,
        {"base.json": baseline(values=[]), "run/run.json": RUN_JSON},
        names="base.json",
        field="values",
    ),
    Case(
        "gate-baseline-value-a-word",
        GATE,
        {
            "base.json": baseline(values={k: {**v, "value": "big"} for k, v in BASELINE["values"].items()}),
            "run/run.json": RUN_JSON,
        },
        names="base.json",
        field="value",
    ),
    Case(
        "gate-baseline-missing",
        ("gate", "{tmp}/run", "--baseline", "{tmp}/none.json"),
        {"run/run.json": RUN_JSON},
        names="none.json",
    ),
    Case(
        "gate-baseline-cell-seeds-and-values-differ",
        GATE,
        {
            "base.json": baseline(
                values={
                    k: {**v, "cells": {"walk / stereo / all": {"seeds": [0, 1], "values": [1.0]}}}
                    for k, v in BASELINE["values"].items()
                }
            ),
            "run/run.json": RUN_JSON,
        },
        names="base.json",
        says="2 seeds but 1 values",
    ),
    Case(
        "gate-baseline-an-older-format",
        GATE,
        {"base.json": baseline(format=3), "run/run.json": RUN_JSON},
        names="base.json",
        field="format",
        says="rewrite it with --update",
    ),
    Case(
        "gate-run-json-not-json",
        GATE,
        {"base.json": baseline(), "run/run.json": "{not json", "run/results.csv": EMPTY_TABLE},
        names="run.json",
    ),
]


@pytest.mark.parametrize("case", params(FOLDER_CASES))
def test_run_folders_and_baselines(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- 8. unwritable outputs -----------------------------------------------------------------------

FILE = {"plain": "a regular file: nothing can be created below it\n"}

OUTPUT_CASES = [
    Case(
        "run-out-under-a-file",
        ("run", "--out", "{tmp}/plain/out", "--cache", "{tmp}/cache"),
        FILE,
        names="plain",
        field="--out",
    ),
    Case(
        "run-cache-under-a-file",
        ("run", "--out", "{tmp}/out", "--cache", "{tmp}/plain/cache"),
        FILE,
        names="plain",
        field="--cache",
    ),
    Case("run-report-under-a-file", RUN + ("--report", "{tmp}/plain/rep"), FILE, names="plain", field="--report"),
    Case(
        "observe-out-under-a-file",
        ("observe", "--clip", "walk", "--rig", "mono-front", "--out", "{tmp}/plain/o.npz", "--cache", "{tmp}/cache"),
        FILE,
        names="plain",
        field="--out",
    ),
    Case(
        "observe-out-is-a-folder",
        ("observe", "--clip", "walk", "--rig", "mono-front", "--out", "{tmp}/dir", "--cache", "{tmp}/cache"),
        {"dir/x": ""},
        names="dir",
        field="--out",
    ),
    Case(
        "report-out-under-a-file",
        ("report", "{tmp}/run", "--out", "{tmp}/plain/rep"),
        {**FILE, "run/run.json": RUN_JSON},
        names="plain",
        field="--out",
    ),
    Case("analyze-out-under-a-file", ("analyze", "--out", "{tmp}/plain/table.csv"), FILE, names="plain", field="--out"),
    Case(
        "clips-export-under-a-file",
        ("clips", "--export", "walk", "{tmp}/plain/walk.bvh"),
        FILE,
        names="plain",
        field="--export",
    ),
    Case(
        "gate-update-under-a-file",
        ("gate", "{tmp}/run", "--update", "--baseline", "{tmp}/plain/b.json"),
        {**FILE, "run/run.json": RUN_JSON},
        names="plain",
        field="--baseline",
    ),
]


@pytest.mark.parametrize("case", params(OUTPUT_CASES))
def test_unwritable_outputs(case, tmp_path, capsys, monkeypatch):
    check(case, tmp_path, capsys, monkeypatch)


# ---- the corpus itself ---------------------------------------------------------------------------

SURFACES = {
    "preset files": PRESET_CASES,
    "rig files": RIG_CASES,
    "scene files": SCENE_CASES,
    "clips": CLIP_CASES,
    "calibration files": CALIBRATION_CASES,
    "flags": FLAG_CASES,
    "run folders and baselines": FOLDER_CASES,
    "unwritable outputs": OUTPUT_CASES,
}


def test_corpus_size():
    counts = {name: len(cases) for name, cases in SURFACES.items()}
    assert all(n >= 2 for n in counts.values()), counts
    assert sum(counts.values()) >= 60, counts
    ids = [f"{name}/{c.id}" for name, cases in SURFACES.items() for c in cases]
    assert len(ids) == len(set(ids)), "case ids must be unique within a surface"
