"""AQI, the anisotropic quality index (Gabarda & Cristóbal 2007)."""
from __future__ import annotations

import math

import numba
import numpy as np

from holo2d.metrics._input import channel_mean_gray, check_image, check_not_constant, check_size

__all__ = ["aqi", "directional_entropy"]

N = 8  # samples of the oriented window
DIRECTIONS = tuple(range(0, 180, 30))  # degrees


def _round(x: float) -> int:
    """MATLAB ``round`` (half away from zero) of a scalar."""
    return int(math.copysign(math.floor(abs(x) + 0.5), x))


def window_offsets(theta: float, n: int = N) -> list:
    """(row, column) offsets of the oriented window's samples 0 .. n/2 (``localwigner.m``).

    With ``m = tan(theta - 90 deg)``: for ``|m| <= 1`` the sample at step
    ``j`` is ``(j, round(m j))``, otherwise ``(round(j / m), j)``; ``j`` runs
    from ``-n/2`` (the first sample) to 0 (the centre), the order in which the
    pseudo-Wigner sequence ``[r4 r3 r2 r1 r0 r1 r2 r3]`` is built.
    """
    m = math.tan(math.radians(theta - 90.0))
    out = []
    for j in range(-n // 2, 1):
        if abs(m) <= 1:
            out.append((j, _round(m * j)))
        else:
            out.append((_round(j / m), j))
    return out


def directional_entropy(gray: np.ndarray, theta: float) -> np.ndarray:
    """Pixel-wise normalised Rényi entropy (order 3) of the pseudo-Wigner distribution.

    For each pixel ``n`` and the oriented window of direction ``theta``:
    ``r_j = z(n + d_j) z(n - d_j)`` (``j = 0..4``), the 8-point DFT ``W`` of
    ``[r4 r3 r2 r1 r0 r1 r2 r3]`` (real, as the sequence is symmetric),
    ``P = W^2 / (sum W^2 + eps)``, ``R = -1/2 log2(sum P^3 + eps)``, set to 0
    outside [0, log2 8], divided by log2 8 (``localwigner.m``,
    ``renyientropy.m``).

    Parameters
    ----------
    gray : (M, N) float64 array
    theta : float
        Direction in degrees.

    Returns
    -------
    entropy : (M, N) float64 array in [0, 1]
    """
    offsets = np.array([window_offsets(theta)], dtype=np.int64)
    _, maps = _entropy_rows(_padded(gray), offsets, gray.shape[0], gray.shape[1], True)
    return maps[0]


def _padded(gray: np.ndarray) -> np.ndarray:
    """``gray + eps`` (``localwigner.m``: "avoid zeros"), padded symmetrically by N/2."""
    eps = np.finfo(np.float64).eps
    return np.pad(np.asarray(gray, np.float64) + eps, N // 2, mode="symmetric")


@numba.njit(cache=True, inline="always")
def _pixel_entropy(z, cy, cx, y1, x1, y2, x2, y3, x3, y4, x4):  # pragma: no cover
    """Normalised Rényi entropy at padded position ``(cy, cx)`` for one direction.

    ``(y_j, x_j)`` is the offset ``d_j`` of the window sample ``j`` steps from
    the centre; ``r_j = z(n + d_j) z(n - d_j)``.
    """
    eps = 2.220446049250313e-16  # np.finfo(np.float64).eps, MATLAB eps
    c = math.sqrt(0.5)
    r0 = z[cy, cx] * z[cy, cx]
    r1 = z[cy + y1, cx + x1] * z[cy - y1, cx - x1]
    r2 = z[cy + y2, cx + x2] * z[cy - y2, cx - x2]
    r3 = z[cy + y3, cx + x3] * z[cy - y3, cx - x3]
    r4 = z[cy + y4, cx + x4] * z[cy - y4, cx - x4]
    # DFT of [r4 r3 r2 r1 r0 r1 r2 r3]: W_k = (-1)^k (r0 + 2 r1 cos(pi k/4)
    # + 2 r2 cos(pi k/2) + 2 r3 cos(3 pi k/4) + (-1)^k r4), W_k = W_(8-k);
    # only W^2 enters, so the sign (-1)^k is dropped
    s13 = c * (r1 - r3)
    w0 = r0 + 2.0 * (r1 + r2 + r3) + r4
    w1 = r0 + 2.0 * s13 - r4
    w2 = r0 - 2.0 * r2 + r4
    w3 = r0 - 2.0 * s13 - r4
    w4 = r0 - 2.0 * (r1 - r2 + r3) + r4
    p0 = w0 * w0
    p1 = w1 * w1
    p2 = w2 * w2
    p3 = w3 * w3
    p4 = w4 * w4
    # sum P^3 with P = W^2 / (sum W^2 + eps): one division per pixel
    inv = 1.0 / (p0 + 2.0 * (p1 + p2 + p3) + p4 + eps)
    s3 = (p0 * p0 * p0 + 2.0 * (p1 * p1 * p1 + p2 * p2 * p2 + p3 * p3 * p3)
          + p4 * p4 * p4) * (inv * inv * inv)
    q = -0.5 * math.log2(s3 + eps)
    if q < 0.0 or q > 3.0:  # outside [0, log2 8]
        q = 0.0
    return q / 3.0


@numba.njit(cache=True)
def _entropy_rows(z, offsets, h, w, keep_map):  # pragma: no cover - compiled
    """Entropy of every pixel for every direction of ``offsets`` (``(n_dir, 5, 2)``).

    Returns the per-row sums ``(n_dir, h)`` and, with ``keep_map``, the
    pixel-wise map ``(n_dir, h, w)`` (else an empty array).
    """
    nd = offsets.shape[0]
    sums = np.zeros((nd, h))
    maps = np.empty((nd, h, w) if keep_map else (0, 0, 0))
    for d in range(nd):
        # offsets[d, k] is the sample k steps from the first: d_(4-k)
        y4, x4 = offsets[d, 0, 0], offsets[d, 0, 1]
        y3, x3 = offsets[d, 1, 0], offsets[d, 1, 1]
        y2, x2 = offsets[d, 2, 0], offsets[d, 2, 1]
        y1, x1 = offsets[d, 3, 0], offsets[d, 3, 1]
        for y in range(h):
            s = 0.0
            for x in range(w):
                e = _pixel_entropy(z, y + 4, x + 4, y1, x1, y2, x2, y3, x3, y4, x4)
                if keep_map:
                    maps[d, y, x] = e
                s += e
            sums[d, y] = s
    return sums, maps


def aqi(image) -> float:
    """Anisotropic quality index: the spread of directional entropy over directions.

    Higher is better: blur and noise both make an image more isotropic and
    lower the index.  Values are small (about 1e-4 to 1e-2 for photographs);
    they compare images of the same content, which is why the thesis (§5.2.1)
    normalises them over a set.

    Parameters
    ----------
    image : (M, N) or (M, N, 3) array
        uint8, uint16, or float in [0, 1]; at least 8 x 8 pixels.  Gray =
        the mean of the channels (on 8-bit levels), as the author's release.

    Returns
    -------
    score : float

    Raises
    ------
    InputError
        For an image smaller than 8 x 8, a constant image, or NaN values.

    Notes
    -----
    Gabarda & Cristóbal (2007), "Blind image quality assessment through
    anisotropy", J. Opt. Soc. Am. A 24(12), B42-B51, Eq. (8)-(12), as the
    authors' ``blindimagequality.m`` computes it (N = 8, six directions 0, 30,
    ..., 150 degrees, symmetric padding by N/2): the mean of
    :func:`directional_entropy` over the image for each direction, and the
    score is their standard deviation (``ddof=1``).

    Examples
    --------
    >>> from skimage import data
    >>> round(aqi(data.camera()), 6)
    0.003531
    """
    a = check_image(image)
    check_size(a, N, N, "AQI", "one 8-sample window")
    gray = channel_mean_gray(a)
    check_not_constant(gray, "AQI")
    return _aqi_of_gray(gray)


def _aqi_of_gray(gray: np.ndarray) -> float:
    """AQI of a ``float64`` gray image on the 0-255 scale (no checks)."""
    offsets = np.array([window_offsets(t) for t in DIRECTIONS], dtype=np.int64)
    sums, _ = _entropy_rows(_padded(gray), offsets, gray.shape[0], gray.shape[1], False)
    means = sums.sum(axis=1) / gray.size
    return float(np.std(means, ddof=1))
