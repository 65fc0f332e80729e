import numpy as np

from bench.cli import main
from bench.observe import Observations


def test_observe_cli_writes_oracle_observations(tmp_path, capsys):
    out = tmp_path / "obs.npz"
    args = ["observe", "--clip", "walk", "--rig", "stereo", "--width", "160", "--height", "120", "--out", str(out),
            "--box-px", "2", "--cache", str(tmp_path / "cache")]
    assert main(args) == 0
    obs = Observations.load_npz(out)
    assert obs.uv_px.shape[1:] == (2, 18, 2) and obs.camera_names == ("left", "right")
    seen = np.isfinite(obs.d_px)
    assert np.all(obs.d_px[seen] == 1.0)  # d = box / 2
    assert np.all(np.mod(obs.uv_px[np.isfinite(obs.uv_px)], 2.0) == 0)  # centres of 2-px boxes
    assert "box 2px, noise 0px" in capsys.readouterr().out
