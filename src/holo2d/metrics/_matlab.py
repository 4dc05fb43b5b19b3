"""MATLAB conventions that the published reference implementations rely on.

The NIQE and BRISQUE releases of LIVE (UT Austin) are MATLAB programs; their
numbers depend on MATLAB's ``round``, ``im2uint8``, ``rgb2gray``,
``fspecial('gaussian')`` and, above all, ``imresize``, whose default bicubic
kernel is widened ("antialiased") when an image is shrunk.  This module
re-implements exactly those conventions, so that the metrics built on them give
the published numbers.  Nothing here is specific to one metric.
"""
from __future__ import annotations

import functools
import math

import numpy as np

__all__ = ["round_half_away", "im2uint8", "rgb2gray", "fspecial_gaussian", "imresize"]

#: MATLAB ``rgb2gray``: the first row of the inverse of the NTSC (YIQ) matrix
_NTSC = np.array([[1.0, 0.956, 0.621],
                  [1.0, -0.272, -0.647],
                  [1.0, -1.106, 1.703]])
RGB2GRAY_COEFFS = np.linalg.inv(_NTSC)[0]


def round_half_away(x):
    """Round to the nearest integer, halves away from zero (MATLAB ``round``).

    NumPy's :func:`numpy.round` rounds halves to even; MATLAB rounds them away
    from zero, which is what the reference code does in every integer
    conversion.
    """
    x = np.asarray(x, dtype=np.float64)
    return np.sign(x) * np.floor(np.abs(x) + 0.5)


def im2uint8(image) -> np.ndarray:
    """Convert an image to ``uint8`` as MATLAB's ``im2uint8`` does.

    Parameters
    ----------
    image : array
        ``uint8`` (returned as is), ``uint16`` (divided by 257), ``bool``
        (0 or 255) or float in [0, 1] (times 255).

    Returns
    -------
    out : uint8 array
        Rounded half away from zero and saturated to [0, 255].
    """
    a = np.asarray(image)
    if a.dtype == np.uint8:
        return a
    if a.dtype == bool:
        return a.astype(np.uint8) * np.uint8(255)
    if a.dtype == np.uint16:
        return round_half_away(a / 257.0).astype(np.uint8)
    if np.issubdtype(a.dtype, np.integer):
        top = float(np.iinfo(a.dtype).max)
        return round_half_away(np.clip(a, 0, None) * (255.0 / top)).astype(np.uint8)
    # floor(255 clip(x, 0, 1) + 0.5), in place: clipping 255 x + 0.5 to [0, 255]
    # and truncating gives the same levels
    scaled = a.astype(np.float64)
    scaled *= 255.0
    scaled += 0.5
    np.maximum(scaled, 0.0, out=scaled)
    np.minimum(scaled, 255.0, out=scaled)
    return scaled.astype(np.uint8)


def rgb2gray(image) -> np.ndarray:
    """Luminance as MATLAB's ``rgb2gray`` computes it.

    ``Y = 0.298936 R + 0.587043 G + 0.114021 B`` (the first row of the inverse
    NTSC matrix).  Integer input gives a rounded, saturated result of the same
    type, as in MATLAB; float input gives ``float64``.

    Parameters
    ----------
    image : (M, N, 3) array

    Returns
    -------
    gray : (M, N) array
    """
    a = np.asarray(image)
    y = a[..., :3].astype(np.float64) @ RGB2GRAY_COEFFS
    if np.issubdtype(a.dtype, np.integer):
        top = np.iinfo(a.dtype).max
        # y >= 0 (non-negative levels, positive weights): round half away = floor(y + 0.5)
        return np.clip(np.floor(y + 0.5), 0, top).astype(a.dtype)
    return y.astype(np.float64)


def fspecial_gaussian(size: int = 7, sigma: float = 7 / 6) -> np.ndarray:
    """The 2-D Gaussian window of MATLAB ``fspecial('gaussian', size, sigma)``.

    Normalised to sum 1; values below ``eps * max`` are set to zero, as in
    MATLAB.  It is the outer product of :func:`gaussian_1d` with itself (up to
    rounding).
    """
    r = (size - 1) / 2.0
    x = np.arange(-r, r + 1)
    h = np.exp(-(x[:, None] ** 2 + x[None, :] ** 2) / (2.0 * sigma * sigma))
    h[h < np.finfo(float).eps * h.max()] = 0.0
    return h / h.sum()


