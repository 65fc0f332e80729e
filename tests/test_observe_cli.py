import numpy as np

from bench.cli import main
from bench.observe import Observations
from bench.observe.oracle import OracleConfig, grid_offsets_px


def test_observe_cli_writes_oracle_observations(tmp_path, capsys):
    out = tmp_path / "obs.npz"
    args = [
        "observe",
        "--clip",
        "walk",
        "--rig",
        "stereo",
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        str(out),
        "--box-px",
        "2",
        "--cache",
        str(tmp_path / "cache"),
    ]
    assert main(args) == 0
    obs = Observations.load_npz(out)
    assert obs.uv_px.shape[1:] == (2, 18, 2) and obs.camera_names == ("left", "right")
    seen = np.isfinite(obs.d_px)
    assert np.all(obs.d_px[seen] == 1.0)  # d = box / 2
    # centres of 2-px boxes on each camera's grid (shifted by its seeded sub-box offset)
    offsets = grid_offsets_px(OracleConfig(box_px=2.0), 0, "walk", obs.camera_names)
    on_grid = (obs.uv_px - offsets[None, :, None, :]) / 2.0
    np.testing.assert_allclose(on_grid[np.isfinite(on_grid)], np.round(on_grid[np.isfinite(on_grid)]), atol=1e-9)
    assert "box 2px, noise 0px" in capsys.readouterr().out
