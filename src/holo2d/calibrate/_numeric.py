"""The few filters and transforms the calibration needs, in numpy alone.

``scipy.fft``, ``scipy.ndimage`` and ``skimage.feature`` cost 0.3-0.5 s to import on a
2-core machine (more than the whole calibration of a 1 Mpx raw should take); these are
their calls as the calibration makes them, with the same boundary modes:
:func:`uniform_filter` (``mode="nearest"``, odd sizes), :func:`uniform_filter1d`,
:func:`maximum_filter` (scipy's default ``reflect``, which for a maximum is the window
clipped to the image), :func:`gaussian_filter_wrap` (``mode="wrap"``, ``truncate``),
:func:`bilinear_wrap` (``map_coordinates(order=1, mode="grid-wrap")``) and
:func:`peak_local_max` (``min_distance=1, exclude_border=False``).
"""
from __future__ import annotations

import math

import numpy as np

fft2 = np.fft.fft2
rfft = np.fft.rfft
rfft2 = np.fft.rfft2
irfft2 = np.fft.irfft2


def next_fast_len(n: int) -> int:
    """``scipy.fft.next_fast_len(n)``: the smallest ``2^a 3^b 5^c 7^d 11^e >= n``."""
    n = max(1, int(n))
    best = 1 << (n - 1).bit_length()
    stack = [(1, 0)]
    primes = (11, 7, 5, 3)
    while stack:
        v, i = stack.pop()
        q = v
        while q < n:
            q *= 2
        best = min(best, q)
        for j in range(i, len(primes)):
            if v * primes[j] < best:
                stack.append((v * primes[j], j))
    return best


def _box1d(a: np.ndarray, size: int, axis: int) -> np.ndarray:
    """Mean over ``size`` (odd) samples centred on each one along ``axis``, edges repeated
    (sums of shifted copies for small windows, a running sum for larger ones)."""
    r = size // 2
    a = np.moveaxis(np.asarray(a), axis, -1)
    pad = np.concatenate([np.repeat(a[..., :1], r, axis=-1), a, np.repeat(a[..., -1:], r, axis=-1)], axis=-1)
    n = a.shape[-1]
    if size <= 9:
        out = pad[..., :n].copy()
        for d in range(1, size):
            out += pad[..., d:d + n]
        out *= out.dtype.type(1.0 / size)
    else:
        c = np.zeros(pad.shape[:-1] + (pad.shape[-1] + 1,), np.float64)
        np.cumsum(pad, axis=-1, dtype=np.float64, out=c[..., 1:])
        out = ((c[..., size:] - c[..., :-size]) / size).astype(a.dtype, copy=False)
    return np.moveaxis(out, -1, axis)


def uniform_filter1d(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter1d(a, size, mode="nearest")`` of a 1D array, odd ``size``."""
    return _box1d(np.asarray(a), int(size) | 1, 0)


def uniform_filter(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.uniform_filter(a, size, mode="nearest")`` of a 2D array, odd ``size``."""
    size = int(size) | 1
    return _box1d(_box1d(np.asarray(a), size, 0), size, 1)


def maximum_filter(a: np.ndarray, size: int) -> np.ndarray:
    """``scipy.ndimage.maximum_filter(a, size)``: the maximum over the ``size x size`` window
    (odd), clipped to the image."""
    r = int(size) // 2
    out = np.array(a, copy=True)
    for axis in (0, 1):
        src = out.copy()
        n = src.shape[axis]
        for d in range(1, r + 1):
            if d >= n:
                break
            lo = [slice(None)] * 2
            hi = [slice(None)] * 2
            lo[axis], hi[axis] = slice(0, n - d), slice(d, n)
            np.maximum(out[tuple(lo)], src[tuple(hi)], out=out[tuple(lo)])
            np.maximum(out[tuple(hi)], src[tuple(lo)], out=out[tuple(hi)])
    return out


def gaussian_filter_wrap(a: np.ndarray, sigma: float, truncate: float = 3.0) -> np.ndarray:
    """``scipy.ndimage.gaussian_filter(a, sigma, mode="wrap", truncate=truncate)`` of a 2D
    array: the truncated, normalised kernel applied circularly along each axis (by FFT)."""
    r = int(truncate * float(sigma) + 0.5)
    x = np.arange(-r, r + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / float(sigma)) ** 2)
    k /= k.sum()
    out = np.asarray(a, dtype=np.float64)
    for axis in (0, 1):
        n = out.shape[axis]
        kw = np.zeros(n)
        np.add.at(kw, np.arange(-r, r + 1) % n, k)
        kf = np.fft.rfft(kw)
        shape = [1, 1]
        shape[axis] = len(kf)
        out = np.fft.irfft(np.fft.rfft(out, axis=axis) * kf.reshape(shape), n=n, axis=axis)
    return out.astype(np.asarray(a).dtype, copy=False)


def bilinear_wrap(img: np.ndarray, ys: np.ndarray, xs: np.ndarray) -> np.ndarray:
    """``scipy.ndimage.map_coordinates(img, [ys, xs], order=1, mode="grid-wrap")``."""
    h, w = img.shape
    y0 = np.floor(ys)
    x0 = np.floor(xs)
    fy, fx = ys - y0, xs - x0
    y0 = y0.astype(np.int64) % h
    x0 = x0.astype(np.int64) % w
    y1, x1 = (y0 + 1) % h, (x0 + 1) % w
    return ((1 - fy) * ((1 - fx) * img[y0, x0] + fx * img[y0, x1])
            + fy * ((1 - fx) * img[y1, x0] + fx * img[y1, x1]))


def peak_local_max(image: np.ndarray, num_peaks: float = math.inf) -> np.ndarray:
    """``skimage.feature.peak_local_max(image, min_distance=1, num_peaks=num_peaks,
    exclude_border=False)``: the (row, col) of the samples equal to the maximum of their
    3 x 3 neighbourhood (edges repeated) and above the image's minimum, highest first, a
    plateau's samples one apart kept once."""
    a = np.asarray(image)
    if a.ndim == 1:
        a = a[:, None]
    pad = np.pad(a, 1, mode="edge")
    h, w = a.shape
    m = a.copy()
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            np.maximum(m, pad[dy:dy + h, dx:dx + w], out=m)
    cand = np.argwhere((a == m) & (a > a.min()))
    if not len(cand):
        return np.zeros((0, 2), int)
    order = np.argsort(-a[cand[:, 0], cand[:, 1]], kind="stable")
    cand = cand[order]
    kept = []
    taken = set()
    for y, x in cand:
        if (int(y), int(x)) in taken:
            continue
        kept.append((int(y), int(x)))
        if len(kept) >= num_peaks:
            break
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                taken.add((int(y) + dy, int(x) + dx))
    return np.array(kept, int).reshape(-1, 2)
