"""bench.analysis: the seed §4 single-link ambiguity (components, theta), checked against closed forms."""

import argparse
import math

import numpy as np
import pandas as pd
import pytest

from bench.analysis import link_ambiguity, link_at_orientation, save_csv, sweep
from bench.cli.analyze import register_cli


def along_axis_closed_form(distance_m, link_m, f_px, d_px):
    """Link on the optical axis, pointing away: the box corner rays bound both components.

    A corner ray makes gamma = atan(sqrt(2) d / f) with the axis and meets the sphere at
    lambda = D cos g -+ sqrt(l^2 - D^2 sin^2 g); the link then leans by psi with
    sin psi = lambda sin g / l. Opposite corners are 2 psi apart (theta); the seed's
    max-z / min-z angle is psi (the pole B = A + l z is inside the far component).
    """
    g = math.atan(math.sqrt(2) * d_px / f_px)
    root = math.sqrt(link_m**2 - distance_m**2 * math.sin(g) ** 2)
    psi_far = math.degrees(math.asin((distance_m * math.cos(g) + root) * math.sin(g) / link_m))
    psi_near = math.degrees(math.asin((distance_m * math.cos(g) - root) * math.sin(g) / link_m))
    return psi_near, psi_far


@pytest.mark.parametrize("d_px", [0.5, 1.0, 2.0])
def test_link_along_the_optical_axis_matches_the_hand_computation(d_px):
    a, b = link_at_orientation(0.25, 1.5, 90.0)
    r = link_ambiguity(a, b, d_px, 800.0, samples=50)
    psi_near, psi_far = along_axis_closed_form(1.5, 0.25, 800.0, d_px)
    assert r.n_components == 2 and r.box_inside_silhouette
    np.testing.assert_allclose(r.theta_deg, [2 * psi_near, 2 * psi_far], atol=1e-9)
    np.testing.assert_allclose(r.theta_z_deg, [psi_near, psi_far], atol=1e-9)
    np.testing.assert_allclose(r.fork_angle_deg, 180.0, atol=1e-9)
    # the components are nearly antipodal: the gap is 180 minus the two half-ranges
    np.testing.assert_allclose(r.component_gap_deg, 180.0 - psi_near - psi_far, atol=1e-6)


def test_hand_numbers_for_the_seed_case():
    # 25 cm link, 1.5 m, f = 800 px, d = 1 px: about 1 degree per component, two components 180 degrees apart
    psi_near, psi_far = along_axis_closed_form(1.5, 0.25, 800.0, 1.0)
    assert abs(2 * psi_near - 1.0129) < 1e-4 and abs(2 * psi_far - 1.4180) < 1e-4


def test_fronto_parallel_fork_angle_is_analytic():
    # on the central ray through B = A + l x, the two sphere intersections are B and its mirror;
    # the true link is perpendicular to the axis, the mirror one leans toward the camera by 2 * atan(l / D)
    a, b = link_at_orientation(0.25, 1.5, 0.0)
    r = link_ambiguity(a, b, 0.5, 800.0, samples=50)
    np.testing.assert_allclose(r.fork_angle_deg, 2 * math.degrees(math.atan(0.25 / 1.5)), atol=1e-9)


def test_component_count_follows_the_silhouette():
    a, b = link_at_orientation(0.25, 1.5, 0.0)
    # fronto-parallel B sits 0.13 deg (~1.8 px at 800 px) inside the sphere's outline:
    # a 1 px box is inside it (two forks), a 2 px box straddles it (one connected set)
    assert link_ambiguity(a, b, 1.0, 800.0, samples=50).n_components == 2
    single = link_ambiguity(a, b, 2.0, 800.0, samples=50)
    assert single.n_components == 1 and math.isnan(single.component_gap_deg)
    # a box larger than the whole sphere's image: every B is feasible
    whole = link_ambiguity(a, b, 1000.0, 800.0, samples=50)
    assert whole.n_components == 1 and whole.theta_deg == (180.0,)


def test_boundary_sampling_converges():
    for e in (0.0, 30.0, 75.0):
        a, b = link_at_orientation(0.25, 1.5, e)
        coarse = link_ambiguity(a, b, 1.0, 800.0, samples=200)
        fine = link_ambiguity(a, b, 1.0, 800.0, samples=2000)
        np.testing.assert_allclose(coarse.theta_deg, fine.theta_deg, atol=1e-5)
        np.testing.assert_allclose(coarse.theta_z_deg, fine.theta_z_deg, atol=1e-5)


@pytest.mark.slow
def test_theta_bounds_a_monte_carlo_sample_of_the_feasible_set():
    a, b = link_at_orientation(0.25, 1.5, 20.0)
    f, d = 800.0, 1.0
    r = link_ambiguity(a, b, d, f, samples=400)
    rng = np.random.default_rng(0)
    u0 = (b - a) / 0.25
    # directions in a 4 degree cap around the true link (the far component, where B is)
    v = rng.normal(size=(400000, 3))
    v -= (v @ u0)[:, None] * u0
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    ang = np.radians(4.0) * np.sqrt(rng.random(400000))
    u = np.cos(ang)[:, None] * u0 + np.sin(ang)[:, None] * v
    pts = a + 0.25 * u
    x0, y0 = b[0] / b[2], b[1] / b[2]
    ok = (np.abs(pts[:, 0] / pts[:, 2] - x0) <= d / f) & (np.abs(pts[:, 1] / pts[:, 2] - y0) <= d / f)
    feas = u[ok]
    assert len(feas) > 200
    cos = np.clip(feas @ feas.T, -1, 1)
    sampled = np.degrees(np.arccos(cos.min()))
    assert sampled <= r.theta_deg[1] + 1e-6 and sampled > 0.95 * r.theta_deg[1]


def test_sweep_reproduces_the_seeds_picture():
    df = sweep(d_px=(1.0, 2.0), elevations_deg=(0.0, 85.0, 90.0), samples=100)
    assert isinstance(df, pd.DataFrame) and len(df) == 6
    fronto = df[(df.elevation_deg == 0) & (df.d_px == 1.0)].iloc[0]
    assert 3.0 < fronto.theta_near_deg < 8.0  # seed: "on the order of 5 degrees"
    axial = df[(df.elevation_deg == 85.0)]
    assert (axial.components == 2).all()
    assert (axial.theta_near_deg < 3).all() and (axial.theta_far_deg < 3).all()  # seed: ~1 degree each
    assert (axial.fork_angle_deg > 120).all()  # seed: "upwards of 120 degrees" apart


def test_analyze_cli_prints_and_writes_csv(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    register_cli(parser.add_subparsers())
    out = tmp_path / "sweep.csv"
    args = parser.parse_args(
        ["analyze", "--d-px", "1", "--elevations-deg", "0", "90", "--samples", "50", "--out", str(out)]
    )
    assert args.func(args) == 0
    text = capsys.readouterr().out
    assert "theta_near_deg" in text and "fork_angle_deg" in text
    df = pd.read_csv(out)
    assert list(df.elevation_deg) == [0, 90] and list(df.components) == [2, 2]
    assert [p.name for p in tmp_path.iterdir()] == ["sweep.csv"]
    assert save_csv(df, out) == out


def test_bad_geometry_is_rejected():
    with pytest.raises(ValueError, match="inside the sphere"):
        link_ambiguity([0, 0, 0.2], [0, 0, 0.5], 1.0, 800.0)
    with pytest.raises(ValueError, match="in front"):
        link_ambiguity([0, 0, -1.0], [0, 0, -1.25], 1.0, 800.0)
