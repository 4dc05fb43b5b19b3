"""Natural-scene-statistics helpers shared by NIQE and BRISQUE.

Both metrics (Mittal, Moorthy & Bovik 2012; Mittal, Soundararajan & Bovik
2013) normalise an image into MSCN coefficients (mean subtracted, contrast
normalised, Eq. 1-3 of the BRISQUE paper) and fit a generalised Gaussian
(GGD) or asymmetric generalised Gaussian (AGGD) to the coefficients and to the
products of neighbouring coefficients.  The fits are the moment-matching grid
searches of the LIVE MATLAB code (``estimateggdparam.m``,
``estimateaggdparam.m``): the shape is looked up on the grid 0.2:0.001:10.
"""
from __future__ import annotations

import functools

import numba
import numpy as np
from scipy.ndimage import correlate1d
from scipy.special import gamma

from holo2d.metrics._matlab import gaussian_1d

#: the shape-parameter grid of the reference code, 0.2:0.001:10
_GAM = np.arange(200, 10001) / 1000.0


@functools.lru_cache(maxsize=1)
def _ratio_tables():
    g = _GAM
    # GGD: rho(gamma) = Gamma(1/g) Gamma(3/g) / Gamma(2/g)^2 (decreasing in g)
    ggd = gamma(1.0 / g) * gamma(3.0 / g) / gamma(2.0 / g) ** 2
    # AGGD: r(gamma) = Gamma(2/g)^2 / (Gamma(1/g) Gamma(3/g)) (increasing in g)
    aggd = gamma(2.0 / g) ** 2 / (gamma(1.0 / g) * gamma(3.0 / g))
    return ggd, aggd


def _nearest_on_grid(table: np.ndarray, values: np.ndarray, increasing: bool) -> np.ndarray:
    """Index of the first table entry nearest to each value (MATLAB ``min``).

    Equivalent to ``argmin(|table - v|)`` for a strictly monotonic table, in
    O(log n) per value.  NaN values give index 0 (a NaN result downstream).
    """
    t = table if increasing else table[::-1]
    v = np.asarray(values, dtype=np.float64)
    j = np.searchsorted(t, v)
    j = np.clip(j, 1, len(t) - 1)
    lower, upper = t[j - 1], t[j]
    # a tie goes to the smaller index of the original (unreversed) table
    if increasing:
        pick = np.where(np.abs(v - lower) <= np.abs(upper - v), j - 1, j)
    else:
        pick = np.where(np.abs(upper - v) <= np.abs(v - lower), j, j - 1)
        pick = len(t) - 1 - pick
    return np.where(np.isnan(v), 0, pick)


def mscn(image: np.ndarray, mode: str):
    """MSCN coefficients and local deviation of a ``float64`` image.

    ``mu = w * I``, ``sigma = sqrt(|w * I^2 - mu^2|)``,
    ``mscn = (I - mu) / (sigma + 1)`` with ``w`` the 7x7 Gaussian window
    (sigma 7/6) of ``fspecial`` (applied separably); Eq. 1-2 of Mittal et al.
    (2012).

    Parameters
    ----------
    image : (M, N) float64 array
        Gray levels on the 0-255 scale.
    mode : {'constant', 'nearest'}
        Border handling: 'constant' = zero padding (MATLAB ``filter2``, as in
        BRISQUE), 'nearest' = replicate (``imfilter(..., 'replicate')``, as in
        NIQE).

    Returns
    -------
    mscn, sigma : (M, N) float64 arrays
    """
    g = gaussian_1d(7, 7.0 / 6.0)

    def smooth(a):
        return correlate1d(correlate1d(a, g, axis=0, mode=mode, cval=0.0),
                           g, axis=1, mode=mode, cval=0.0)

    mu = smooth(image)
    sigma = np.sqrt(np.abs(smooth(image * image) - mu * mu))
    return (image - mu) / (sigma + 1.0), sigma


