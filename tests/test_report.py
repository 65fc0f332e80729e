import re
import shutil
import subprocess

import numpy as np
import pytest

from bench.motion import CANONICAL_JOINTS
from bench.report import build_report, worst_moments
from bench.runner import expand_preset, leaderboard, run, summarize

from test_runner import write_preset

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"]


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    config = expand_preset(str(write_preset(tmp, ["seed-constraint-p0", "taylor", "methods_for_tests:Raises"])))
    df, _ = run(config, tmp / "run", tmp / "cache")
    paths = build_report(tmp / "run", tmp / "reports")
    return tmp, df, paths


def test_markdown_has_a_ranked_table_per_track_with_units(report):
    tmp, df, (md_path, html_path) = report
    md = md_path.read_text()
    assert "## monocular track" in md and "## multi-view track" in md
    assert "MPJPE mm" in md and "jitter mm" in md and "pops /min" in md
    summary = summarize(df)
    mono = leaderboard(summary, "monocular")
    # ranked by MPJPE: rows appear in ascending MPJPE order
    order = [m for m in mono.index]
    assert order == sorted(order, key=lambda m: (np.nan_to_num(mono.loc[m, "mpjpe"], nan=np.inf)))
    rows = [line for line in md.splitlines() if line.startswith("| 1 | ")]
    assert any(f"| 1 | {order[0]} |" in r and "**" in r for r in rows)  # the best value is marked
    assert "## Failed runs" in md and "RuntimeError: boom" in md
    for fig in ("trajectories", "spectrum", "artefacts"):
        assert (tmp / "reports" / "figures" / f"{fig}.png").stat().st_size > 10_000


def test_worst_moments_name_clip_time_and_joint(report):
    _, df, _ = report
    moments = worst_moments(df, top=3)
    assert len(moments) == 3 and moments[0]["jump_mm"] >= moments[1]["jump_mm"] >= moments[2]["jump_mm"]
    assert moments[0]["clip"] == "walk" and moments[0]["joint"] in CANONICAL_JOINTS
    assert 0 <= moments[0]["time_s"] <= 1.3


def test_html_is_self_contained(report):
    html = report[2][1].read_text()
    assert html.count("data:image/png;base64,") == 3
    assert not re.search(r'src="(?!data:)', html) and "<link" not in html


@pytest.mark.slow
def test_html_renders_in_headless_chromium(report, tmp_path):
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    if browser is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    _, df, (_, html_path) = report
    flags = CHROMIUM_FLAGS + [f"--user-data-dir={tmp_path / 'profile'}"]
    shot = tmp_path / "shot.png"
    subprocess.run([browser, *flags, f"--screenshot={shot}", "--window-size=1400,1800", html_path.as_uri()],
                   check=True, capture_output=True, timeout=120)
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("L"), dtype=float)
    assert pixels.std() > 10 and (pixels < 128).mean() > 0.005  # text, tables and plots, not a blank page
    dom = subprocess.run([browser, *flags, "--dump-dom", html_path.as_uri()], check=True, capture_output=True,
                         text=True, timeout=120).stdout
    for track in ("monocular", "multi-view"):
        table = re.search(rf'<table class="leaderboard" data-track="{track}">(.*?)</table>', dom, re.S).group(1)
        rows = re.findall(r'<tr class="method-row" data-method="([^"]+)"', table)
        expected = set(df[(df.track == track)].method)
        assert sorted(rows) == sorted(expected)


@pytest.mark.slow
def test_the_main_job_prints_the_leaderboard_writes_reports_and_passes_the_gate(tmp_path, capsys):
    """What `make demo` runs, and what .ci/run gates: the quick preset against the committed baseline."""
    from pathlib import Path

    from bench.cli import main

    out, reports = tmp_path / "run", tmp_path / "reports"
    assert main(["run", "--preset", "quick", "--jobs", "2", "--out", str(out), "--cache", str(tmp_path / "cache"),
                 "--report", str(reports)]) == 0
    printed = capsys.readouterr().out
    assert "monocular track" in printed and "multi-view track" in printed
    for method in ("seed-constraint-p0", "seed-constraint-limits", "taylor", "dlt", "skeleton-fit"):
        assert method in printed
    assert (reports / "leaderboard.md").exists() and (reports / "leaderboard.html").exists()
    baseline = Path(__file__).resolve().parents[1] / "reports" / "baseline.json"
    assert main(["gate", str(out), "--baseline", str(baseline)]) == 0, capsys.readouterr().out
