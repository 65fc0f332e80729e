"""Statistics with known answers (issue 25): one number per condition, intervals over cells,
ranks from paired comparisons, and a gate that accepts a fresh rerun and catches a small change."""

import json

import numpy as np
import pytest

from bench.board import leaderboard
from bench.gate import baseline_from_run, compare
from bench.results import RESULT_COLUMNS, SCHEMA_VERSION, results_frame, write_results
from bench.statistics import MIN_CELLS, bootstrap_intervals, cell_means, holm, pairwise, sign_flip_p_values, summarize

CLIPS = ("walk", "kick", "run", "jump", "punch", "dance_a")
RIGS = ("stereo", "quad")


def _row(method, clip, rig, seed, value, observer="oracle", noise_px=0.0, metric="mpjpe", unit="mm"):
    oracle = observer == "oracle"
    return {
        "track": "multi-view",
        "clip_name": clip,
        "rig": rig,
        "cameras": "all",
        "observer": observer,
        "box_px": 1.0 if oracle else float("nan"),
        "noise_px": noise_px if oracle else float("nan"),
        "dropout": 0.0 if oracle else float("nan"),
        "focal_error_pct": 0.0,
        "rotation_error_deg": 0.0,
        "translation_error_mm": 0.0,
        "sweep": "",
        "sweep_value": float("nan"),
        "method": method,
        "version": "1",
        "seed": seed,
        "metric": metric,
        "joint_group": "all",
        "value": float(value),
        "unit": unit,
        "higher_is_better": False,
        "status": "ok",
        "reason": "",
        "detail": "",
    }


def _twelve_cells(rng, cells=None, seeds=(0, 1, 2), gap_mm=1.0, replicate_sd_mm=0.05):
    """A beats B by `gap_mm` in every cell; the cells' levels vary by 5 mm (SD)."""
    cells = cells or [(c, r) for c in CLIPS for r in RIGS]
    level = dict(zip(cells, rng.normal(30.0, 5.0, len(cells))))
    rows = []
    for (clip, rig), mm in level.items():
        for seed in seeds:
            rows.append(_row("A", clip, rig, seed, mm - gap_mm + rng.normal(0, replicate_sd_mm)))
            rows.append(_row("B", clip, rig, seed, mm + rng.normal(0, replicate_sd_mm)))
    return results_frame(rows)


def test_a_consistent_1_mm_win_over_12_cells_separates_the_ranks_though_the_intervals_overlap():
    df = _twelve_cells(np.random.default_rng(3))
    pairs = pairwise(df)
    row = pairs[(pairs.method_a == "A") & (pairs.method_b == "B")].iloc[0]
    assert row.n_cells == 12 and row.wins_a == 12 and row.wins_b == 0
    assert row.mean_diff == pytest.approx(-1.0, abs=0.05)
    assert row.ci_high < 0  # the paired interval excludes 0
    assert row.p_value == pytest.approx(2 / 4096) and row.p_holm == pytest.approx(2 / 4096)  # all 12 one sign
    s = summarize(df, pairs=pairs).set_index("method")
    s = s[s.metric == "mpjpe"]
    assert s.loc["A", "ci_high"] > s.loc["B", "ci_low"]  # the unpaired intervals overlap ...
    assert s.loc["A", "rank_worst"] == 1 and s.loc["B", "rank_best"] == 2  # ... yet the ranks separate
    board = leaderboard(summarize(df), "multi-view")
    assert board.methods == ["A", "B"] and board.rank_label("A") == "1" and board.rank_label("B") == "2"


def test_the_interval_resamples_cells_not_replicates():
    rng = np.random.default_rng(5)
    df = _twelve_cells(rng)
    s = summarize(df)
    s = s[s.metric == "mpjpe"].set_index("method")
    means = cell_means(df)
    b = means[(means.method == "B") & (means.metric == "mpjpe")].value.to_numpy()
    assert s.loc["B", "value"] == pytest.approx(b.mean()) and s.loc["B", "n_cells"] == 12
    low, high = bootstrap_intervals([b])  # the percentile bootstrap over the 12 cell means
    assert (s.loc["B", "ci_low"], s.loc["B", "ci_high"]) == (pytest.approx(low[0]), pytest.approx(high[0]))
    assert high[0] - low[0] > 2.0  # cells vary by 5 mm: about +-1.96 * 5 / sqrt(12)
    assert s.loc["B", "within_sd"] < 0.1  # the replicate spread is reported apart: stability


