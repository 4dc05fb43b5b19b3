# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.patches.similarity` (thesis §4.2.2.1, Eq. 9-12).

The NCC of thesis Eq. 9-11 between each micro-image's templates and the
search patches in its four neighbours, ``Sim(k, l, r, q)`` (Eq. 12), one
chunk of micro-images per OpenMP task; each micro-image writes only its own
``out[l, k]``, so the result does not depend on the thread count.  The
float64 / float32 expressions are those of the former numba kernels (no
fast-math, no contraction), evaluated in the same order, so the numbers are
the same to the bit.
"""
from cython.parallel cimport prange
from libc.math cimport sqrt, NAN
from libc.stdlib cimport malloc, calloc, free

import numpy as np

ctypedef fused real:
    float
    double


cdef inline Py_ssize_t _max(Py_ssize_t a, Py_ssize_t b) noexcept nogil:
    return a if a > b else b


cdef inline Py_ssize_t _abs(Py_ssize_t a) noexcept nogil:
    return -a if a < 0 else a


cdef inline void* _alloc(size_t size, bint zero) noexcept nogil:
    """malloc / calloc of at least one byte (NULL only when memory is short)."""
    if size == 0:
        size = 1
    return calloc(size, 1) if zero else malloc(size)


cdef void _luma_box(const float[:, :, :, :, :] data, Py_ssize_t l, Py_ssize_t k,
                    const double[::1] weights, Py_ssize_t u_lo, Py_ssize_t v_lo,
                    Py_ssize_t u_hi, Py_ssize_t v_hi, double* out,
                    Py_ssize_t ld) noexcept nogil:
    """Luma (weights . channels) of micro-image (l, k) inside the box into ``out`` (row stride ``ld``)."""
    cdef Py_ssize_t C = data.shape[4], v, u, c
    cdef double acc
    cdef double w0, w1, w2
    cdef Py_ssize_t su = data.strides[3], sc = data.strides[4]
    cdef const char* px
    if C == 3:   # the loop below, unrolled: the same sums in the same order
        w0 = weights[0]
        w1 = weights[1]
        w2 = weights[2]
        for v in range(v_lo, v_hi + 1):
            px = <const char*>&data[l, k, v, u_lo, 0]
            for u in range(u_hi - u_lo + 1):
                out[(v - v_lo) * ld + u] = (
                    ((0.0 + w0 * (<const float*>px)[0]) + w1 * (<const float*>(px + sc))[0])
                    + w2 * (<const float*>(px + 2 * sc))[0])
                px += su
        return
    for v in range(v_lo, v_hi + 1):
        for u in range(u_lo, u_hi + 1):
            acc = 0.0
            for c in range(C):
                acc += weights[c] * data[l, k, v, u, c]
            out[(v - v_lo) * ld + (u - u_lo)] = acc


cdef inline float _ncc(Py_ssize_t n, double st, double ss_t, double s1, double s2,
                       double flat_var) noexcept nogil:
    """Eq. 9 with Eq. 11's sigmas, ``(1/n) sum / (sigma_T sigma_S)``, from the sums (0 if S is flat)."""
    cdef double ss_s = s2 - s1 * s1 / <double>n
    if ss_s <= flat_var * <double>(n - 1):
        return 0.0
    return <float>(<double>(n - 1) / <double>n * st / sqrt(ss_t * ss_s))


cdef void _template_stats(const double* tbuf, Py_ssize_t ld, const long long[:, ::1] template,
                          Py_ssize_t r, Py_ssize_t tu, Py_ssize_t tv, double* mean_out,
                          double* ss_out) noexcept nogil:
    """Mean (Eq. 10) and sum of squared deviations (Eq. 11) of template ``r``."""
    cdef Py_ssize_t u0 = template[r, 0] - tu, v0 = template[r, 1] - tv, p = template[r, 2]
    cdef Py_ssize_t n = p * p, i, j
    cdef double mean = 0.0, ss = 0.0, d
    for j in range(p):
        for i in range(p):
            mean += tbuf[(v0 + j) * ld + u0 + i]
    mean /= <double>n
    for j in range(p):
        for i in range(p):
            d = tbuf[(v0 + j) * ld + u0 + i] - mean
            ss += d * d
    mean_out[0] = mean
    ss_out[0] = ss


