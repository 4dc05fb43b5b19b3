# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.patches.disparity` (thesis §4.2.2.1-4.2.2.2, Eq. 16).

The inconsistent-series test of §4.2.2.1 and the mean over the kept valid
series of Eq. 16, on float32 or float64 similarity maps; sums and
comparisons in float64, in the order of the former numba kernels, so the
numbers are the same to the bit; :func:`estimate` makes both in one pass
over each micro-image's series.
"""
from libc.math cimport INFINITY, NAN

import numpy as np

ctypedef fused real:
    float
    double


cdef inline unsigned char _inconsistent(const real *series, Py_ssize_t Q) noexcept nogil:
    """1 where the series peaks at its first or last valid ``q`` or has < 3 valid values."""
    cdef Py_ssize_t q, first = -1, last = -1, count = 0, peak = -1
    cdef double v, best = -INFINITY
    cdef bint valid, higher
    for q in range(Q):
        v = series[q]
        valid = v == v                          # not NaN
        higher = v > best                       # false for NaN
        first = q if (valid and first < 0) else first
        last = q if valid else last
        count += valid
        peak = q if higher else peak
        best = v if higher else best
    return count < 3 or peak == first or peak == last


def inconsistent(const real[:, ::1] sim, unsigned char[::1] out):
    """``out[n]`` = 1 where series ``sim[n]`` peaks at its first or last valid ``q`` or has < 3 valid values."""
    cdef Py_ssize_t N = sim.shape[0], Q = sim.shape[1], n
    with nogil:
        for n in range(N):
            out[n] = _inconsistent(&sim[n, 0], Q)


def estimate(const real[:, :, ::1] sim, bint drop_inconsistent, double[:, ::1] out):
    """Eq. 16 in one pass: ``out[n, q]`` = the mean of the kept, valid ``sim[n, r, q]`` (NaN if none).

    With ``drop_inconsistent`` a series is kept when it is consistent, and
    all are kept where none is; without, all are kept.  Each ``q`` sums its
    series in the order ``r = 0, 1, ...``.
    """
    cdef Py_ssize_t N = sim.shape[0], R = sim.shape[1], Q = sim.shape[2], n, q, r, kept
    cdef double v
    cdef unsigned char[::1] keep = np.empty(R, np.uint8)
    cdef double[::1] total = np.empty(Q, np.float64)
    cdef Py_ssize_t[::1] count = np.empty(Q, np.intp)
    with nogil:
        for n in range(N):
            kept = 0
            for r in range(R):
                keep[r] = not drop_inconsistent or not _inconsistent(&sim[n, r, 0], Q)
                kept += keep[r]
            if kept == 0:   # no consistent series: all valid ones
                for r in range(R):
                    keep[r] = 1
            for q in range(Q):
                total[q] = 0.0
                count[q] = 0
            for r in range(R):   # series by series: each q still sums r = 0, 1, ... in order
                if not keep[r]:
                    continue
                for q in range(Q):
                    v = sim[n, r, q]
                    if v == v:
                        total[q] += v
                        count[q] += 1
            for q in range(Q):
                out[n, q] = total[q] / <double>count[q] if count[q] > 0 else NAN
