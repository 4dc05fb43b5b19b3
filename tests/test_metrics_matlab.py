"""MATLAB conventions the reference metrics depend on (holo2d.metrics._matlab)."""
import math

import numpy as np
import pytest

from holo2d.metrics._matlab import (fspecial_gaussian, gaussian_1d, im2uint8, imresize,
                                    rgb2gray, round_half_away)


def test_round_half_away_from_zero():
    assert round_half_away([0.5, 1.5, 2.5, -0.5, -2.5, 2.4]).tolist() == [1, 2, 3, -1, -3, 2]


def test_rgb2gray_matches_matlab_on_primaries():
    # MATLAB: rgb2gray(uint8(cat(3, 255, 0, 0))) = 76, green 150, blue 29
    px = np.array([[[255, 0, 0], [0, 255, 0], [0, 0, 255], [255, 255, 255]]], np.uint8)
    assert rgb2gray(px).tolist() == [[76, 150, 29, 255]]
    assert rgb2gray(px).dtype == np.uint8
    assert rgb2gray(px.astype(float) / 255)[0, 0] == pytest.approx(0.298936021293775)


def test_im2uint8():
    assert im2uint8(np.array([0.0, 0.5, 1.0, 1 / 255, 0.501 / 255])).tolist() == [0, 128, 255, 1, 1]
    assert im2uint8(np.array([0, 257, 65535], np.uint16)).tolist() == [0, 1, 255]
    assert im2uint8(np.array([True, False])).tolist() == [255, 0]


def test_gaussian_window_is_fspecial():
    w = fspecial_gaussian(7, 7 / 6)
    assert w.shape == (7, 7) and w.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(np.outer(gaussian_1d(), gaussian_1d()), w, rtol=1e-12)


def _imresize_direct(a, scale):
    """Straight transcription of MATLAB's contributions() per output sample (1-based)."""
    def cubic(x):
        x = abs(x)
        if x <= 1:
            return 1.5 * x ** 3 - 2.5 * x ** 2 + 1
        if x <= 2:
            return -0.5 * x ** 3 + 2.5 * x ** 2 - 4 * x + 2
        return 0.0

    def along(v, n_out):
        n_in = len(v)
        width = 4 / scale
        out = np.zeros(n_out)
        for x in range(1, n_out + 1):
            u = x / scale + 0.5 * (1 - 1 / scale)
            left = math.floor(u - width / 2)
            idx = [left + p for p in range(math.ceil(width) + 2)]
            w = [scale * cubic(scale * (u - i)) for i in idx]
            s = sum(w)
            total = 0.0
            for i, wi in zip(idx, w):
                j = (i - 1) % (2 * n_in)  # mirror: 1..n, n..1
                j = j if j < n_in else 2 * n_in - 1 - j
                total += wi / s * v[j]
            out[x - 1] = total
        return out

    h, w = a.shape
    rows = np.stack([along(a[:, c], math.ceil(scale * h)) for c in range(w)], axis=1)
    return np.stack([along(rows[r], math.ceil(scale * w)) for r in range(rows.shape[0])])


@pytest.mark.parametrize("shape", [(9, 13), (16, 16), (21, 8)])
def test_imresize_half_matches_a_direct_transcription(shape):
    a = np.random.default_rng(1).uniform(0, 255, shape)
    np.testing.assert_allclose(imresize(a, 0.5), _imresize_direct(a, 0.5), rtol=0, atol=1e-9)


def test_imresize_sizes_are_ceil_and_constants_and_ramps_survive():
    assert imresize(np.zeros((11, 7)), 0.5).shape == (6, 4)
    np.testing.assert_allclose(imresize(np.full((10, 10), 7.0), 0.5), 7.0)
    ramp = np.tile(np.arange(1.0, 65.0), (4, 1))
    out = imresize(ramp, 0.5)[0]
    x = np.arange(1, 33)
    # the symmetric antialiased kernel reproduces a ramp away from the mirrored border
    np.testing.assert_allclose(out[3:-3], (2 * x - 0.5)[3:-3], atol=1e-12)
