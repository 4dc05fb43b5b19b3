"""NIQE, BRISQUE and AQI against every row of the reference table (docs/metrics.md)."""
import numpy as np
import pytest

from holo2d.metrics import aqi, brisque, niqe

from _metrics_images import REFERENCE, reference_image

ROWS = list(REFERENCE)


@pytest.mark.parametrize("name", ROWS)
def test_niqe_matches_reference(name):
    assert niqe(reference_image(name)) == pytest.approx(REFERENCE[name][0], abs=0.05)


@pytest.mark.parametrize("name", ROWS)
def test_brisque_matches_reference(name):
    assert brisque(reference_image(name)) == pytest.approx(REFERENCE[name][1], abs=0.15)


@pytest.mark.parametrize("name", ROWS)
def test_aqi_matches_reference(name):
    want = REFERENCE[name][2]
    got = aqi(reference_image(name))
    assert abs(got - want) <= 1e-6 or abs(got - want) <= 1e-4 * abs(want)


def test_float_input_gives_the_uint8_numbers():
    # an 8-bit image read as float32 [0, 1] (holo2d.io) is rated as the 8-bit data
    g = reference_image("coffee")
    f = (g.astype(np.float32) / np.float32(255))
    assert niqe(f) == niqe(g)
    assert brisque(f) == brisque(g)
    assert aqi(f) == aqi(g)


def test_rgb_uses_matlab_rgb2gray_for_niqe_brisque_and_channel_mean_for_aqi():
    from skimage import data

    from holo2d.metrics._matlab import rgb2gray
    from holo2d.metrics.aqi import _aqi_of_gray
    rgb = data.chelsea()
    gray = rgb2gray(rgb)  # uint8, MATLAB coefficients, rounded
    assert niqe(rgb) == niqe(gray)
    assert brisque(rgb) == brisque(gray)
    # AQI: plain mean of the channels, not rounded
    assert aqi(rgb) == _aqi_of_gray((1 / 3) * rgb.astype(np.float64).sum(axis=2))
    assert aqi(rgb) != aqi(gray)


def test_ordering_blur_and_noise_are_worse():
    for base in ("camera", "astronaut"):
        clean, blur, noise = (reference_image(f"{base}{s}") for s in ("", " blur", " noise"))
        assert niqe(clean) < min(niqe(blur), niqe(noise))
        assert brisque(clean) < min(brisque(blur), brisque(noise))
        assert aqi(clean) > max(aqi(blur), aqi(noise))
