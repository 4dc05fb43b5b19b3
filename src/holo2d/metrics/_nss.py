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


@numba.njit(cache=True)
def _smooth_pair(a, fw, replicate):  # pragma: no cover - compiled
    """``w * a`` and ``w * a^2`` for the separable symmetric window ``fw``.

    Along axis 0, then axis 1, each output summed as
    ``x[0] fw[0] + sum_(j = r..1) (x[-j] + x[j]) fw[j]``: the order of
    ``scipy.ndimage.correlate1d`` for a symmetric filter, so the result is
    the same to the last bit.  Borders: replicate, or zeros.
    """
    h, w = a.shape
    r = fw.shape[0] // 2
    ta = np.empty((h, w))
    tb = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            v = a[i, j]
            sa = v * fw[r]
            sb = (v * v) * fw[r]
            for k in range(-r, 0):
                i1 = i + k
                i2 = i - k
                if replicate:
                    x1 = a[max(i1, 0), j]
                    x2 = a[min(i2, h - 1), j]
                else:
                    x1 = a[i1, j] if i1 >= 0 else 0.0
                    x2 = a[i2, j] if i2 < h else 0.0
                sa += (x1 + x2) * fw[r + k]
                sb += (x1 * x1 + x2 * x2) * fw[r + k]
            ta[i, j] = sa
            tb[i, j] = sb
    mu = np.empty((h, w))
    mu2 = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            sa = ta[i, j] * fw[r]
            sb = tb[i, j] * fw[r]
            for k in range(-r, 0):
                j1 = j + k
                j2 = j - k
                if replicate:
                    j1 = max(j1, 0)
                    j2 = min(j2, w - 1)
                    sa += (ta[i, j1] + ta[i, j2]) * fw[r + k]
                    sb += (tb[i, j1] + tb[i, j2]) * fw[r + k]
                else:
                    a1 = ta[i, j1] if j1 >= 0 else 0.0
                    a2 = ta[i, j2] if j2 < w else 0.0
                    b1 = tb[i, j1] if j1 >= 0 else 0.0
                    b2 = tb[i, j2] if j2 < w else 0.0
                    sa += (a1 + a2) * fw[r + k]
                    sb += (b1 + b2) * fw[r + k]
            mu[i, j] = sa
            mu2[i, j] = sb
    return mu, mu2


@numba.njit(cache=True)
def _normalise(a, mu, mu2):  # pragma: no cover - compiled
    h, w = a.shape
    out = np.empty((h, w))
    sigma = np.empty((h, w))
    for i in range(h):
        for j in range(w):
            m = mu[i, j]
            sd = np.sqrt(np.abs(mu2[i, j] - m * m))
            sigma[i, j] = sd
            out[i, j] = (a[i, j] - m) / (sd + 1.0)
    return out, sigma