cdef void _integral(const real* buf, Py_ssize_t ld, Py_ssize_t hh, Py_ssize_t ww,
                    double* i1, double* i2, Py_ssize_t li) noexcept nogil:
    """Integral images of ``buf[:hh, :ww]`` and of its squares (row/column 0 stay 0)."""
    cdef Py_ssize_t y, x
    cdef double row1, row2, val
    for y in range(hh):
        row1 = 0.0
        row2 = 0.0
        for x in range(ww):
            val = <double>buf[y * ld + x]
            row1 += val
            row2 += val * val
            i1[(y + 1) * li + x + 1] = i1[y * li + x + 1] + row1
            i2[(y + 1) * li + x + 1] = i2[y * li + x + 1] + row2


cdef inline double _window(const double* ii, Py_ssize_t li, Py_ssize_t y, Py_ssize_t x,
                           Py_ssize_t p) noexcept nogil:
    """Sum over the ``p x p`` window at (y, x) from an integral image."""
    return (ii[(y + p) * li + x + p] - ii[y * li + x + p] - ii[(y + p) * li + x]
            + ii[y * li + x])


cdef void _general_lookups(const float[:, :, :, :, :] data, const double[::1] weights,
                           Py_ssize_t l, Py_ssize_t k, Py_ssize_t ln, Py_ssize_t kn,
                           Py_ssize_t r_lo, Py_ssize_t n_sizes,
                           const long long[:, ::1] template,
                           const long long[:, :, ::1] shift_int,
                           const double[:, :, ::1] shift_frac,
                           const unsigned char[:, ::1] valid, const long long[:, ::1] search_box,
                           Py_ssize_t a, const double* tbuf, Py_ssize_t tw, Py_ssize_t tu,
                           Py_ssize_t tv, const double* tmean, const double* tss, double* nbuf,
                           double* i1, double* i2, Py_ssize_t side, double* zt, Py_ssize_t pmax,
                           double flat_var, float[:, :, :, ::1] out) noexcept nogil:
    """The lookups of one neighbour, any displacement (bilinear where it is fractional)."""
    cdef Py_ssize_t Q = valid.shape[1]
    cdef Py_ssize_t bu0 = search_box[a, 0], bv0 = search_box[a, 1]
    cdef Py_ssize_t bu1 = search_box[a, 2], bv1 = search_box[a, 3]
    cdef Py_ssize_t li = side + 1
    cdef Py_ssize_t s, r, u0, v0, p, n, i, j, q, su, sv, du, dv
    cdef double mean, ss_t, fu, fv, st, s1, s2, w00, w01, w10, w11, x
    _luma_box(data, ln, kn, weights, bu0, bv0, bu1, bv1, nbuf, side)
    _integral(<const double*>nbuf, side, bv1 - bv0 + 1, bu1 - bu0 + 1, i1, i2, li)
    for s in range(n_sizes):
        r = r_lo + s
        u0 = template[r, 0]
        v0 = template[r, 1]
        p = template[r, 2]
        n = p * p
        mean = tmean[s]
        ss_t = tss[s]
        if ss_t <= flat_var * <double>(n - 1):
            continue
        for j in range(p):
            for i in range(p):
                zt[j * pmax + i] = tbuf[(v0 - tv + j) * tw + u0 - tu + i] - mean
        for q in range(Q):
            if not valid[r, q]:
                continue
            su = u0 + shift_int[r, q, 0] - bu0
            sv = v0 + shift_int[r, q, 1] - bv0
            fu = shift_frac[r, q, 0]
            fv = shift_frac[r, q, 1]
            st = 0.0
            if fu == 0.0 and fv == 0.0:
                for j in range(p):
                    for i in range(p):
                        st += zt[j * pmax + i] * nbuf[(sv + j) * side + su + i]
                s1 = _window(i1, li, sv, su, p)
                s2 = _window(i2, li, sv, su, p)
            else:
                du = 1 if fu > 0.0 else 0
                dv = 1 if fv > 0.0 else 0
                w00 = (1.0 - fu) * (1.0 - fv)
                w01 = fu * (1.0 - fv)
                w10 = (1.0 - fu) * fv
                w11 = fu * fv
                s1 = 0.0
                s2 = 0.0
                for j in range(p):
                    for i in range(p):
                        x = (w00 * nbuf[(sv + j) * side + su + i]
                             + w01 * nbuf[(sv + j) * side + su + i + du]
                             + w10 * nbuf[(sv + j + dv) * side + su + i]
                             + w11 * nbuf[(sv + j + dv) * side + su + i + du])
                        s1 += x
                        s2 += x * x
                        st += zt[j * pmax + i] * x
            out[l, k, r, q] = _ncc(n, st, ss_t, s1, s2, flat_var)


