# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.resample` (thesis §4.2.1; SPEC §2).

Bilinear samples of every micro-image at ``c_kl + (du, dv)``, clamped to the
micro-image's own cell, in float32 with the arithmetic of
:func:`holo2d.camera.bilinear_gather`, one micro-image per OpenMP task.
"""
from cython.parallel cimport prange
from libc.math cimport floor


cdef inline Py_ssize_t _clamp(Py_ssize_t v, Py_ssize_t lo, Py_ssize_t hi) noexcept nogil:
    return lo if v < lo else (hi if v > hi else v)


def samples(const float[:, :, ::1] image, const double[:, :, ::1] centres,
            const long long[:, :, ::1] bounds, const double[::1] du, const double[::1] dv,
            float[:, :, :, :, ::1] out):
    """Fill ``out[l, k, v, u, c]`` with the bilinear sample at ``c_kl + (du[u], dv[v])``."""
    cdef Py_ssize_t L = centres.shape[0], K = centres.shape[1], C = image.shape[2]
    cdef Py_ssize_t V = dv.shape[0], U = du.shape[0]
    cdef Py_ssize_t lk, l, k, v, u, c, x0, x1, y0, y1, xlo, xhi, ylo, yhi
    cdef double fx, fy
    cdef float ax, ay, top, bottom
    for lk in prange(L * K, nogil=True, schedule="dynamic", chunksize=16):
        l = lk // K
        k = lk % K
        xlo = bounds[0, l, k]
        xhi = bounds[1, l, k]
        ylo = bounds[2, l, k]
        yhi = bounds[3, l, k]
        for v in range(V):
            fy = (centres[l, k, 1] + dv[v]) - 0.5
            y0 = <Py_ssize_t>floor(fy)
            ay = <float>(fy - y0)
            y1 = _clamp(y0 + 1, ylo, yhi)
            y0 = _clamp(y0, ylo, yhi)
            for u in range(U):
                fx = (centres[l, k, 0] + du[u]) - 0.5
                x0 = <Py_ssize_t>floor(fx)
                ax = <float>(fx - x0)
                x1 = _clamp(x0 + 1, xlo, xhi)
                x0 = _clamp(x0, xlo, xhi)
                for c in range(C):
                    top = image[y0, x0, c] * (<float>1.0 - ax) + image[y0, x1, c] * ax
                    bottom = image[y1, x0, c] * (<float>1.0 - ax) + image[y1, x1, c] * ax
                    out[l, k, v, u, c] = top * (<float>1.0 - ay) + bottom * ay