def test_conditions_are_rows_never_pooled():
    rows = [_row("A", c, "stereo", seed, 10.0) for c in CLIPS for seed in (0, 1)]
    rows += [_row("A", c, "stereo", seed, 40.0, noise_px=1.0) for c in CLIPS for seed in (0, 1)]
    s = summarize(results_frame(rows))
    s = s[s.metric == "mpjpe"]
    assert sorted(zip(s.noise_px, s.value)) == [(0.0, 10.0), (1.0, 40.0)]  # not one 25 mm
    board = leaderboard(s, "multi-view", {"observer": "oracle", "noise_px": 1.0})
    assert board.mean.at["A", "mpjpe"] == 40.0 and board.label == "box 1px, noise 1px"


def test_a_3_cell_board_prints_the_cells_and_says_too_few_cells(capsys):
    from bench.report.terminal import print_leaderboard

    rng = np.random.default_rng(2)
    df = _twelve_cells(rng, cells=[("walk", "stereo"), ("kick", "stereo"), ("run", "stereo")])
    s = summarize(df)
    assert s.ci_low.isna().all() and s.ci_high.isna().all() and (s.n_cells == 3).all()  # mpjpe and runs_failed
    board = leaderboard(s, "multi-view", cells=cell_means(df))
    assert board.too_few_cells and board.cell("A", "mpjpe").count(",") == 2  # the three cell values
    assert board.rank_label("A") == board.rank_label("B") == "1–2"  # 3 cells cannot separate at 5 %
    print_leaderboard(df)
    printed = " ".join(capsys.readouterr().out.split())
    assert "too few cells for an interval" in printed and "(cells: " in printed
    assert MIN_CELLS == 5


def test_sign_flip_and_holm_by_hand():
    p = sign_flip_p_values([np.array([1.0, 2.0, 3.0]), np.array([1.0, -1.0]), np.zeros(4), np.array([])])
    assert p[0] == pytest.approx(2 / 8) and p[1] == pytest.approx(1.0) and p[2] == 1.0 and np.isnan(p[3])
    # Holm: sorted 0.01, 0.02, 0.04 -> 0.03, 0.04, 0.04; two families apart
    got = holm(np.array([0.04, 0.01, 0.02, 0.5, np.nan]), np.array([0, 0, 0, 1, 1]))
    assert np.allclose(got[:4], [0.04, 0.03, 0.04, 0.5]) and np.isnan(got[4])


def _run_folder(path, df, seeds):
    """A run folder holding `df` and a run.json for it (what the gate reads)."""
    path.mkdir(parents=True)
    write_results(df, path)
    config = {
        "preset": "synthetic",
        "clips": list(CLIPS),
        "rigs": list(RIGS),
        "observers": [{"box_px": 1.0, "noise_px": 0.0}],
        "seeds": list(seeds),
        "monocular": [],
        "multiview": ["A", "B"],
    }
    info = {
        "schema_version": SCHEMA_VERSION,
        "preset": "synthetic",
        "config": config,
        "config_key": f"key-{'-'.join(map(str, seeds))}",
        "versions": {},
        "jobs": [],
        "failures": 0,
        "wall_s": {},
    }
    (path / "run.json").write_text(json.dumps(info))
    return path


def _with_markers(df, rng, seeds):
    """`df` plus a one-cell condition (markers, walk / stereo) with a 0.4 mm replicate spread, and
    pop counts that every replicate shares (SD 0): 3 pops of B and 2 of C on each 0.9 s clip, so
    the metric moves in steps of 66.7 per minute."""
    rows = [_row("B", "walk", "stereo", s, 30.6 + rng.normal(0, 0.4), observer="markers") for s in seeds]
    for method, pops in (("B", 3), ("C", 2)):
        rows += [
            _row(method, c, "stereo", s, 66.7 * pops, metric="pops_per_min", unit="1/min") for c in CLIPS for s in seeds
        ]
    return results_frame(df.to_dict("records") + rows)