cdef void _line_lookups(const float[:, :, :, :, :] data, const double[::1] weights,
                        Py_ssize_t l, Py_ssize_t k, Py_ssize_t ln, Py_ssize_t kn,
                        Py_ssize_t r_lo, Py_ssize_t n_sizes, const long long[:, ::1] template,
                        const unsigned char[:, ::1] valid, const long long[:, ::1] search_box,
                        Py_ssize_t a, Py_ssize_t axis, Py_ssize_t direction, float* line,
                        double* i1, double* i2, Py_ssize_t side, const float* tref,
                        Py_ssize_t pmax, const double* tmean, const double* tss, float* acc,
                        const long long* ring_of, const long long[:, ::1] qreach,
                        double flat_var, float[:, :, :, ::1] out) noexcept nogil:
    """The lookups of one neighbour whose searches run along one axis by whole samples.

    The neighbour's search box is copied so that the search always runs along
    the rows of ``line`` toward increasing index (transposed for a vertical
    search, mirrored for a negative one), and the concentric templates share
    their products: ``acc[s, q]`` sums ``(T - mean_ref) S(. + q)`` over the
    ring of samples that belong to size ``s`` and not to the smaller ones, for
    every ``q`` the sizes containing the ring reach (``qreach[a, s]``).  A
    template's sum is then the sum of its rings, made zero-mean with the
    window sum of ``S`` (integral images):
    ``sum (T - mean_p) S = sum (T - mean_ref) S - (mean_p - mean_ref) sum S``.
    """
    cdef Py_ssize_t Q = valid.shape[1], C = data.shape[4]
    cdef Py_ssize_t bu0 = search_box[a, 0], bv0 = search_box[a, 1]
    cdef Py_ssize_t bu1 = search_box[a, 2], bv1 = search_box[a, 3]
    cdef Py_ssize_t nc, na, step_v, step_u, off, row, u, v, ch, li = side + 1
    cdef Py_ssize_t c_lo, a_lo, a_hi, rb, u0, v0, P, h, s, q, i, j, qm, c, al, base
    cdef Py_ssize_t r, p, n, c0, a0, x_start, x0, z
    cdef double val, ref_mean, ss_t, dm, st, s1, s2
    cdef double w0 = weights[0] if C == 3 else 0.0, w1 = weights[1] if C == 3 else 0.0
    cdef double w2 = weights[2] if C == 3 else 0.0
    cdef Py_ssize_t su = data.strides[3], sc = data.strides[4]
    cdef const char* px
    cdef float t
    cdef float* arow
    cdef const float* lrow
    if axis == 0:
        nc = bv1 - bv0 + 1
        na = bu1 - bu0 + 1
        step_v = side
        step_u = direction
    else:
        nc = bu1 - bu0 + 1
        na = bv1 - bv0 + 1
        step_v = direction
        step_u = side
    # line[c, x] <- luma[v, u]: one affine index map, no branch in the loop
    off = 0 if direction > 0 else na - 1
    for v in range(bv0, bv1 + 1):
        row = off + (v - bv0) * step_v
        if C == 1:
            for u in range(bu0, bu1 + 1):
                line[row + (u - bu0) * step_u] = data[ln, kn, v, u, 0]
        elif C == 3:   # the loop below, unrolled: the same sums in the same order
            px = <const char*>&data[ln, kn, v, bu0, 0]
            for u in range(bu1 - bu0 + 1):
                line[row + u * step_u] = <float>(
                    ((0.0 + w0 * (<const float*>px)[0]) + w1 * (<const float*>(px + sc))[0])
                    + w2 * (<const float*>(px + 2 * sc))[0])
                px += su
        else:
            for u in range(bu0, bu1 + 1):
                val = 0.0
                for ch in range(C):
                    val += weights[ch] * data[ln, kn, v, u, ch]
                line[row + (u - bu0) * step_u] = <float>val
    _integral(<const float*>line, side, nc, na, i1, i2, li)
    c_lo = bv0 if axis == 0 else bu0
    a_lo = bu0 if axis == 0 else bv0
    a_hi = bu1 if axis == 0 else bv1
    rb = r_lo + n_sizes - 1
    u0 = template[rb, 0]
    v0 = template[rb, 1]
    P = template[rb, 2]
    h = (P - 1) // 2
    ref_mean = tmean[n_sizes - 1]
    for s in range(n_sizes):
        for q in range(Q):
            acc[s * Q + q] = 0.0
    for j in range(P):
        for i in range(P):
            s = ring_of[_max(_abs(j - h), _abs(i - h))]
            qm = qreach[a, s]
            if axis == 0:
                c = v0 + j - c_lo
                al = u0 + i
            else:
                c = u0 + i - c_lo
                al = v0 + j
            base = al - a_lo if direction > 0 else a_hi - al
            t = tref[j * pmax + i]
            arow = acc + s * Q
            lrow = line + c * side + base
            for q in range(qm):
                arow[q] += t * lrow[q]
    for s in range(n_sizes):
        r = r_lo + s
        p = template[r, 2]
        n = p * p
        ss_t = tss[s]
        if ss_t <= flat_var * <double>(n - 1):
            continue
        if axis == 0:
            c0 = template[r, 1] - c_lo
            a0 = template[r, 0]
        else:
            c0 = template[r, 0] - c_lo
            a0 = template[r, 1]
        x_start = a0 - a_lo if direction > 0 else a_hi - (a0 + p - 1)
        dm = tmean[s] - ref_mean
        for q in range(Q):
            if not valid[r, q]:
                continue
            st = 0.0
            for z in range(s + 1):
                st += acc[z * Q + q]
            x0 = x_start + q
            s1 = _window(i1, li, c0, x0, p)
            s2 = _window(i2, li, c0, x0, p)
            out[l, k, r, q] = _ncc(n, st - dm * s1, ss_t, s1, s2, flat_var)


