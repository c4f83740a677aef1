import numpy as np
import pytest

from timebound import metrics


def test_metrics_on_known_images():
    ref = np.full((4, 4, 3), 0.5)
    img = ref + 0.1
    assert metrics.mse(img, ref) == pytest.approx(0.01)
    assert metrics.rmse(img, ref) == pytest.approx(0.1)
    assert metrics.relmse(img, ref) == pytest.approx(0.01 / (0.25 + 0.01))
    assert metrics.psnr(img, ref) == pytest.approx(10 * np.log10(0.25 / 0.01))
    assert metrics.psnr(ref, ref) == float("inf")


def test_relmse_trim_drops_the_worst_pixels():
    ref = np.zeros((10, 10, 3))
    img = np.zeros((10, 10, 3))
    img[0, 0] = 100.0
    assert metrics.relmse(img, ref) > 0
    assert metrics.relmse(img, ref, trim=0.01) == 0


def test_metrics_refuse_bad_input():
    with pytest.raises(ValueError, match="shape"):
        metrics.mse(np.zeros((2, 2, 3)), np.zeros((2, 3, 3)))
    bad = np.zeros((2, 2, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        metrics.relmse(bad, np.zeros((2, 2, 3)))


def test_flip_orders_images_by_visible_error():
    rng = np.random.default_rng(3)
    ref = rng.random((32, 32, 3)).astype(np.float32)
    slightly = ref + 0.01 * rng.random((32, 32, 3)).astype(np.float32)
    badly = ref + 0.5 * rng.random((32, 32, 3)).astype(np.float32)
    assert metrics.flip(ref, ref) == pytest.approx(0, abs=1e-6)
    assert 0 < metrics.flip(slightly, ref) < metrics.flip(badly, ref) <= 1
    assert 0 < metrics.flip(badly, ref, hdr=False) <= 1
