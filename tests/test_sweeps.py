"""Sweeps (bench.sweeps, [[sweeps]] in a preset, `mocapbench sweep`): degradation curves with
interval bands, breaking points and slopes; and the seed's §5 claims reproduced on the kick."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from bench.cli import main
from bench.config import ConfigError, SweepTable, load_preset, parse
from bench.plan import camera_subset, expand_preset, one_off_sweep, sweep_reference
from bench.runner import run
from bench.sweeps import curves, sweep_summary
from conftest import preset_toml


def _rows(method: str, values: dict[float, list[float]], sweep: str = "box_px") -> list[dict]:
    return [
        {
            "sweep": sweep,
            "sweep_value": v,
            "track": "monocular",
            "observer": "oracle",
            "method": method,
            "metric": "mpjpe",
            "joint_group": "all",
            "value": x,
            "unit": "mm",
            "higher_is_better": False,
            "status": "ok",
        }
        for v, xs in values.items()
        for x in xs
    ]


BOX = parse(SweepTable, {"factor": "box_px", "values": [0.5, 1, 2, 4]}, None)


def test_curve_points_are_means_with_bootstrap_intervals_and_the_reference_is_marked():
    df = pd.DataFrame(_rows("a", {0.5: [10, 12], 1: [11, 13], 2: [20, 24], 4: [40, 44]}))
    table = curves(df, (BOX,), {"box_px": 1.0})
    mpjpe = table.set_index("factor_value")
    assert list(mpjpe.index) == [0.5, 1, 2, 4]
    assert mpjpe.loc[2, "value"] == pytest.approx(22.0) and mpjpe.loc[2, "n_runs"] == 2
    assert (mpjpe["ci_low"] <= mpjpe["value"]).all() and (mpjpe["value"] <= mpjpe["ci_high"]).all()
    assert mpjpe.loc[2, "ci_low"] < mpjpe.loc[2, "ci_high"]  # replicates that differ give a band
    assert list(mpjpe["is_reference"]) == [False, True, False, False]
    assert set(table["factor_unit"]) == {"px"}


def test_breaking_point_is_the_first_value_past_twice_the_reference_and_slope_is_near_it():
    df = pd.DataFrame(
        _rows("breaks", {0.5: [10], 1: [12], 2: [20], 4: [30]}) + _rows("holds", {0.5: [10], 1: [10], 2: [11], 4: [15]})
    )
    table = curves(df, (BOX,), {"box_px": 1.0})
    summary = sweep_summary(table, (BOX,), {"box_px": 1.0}).set_index("method")
    assert summary.loc["breaks", "reference_mpjpe_mm"] == 12
    assert summary.loc["breaks", "breaking_point"] == 4  # 30 > 2 x 12; 20 is not
    assert summary.loc["breaks", "slope_mm_per_unit"] == pytest.approx((20 - 12) / (2 - 1))
    assert math.isnan(summary.loc["holds", "breaking_point"])  # never past 2 x within the range
    # a reference outside the swept values: the smallest value is the reference
    summary = sweep_summary(table, (BOX,), {"box_px": 3.0}).set_index("method")
    assert (
        summary.loc["breaks", "reference_value"] == 0.5 and summary.loc["breaks", "breaking_point"] == 4
    )  # 20 = 2 x 10


def test_sweep_tables_are_validated_naming_the_field(tmp_path):
    head = 'clips = ["walk"]\nrigs = ["stereo"]\n[methods]\nmultiview = ["dlt"]\n'
    for text, field in [
        ('[[sweeps]]\nfactor = "box"\nvalues = [1, 2]\n', "sweeps[0].factor"),
        ('[[sweeps]]\nfactor = "box_px"\nvalues = [2, 1]\n', "sweeps[0].values"),
        ('[[sweeps]]\nfactor = "box_px"\nvalues = [1]\n', "sweeps[0].values"),
        ('[[sweeps]]\nfactor = "box_px"\nvalues = [1, 2]\nclips = ["kick"]\n', "sweeps[0].clips"),
        ('[[sweeps]]\nfactor = "box_px"\nvalues = [1, 2]\nvaleus = 3\n', "sweeps[0].valeus"),
        ('[[sweeps]]\nfactor = "num_cameras"\nvalues = [1, 2]\n', "sweeps[0].rigs"),
        ('[[sweeps]]\nfactor = "num_cameras"\nvalues = [2, 3]\nrigs = ["stereo"]\n', "sweeps[0].values"),
        ('[[sweeps]]\nfactor = "exposure_s"\nvalues = [0.001, 0.01]\n', "sweeps[0].factor"),
        ('[[sweeps]]\nfactor = "dropout"\nvalues = [0.5, 2]\n', "sweeps[0].values"),
    ]:
        path = tmp_path / "p.toml"
        path.write_text(head + text)
        with pytest.raises(ConfigError) as err:
            load_preset(path)
        assert err.value.field == field, (text, str(err.value))
        assert str(path) in str(err.value)


def test_camera_subsets_are_evenly_spaced():
    assert camera_subset(2, 8) == (0, 2)  # a quarter of the ring apart: opposite cameras cannot triangulate
    assert camera_subset(4, 8) == (0, 2, 4, 6)
    assert camera_subset(8, 8) == tuple(range(8))
    assert camera_subset(3, 4) == (0, 1, 3)
    assert camera_subset(2, 3) == (0, 2) and camera_subset(2, 4) == (0, 1)


TINY_FIELDS = dict(
    description="tiny sweep",
    clips=["kick"],
    rigs=["quad"],
    clip_windows={"walk": None, "kick": [0.3, 0.8]},
    camera={"width_px": 160, "height_px": 120},
    observer={"noise_px": 0.0, "occlusion": "flag"},
    methods={"monocular": ["seed-constraint-p0"], "multiview": ["dlt"]},
    run={"replicates": 2},
    sweeps=[
        {"factor": "box_px", "values": [1.0, 4.0]},
        {"factor": "num_cameras", "values": [2.0, 4.0], "rigs": ["quad"]},
    ],
)
TINY = preset_toml(**TINY_FIELDS)


def test_a_sweep_is_more_cells_each_with_the_factor_set(tmp_path):
    from bench.plan import plan

    preset = tmp_path / "tiny.toml"
    preset.write_text(TINY)
    cells = plan(expand_preset(str(preset)))
    main = [c for c in cells if not c.sweep]
    box = [c for c in cells if c.sweep == "box_px"]
    cams = [c for c in cells if c.sweep == "num_cameras"]
    assert len(main) == 1 and main[0].observer.box_px == 1.0 and main[0].num_cameras is None
    # one cell per (clip, rig, value): the oracle at the reference setting but for the swept factor
    assert [(c.sweep_value, c.observer.box_px, c.observer.noise_px) for c in box] == [(1.0, 1.0, 0.0), (4.0, 4.0, 0.0)]
    assert [(c.sweep_value, c.num_cameras, c.observer.box_px) for c in cams] == [(2.0, 2, 1.0), (4.0, 4, 1.0)]
    assert {c.rig.name for c in cells} == {"quad"} and {c.clip.window_s for c in cells} == {(0.3, 0.8)}


@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("sweep")
    preset = tmp / "tiny.toml"
    preset.write_text(TINY)
    config = expand_preset(str(preset))
    df, _ = run(config, tmp / "run", tmp / "cache")
    return config, df, tmp


def test_a_preset_sweep_runs_beside_the_main_matrix_and_writes_curves(tiny_sweep):
    config, df, tmp = tiny_sweep
    main_rows = df[df["sweep"] == ""]
    box = df[df["sweep"] == "box_px"]
    cams = df[df["sweep"] == "num_cameras"]
    assert set(box["sweep_value"]) == {1.0, 4.0} and set(box["box_px"]) == {1.0, 4.0}
    assert main_rows["sweep_value"].isna().all() and not main_rows.empty
    # the camera-count sweep runs the multi-view method on subsets of the quad
    assert set(cams["track"]) == {"multi-view"} and set(cams["cameras"]) == {"2 of 4", "4 of 4"}
    curve = pd.read_csv(tmp / "run" / "curves.csv")
    dlt = curve[(curve.sweep == "box_px") & (curve.method == "dlt") & (curve.metric == "mpjpe")]
    assert list(dlt.factor_value) == [1.0, 4.0] and dlt.value.iloc[1] > dlt.value.iloc[0]  # bigger boxes, worse
    summary = pd.read_csv(tmp / "run" / "sweep_summary.csv")
    assert {"breaking_point", "slope_mm_per_unit", "reference_mpjpe_mm"} <= set(summary.columns)
    two = curve[(curve.sweep == "num_cameras") & (curve.metric == "mpjpe")].set_index("factor_value")["value"]
    assert two.loc[2.0] > two.loc[4.0]  # fewer cameras, worse triangulation
    assert sweep_reference(config, config.sweeps[1]) == 4.0  # every camera of the rig


def test_the_board_is_the_main_matrix_only(tiny_sweep):
    from bench.statistics import summarize

    _, df, _ = tiny_sweep
    assert summarize(df).equals(summarize(df[df["sweep"] == ""]))


@pytest.mark.slow
def test_the_report_has_one_sweep_plot_per_factor_and_the_breaking_points(tiny_sweep, tmp_path):
    from bench.report import build_report

    _, _, tmp = tiny_sweep
    md, html = build_report(tmp / "run", tmp_path / "rep")
    assert (tmp_path / "rep" / "figures" / "sweep-box_px.png").stat().st_size > 1000
    assert (tmp_path / "rep" / "figures" / "sweep-num_cameras.png").stat().st_size > 1000
    text = md.read_text()
    assert "Sweep 'box_px'" in text and "breaks at" in text and "slope mm/px" in text
    assert "Sweep &#x27;box_px&#x27;: each metric against box_px" in html.read_text()  # the figure, embedded


@pytest.mark.slow
def test_mocapbench_sweep_runs_one_factor_and_names_bad_flags(tmp_path, capsys, monkeypatch):
    preset = tmp_path / "tiny.toml"
    preset.write_text(preset_toml(**{**TINY_FIELDS, "sweeps": None}))
    out = tmp_path / "sweep"
    args = ["sweep", "--preset", str(preset), "--factor", "noise_px", "--values", "0", "1", "--out", str(out)]
    assert main(args + ["--cache", str(tmp_path / "cache"), "--method", "dlt"]) == 0
    printed = capsys.readouterr().out
    assert "sweep 'noise_px'" in printed and "breaks at" in printed
    curve = pd.read_csv(out / "curves.csv")
    assert set(curve.method) == {"dlt"} and set(curve.factor_value) == {0.0, 1.0}
    assert (out / "figures" / "sweep-noise_px.png").exists() and (out / "leaderboard.md").exists()
    results = pd.read_parquet(out / "results.parquet")
    assert set(results["sweep"]) == {"noise_px"}  # a one-off sweep runs the sweep cells only
    for bad, needle in [
        (["--values", "1"], "--values: expected at least 2"),  # the flag the user typed, not the table's field
        (["--values", "2", "1"], "ascending"),
        (["--values", "0", "1", "--clip", "walk"], "--clip"),
        (["--values", "0", "-1"], "--values"),
    ]:
        argv = ["sweep", "--preset", str(preset), "--factor", "noise_px", *bad, "--out", str(tmp_path / "x")]
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and needle in err[0] and "/--" not in err[0], err
        assert not (tmp_path / "x").exists()


def test_one_off_sweep_checks_the_preset_has_what_it_names():
    from dataclasses import replace

    from bench.errors import InputError

    no_render = replace(expand_preset("quick"), renders=())
    with pytest.raises(InputError, match="--factor: an exposure sweep films rendered cells"):
        one_off_sweep(no_render, parse(SweepTable, {"factor": "exposure_s", "values": [0.004, 0.008]}, None))
    quad = parse(SweepTable, {"factor": "num_cameras", "values": [2, 8], "rigs": ["stereo"]}, None)
    with pytest.raises(InputError, match="--values: rig 'stereo' has 2 cameras"):
        one_off_sweep(expand_preset("quick"), quad)


@pytest.mark.slow
def test_an_exposure_sweep_renders_each_value_and_observes_it_with_the_marker_detector(tmp_path):
    preset = tmp_path / "blur.toml"
    preset.write_text(
        'clips = ["kick"]\nrigs = ["stereo"]\n[clip_windows]\nkick = [0.5, 0.7]\n[camera]\nwidth_px = 64\n'
        'height_px = 48\n[methods]\nmultiview = ["dlt"]\n[render]\nrigs = ["stereo"]\npreset = "quick"\n'
        '[[sweeps]]\nfactor = "exposure_s"\nvalues = [0.002, 0.03]\n'
    )
    config = one_off_sweep(expand_preset(str(preset)), load_preset(preset).sweeps[0])
    df, _ = run(config, tmp_path / "run", tmp_path / "cache")
    rows = df[(df.metric == "mpjpe") & (df.joint_group == "all")]
    assert set(rows.observer) == {"markers"} and set(rows.sweep_value) == {0.002, 0.03}
    assert (tmp_path / "run" / "curves.csv").exists()


SEED_CHECK = """
description = "the seed's section 5 on the kick: oracle boxes, monocular, the rig's own resolution"
clips = ["kick"]
rigs = ["mono-front"]
[observer]
box_px = 1.0
noise_px = 0.0
occlusion = "flag"
[methods]
monocular = ["seed-constraint-p0", "seed-constraint-p1"]
[run]
replicates = 8
[[sweeps]]
factor = "box_px"
values = [0.25, 1.0, 4.0, 16.0]
[[sweeps]]
factor = "calibration"
values = [0.0, 1.0, 2.0, 4.0]
"""


@pytest.mark.slow
def test_the_seeds_claims_hold_on_the_kick(tmp_path):
    """Gleicher & Ferrier §5: the hard-constraint solver degrades as the bounds d are enlarged and
    as the assumed optical parameters grow wrong, and a first-order predictor is thrown off by the
    kick's high-frequency snaps (p1 worse than p0)."""
    preset = tmp_path / "seed.toml"
    preset.write_text(SEED_CHECK)
    run(expand_preset(str(preset)), tmp_path / "run", tmp_path / "cache", jobs=2)
    curve = pd.read_csv(tmp_path / "run" / "curves.csv")
    mpjpe = curve[curve.metric == "mpjpe"]
    print(mpjpe.pivot_table(index=["sweep", "method"], columns="factor_value", values="value").round(1).to_string())
    for sweep in ("box_px", "calibration"):
        p0 = mpjpe[(mpjpe.sweep == sweep) & (mpjpe.method == "seed-constraint-p0")].sort_values("factor_value")
        values = p0.value.to_numpy()
        assert values[-1] > 1.2 * values[0], (sweep, values.tolist())  # it rises ...
        # ... with the factor: at most one step down between neighbours (the solver is chaotic: another CPU's
        # rounding moved the d = 1 and d = 4 px points past each other, 133.6 vs 130.3 mm, under Prescott)
        assert int((np.diff(values) < 0).sum()) <= 1, (sweep, values.tolist())
    box = mpjpe[mpjpe.sweep == "box_px"].pivot_table(index="factor_value", columns="method", values="value")
    assert (box["seed-constraint-p1"] > box["seed-constraint-p0"]).all(), box.to_string()
    assert np.isfinite(box.to_numpy()).all()
