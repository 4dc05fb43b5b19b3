# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.patches.disparity` (thesis §4.2.2.1-4.2.2.2, Eq. 16).

The inconsistent-series test of §4.2.2.1 and the mean over the kept valid
series of Eq. 16, on float32 or float64 similarity maps; sums and
comparisons in float64, in the order of the former numba kernels, so the
numbers are the same to the bit.
"""
from libc.math cimport INFINITY, NAN

ctypedef fused real:
    float
    double


def inconsistent(const real[:, ::1] sim, unsigned char[::1] out):
    """``out[n]`` = 1 where series ``sim[n]`` peaks at its first or last valid ``q`` or has < 3 valid values."""
    cdef Py_ssize_t N = sim.shape[0], Q = sim.shape[1], n, q, first, last, count, peak
    cdef double v, best
    with nogil:
        for n in range(N):
            first = -1
            last = -1
            count = 0
            peak = -1
            best = -INFINITY
            for q in range(Q):
                v = sim[n, q]
                if v == v:                      # not NaN
                    if first < 0:
                        first = q
                    last = q
                    count += 1
                    if v > best:
                        best = v
                        peak = q
            out[n] = count < 3 or peak == first or peak == last


def mean(const real[:, :, ::1] sim, const unsigned char[:, ::1] keep, double[:, ::1] out):
    """``out[n, q]`` = the mean of the kept, valid ``sim[n, r, q]`` over ``r`` (NaN if none)."""
    cdef Py_ssize_t N = sim.shape[0], R = sim.shape[1], Q = sim.shape[2], n, q, r, count
    cdef double total, v
    with nogil:
        for n in range(N):
            for q in range(Q):
                total = 0.0
                count = 0
                for r in range(R):
                    v = sim[n, r, q]
                    if keep[n, r] and v == v:
                        total += v
                        count += 1
                out[n, q] = total / <double>count if count > 0 else NAN