def gaussian_1d(size: int = 7, sigma: float = 7 / 6) -> np.ndarray:
    """The normalised 1-D factor of :func:`fspecial_gaussian` (separable filtering)."""
    r = (size - 1) / 2.0
    x = np.arange(-r, r + 1)
    g = np.exp(-(x ** 2) / (2.0 * sigma * sigma))
    return g / g.sum()


def _cubic(x: np.ndarray) -> np.ndarray:
    """Keys' cubic convolution kernel with a = -0.5 (MATLAB ``imresize``'s 'bicubic')."""
    ax = np.abs(x)
    ax2 = ax * ax
    ax3 = ax2 * ax
    return ((1.5 * ax3 - 2.5 * ax2 + 1.0) * (ax <= 1)
            + (-0.5 * ax3 + 2.5 * ax2 - 4.0 * ax + 2.0) * ((ax > 1) & (ax <= 2)))


@functools.lru_cache(maxsize=64)
def _contributions(in_length: int, out_length: int, scale: float, antialiasing: bool):
    """Weights and (0-based) source indices of each output sample along one axis.

    Follows ``contributions`` in MATLAB's ``imresize.m``: output sample ``x``
    (1-based) maps to ``u = x / scale + 0.5 (1 - 1 / scale)``; when shrinking
    with antialiasing the kernel becomes ``scale * cubic(scale * t)`` and its
    width ``4 / scale``; weights are normalised to sum 1, indices outside the
    input are mirrored (symmetric, edge repeated), and taps that are zero for
    every output sample are dropped.
    """
    kernel_width = 4.0
    if scale < 1 and antialiasing:
        def kernel(t):
            return scale * _cubic(scale * t)
        kernel_width = kernel_width / scale
    else:
        kernel = _cubic
    x = np.arange(1, out_length + 1, dtype=np.float64)
    u = x / scale + 0.5 * (1.0 - 1.0 / scale)
    left = np.floor(u - kernel_width / 2.0)
    taps = int(math.ceil(kernel_width)) + 2
    indices = left[:, None] + np.arange(taps)[None, :]
    weights = kernel(u[:, None] - indices)
    weights = weights / weights.sum(axis=1, keepdims=True)
    mirror = np.concatenate([np.arange(in_length), np.arange(in_length - 1, -1, -1)])
    indices = mirror[np.mod(indices.astype(np.int64) - 1, 2 * in_length)]
    keep = np.any(weights != 0, axis=0)
    weights = np.ascontiguousarray(weights[:, keep])
    indices = np.ascontiguousarray(indices[:, keep])
    weights.setflags(write=False)
    indices.setflags(write=False)
    return weights, indices


def _resize_rows(a: np.ndarray, out_length: int, scale: float, antialiasing: bool) -> np.ndarray:
    """Resize along axis 0: ``out[x] = sum_p w[x, p] a[idx[x, p]]``, taps in order."""
    weights, indices = _contributions(a.shape[0], out_length, scale, antialiasing)
    out = np.zeros((out_length,) + a.shape[1:], dtype=np.float64)
    shape = (out_length,) + (1,) * (a.ndim - 1)
    for p in range(weights.shape[1]):
        out += weights[:, p].reshape(shape) * a[indices[:, p]]
    return out


def imresize(image, scale: float, antialiasing: bool = True) -> np.ndarray:
    """Resize by a scale factor as MATLAB ``imresize(image, scale)`` (bicubic).

    The output size is ``ceil(scale * size)``; rows are resized first, then
    columns (MATLAB's order for equal scales).  Float in, ``float64`` out, no
    rounding (the reference metrics resize ``double`` images).

    Parameters
    ----------
    image : (M, N[, C]) array
    scale : float
        Resize factor, e.g. 0.5.
    antialiasing : bool
        Widen the kernel when shrinking (MATLAB's default for 'bicubic').

    Returns
    -------
    out : (ceil(scale M), ceil(scale N)[, C]) float64 array

    Examples
    --------
    >>> imresize(np.ones((5, 7)), 0.5).shape
    (3, 4)
    """
    a = np.asarray(image, dtype=np.float64)
    h, w = a.shape[:2]
    out = _resize_rows(a, int(math.ceil(scale * h)), float(scale), antialiasing)
    # columns: on the transposed (contiguous) array, so that the gathers are rows
    out = np.ascontiguousarray(np.swapaxes(out, 0, 1))
    out = _resize_rows(out, int(math.ceil(scale * w)), float(scale), antialiasing)
    return np.swapaxes(out, 0, 1)