cdef int _chunk(Py_ssize_t m_lo, Py_ssize_t m_hi, const float[:, :, :, :, :] data,
                const double[::1] weights, const int[:, :, :, ::1] nbr,
                const long long[:, ::1] template, const long long[:, :, ::1] shift_int,
                const double[:, :, ::1] shift_frac, const unsigned char[:, ::1] valid,
                Py_ssize_t n_sizes, const long long[:, ::1] search_box,
                const long long[::1] template_box, const long long[::1] line_axis,
                const long long[::1] line_dir, const long long* ring_of,
                const long long[:, ::1] qreach, Py_ssize_t pmax, Py_ssize_t side,
                double flat_var, float[:, :, :, ::1] out) noexcept nogil:
    """Micro-images ``m_lo <= m < m_hi`` with this chunk's scratch buffers; 1 if memory ran out."""
    cdef Py_ssize_t K = data.shape[1], R = valid.shape[0], Q = valid.shape[1]
    cdef Py_ssize_t tu = template_box[0], tv = template_box[1]
    cdef Py_ssize_t th = template_box[3] - tv + 1, tw = template_box[2] - tu + 1
    cdef Py_ssize_t rb = n_sizes - 1, li = side + 1
    cdef Py_ssize_t m, l, k, r, q, s, i, j, P, a, ln, kn, r_lo
    cdef int failed = 0
    cdef double* tbuf = <double*>_alloc(th * tw * sizeof(double), False)
    cdef double* nbuf = <double*>_alloc(side * side * sizeof(double), False)
    cdef float* line = <float*>_alloc(side * side * sizeof(float), False)
    cdef double* i1 = <double*>_alloc(li * li * sizeof(double), True)   # row and column 0 stay 0
    cdef double* i2 = <double*>_alloc(li * li * sizeof(double), True)
    cdef double* zt = <double*>_alloc(pmax * pmax * sizeof(double), False)
    cdef float* tref = <float*>_alloc(pmax * pmax * sizeof(float), False)
    cdef float* acc = <float*>_alloc(n_sizes * Q * sizeof(float), False)
    cdef double* tmean = <double*>_alloc(n_sizes * sizeof(double), False)
    cdef double* tss = <double*>_alloc(n_sizes * sizeof(double), False)
    if (tbuf == NULL or nbuf == NULL or line == NULL or i1 == NULL or i2 == NULL or zt == NULL
            or tref == NULL or acc == NULL or tmean == NULL or tss == NULL):
        failed = 1
    else:
        for m in range(m_lo, m_hi):
            l = m // K
            k = m - l * K
            for r in range(R):
                for q in range(Q):
                    out[l, k, r, q] = NAN
            # the templates (the same for the four neighbours): Eq. 10-11 statistics
            _luma_box(data, l, k, weights, template_box[0], template_box[1], template_box[2],
                      template_box[3], tbuf, tw)
            for s in range(n_sizes):
                _template_stats(tbuf, tw, template, s, tu, tv, tmean + s, tss + s)
            P = template[rb, 2]
            for j in range(P):
                for i in range(P):
                    tref[j * pmax + i] = <float>(tbuf[(template[rb, 1] - tv + j) * tw
                                                      + template[rb, 0] - tu + i] - tmean[rb])
            for a in range(4):
                ln = nbr[l, k, a, 0]
                kn = nbr[l, k, a, 1]
                if ln < 0:
                    continue
                r_lo = n_sizes * a
                if line_axis[a] >= 0:
                    _line_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template, valid,
                                  search_box, a, line_axis[a], line_dir[a], line, i1, i2, side,
                                  tref, pmax, tmean, tss, acc, ring_of, qreach, flat_var, out)
                else:
                    _general_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template,
                                     shift_int, shift_frac, valid, search_box, a, tbuf, tw, tu,
                                     tv, tmean, tss, nbuf, i1, i2, side, zt, pmax, flat_var, out)
    free(tbuf)
    free(nbuf)
    free(line)
    free(i1)
    free(i2)
    free(zt)
    free(tref)
    free(acc)
    free(tmean)
    free(tss)
    return failed


