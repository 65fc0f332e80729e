"""`mocapbench perf --render-configs`: image quality against a reference, and the detector's shift."""

import numpy as np
import pytest


def test_ssim_and_psnr_are_perfect_for_equal_images_and_fall_with_noise():
    from bench.perf_render import psnr_db, ssim

    rng = np.random.default_rng(0)
    img = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    assert ssim(img, img) == pytest.approx(1.0) and psnr_db(img, img) == float("inf")
    noisy = [np.clip(img + rng.normal(0, s, img.shape), 0, 255).astype(np.uint8) for s in (2.0, 8.0, 32.0)]
    assert ssim(img, noisy[0]) > ssim(img, noisy[1]) > ssim(img, noisy[2])
    assert psnr_db(img, noisy[0]) > psnr_db(img, noisy[1]) > psnr_db(img, noisy[2])
    # 8-bit noise of sigma 8 is 30.0 dB (20 log10(255 / 8)), give or take the clipping
    assert psnr_db(img, noisy[1]) == pytest.approx(20 * np.log10(255 / 8), abs=0.5)


@pytest.mark.slow
def test_fewer_samples_score_worse_against_the_reference_and_the_old_row_is_the_speed_unit(monkeypatch):
    import bench.perf_render as pr

    monkeypatch.setattr(pr, "REFERENCE_SPP", 64)  # a test-sized reference
    configs = [
        pr.RenderConfiguration(pr.OLD, "capsules", 16, 1, False),
        pr.RenderConfiguration("2 spp", "capsules", 2, 1, False),
    ]
    seen = []
    rows = pr.render_configurations(configs, progress=seen.append)
    assert len(seen) == 3 and seen[-1].startswith("render 3/3: capsules reference: 64 spp")
    old, fewer = rows
    assert old["speedup"] == pytest.approx(1.0) and fewer["speedup"] > 1.0
    assert old["psnr_db"] > fewer["psnr_db"] and old["ssim"] > fewer["ssim"]
    # the marker detector finds the LEDs on both, and 2 spp moves them further from the reference's
    assert old["reported"] > 50 and fewer["reported"] > 50
    assert 0.0 < old["shift_median_px"] < fewer["shift_p95_px"]