def test_the_gate_passes_a_rerun_with_fresh_seeds_and_fails_a_small_change_on_a_one_cell_key(tmp_path):
    rng = np.random.default_rng(11)
    cells = [(c, r) for c in CLIPS for r in RIGS]
    base_df = _with_markers(_twelve_cells(rng, cells, (0, 1, 2), replicate_sd_mm=0.4), rng, (0, 1, 2))
    base = baseline_from_run(_run_folder(tmp_path / "base", base_df, (0, 1, 2)))
    assert base["format"] == 4
    key = "multi-view | markers | B | mpjpe | all"
    assert list(base["values"][key]["cells"]) == ["walk / stereo / all"]
    assert base["values"][key]["cells"]["walk / stereo / all"]["seeds"] == [0, 1, 2]
    # the same cells, fresh seeds (the cell levels are the cells', the replicate draws are new); the
    # pop count moved by one step on every replicate (SD 0 on both sides): within the resolution
    rerun = base_df.copy()
    fresh = rng.normal(0, 0.4, len(rerun))
    mm = rerun.metric == "mpjpe"
    rerun.loc[mm, "value"] = rerun.loc[mm, "value"] + fresh[mm.to_numpy()]
    rerun.loc[(rerun.metric == "pops_per_min") & (rerun.method == "B"), "value"] += 66.7  # one more pop
    rerun["seed"] += 3
    code, changed, reason = compare(_run_folder(tmp_path / "fresh", rerun, (3, 4, 5)), base)
    assert code == 0 and not [r for r in changed if r["change"] == "regressed"], (reason, changed)
    pops = base["values"]["multi-view | oracle box_px=1 noise_px=0 | B | pops_per_min | all"]
    assert pops["sd"] == 0.0 and pops["resolution"] == pytest.approx(66.7)
    # the same seeds, the one-cell markers condition 2 mm worse (5 % of 30.6 mm is the floor, 1.53 mm)
    worse = base_df.copy()
    worse.loc[(worse.observer == "markers") & (worse.metric == "mpjpe"), "value"] += 2.0
    code, changed, _ = compare(_run_folder(tmp_path / "worse", worse, (0, 1, 2)), base)
    assert code == 1 and {r["key"] for r in changed if r["change"] == "regressed"} == {key}
    assert "paired over 1 cell)" in changed[0]["why"]
    # fresh seeds and 5 mm worse: 3 + 3 replicates with a 0.4 mm spread tell, on their own cell
    worse_fresh = rerun.copy()
    worse_fresh.loc[(worse_fresh.observer == "markers") & (worse_fresh.metric == "mpjpe"), "value"] += 5.0
    code, changed, _ = compare(_run_folder(tmp_path / "worse-fresh", worse_fresh, (3, 4, 5)), base)
    assert code == 1 and key in {r["key"] for r in changed if r["change"] == "regressed"}


def test_the_gate_refuses_another_configuration_but_names_the_seeds_it_ignored(tmp_path):
    from bench.gate import ignored_differences, parse_baseline
    from bench.rundir import read_run_info

    df = _twelve_cells(np.random.default_rng(1))
    base = baseline_from_run(_run_folder(tmp_path / "base", df, (0, 1, 2)))
    fresh = _run_folder(tmp_path / "fresh", df.assign(seed=df.seed + 3), (3, 4, 5))
    lines = ignored_differences(read_run_info(fresh), parse_baseline(base))
    assert lines == ["config.seeds: run has [3, 4, 5], baseline has [0, 1, 2]"]
    doc = json.loads((fresh / "run.json").read_text())
    doc["config"]["multiview"] = ["A"]
    (fresh / "run.json").write_text(json.dumps(doc))
    code, _, reason = compare(fresh, base)
    assert code == 2 and "config.multiview" in reason and "seeds" not in reason
    old = dict(base, format=3)
    with pytest.raises(Exception, match="format 3, this gate reads format 4"):
        compare(fresh, old)
    assert RESULT_COLUMNS[0] == "track"


def test_benjamini_hochberg_and_the_family_selection_by_hand():
    from bench.gate import benjamini_hochberg, selective_q_values

    # BH: sorted 0.01, 0.02, 0.03, 0.5 -> x 4 / rank = 0.04, 0.04, 0.04, 0.5
    assert np.allclose(benjamini_hochberg(np.array([0.03, 0.01, 0.5, 0.02])), [0.04, 0.04, 0.5, 0.04])
    # a method whose keys all moved is selected and each of its keys passes on less evidence than
    # Bonferroni over the 6 keys would allow (0.05 / 6 = 0.0083); the other method's 0.03 (Simes 0.09) stays
    families = ["dlt"] * 3 + ["taylor"] * 3
    q = selective_q_values(families, np.array([0.001, 0.012, 0.015, 0.03, 0.6, 0.9]))
    assert (q[:3] < 0.05).all() and q[1] > 0.0083 and q[3] > 0.05
    # no change anywhere: nothing selected
    assert (selective_q_values(families, np.array([0.2, 0.5, 0.9, 0.3, 0.6, 0.04])) >= 0.05).all()