def similarity(const float[:, :, :, :, :] data, const double[::1] weights,
               const int[:, :, :, ::1] nbr, const long long[:, ::1] template,
               const long long[:, :, ::1] shift_int, const double[:, :, ::1] shift_frac,
               const unsigned char[:, ::1] valid, Py_ssize_t n_sizes,
               const long long[:, ::1] search_box, const long long[::1] template_box,
               const long long[::1] line_axis, const long long[::1] line_dir, double flat_var,
               float[:, :, :, ::1] out, int nworkers=1):
    """Fill ``out[l, k, r, q]`` with ``Sim(k, l, r, q)`` (thesis Eq. 12) of every micro-image.

    The arguments are :class:`holo2d.patches.similarity.LookupGeometry`'s
    arrays (``valid`` as uint8), the ``(L, K, V, U, C)`` float32 data, the
    luma weights and the neighbour indices of
    :func:`holo2d.patches.similarity.neighbours`; ``nworkers`` threads.
    """
    cdef Py_ssize_t L = data.shape[0], K = data.shape[1], R = valid.shape[0], Q = valid.shape[1]
    cdef Py_ssize_t pmax = 0, side = 1, r, a, d, s, z, q, chunk, n_chunks
    cdef int failed = 0
    for r in range(R):
        pmax = max(pmax, template[r, 2])
    for a in range(4):
        side = max(side, search_box[a, 3] - search_box[a, 1] + 1,
                   search_box[a, 2] - search_box[a, 0] + 1)
    # ring of a sample by its Chebyshev distance from the (concentric) centre
    ring_arr = np.zeros(pmax // 2 + 1, np.int64)
    cdef long long[::1] ring_of = ring_arr
    for d in range(pmax // 2 + 1):
        s = n_sizes - 1
        for z in range(n_sizes - 1, -1, -1):
            if (template[z, 2] - 1) // 2 >= d:
                s = z
        ring_of[d] = s
    # how far (q) the samples of each ring are needed, per neighbour
    qreach_arr = np.zeros((4, max(n_sizes, 1)), np.int64)
    cdef long long[:, ::1] qreach = qreach_arr
    for a in range(4):
        for s in range(n_sizes):
            for q in range(Q):
                if valid[n_sizes * a + s, q]:
                    qreach[a, s] = q + 1
        for s in range(n_sizes - 2, -1, -1):
            qreach[a, s] = max(qreach[a, s], qreach[a, s + 1])
    # scratch buffers are allocated once per chunk of micro-images (not per micro-image)
    n_chunks = min(L * K, 256)
    # each chunk to whichever thread is free
    for chunk in prange(n_chunks, nogil=True, num_threads=max(1, nworkers), schedule="dynamic"):
        failed += _chunk(chunk * (L * K) // n_chunks, (chunk + 1) * (L * K) // n_chunks, data,
                         weights, nbr, template, shift_int, shift_frac, valid, n_sizes,
                         search_box, template_box, line_axis, line_dir, &ring_of[0], qreach,
                         pmax, side, flat_var, out)
    if failed:
        raise MemoryError("holo2d: out of memory for the similarity map's scratch buffers")
