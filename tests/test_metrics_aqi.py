"""AQI's pseudo-Wigner kernel against a direct transcription of the authors' FFT code."""
import math

import numpy as np
import pytest

from holo2d.metrics.aqi import DIRECTIONS, directional_entropy, window_offsets


def _mask_offsets(theta, n=8):
    """The sample offsets as ``localwigner.m`` builds them: a mask, then one point per slice."""
    m = math.tan(math.radians(theta - 90))

    def mround(v):
        return int(math.copysign(math.floor(abs(v) + 0.5), v))

    h = np.zeros((n + 1, n + 1), int)
    steps = range(-n // 2, n // 2 + 1)
    pts = [(s, mround(m * s)) for s in steps] if abs(m) < 1 else [(mround(s / m), s) for s in steps]
    for r, c in pts:
        h[r + n // 2, c + n // 2] = 1
    out = []
    for k in range(n // 2 + 1):
        sl = h[k, :] if abs(m) <= 1 else h[:, k]
        (j,) = np.flatnonzero(sl)
        out.append((k - n // 2, j - n // 2) if abs(m) <= 1 else (j - n // 2, k - n // 2))
    return out


def _entropy_fft(gray, theta, n=8):
    eps = np.finfo(float).eps
    p = n // 2
    z = np.pad(gray + eps, p, mode="symmetric")
    h, w = gray.shape
    A = np.zeros((h, w, n))
    offs = _mask_offsets(theta, n)
    for k in range(n):
        kk = k if k <= n // 2 else n - k  # A(:,:,k) = A(:,:,N+2-k), 0-based
        dy, dx = offs[kk]
        A[..., k] = (z[p + dy:p + dy + h, p + dx:p + dx + w]
                     * z[p - dy:p - dy + h, p - dx:p - dx + w])
    W = np.real(np.fft.fftshift(np.fft.fft(A, axis=2), axes=2))
    P = W * W
    P = P / (P.sum(axis=2, keepdims=True) + eps)
    Q = -0.5 * np.log2((P ** 3).sum(axis=2) + eps)
    Q[(Q < 0) | (Q > math.log2(n))] = 0
    return Q / math.log2(n)


@pytest.mark.parametrize("theta", DIRECTIONS)
def test_offsets_are_those_of_localwigner(theta):
    assert window_offsets(theta) == _mask_offsets(theta)


@pytest.mark.parametrize("theta", DIRECTIONS)
def test_entropy_map_equals_the_fft_formulation(theta):
    rng = np.random.default_rng(7)
    g = np.round(rng.uniform(0, 255, (23, 31)))
    g[:5, :6] = 0  # black corner: the entropy is set to 0 there
    np.testing.assert_allclose(directional_entropy(g, theta), _entropy_fft(g, theta),
                               rtol=0, atol=1e-12)


def test_window_offsets_pinned():
    assert window_offsets(0) == [(0, -4), (0, -3), (0, -2), (0, -1), (0, 0)]
    assert window_offsets(90) == [(-4, 0), (-3, 0), (-2, 0), (-1, 0), (0, 0)]
    assert window_offsets(30) == [(2, -4), (2, -3), (1, -2), (1, -1), (0, 0)]
