"""bench.rigs: rig and preset files, auto-framing, framing errors, the `rigs` CLI."""

import numpy as np
import pytest

from bench.config import ConfigError as RigError
from bench.config import list_presets, list_rigs, load_preset, load_rig
from bench.motion import to_canonical
from bench.motion.core import ClipError
from bench.motion.deepmimic import clip_paths, read_deepmimic
from bench.rigs import FramingError, clip_extent, clip_facing, frame_rig


@pytest.fixture(scope="module")
def walk():
    return to_canonical(read_deepmimic(clip_paths()["walk"]))


@pytest.fixture(scope="module")
def kick():
    return to_canonical(read_deepmimic(clip_paths()["kick"]))


def test_shipped_rigs_and_presets_exist():
    assert {"mono-front", "mono-side", "stereo", "quad", "ring8"} <= set(list_rigs())
    assert {"quick", "standard"} <= set(list_presets())
    counts = {r: len(load_rig(r).cameras) for r in ("mono-front", "mono-side", "stereo", "quad", "ring8")}
    assert counts == {"mono-front": 1, "mono-side": 1, "stereo": 2, "quad": 4, "ring8": 8}


@pytest.mark.parametrize("rig_name", ["mono-front", "mono-side", "stereo", "quad", "ring8"])
def test_auto_framing_keeps_every_joint_in_every_image(rig_name, walk, kick):
    for motion in (walk, kick):
        rig = frame_rig(load_rig(rig_name), motion)
        centre, radius = clip_extent(motion.positions_m)
        for cam in rig:
            uv = cam.project(motion.positions_m)
            assert cam.in_image(uv).all()
            assert (cam.world_to_camera(motion.positions_m)[..., 2] > 0).all()
            # looks at the clip centre, and is not absurdly far: the sphere fills a good part of the image
            np.testing.assert_allclose(
                cam.project(centre), [(cam.width_px - 1) / 2, (cam.height_px - 1) / 2], atol=1e-6
            )
            assert np.linalg.norm(cam.center_m - centre) < 6 * radius
        assert rig.metadata["clip"] == motion.name and rig.metadata["rig"] == rig_name


def horizontal_bearing(cam, centre, facing):
    d = cam.center_m - centre
    left = np.cross([0, 1, 0], facing)
    return np.degrees(np.arctan2(d @ left, d @ facing))


def test_cameras_sit_where_the_rig_says(walk):
    centre, _ = clip_extent(walk.positions_m)
    facing = clip_facing(walk)
    assert facing[0] > 0.9  # the walk heads along +x
    front = frame_rig(load_rig("mono-front"), walk)["front"]
    side = frame_rig(load_rig("mono-side"), walk)["side"]
    assert abs(horizontal_bearing(front, centre, facing)) < 1e-6
    assert abs(horizontal_bearing(side, centre, facing) - 90) < 1e-6
    stereo = frame_rig(load_rig("stereo"), walk)
    sep = horizontal_bearing(stereo["left"], centre, facing) - horizontal_bearing(stereo["right"], centre, facing)
    assert abs(sep - 60) < 1e-6
    np.testing.assert_allclose(front.center_m[1], 1.3)


def test_overrides_change_every_camera():
    spec = load_rig("ring8", overrides={"width_px": 64, "height_px": 48})
    assert {(c.width_px, c.height_px) for c in spec.cameras} == {(64, 48)}


def test_rig_that_cannot_frame_the_clip_is_reported(tmp_path, walk):
    path = tmp_path / "too-close.toml"
    path.write_text('description = "x"\n[camera]\ndistance_m = 0.6\n[[cameras]]\nname = "near"\nazimuth_deg = 0.0\n')
    with pytest.raises(FramingError) as exc:
        frame_rig(load_rig(path), walk)
    msg = str(exc.value)
    assert "too-close.toml" in msg and "'walk'" in msg and "'near'" in msg and "frame" in msg


@pytest.mark.parametrize(
    "text, field",
    [
        ('[[cameras]]\nname = "a"\n', "cameras[0].azimuth_deg"),
        ('[[cameras]]\nname = "a"\nazimuth_deg = 0.0\nhfvo_deg = 50.0\n', "cameras[0].hfvo_deg"),
        ('[camera]\nwidth_px = 0\n[[cameras]]\nname = "a"\nazimuth_deg = 0.0\n', "camera.width_px"),
        ('[camera]\nhfov_deg = 200.0\n[[cameras]]\nname = "a"\nazimuth_deg = 0.0\n', "camera.hfov_deg"),
        ('description = "no cameras"\n', "cameras"),
    ],
)
def test_bad_rig_file_names_file_and_field(tmp_path, text, field):
    path = tmp_path / "bad-rig.toml"
    path.write_text(text)
    with pytest.raises(RigError) as exc:
        load_rig(path)
    assert "bad-rig.toml" in str(exc.value) and exc.value.field == field


