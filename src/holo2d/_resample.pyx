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
            float[:, :, :, :, ::1] out, int nworkers=1):
    """Fill ``out[l, k, v, u, c]`` with the bilinear sample at ``c_kl + (du[u], dv[v])``,
    on ``nworkers`` threads."""
    cdef Py_ssize_t L = centres.shape[0], K = centres.shape[1], C = image.shape[2]
    cdef Py_ssize_t V = dv.shape[0], U = du.shape[0]
    cdef Py_ssize_t lk, l, k, v, u, c, x0, x1, y0, y1, xlo, xhi, ylo, yhi
    cdef double fx, fy
    cdef float ax, ay, top, bottom
    for lk in prange(L * K, nogil=True, num_threads=max(1, nworkers), schedule="dynamic",
                     chunksize=16):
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



cdef extern from *:
    """
    /* o[i] += (double)row[i] for one contiguous row of n samples */
    #if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
    __attribute__((target_clones("avx2", "default")))
    #endif
    static void holo2d_add_row(double *restrict o, const float *restrict row, Py_ssize_t n)
    {
        for (Py_ssize_t i = 0; i < n; i++)
            o[i] += (double)row[i];
    }
    """
    void holo2d_add_row(double *o, const float *row, Py_ssize_t n) noexcept nogil


def row_sums(const float[:, :, :, :, :] data, double[:, :, :, ::1] out, int nworkers=1):
    """``out[l, v, u, c] = sum_k data[l, k, v, u, c]`` in float64, ``k`` in order, a row of
    micro-images per task on ``nworkers`` threads (the numbers do not depend on their
    count)."""
    cdef Py_ssize_t L = data.shape[0], K = data.shape[1], V = data.shape[2]
    cdef Py_ssize_t U = data.shape[3], C = data.shape[4], l, k, v, u, c
    # a micro-image row's samples lie side by side in the image (the usual 4D view)
    cdef Py_ssize_t f = sizeof(float)
    cdef bint packed = (C == 1 or data.strides[4] == f) and data.strides[3] == C * f
    for l in prange(L, nogil=True, num_threads=max(1, nworkers), schedule="dynamic"):
        for v in range(V):
            for u in range(U):
                for c in range(C):
                    out[l, v, u, c] = 0.0
        for k in range(K):
            for v in range(V):
                if packed and U > 0 and C > 0:
                    holo2d_add_row(&out[l, v, 0, 0], &data[l, k, v, 0, 0], U * C)
                    continue
                for u in range(U):
                    for c in range(C):
                        out[l, v, u, c] += data[l, k, v, u, c]