def ggd_fit(moments: np.ndarray):
    """Shape and standard deviation of a zero-mean GGD (``estimateggdparam.m``).

    ``rho = E x^2 / (E|x|)^2`` matched to ``Gamma(1/a) Gamma(3/a) / Gamma(2/a)^2``
    on the grid.

    Parameters
    ----------
    moments : (B, 7) array
        From :func:`block_moments` (values, not products).

    Returns
    -------
    alpha, sigma : (B,) float64 arrays
    """
    m = np.asarray(moments, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        sigma_sq = m[:, 5] / m[:, 6]
        rho = sigma_sq / (m[:, 4] / m[:, 6]) ** 2
    table, _ = _ratio_tables()
    alpha = _GAM[_nearest_on_grid(table, rho, increasing=False)]
    return alpha, np.sqrt(sigma_sq)


@numba.njit(cache=True)
def _row_moments(a, bh, bw, dy, dx, product):  # pragma: no cover - compiled
    """Per-row partial moments of ``v`` inside every ``bh`` x ``bw`` block of ``a``.

    ``v = a`` (``product`` False) or ``v = a * roll(a, (dy, dx))`` with the
    roll circular inside each block (MATLAB ``circshift`` on the block).
    Returns ``(n_blocks, bh, 6)``: count and sum of squares of the negative
    and of the positive values, sum of ``|v|``, sum of ``v^2``; blocks in
    column-major order (MATLAB ``blkproc``).
    """
    h, w = a.shape
    nbr = h // bh
    nbc = w // bw
    out = np.zeros((nbr * nbc, bh, 6))
    dxm = dx % bw
    for y in range(nbr * bh):
        br = y // bh
        i = y - br * bh
        yy = br * bh + (i - dy) % bh
        for bc in range(nbc):
            b = bc * nbr + br
            n_neg = 0.0
            s_neg = 0.0
            n_pos = 0.0
            s_pos = 0.0
            s_abs = 0.0
            x0 = bc * bw
            for j in range(bw):
                v = a[y, x0 + j]
                if product:
                    jj = j - dxm
                    if jj < 0:
                        jj += bw
                    v = v * a[yy, x0 + jj]
                q = v * v
                neg = 1.0 if v < 0.0 else 0.0  # branch-free; adding 0.0 changes no sum
                pos = 1.0 if v > 0.0 else 0.0
                n_neg += neg
                s_neg += neg * q
                n_pos += pos
                s_pos += pos * q
                s_abs += abs(v)
            out[b, i, 0] = n_neg
            out[b, i, 1] = s_neg
            out[b, i, 2] = n_pos
            out[b, i, 3] = s_pos
            out[b, i, 4] = s_abs
            out[b, i, 5] = s_neg + s_pos
    return out


def block_moments(a: np.ndarray, block: tuple, shift=None) -> np.ndarray:
    """Moments of the values (or of the products with a circular neighbour) per block.

    Parameters
    ----------
    a : (M, N) float64 array
        MSCN coefficients; M, N multiples of the block size.
    block : (bh, bw)
        Block size; ``a.shape`` for the whole image.
    shift : (dy, dx) or None
        Neighbour for the products ``a * roll(a, shift)`` (inside each block),
        or None for the values themselves.

    Returns
    -------
    moments : (n_blocks, 7) float64 array
        Count and sum of squares of negatives, of positives, sum of absolute
        values, sum of squares, number of values; blocks in column-major order.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    dy, dx = shift if shift is not None else (0, 0)
    bh, bw = int(block[0]), int(block[1])
    partial = _row_moments(a, bh, bw, int(dy), int(dx), shift is not None)
    m = partial.sum(axis=1)
    return np.hstack([m, np.full((m.shape[0], 1), float(bh * bw))])


def aggd_fit(moments: np.ndarray):
    """AGGD parameters from block moments (``estimateaggdparam.m``).

    Moment matching: left/right standard deviations from the negative and
    positive samples, ``rhat = E|x|^2 / E x^2``, normalised by the asymmetry
    ``gammahat = sigma_l / sigma_r``, and the shape looked up on the grid.

    Parameters
    ----------
    moments : (B, 7) array
        From :func:`block_moments`.

    Returns
    -------
    alpha, left_std, right_std : (B,) float64 arrays
        The deviations are NaN where a block has no negative or no positive
        sample; ``alpha`` is then 0.2, as in the reference code.
    """
    m = np.asarray(moments, dtype=np.float64)
    n = m[:, 6]
    with np.errstate(invalid="ignore", divide="ignore"):
        left_std = np.sqrt(m[:, 1] / m[:, 0])
        right_std = np.sqrt(m[:, 3] / m[:, 2])
        gammahat = left_std / right_std
        rhat = (m[:, 4] / n) ** 2 / (m[:, 5] / n)
        rhatnorm = (rhat * (gammahat ** 3 + 1) * (gammahat + 1)) / ((gammahat ** 2 + 1) ** 2)
    _, table = _ratio_tables()
    # as MATLAB's min over an all-NaN vector, an undefined fit gives the first
    # grid value (0.2); the standard deviations stay NaN
    alpha = _GAM[_nearest_on_grid(table, rhatnorm, increasing=True)]
    return alpha, left_std, right_std
