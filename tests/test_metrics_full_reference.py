"""PSNR and SSIM (scikit-image, Wang et al. 2004 settings) with a border option."""
import numpy as np
import pytest
from skimage import data

from holo2d.errors import InputError
from holo2d.metrics import psnr, ssim


def test_psnr_known_value_and_identity():
    ref = np.zeros((32, 32), np.float32)
    assert psnr(ref + 0.1, ref) == pytest.approx(20.0, abs=1e-5)
    assert psnr(ref, ref) == float("inf")
    assert ssim(data.camera(), data.camera()) == pytest.approx(1.0)


def test_uint8_and_float_agree():
    g = data.camera()
    noisy = np.clip(g + np.random.default_rng(0).normal(0, 10, g.shape), 0, 255).astype(np.uint8)
    assert psnr(noisy, g) == pytest.approx(psnr(noisy / 255.0, g / 255.0))
    assert ssim(noisy, g) == pytest.approx(ssim(noisy / 255.0, g / 255.0))
    assert 0 < ssim(noisy, g) < 1


def test_rgb():
    rgb = data.astronaut()
    assert ssim(rgb, rgb) == pytest.approx(1.0)
    assert np.isfinite(psnr(rgb[::-1], rgb))


def test_border_ignores_the_edge():
    ref = data.camera().astype(np.float64) / 255
    img = ref.copy()
    img[:5] = 0
    img[:, -5:] = 1
    assert psnr(img, ref) < 30
    assert psnr(img, ref, border=5) == float("inf")
    assert ssim(img, ref, border=5) == pytest.approx(1.0)


@pytest.mark.parametrize("kwargs, message", [
    (dict(image=np.zeros((10, 10)), reference=np.zeros((10, 12))),
     "10x10 gray but the reference is 12x10"),
    (dict(image=np.zeros((40, 40)), reference=np.zeros((40, 40)), border=-1), "border"),
    (dict(image=np.zeros((40, 40)), reference=np.zeros((40, 40)), border=15), "smaller border"),
])
def test_bad_input(kwargs, message):
    with pytest.raises(InputError, match=message):
        ssim(**kwargs)