def test_quick_preset_is_tiny_and_standard_is_the_full_set():
    quick = load_preset("quick")
    assert len(quick.clips) <= 2 and len(quick.rigs) <= 2
    sizes = {(c.width_px, c.height_px) for spec in quick.load_rigs() for c in spec.cameras}
    assert all(w * h <= 160 * 120 for w, h in sizes)
    standard = load_preset("standard")
    assert set(standard.rigs) == {"mono-front", "mono-side", "stereo", "quad", "ring8"}
    known = set(clip_paths())
    assert set(quick.clips) <= known and set(standard.clips) <= known
    configs = quick.observer.configs()
    assert [(c.box_px, c.noise_px) for c in configs] == [
        (b, n) for b in quick.observer.box_px for n in quick.observer.noise_px
    ]
    assert len(configs) >= 2


PRESET_HEAD = 'clips = ["walk", "kick"]\nrigs = ["mono-front"]\n'


@pytest.mark.parametrize(
    "text, field",
    [
        ("[run]\nreplicates = 3\nseeds = [0, 1]\n", "run.replicates"),
        ("[run]\nreplicates = 0\n", "run.replicates"),
        ("[run]\nreplicates = 2.5\n", "run.replicates"),
        ("[run]\nseeds = [1, 1]\n", "run.seeds"),
        ("[run]\nseeds = [-1]\n", "run.seeds"),
        ("[clip_windows]\nrun = [0.0, 1.0]\n", "clip_windows.run"),
        ("[clip_windows]\nwalk = [1.0, 0.5]\n", "clip_windows.walk"),
        ("[clip_windows]\nwalk = [0.0]\n", "clip_windows.walk"),
    ],
)
def test_bad_replicates_and_clip_windows_name_the_field(tmp_path, text, field):
    path = tmp_path / "p.toml"
    path.write_text(PRESET_HEAD + text)
    with pytest.raises(RigError, match=field.replace(".", r"\.")) as err:
        load_preset(path)
    assert str(path) in str(err.value)