def mscn(image: np.ndarray, mode: str):
    """MSCN coefficients and local deviation of a ``float64`` image.

    ``mu = w * I``, ``sigma = sqrt(|w * I^2 - mu^2|)``,
    ``mscn = (I - mu) / (sigma + 1)`` with ``w`` the 7x7 Gaussian window
    (sigma 7/6) of ``fspecial``, applied separably (rows, then columns); Eq.
    1-2 of Mittal et al. (2012).  The arithmetic is that of
    ``scipy.ndimage.correlate1d`` and NumPy, to the last bit (see
    ``tests/test_metrics_nss.py``): NIQE and BRISQUE of images with exactly
    flat areas depend on the rounding of ``I - mu`` there (docs/metrics.md).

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
    if mode not in ("constant", "nearest"):
        raise ValueError(f"mode must be 'constant' or 'nearest', not {mode!r}")
    a = np.ascontiguousarray(image, dtype=np.float64)
    mu, mu2 = _smooth_pair(a, gaussian_1d(7, 7.0 / 6.0), mode == "nearest")
    return _normalise(a, mu, mu2)


def ggd_fit(moments: np.ndarray):
    """Shape and standard deviation of a zero-mean GGD (``estimateggdparam.m``).

    ``rho = E x^2 / (E|x|)^2`` matched to ``Gamma(1/a) Gamma(3/a) / Gamma(2/a)^2``
    on the grid.

    Parameters
    ----------
    moments : (B, 7) array
        Set 0 of :func:`block_moments` (the values, not products).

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
def _row_moments(a, bh, bw, shifts):  # pragma: no cover - compiled
    """Per-row partial moments inside every ``bh`` x ``bw`` block of ``a``.

    Set 0 is ``v = a``; set ``s + 1`` is ``v = a * roll(a, shifts[s])`` with
    the roll circular inside each block (MATLAB ``circshift`` on the block).
    Returns ``(1 + n_shifts, n_blocks, bh, 6)``: count and sum of squares of
    the negative and of the positive values, sum of ``|v|``, sum of ``v^2``;
    blocks in column-major order (MATLAB ``blkproc``).  Every sum runs along
    the row in order, so each set gives the same bits as when computed alone.
    """
    h, w = a.shape
    nbr = h // bh
    nbc = w // bw
    ns = shifts.shape[0]
    out = np.zeros((ns + 1, nbr * nbc, bh, 6))
    acc = np.zeros((ns + 1, 5))
    rows = np.empty(ns, np.int64)
    cols = np.empty(ns, np.int64)
    for y in range(nbr * bh):
        br = y // bh
        i = y - br * bh
        for s in range(ns):
            rows[s] = br * bh + (i - shifts[s, 0]) % bh
            cols[s] = shifts[s, 1] % bw
        for bc in range(nbc):
            b = bc * nbr + br
            acc[:] = 0.0
            x0 = bc * bw
            for j in range(bw):
                u = a[y, x0 + j]
                for s in range(ns + 1):
                    if s == 0:
                        v = u
                    else:
                        jj = j - cols[s - 1]
                        if jj < 0:
                            jj += bw
                        v = u * a[rows[s - 1], x0 + jj]
                    q = v * v
                    neg = 1.0 if v < 0.0 else 0.0  # branch-free; adding 0.0 changes no sum
                    pos = 1.0 if v > 0.0 else 0.0
                    acc[s, 0] += neg
                    acc[s, 1] += neg * q
                    acc[s, 2] += pos
                    acc[s, 3] += pos * q
                    acc[s, 4] += abs(v)
            for s in range(ns + 1):
                out[s, b, i, 0] = acc[s, 0]
                out[s, b, i, 1] = acc[s, 1]
                out[s, b, i, 2] = acc[s, 2]
                out[s, b, i, 3] = acc[s, 3]
                out[s, b, i, 4] = acc[s, 4]
                out[s, b, i, 5] = acc[s, 1] + acc[s, 3]
    return out


def block_moments(a: np.ndarray, block: tuple, shifts=()) -> np.ndarray:
    """Moments of the values, and of the products with circular neighbours, per block.

    Parameters
    ----------
    a : (M, N) float64 array
        MSCN coefficients; M, N multiples of the block size.
    block : (bh, bw)
        Block size; ``a.shape`` for the whole image.
    shifts : sequence of (dy, dx)
        Neighbours for the products ``a * roll(a, shift)`` (inside each block).

    Returns
    -------
    moments : (1 + len(shifts), n_blocks, 7) float64 array
        ``[0]`` for the values, ``[s + 1]`` for the products with neighbour
        ``s``; per block: count and sum of squares of negatives, of
        positives, sum of absolute values, sum of squares, number of values;
        blocks in column-major order.
    """
    a = np.ascontiguousarray(a, dtype=np.float64)
    bh, bw = int(block[0]), int(block[1])
    sh = np.array(list(shifts), dtype=np.int64).reshape(-1, 2)
    m = _row_moments(a, bh, bw, sh).sum(axis=2)
    count = np.full(m.shape[:2] + (1,), float(bh * bw))
    return np.concatenate([m, count], axis=2)


def aggd_fit(moments: np.ndarray):
    """AGGD parameters from block moments (``estimateaggdparam.m``).

    Moment matching: left/right standard deviations from the negative and
    positive samples, ``rhat = E|x|^2 / E x^2``, normalised by the asymmetry
    ``gammahat = sigma_l / sigma_r``, and the shape looked up on the grid.

    Parameters
    ----------
    moments : (B, 7) array
        One set of :func:`block_moments`.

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
