"""The median of float arrays, ignoring NaN, to the bit of ``np.nanmedian``.

``np.median`` and ``np.nanmedian`` import ``numpy.ma`` on first use: 30 ms of
a small extraction's start-up, for the few medians RPBe takes over its
patch-size map.  :func:`nanmedian` sorts along the axes instead (NaN sorts
last) and takes the middle value, or the mean of the two middle values,
exactly as NumPy does.
"""
from __future__ import annotations

import numpy as np

__all__ = ["nanmedian"]


def nanmedian(a, axis=None):
    """``np.nanmedian(a, axis)`` of a float array: the same values, NaN where all are NaN.

    Parameters
    ----------
    a : float array
    axis : None, int or tuple of int
        The axes to reduce (None: all).

    Examples
    --------
    >>> nanmedian(np.array([[1.0, np.nan, 3.0], [4.0, 2.0, 8.0]]), axis=1).tolist()
    [2.0, 4.0]
    """
    a = np.asarray(a)
    if not np.issubdtype(a.dtype, np.floating):
        a = a.astype(np.float64)
    axes = tuple(range(a.ndim)) if axis is None else np.atleast_1d(axis).tolist()
    axes = tuple(sorted(ax % a.ndim for ax in axes))
    keep = [ax for ax in range(a.ndim) if ax not in axes]
    flat = np.moveaxis(a, axes, range(a.ndim - len(axes), a.ndim))
    flat = flat.reshape(flat.shape[:len(keep)] + (-1,))
    s = np.sort(flat, axis=-1)
    n = np.count_nonzero(~np.isnan(flat), axis=-1)
    lo = np.take_along_axis(s, np.maximum(n - 1, 0)[..., None] // 2, axis=-1)[..., 0]
    hi = np.take_along_axis(s, (n // 2)[..., None], axis=-1)[..., 0] if s.shape[-1] else lo
    # NumPy's median of an even count is the mean of the two middle values: (lo + hi) / 2
    out = np.where(n % 2 == 1, lo, (lo + hi) / a.dtype.type(2))
    out = np.where(n > 0, out, np.nan).astype(a.dtype, copy=False)
    return out[()] if out.ndim == 0 else out