def test_replicates_and_clip_windows_are_read(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(PRESET_HEAD + "[clip_windows]\nkick = [0.3, 1.1]\n[run]\nreplicates = 4\n")
    preset = load_preset(path)
    assert preset.seeds == (0, 1, 2, 3) and preset.clip_windows == {"kick": (0.3, 1.1)}
    quick = load_preset("quick")
    assert len(quick.seeds) >= 3  # a benchmark cell is a distribution: the quick preset runs replicates


def test_a_clip_window_keeps_its_frames_and_rotations(kick):
    part = kick.window(0.3, 1.1)
    k0 = int(round(0.3 * kick.fps))
    assert part.num_frames == int(round(0.8 * kick.fps)) + 1
    np.testing.assert_array_equal(part.positions_m, kick.positions_m[k0 : k0 + part.num_frames])
    np.testing.assert_allclose(part.positions_from_local(part.local), part.positions_m, atol=1e-12)
    with pytest.raises(ClipError, match="at least 2"):
        kick.window(0.30, 0.31)


def test_bad_preset_names_the_missing_rig(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text('clips = ["walk"]\nrigs = ["no-such-rig"]\n')
    with pytest.raises(RigError, match=r"p\.toml: rigs\[0\]: no rig 'no-such-rig'"):
        load_preset(path)


def test_rigs_cli_lists_rigs_and_presets(capsys):
    from bench.cli import main

    assert main(["rigs"]) == 0
    out = capsys.readouterr().out
    for name in ("mono-front", "mono-side", "stereo", "quad", "ring8", "quick", "standard"):
        assert name in out
    assert "1280x1024" in out and "100" in out


# ---- one source per setting; specs as data --------------------------------------------------------

SPEC_PRESET = """
clips = ["walk"]
rigs = ["stereo"]
[methods]
multiview = [{multiview}]
[render]
rigs = ["stereo"]
observers = [{observers}]
"""


def _spec_preset(tmp_path, name, multiview, observers):
    path = tmp_path / f"{name}.toml"
    path.write_text(SPEC_PRESET.format(multiview=multiview, observers=observers))
    return path


def test_a_spec_table_and_its_text_give_the_same_run(tmp_path):
    from dataclasses import asdict

    from bench.runner import expand_preset

    text = _spec_preset(tmp_path, "text", '"dlt", "lowpass(dlt, 6)"', '"markers(circle_fit=false)"')
    table = _spec_preset(
        tmp_path,
        "table",
        '{ name = "dlt" }, { name = "lowpass", args = ["dlt", 6] }',
        '{ name = "markers", circle_fit = false }',
    )
    assert load_preset(table).methods.multiview == ("dlt", "lowpass(dlt, 6)")
    assert load_preset(table).renders[0].observers == ("markers(circle_fit=false)",)
    a, b = asdict(expand_preset(str(text))), asdict(expand_preset(str(table)))
    assert a.pop("preset") == "text" and b.pop("preset") == "table"
    assert a == b


@pytest.mark.parametrize(
    "multiview, observers, field, cause",
    [
        ('"dlt", { name = "dlt" }', '"markers"', "methods.multiview[1]", "'dlt' is listed twice"),
        ('"dlt"', '{ name = "markers", args = [1] }', "render.observers[0]", "settings are named"),
        ('"dlt"', '"markers(true)"', "render.observers[0]", "settings are named"),
        ('{ args = ["dlt"] }', '"markers"', "methods.multiview[0]", "a spec table needs name"),
    ],
)
def test_bad_spec_tables_name_the_file_and_field(tmp_path, multiview, observers, field, cause):
    with pytest.raises(RigError) as info:
        load_preset(_spec_preset(tmp_path, "p", multiview, observers))
    assert info.value.field == field and cause in info.value.cause and "\n" not in str(info.value)


def test_shipped_preset_specs_are_canonical_text():
    from bench.spec import parse_spec

    for name in ("quick", "standard"):
        preset = load_preset(name)
        specs = [*preset.methods.monocular, *preset.methods.multiview]
        specs += [spec for table in preset.renders for spec in table.observers]
        assert specs and all(str(parse_spec(spec)) == spec for spec in specs)


@pytest.mark.parametrize("spec", ["markers", "markers(circle_fit=false)", "markers(min_chroma=0.3, merge_radius_px=2)"])
def test_an_observer_label_is_its_spec_text_in_config_and_in_results(spec):
    from bench.board import condition_label
    from bench.config import observer_label
    from bench.observe import get_observer
    from bench.results import settings_of
    from bench.spec import parse_spec

    parsed = parse_spec(spec)
    label = get_observer(spec).label
    assert label == observer_label(parsed.name, dict(parsed.kwargs)) == str(parsed) == spec
    assert condition_label({"observer": label, **settings_of(None)}) == spec


def test_the_oracle_settings_are_written_once():
    from dataclasses import fields

    from bench.config import ORACLE_FACTORS, ORACLE_SETTING_NAMES, SWEPT_SETTINGS, ObserverTable, OracleConfig, parse
    from bench.results import SETTING_COLUMNS, settings_of

    # the results columns (and the baseline's keys) depend on this order
    names = ["box_px", "noise_px", "dropout", "focal_error_pct", "rotation_error_deg", "translation_error_mm"]
    assert SETTING_COLUMNS == list(ORACLE_SETTING_NAMES) == list(ORACLE_FACTORS) == names
    assert SWEPT_SETTINGS == ("box_px", "noise_px")
    assert [f.name for f in fields(ObserverTable)] == [f.name for f in fields(OracleConfig)]
    oracle = OracleConfig(box_px=4.0, noise_px=0.5, dropout=0.1, focal_error_pct=2.0)
    assert settings_of(oracle) == {
        **dict.fromkeys(names, 0.0),
        "box_px": 4.0,
        "noise_px": 0.5,
        "dropout": 0.1,
        "focal_error_pct": 2.0,
    }
    detector = settings_of(None)
    assert all(np.isnan(detector[n]) for n in names[:3]) and all(detector[n] == 0.0 for n in names[3:])
    table = ObserverTable(box_px=(1.0, 4.0), noise_px=0.5, dropout=0.2)
    assert [(c.box_px, c.noise_px, c.dropout) for c in table.configs()] == [(1.0, 0.5, 0.2), (4.0, 0.5, 0.2)]
    with pytest.raises(RigError, match=r"p\.toml: observer\.noise_px\[1\]: "):  # a level has its level's range
        parse(ObserverTable, {"noise_px": [0.0, -1.0]}, "p.toml", "observer")


def test_render_names_come_from_their_owners():
    import typing

    from bench.body.human import ALBEDO_SETS
    from bench.body.performer import BODY_MODELS
    from bench.config import RenderSettings

    hints = typing.get_type_hints(RenderSettings)
    assert typing.get_args(hints["body"]) == BODY_MODELS
    assert typing.get_args(hints["albedo"]) == tuple(ALBEDO_SETS)


def test_rigs_export_with_a_preset_writes_the_calibration_its_cell_films_with(tmp_path):
    from bench.calibration import load_calibration
    from bench.cli import main
    from bench.config import load_rig
    from bench.dataset import build_dataset
    from bench.plan import clip_ref, expand_preset

    out = tmp_path / "stereo.json"
    assert main(["rigs", "--export", "stereo", str(out), "--preset", "quick", "--clip", "walk"]) == 0
    config = expand_preset("quick")
    dataset = build_dataset(clip_ref(config, "walk"), load_rig("stereo", overrides=config.camera), tmp_path / "cache")
    exported, filmed = load_calibration(out), dataset.rig
    assert [c.image_size for c in exported] == [c.image_size for c in filmed] == [(160, 120)] * 2
    for a, b in zip(exported, filmed):
        assert np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
    assert main(["rigs", "--export", "quad", str(tmp_path / "q.json"), "--preset", "quick"]) == 2  # not quick's


def test_rigs_preset_without_export_is_a_usage_error(capsys):
    from bench.cli import main

    assert main(["rigs", "--preset", "quick"]) == 2
    assert "--preset: only with --export" in capsys.readouterr().err
