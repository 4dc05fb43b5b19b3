# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.render.projection`: the scatter kernel (thesis Eq. 19-28).

One patch size per micro-image (SSPBe, DAPBe, RPBe): each micro-image is
scattered over its footprint on the X plane.  With ``PS_k`` fixed per
micro-image, ``du`` (so the x part of the Gaussian and of the bilinear
sampling) depends on the output column only, ``dv`` on the output row only.
Pass 1 tabulates the column terms of every micro-image once (``du^2``,
``exp(-du^2 / 2 sigma^2)``, ``x0``, ``x1``, ``a``); pass 2 hands out bands of
output rows to the threads, and for every micro-image reaching into a band
interpolates its sensor rows in use along x once, then blends row by row
with ``w = wy[i] * wx[j]`` and ``val = (1 - b) top + b bottom``.  Every
output pixel sums its micro-images in (l, k) order whatever the band height
or the thread count, so the result depends on neither.

With a lens-gain table (non-empty ``gain``) a sample of Gaussian weight
``w``, bilinear value ``v`` and lens gain ``g`` counts with weight ``w g``
and value ``v / g``, and samples with ``g < gain_min`` are left out
(docs/rpbe.md Eq. R4); without one the sums are exactly Eq. 23-28.
"""
from cython.parallel cimport prange, threadid
from libc.math cimport exp, floor, INFINITY
from libc.stdlib cimport calloc, free, malloc
from libc.string cimport memset

ctypedef Py_ssize_t idx


cdef inline idx _imin(idx a, idx b) noexcept nogil:
    return a if a < b else b


cdef inline idx _imax(idx a, idx b) noexcept nogil:
    return a if a > b else b


cdef struct Tables:
    # pass 1's column terms, ``xoff[l, k]`` onwards for micro-image (l, k)
    double *tdu2
    double *twx
    double *ta
    double *tsx
    idx *tx0
    idx *tx1


cdef struct Scratch:
    # one worker's buffers: a band's sums, the interpolated sensor rows, per-row terms
    double *acc
    double *hrow
    idx *ri
    idx *ry0
    idx *ry1
    idx *rjl
    idx *rjr
    double *rb
    double *rwy
    double *rsy
    # per micro-image (``(z L + l) K + k``), the ends of the run of columns of the last row
    # this worker rendered: where the next band's first row starts looking for its own
    idx *runl
    idx *runr


cdef extern from *:
    """
    /* One row of one micro-image's footprint, Eq. 25-27 (and RPBe's Eq. R4): for output
       column t, the sample val_c = (1 - b) top_c[t] + b bot_c[t] of weight w = wy wx[t] adds
       w val_c to the channel sums, w to the weight sum and, with dvar, w val_c^2 to the
       sum of squares.  With a lens-gain table, a sample of gain g (table over r^2) adds
       w val_c, w g and w (sum_c val_c^2) / g; samples with g < gmin (or beyond the table)
       add nothing.  These are the expressions of the Cython loops they replace, element by
       element (no contraction, no reassociation: -ffp-contract=off); restrict lets the
       compiler vectorise them, and target_clones picks AVX2 where the CPU has it. */
    #if defined(__GNUC__) && defined(__x86_64__) && !defined(__clang__)
    #define HOLO2D_CLONES __attribute__((target_clones("avx2", "default")))
    #else
    #define HOLO2D_CLONES
    #endif
    /* comparisons that need not trap on NaN: lets gcc turn a branchy loop into selects (the
       same values; only the floating-point exception flags may differ) */
    #if defined(__GNUC__) && !defined(__clang__)
    #define HOLO2D_SELECTS __attribute__((optimize("no-trapping-math")))
    #else
    #define HOLO2D_SELECTS
    #endif
    /* The lens gain of the sample at (sx, sy) (table over r^2, gstep entries per sample^2):
       1 and *g = the gain when the sample is inside the aperture, else 0 and *g = 1. */
    static inline int holo2d_gain(double sx, double sy2, const double *restrict gain,
                                  Py_ssize_t ng, double gstep, double gmin, double *g)
    {
        const Py_ssize_t q = (Py_ssize_t)((sx * sx + sy2) * gstep);
        const double g0 = gain[q < ng ? q : 0];
        const int ok = q < ng && !(g0 < gmin);
        *g = ok ? g0 : 1.0;
        return ok;
    }
    HOLO2D_CLONES
    static void holo2d_row3(double *restrict d0, double *restrict d1, double *restrict d2,
                            double *restrict ws, double *restrict dvar,
                            const double *restrict t0, const double *restrict t1,
                            const double *restrict t2, const double *restrict b0,
                            const double *restrict b1, const double *restrict b2,
                            const double *restrict wx, const double *restrict sx,
                            double wy, double b, double sy2, const double *restrict gain,
                            Py_ssize_t ng, double gstep, double gmin, Py_ssize_t n)
    {
        const double ob = 1 - b;
        Py_ssize_t t;
        if (gain == NULL && dvar == NULL) {
            for (t = 0; t < n; t++) {
                const double wgt = wy * wx[t];
                d0[t] += wgt * (ob * t0[t] + b * b0[t]);
                d1[t] += wgt * (ob * t1[t] + b * b1[t]);
                d2[t] += wgt * (ob * t2[t] + b * b2[t]);
                ws[t] += wgt;
            }
        } else if (gain == NULL) {
            for (t = 0; t < n; t++) {
                const double wgt = wy * wx[t];
                const double v0 = ob * t0[t] + b * b0[t];
                const double v1 = ob * t1[t] + b * b1[t];
                const double v2 = ob * t2[t] + b * b2[t];
                d0[t] += wgt * v0;
                d1[t] += wgt * v1;
                d2[t] += wgt * v2;
                dvar[t] = ((dvar[t] + wgt * v0 * v0) + wgt * v1 * v1) + wgt * v2 * v2;
                ws[t] += wgt;
            }
        } else {
            for (t = 0; t < n; t++) {
                double g;
                const double wgt = holo2d_gain(sx[t], sy2, gain, ng, gstep, gmin, &g) ? wy * wx[t] : 0.0;
                const double v0 = ob * t0[t] + b * b0[t];
                const double v1 = ob * t1[t] + b * b1[t];
                const double v2 = ob * t2[t] + b * b2[t];
                d0[t] += wgt * v0;
                d1[t] += wgt * v1;
                d2[t] += wgt * v2;
                ws[t] += wgt * g;
                if (dvar != NULL)
                    dvar[t] += wgt * ((v0 * v0 + v1 * v1) + v2 * v2) / g;
            }
        }
    }
    HOLO2D_CLONES
    static void holo2d_row1(double *restrict d0, double *restrict ws, double *restrict dvar,
                            const double *restrict t0, const double *restrict b0,
                            const double *restrict wx, const double *restrict sx,
                            double wy, double b, double sy2, const double *restrict gain,
                            Py_ssize_t ng, double gstep, double gmin, Py_ssize_t n)
    {
        const double ob = 1 - b;
        Py_ssize_t t;
        if (gain == NULL) {
            for (t = 0; t < n; t++) {
                const double wgt = wy * wx[t];
                const double v0 = ob * t0[t] + b * b0[t];
                d0[t] += wgt * v0;
                if (dvar != NULL)
                    dvar[t] += wgt * v0 * v0;
                ws[t] += wgt;
            }
        } else {
            for (t = 0; t < n; t++) {
                double g;
                const double wgt = holo2d_gain(sx[t], sy2, gain, ng, gstep, gmin, &g) ? wy * wx[t] : 0.0;
                const double v0 = ob * t0[t] + b * b0[t];
                d0[t] += wgt * v0;
                ws[t] += wgt * g;
                if (dvar != NULL)
                    dvar[t] += wgt * (v0 * v0) / g;
            }
        }
    }
    /* RPBe's depth-edge choice (docs/rpbe.md R6) along one row of a band, for C = 1 or 3.
       acc: the row's sums, set z's channel c at acc[(z nl + c) wpad + j], its weight sum at
       (z nl + C), its sum of squares at (z nl + C + 1); out: the row's pixels, C floats each.
       The expressions of _choose_band's loop, element by element; written as selects, so
       that the compiler vectorises them (the divisions of one pixel no longer wait on each
       other's comparisons).  A pixel that no sample reaches is written 0 (out is 0 on entry). */
    HOLO2D_CLONES HOLO2D_SELECTS
    static void holo2d_choose_row(const double *restrict acc, Py_ssize_t C, Py_ssize_t nl,
                                  Py_ssize_t wpad, Py_ssize_t j0, Py_ssize_t j1,
                                  float *restrict out)
    {
        const double *a0 = acc, *a1 = acc + nl * wpad, *a2 = acc + 2 * nl * wpad;
        const double *w0 = a0 + C * wpad, *w1 = a1 + C * wpad, *w2 = a2 + C * wpad;
        const double *q0 = w0 + wpad, *q1 = w1 + wpad, *q2 = w2 + wpad;
        Py_ssize_t j;
        if (C == 3) {
            const double *r0 = a0, *g0 = a0 + wpad, *b0 = a0 + 2 * wpad;
            const double *r1 = a1, *g1 = a1 + wpad, *b1 = a1 + 2 * wpad;
            const double *r2 = a2, *g2 = a2 + wpad, *b2 = a2 + 2 * wpad;
            for (j = j0; j < j1; j++) {
                const double wa = w0[j], t1 = wa + w1[j], t2 = wa + w2[j];
                const double i0 = 1.0 / (wa > 0 ? wa : 1.0);
                const double i1 = 1.0 / (t1 > 0 ? t1 : 1.0), i2 = 1.0 / (t2 > 0 ? t2 : 1.0);
                const double sr1 = r0[j] + r1[j], sg1 = g0[j] + g1[j], sb1 = b0[j] + b1[j];
                const double sr2 = r0[j] + r2[j], sg2 = g0[j] + g2[j], sb2 = b0[j] + b2[j];
                const double m1 = (sr1 * sr1 + sg1 * sg1) + sb1 * sb1;
                const double m2 = (sr2 * sr2 + sg2 * sg2) + sb2 * sb2;
                double v1 = ((q0[j] + q1[j]) - m1 * i1) * i1;
                double v2 = ((q0[j] + q2[j]) - m2 * i2) * i2;
                v1 = v1 < 0.0 ? 0.0 : v1;
                v2 = v2 < 0.0 ? 0.0 : v2;
                /* set 2 where it has samples and set 1 has none or a higher variance */
                const double edge = (w1[j] > 0 || w2[j] > 0) ? 1.0 : 0.0;
                const double take2 = (t2 > 0 && (!(t1 > 0) || v2 <= v1)) ? 1.0 : 0.0;
                const double sr = edge > 0 ? (take2 > 0 ? sr2 : sr1) : r0[j];
                const double sg = edge > 0 ? (take2 > 0 ? sg2 : sg1) : g0[j];
                const double sb = edge > 0 ? (take2 > 0 ? sb2 : sb1) : b0[j];
                const double inv = edge > 0 ? (take2 > 0 ? i2 : (t1 > 0 ? i1 : 0.0))
                                            : (wa > 0 ? i0 : 0.0);
                out[3 * j] = (float)(sr * inv);
                out[3 * j + 1] = (float)(sg * inv);
                out[3 * j + 2] = (float)(sb * inv);
            }
        } else {
            for (j = j0; j < j1; j++) {
                const double wa = w0[j], t1 = wa + w1[j], t2 = wa + w2[j];
                const double i0 = 1.0 / (wa > 0 ? wa : 1.0);
                const double i1 = 1.0 / (t1 > 0 ? t1 : 1.0), i2 = 1.0 / (t2 > 0 ? t2 : 1.0);
                const double s1 = a0[j] + a1[j], s2 = a0[j] + a2[j];
                double v1 = ((q0[j] + q1[j]) - (s1 * s1) * i1) * i1;
                double v2 = ((q0[j] + q2[j]) - (s2 * s2) * i2) * i2;
                v1 = v1 < 0.0 ? 0.0 : v1;
                v2 = v2 < 0.0 ? 0.0 : v2;
                const double edge = (w1[j] > 0 || w2[j] > 0) ? 1.0 : 0.0;
                const double take2 = (t2 > 0 && (!(t1 > 0) || v2 <= v1)) ? 1.0 : 0.0;
                const double sv = edge > 0 ? (take2 > 0 ? s2 : s1) : a0[j];
                const double inv = edge > 0 ? (take2 > 0 ? i2 : (t1 > 0 ? i1 : 0.0))
                                            : (wa > 0 ? i0 : 0.0);
                out[j] = (float)(sv * inv);
            }
        }
    }
    /* p[t] clamped to [0, 1], as numpy.clip does it (NaN stays NaN) */
    HOLO2D_CLONES HOLO2D_SELECTS
    static void holo2d_clamp01(float *restrict p, Py_ssize_t n)
    {
        Py_ssize_t t;
        for (t = 0; t < n; t++) {
            const float v = p[t] < 0.0f ? 0.0f : p[t];
            p[t] = v > 1.0f ? 1.0f : v;
        }
    }
    /* Eq. 23-24 along x for one sensor row: h_c[t] = (1 - a[t]) row[x0[t]] + a[t] row[x1[t]]
       (row: the image row, C channels per pixel).  For RGB, four columns at a time: each
       pixel's three floats come in one 16-byte load (the fourth float, the next pixel's,
       is read and dropped, so the row must not be the image's last: wide = 0 there), four
       such loads are transposed into R, G, B vectors and widened to double; the same
       expressions as the scalar loop, element by element. */
    typedef float holo2d_v4f __attribute__((vector_size(16)));
    typedef double holo2d_v4d __attribute__((vector_size(32)));
    typedef int holo2d_v4i __attribute__((vector_size(16)));
    static inline holo2d_v4f holo2d_load4f(const float *p)
    {
        holo2d_v4f v;
        memcpy(&v, p, sizeof v);
        return v;
    }
    /* the R, G and B of four pixels (16-byte loads at 3 x[0..3] floats into row), widened */
    static inline void holo2d_rgb4(const float *row, const Py_ssize_t *x, holo2d_v4d *r,
                                   holo2d_v4d *g, holo2d_v4d *b)
    {
        const holo2d_v4f p0 = holo2d_load4f(row + 3 * x[0]), p1 = holo2d_load4f(row + 3 * x[1]);
        const holo2d_v4f p2 = holo2d_load4f(row + 3 * x[2]), p3 = holo2d_load4f(row + 3 * x[3]);
        const holo2d_v4i lo = {0, 4, 1, 5}, hi = {2, 6, 3, 7}, ab = {0, 1, 4, 5}, cd = {2, 3, 6, 7};
        const holo2d_v4f rg01 = __builtin_shuffle(p0, p1, lo), rg23 = __builtin_shuffle(p2, p3, lo);
        const holo2d_v4f bx01 = __builtin_shuffle(p0, p1, hi), bx23 = __builtin_shuffle(p2, p3, hi);
        *r = __builtin_convertvector(__builtin_shuffle(rg01, rg23, ab), holo2d_v4d);
        *g = __builtin_convertvector(__builtin_shuffle(rg01, rg23, cd), holo2d_v4d);
        *b = __builtin_convertvector(__builtin_shuffle(bx01, bx23, ab), holo2d_v4d);
    }
    HOLO2D_CLONES
    static void holo2d_interp_row(const float *restrict row, Py_ssize_t C,
                                  const Py_ssize_t *restrict x0, const Py_ssize_t *restrict x1,
                                  const double *restrict a, double *restrict h0,
                                  double *restrict h1, double *restrict h2, Py_ssize_t n,
                                  int wide)
    {
        Py_ssize_t t = 0;
        if (C == 3) {
            if (wide) {
                for (; t + 4 <= n; t += 4) {
                    holo2d_v4d pr, pg, pb, qr, qg, qb, at;
                    holo2d_rgb4(row, x0 + t, &pr, &pg, &pb);
                    holo2d_rgb4(row, x1 + t, &qr, &qg, &qb);
                    memcpy(&at, a + t, sizeof at);
                    const holo2d_v4d oa = 1 - at;
                    const holo2d_v4d v0 = oa * pr + at * qr, v1 = oa * pg + at * qg;
                    const holo2d_v4d v2 = oa * pb + at * qb;
                    memcpy(h0 + t, &v0, sizeof v0);
                    memcpy(h1 + t, &v1, sizeof v1);
                    memcpy(h2 + t, &v2, sizeof v2);
                }
            }
            for (; t < n; t++) {
                const float *p = row + 3 * x0[t], *q = row + 3 * x1[t];
                const double at = a[t];
                h0[t] = (1 - at) * p[0] + at * q[0];
                h1[t] = (1 - at) * p[1] + at * q[1];
                h2[t] = (1 - at) * p[2] + at * q[2];
            }
        } else {
            for (t = 0; t < n; t++)
                h0[t] = (1 - a[t]) * row[x0[t]] + a[t] * row[x1[t]];
        }
    }
    """
    void holo2d_interp_row(const float *row, Py_ssize_t C, const Py_ssize_t *x0,
                           const Py_ssize_t *x1, const double *a, double *h0, double *h1,
                           double *h2, Py_ssize_t n, int wide) noexcept nogil
    void holo2d_clamp01(float *p, Py_ssize_t n) noexcept nogil
    void holo2d_choose_row(const double *acc, Py_ssize_t C, Py_ssize_t nl, Py_ssize_t wpad,
                           Py_ssize_t j0, Py_ssize_t j1, float *out) noexcept nogil
    void holo2d_row3(double *d0, double *d1, double *d2, double *ws, double *dvar,
                     const double *t0, const double *t1, const double *t2, const double *b0,
                     const double *b1, const double *b2, const double *wx, const double *sx,
                     double wy, double b, double sy2, const double *gain, Py_ssize_t ng,
                     double gstep, double gmin, Py_ssize_t n) noexcept nogil
    void holo2d_row1(double *d0, double *ws, double *dvar, const double *t0, const double *b0,
                     const double *wx, const double *sx, double wy, double b, double sy2,
                     const double *gain, Py_ssize_t ng, double gstep, double gmin,
                     Py_ssize_t n) noexcept nogil


cdef void _blend_band(idx r0, idx r1, const float[:, :, ::1] image, const double[:, :, ::1] centres,
                      const long long[:, :, ::1] bounds, const double[:, :, ::1] ps,
                      const double[::1] ys, double mu_y, double half_y, double pov_y, double sign,
                      double aperture, const long long[:, :, ::1] jc0,
                      const long long[:, :, ::1] xoff, const long long[:, :, ::1] ncand,
                      const long long[:, :, ::1] ic0, const long long[:, :, ::1] ic1,
                      const idx *lrow0, const idx *lrow1,
                      Tables T, const idx *vfirst, const idx *vlast, const idx *vmin, Scratch S,
                      idx nacc, idx wpad, idx maxrows, idx maxw, float[:, :, ::1] out,
                      float[:, ::1] wsum, float[:, ::1] var, bint want_var,
                      const double[::1] gain, double gain_step, double gain_min,
                      double cut, bint clip, const double[:, :, ::1] mweight) noexcept nogil:
    """Output rows ``r0 <= i < r1``; ``S.acc`` is zero on entry and is left zero.

    A non-empty ``mweight`` (P, L, K) scales every weight of micro-image
    (l, k) of layer z by ``mweight[z, l, k]`` (multi-focus cameras: how sharp
    its lens type is at that patch size, docs/rpbe.md); empty, the sums are
    untouched.

    Layer ``z`` of the micro-images (``ps[z]``, ...) adds to its own set of
    sums, ``nacc / P`` of them per pixel; with three layers the band ends in
    the depth-edge choice (:func:`_choose_band`), else in Eq. 27-28.
    """
    cdef idx H = image.shape[0], C = image.shape[2], P = ps.shape[0], L = ps.shape[1]
    cdef idx K = ps.shape[2], nl = nacc // P, z, kz
    cdef idx w = out.shape[1], ng = gain.shape[0]
    cdef bint weighted = ng > 0
    cdef const double *gptr = &gain[0] if weighted else NULL
    cdef idx l, k, i, y, yy, t, q, r, c, ii, j, n, first, last, m, o, ylo, yhi, nrow
    cdef idx ymn, ymx, ul, ur, jl, jr, nw, jbase, s0, jo, h0, h1, x0, x1, y0, y1, gq
    cdef idx i_lo, i_hi, K_, KK
    cdef double p, cy, sig, sig2, dm2, dv, sy, dv2, fy, a, wy, b, ob, wgt, val, sq, v, g, sx
    cdef double sy2, wt, m2, pw = 1.0
    cdef bint scaled = mweight.shape[0] > 0
    cdef idx jtlo = w, jthi = 0  # the output columns the band's sums were touched in
    cdef double *accr
    cdef double *hr
    for l in range(L):
        if lrow1[l] < r0 or lrow0[l] >= r1:
            continue
        for kz in range(K * P):   # micro-image k of each layer z, in (k, z) order
            k = kz // P
            z = kz - k * P
            KK = (z * L + l) * K + k
            first = vfirst[KK]
            if first < 0:
                continue
            i_lo = _imax(ic0[z, l, k], r0)
            i_hi = _imin(ic1[z, l, k], r1 - 1)
            if i_lo > i_hi:
                continue
            last = vlast[KK]
            m = vmin[KK]
            o = xoff[z, l, k]
            p = ps[z, l, k]
            if scaled:
                pw = mweight[z, l, k]
            cy = centres[l, k, 1]
            sig = aperture * p
            sig2 = sig * sig
            ylo = bounds[2, l, k]
            yhi = bounds[3, l, k]
            dm2 = T.tdu2[o + m]
            # the rows of the band that micro-image (k, l) reaches: dv, y part of the
            # weight and of the bilinear sampling, and the run of columns within 3 sigma
            nrow = 0
            ymn = H
            ymx = -1
            ul = ncand[z, l, k]
            ur = -1
            # any left end of a row's run is <= m and any right end >= m (m is in every run),
            # so the search below ends at the same run from either start: this worker's last
            # row of the micro-image, not m, saves walking out from the centre every band
            jl = S.runl[KK]
            jr = S.runr[KK]
            for i in range(i_lo, i_hi + 1):
                dv = sign * (ys[i] - cy) * p / mu_y  # Eq. 20 inverted
                sy = pov_y + dv
                if sy < -half_y or sy > half_y:
                    continue
                dv2 = dv * dv
                if (dm2 + dv2) / sig2 > cut:
                    continue
                # along the row r2 = (du^2 + dv^2) / sigma^2 falls up to column m and rises
                # after it, so the columns with r2 <= 9 are one run around m: move its ends
                # from the previous row's
                if (T.tdu2[o + jl] + dv2) / sig2 > cut:
                    jl += 1
                    while (T.tdu2[o + jl] + dv2) / sig2 > cut:
                        jl += 1
                else:
                    while jl > first and not (T.tdu2[o + jl - 1] + dv2) / sig2 > cut:
                        jl -= 1
                if (T.tdu2[o + jr] + dv2) / sig2 > cut:
                    jr -= 1
                    while (T.tdu2[o + jr] + dv2) / sig2 > cut:
                        jr -= 1
                else:
                    while jr < last and not (T.tdu2[o + jr + 1] + dv2) / sig2 > cut:
                        jr += 1
                fy = cy + sy - 0.5
                y0 = <idx>floor(fy)
                S.rb[nrow] = fy - y0
                S.rsy[nrow] = sy
                y1 = _imin(_imax(y0 + 1, ylo), yhi)
                y0 = _imin(_imax(y0, ylo), yhi)
                S.ry0[nrow] = y0
                S.ry1[nrow] = y1
                S.rwy[nrow] = exp(-0.5 * (dv2 / sig2))  # y part of Eq. 26
                if scaled:
                    S.rwy[nrow] = S.rwy[nrow] * pw
                S.rjl[nrow] = jl
                S.rjr[nrow] = jr
                S.ri[nrow] = i - r0
                ymn = _imin(ymn, y0)
                ymx = _imax(ymx, y1)
                ul = _imin(ul, jl)
                ur = _imax(ur, jr)
                nrow += 1
            S.runl[KK] = jl
            S.runr[KK] = jr
            if nrow == 0:
                continue
            nw = ur - ul + 1
            # Eq. 23-24: the sensor rows in use, interpolated along x at every column
            for y in range(ymn, ymx + 1):
                yy = y - ymn
                if C == 3 or C == 1:
                    hr = S.hrow + yy * maxw
                    holo2d_interp_row(&image[y, 0, 0], C, T.tx0 + o + ul, T.tx1 + o + ul,
                                      T.ta + o + ul, hr, hr + maxrows * maxw,
                                      hr + 2 * maxrows * maxw, nw, y + 1 < H)
                    continue
                for t in range(nw):
                    q = o + ul + t
                    x0 = T.tx0[q]
                    x1 = T.tx1[q]
                    a = T.ta[q]
                    for c in range(C):
                        S.hrow[(c * maxrows + yy) * maxw + t] = \
                            (1 - a) * image[y, x0, c] + a * image[y, x1, c]
            # Eq. 25-27: y interpolation and the weighted sums, row by row
            jbase = jc0[z, l, k]
            for r in range(nrow):
                ii = S.ri[r]
                jl = S.rjl[r]
                n = S.rjr[r] - jl + 1
                wy = S.rwy[r]
                b = S.rb[r]
                ob = 1 - b
                s0 = jl - ul
                jo = jbase + jl
                jtlo = _imin(jtlo, jo)
                jthi = _imax(jthi, jo + n)
                h0 = S.ry0[r] - ymn
                h1 = S.ry1[r] - ymn
                accr = S.acc + (ii * nacc + z * nl) * wpad
                if C == 3 or C == 1:
                    sy = S.rsy[r]
                    hr = S.hrow + s0
                    if C == 3:
                        holo2d_row3(accr + jo, accr + wpad + jo, accr + 2 * wpad + jo,
                                    accr + 3 * wpad + jo,
                                    accr + 4 * wpad + jo if want_var else NULL,
                                    hr + h0 * maxw, hr + (maxrows + h0) * maxw,
                                    hr + (2 * maxrows + h0) * maxw, hr + h1 * maxw,
                                    hr + (maxrows + h1) * maxw, hr + (2 * maxrows + h1) * maxw,
                                    T.twx + o + jl, T.tsx + o + jl, wy, b, sy * sy,
                                    gptr, ng, gain_step, gain_min, n)
                    else:
                        holo2d_row1(accr + jo, accr + wpad + jo,
                                    accr + 2 * wpad + jo if want_var else NULL,
                                    hr + h0 * maxw, hr + h1 * maxw, T.twx + o + jl,
                                    T.tsx + o + jl, wy, b, sy * sy, gptr, ng, gain_step,
                                    gain_min, n)
                elif weighted:
                    sy = S.rsy[r]
                    sy2 = sy * sy
                    for t in range(n):
                        sx = T.tsx[o + jl + t]
                        gq = <idx>((sx * sx + sy2) * gain_step)
                        if gq >= ng:
                            continue
                        g = gain[gq]
                        if g < gain_min:
                            continue
                        wgt = wy * T.twx[o + jl + t]
                        j = jo + t
                        sq = 0.0
                        for c in range(C):
                            hr = S.hrow + c * maxrows * maxw
                            v = ob * hr[h0 * maxw + s0 + t] + b * hr[h1 * maxw + s0 + t]
                            accr[c * wpad + j] += wgt * v
                            sq += v * v
                        accr[C * wpad + j] += wgt * g
                        if want_var:
                            accr[(C + 1) * wpad + j] += wgt * sq / g
                else:
                    for t in range(n):
                        wgt = wy * T.twx[o + jl + t]
                        for c in range(C):
                            hr = S.hrow + c * maxrows * maxw
                            val = ob * hr[h0 * maxw + s0 + t] + b * hr[h1 * maxw + s0 + t]
                            accr[c * wpad + jo + t] += wgt * val
                            if want_var:
                                accr[(C + 1) * wpad + jo + t] += wgt * val * val
                        accr[C * wpad + jo + t] += wgt
    if jthi <= jtlo:  # no micro-image reached the band: nothing to write, acc still zero
        return
    if P == 3:
        _choose_band(r0, r1, S.acc, nl, wpad, jtlo, jthi, C, out)
    else:
        _normalise_band(r0, r1, S.acc, nacc, wpad, jtlo, jthi, C, out, wsum, var, want_var)
    if clip:  # the band's pixels to [0, 1] while they are in cache
        for ii in range(r1 - r0):
            holo2d_clamp01(&out[r0 + ii, jtlo, 0], (jthi - jtlo) * C)


cdef void _normalise_band(idx r0, idx r1, double *acc, idx nacc, idx wpad, idx jtlo, idx jthi,
                          idx C, float[:, :, ::1] out, float[:, ::1] wsum, float[:, ::1] var,
                          bint want_var) noexcept nogil:
    """Eq. 27-28 from a band's sums (and the variance, with ``want_var``); the sums left zero."""
    cdef idx ii, i, j, c
    cdef double wt, m2, v
    cdef double *accr
    for ii in range(r1 - r0):  # Eq. 27-28, and the columns used back to zero
        i = r0 + ii
        accr = acc + ii * nacc * wpad
        for j in range(jtlo, jthi):
            wt = accr[C * wpad + j]
            if not wt > 0:
                # no sample: out, wsum and var stay the zeros they are on entry (and a
                # partial blend's untouched pages stay unallocated)
                continue
            wsum[i, j] = <float>wt
            for c in range(C):
                out[i, j, c] = <float>(accr[c * wpad + j] / wt)
            if want_var:
                m2 = 0.0
                for c in range(C):
                    m2 += accr[c * wpad + j] * accr[c * wpad + j]
                v = (accr[(C + 1) * wpad + j] - m2 / wt) / (wt * C)
                var[i, j] = <float>(v if v > 0.0 else 0.0)
        for c in range(nacc):
            memset(accr + c * wpad + jtlo, 0, (jthi - jtlo) * sizeof(double))


cdef void _choose_band(idx r0, idx r1, double *acc, idx nl, idx wpad, idx jtlo, idx jthi,
                       idx C, float[:, :, ::1] out) noexcept nogil:
    """RPBe's depth-edge choice (docs/rpbe.md R6) from a band's three sets of sums.

    Set 0 holds the micro-images off the depth edges, sets 1 and 2 those on
    them at their smaller and their larger patch size; each set is ``C``
    channel sums, the weight sum and the sum of squares (``nl = C + 2``).
    Per pixel the sums of set 0 and of set 1 or 2 add up (Eq. 27-28 and the
    sum of squares of two disjoint sets of samples), and the merge with the
    lower multi-view variance (DBe's data term, thesis §3.3.2) is written,
    set 2 (the front surface) on ties; a pixel that no edge micro-image
    reaches is set 0's blend, one no micro-image reaches stays 0.  The sums
    are left zero.
    """
    cdef idx ii, i, j, c, z, best
    cdef double wa, wb, wt, s, m2, v, best_v, best_w, inv, best_inv
    cdef double *accr
    for ii in range(r1 - r0):
        i = r0 + ii
        accr = acc + ii * 3 * nl * wpad
        if C == 3 or C == 1:
            holo2d_choose_row(accr, C, nl, wpad, jtlo, jthi, &out[i, 0, 0])
            for c in range(3 * nl):
                memset(accr + c * wpad + jtlo, 0, (jthi - jtlo) * sizeof(double))
            continue
        for j in range(jtlo, jthi):
            wa = accr[C * wpad + j]
            best = -1
            best_v = INFINITY
            best_w = 0.0
            best_inv = 0.0
            if not (accr[(nl + C) * wpad + j] > 0) and not (accr[(2 * nl + C) * wpad + j] > 0):
                if wa > 0:
                    best = 0
                    best_inv = 1.0 / wa
            else:
                # one reciprocal per merge (independent divisions, not a chain of four);
                # the variances compared are C times those of Eq. R6, which orders them alike
                for z in range(1, 3):
                    wb = accr[(z * nl + C) * wpad + j]
                    wt = wa + wb
                    if not wt > 0:
                        continue
                    inv = 1.0 / wt
                    m2 = 0.0
                    for c in range(C):
                        s = accr[c * wpad + j] + accr[(z * nl + c) * wpad + j]
                        m2 += s * s
                    v = ((accr[(C + 1) * wpad + j] + accr[(z * nl + C + 1) * wpad + j])
                         - m2 * inv) * inv
                    if v < 0.0:
                        v = 0.0
                    if z == 1 or v <= best_v or best_w <= 0:
                        best = z
                        best_v = v
                        best_w = wt
                        best_inv = inv
            if best == 0:
                for c in range(C):
                    out[i, j, c] = <float>(accr[c * wpad + j] * best_inv)
            elif best > 0:
                for c in range(C):
                    out[i, j, c] = <float>((accr[c * wpad + j] + accr[(best * nl + c) * wpad + j])
                                           * best_inv)
        for c in range(3 * nl):
            memset(accr + c * wpad + jtlo, 0, (jthi - jtlo) * sizeof(double))


import numpy as _np

_NO_WEIGHT = _np.zeros((0, 0, 0))


def blend_scatter(const float[:, :, ::1] image, const double[:, :, ::1] centres,
                  const long long[:, :, ::1] bounds, const double[:, :, ::1] ps,
                  const double[::1] xs, const double[::1] ys, double mu_x, double mu_y,
                  double half_x, double half_y, double pov_x, double pov_y, double sign,
                  double aperture, const long long[:, :, ::1] jc0,
                  const long long[:, :, ::1] xoff, const long long[:, :, ::1] ncand,
                  const long long[:, :, ::1] ic0, const long long[:, :, ::1] ic1, int band_h,
                  int nworkers, float[:, :, ::1] out, float[:, ::1] wsum, float[:, ::1] var,
                  const double[::1] gain, double gain_step, double gain_min, double truncate,
                  bint clip=False, const double[:, :, ::1] mweight=None):
    """Render ``out`` (h', w', C), ``wsum`` and, if ``var`` is not empty, ``var`` (Eq. 19-28).

    The three must be zero on entry (pixels no sample reaches are left as they are).

    ``ps`` (P, L, K): the patch sizes of ``P`` layers of the micro-images
    (one layer: a blend; three: RPBe's depth-edge choice of
    :func:`_choose_band`, which writes ``out`` only and needs ``var``'s sums,
    ``var`` empty); ``jc0``/``ncand``: the first output column and the
    number of candidate columns of each micro-image of a layer (``xoff``:
    their offsets in the tables; 0 candidates leave it out of the layer);
    ``ic0``/``ic1``: its first and last candidate output rows; ``band_h``
    output rows per band; ``nworkers`` threads; ``clip``: ``out`` clamped to
    [0, 1] as :func:`numpy.clip` does, band by band; ``mweight`` (P, L, K),
    optional: a factor on every weight of each micro-image of each layer (the
    sharpness of its lens type, docs/rpbe.md), ``None`` or empty = 1.
    """
    cdef idx C = image.shape[2], P = ps.shape[0], L = ps.shape[1], K = ps.shape[2]
    cdef idx h = ys.shape[0], z, zk
    cdef bint want_var = var.shape[0] > 0 or P == 3
    cdef double cut = truncate * truncate
    cdef idx ntab = 0, maxw = 1, maxrows = 2, l, k, t, o, j0, first, last, best, x0, KK
    cdef idx nacc, nb, wpad, nwork, wk, bi, off, cc
    cdef double p, cx, sig, sig2, du, du2, sx, fx, bestv
    cdef bint near
    if mweight is None:
        mweight = _NO_WEIGHT
    elif mweight.shape[0] > 0 and (mweight.shape[0] != P or mweight.shape[1] != L
                                   or mweight.shape[2] != K):
        raise ValueError("mweight must have the shape of ps")
    if P != 1 and P != 3:
        raise ValueError("one layer of micro-images, or three (the depth-edge choice)")
    for z in range(P):
        for l in range(L):
            for k in range(K):
                ntab = _imax(ntab, xoff[z, l, k] + ncand[z, l, k])
                maxw = _imax(maxw, ncand[z, l, k])
    for l in range(L):
        for k in range(K):
            maxrows = _imax(maxrows, bounds[3, l, k] - bounds[2, l, k] + 1)
    cdef Tables T
    T.tdu2 = <double *>malloc(_imax(ntab, 1) * sizeof(double))
    T.twx = <double *>malloc(_imax(ntab, 1) * sizeof(double))
    T.ta = <double *>malloc(_imax(ntab, 1) * sizeof(double))
    T.tsx = <double *>malloc(_imax(ntab, 1) * sizeof(double))
    T.tx0 = <idx *>malloc(_imax(ntab, 1) * sizeof(idx))
    T.tx1 = <idx *>malloc(_imax(ntab, 1) * sizeof(idx))
    cdef idx *vfirst = <idx *>malloc(_imax(P * L * K, 1) * sizeof(idx))
    cdef idx *vlast = <idx *>malloc(_imax(P * L * K, 1) * sizeof(idx))
    cdef idx *vmin = <idx *>malloc(_imax(P * L * K, 1) * sizeof(idx))
    cdef idx *lrow0 = <idx *>malloc(_imax(L, 1) * sizeof(idx))
    cdef idx *lrow1 = <idx *>malloc(_imax(L, 1) * sizeof(idx))
    cdef Scratch *SS = NULL
    nwork = 0
    try:
        if (T.tdu2 == NULL or T.twx == NULL or T.ta == NULL or T.tsx == NULL or T.tx0 == NULL
                or T.tx1 == NULL or vfirst == NULL or vlast == NULL or vmin == NULL
                or lrow0 == NULL or lrow1 == NULL):
            raise MemoryError("the projection kernel's tables")
        # pass 1: the column terms of every micro-image, on its candidate columns
        for l in prange(L, nogil=True, num_threads=nworkers, schedule="static"):
            for zk in range(P * K):
                z = zk // K
                k = zk - z * K
                p = ps[z, l, k]
                cx = centres[l, k, 0]
                sig = aperture * p
                sig2 = sig * sig
                o = xoff[z, l, k]
                j0 = jc0[z, l, k]
                first = -1
                last = -2
                best = -1
                bestv = INFINITY
                for t in range(ncand[z, l, k]):
                    du = sign * (xs[j0 + t] - cx) * p / mu_x  # Eq. 20 inverted
                    du2 = du * du
                    T.tdu2[o + t] = du2
                    sx = pov_x + du
                    T.tsx[o + t] = sx
                    # outside the cell, or beyond 3 sigma whatever dv: never used
                    if sx < -half_x or sx > half_x or du2 / sig2 > cut:
                        continue
                    if first < 0:
                        first = t
                    last = t
                    if du2 < bestv:
                        bestv = du2
                        best = t
                    fx = cx + sx - 0.5
                    x0 = <idx>floor(fx)
                    T.ta[o + t] = fx - x0
                    T.tx1[o + t] = _imin(_imax(x0 + 1, bounds[0, l, k]), bounds[1, l, k])
                    T.tx0[o + t] = _imin(_imax(x0, bounds[0, l, k]), bounds[1, l, k])
                    T.twx[o + t] = exp(-0.5 * (du2 / sig2))  # x part of Eq. 26
                KK = (z * L + l) * K + k
                vfirst[KK] = first
                vlast[KK] = last
                vmin[KK] = best
        # output rows reached by each row of micro-images
        for l in range(L):
            lrow0[l] = h
            lrow1[l] = -1
            for z in range(P):
                for k in range(K):
                    if vfirst[(z * L + l) * K + k] >= 0 and ic0[z, l, k] <= ic1[z, l, k]:
                        lrow0[l] = _imin(lrow0[l], ic0[z, l, k])
                        lrow1[l] = _imax(lrow1[l], ic1[z, l, k])
        nacc = P * (C + 2 if want_var else C + 1)
        nb = (h + band_h - 1) // band_h
        # the sums of one pixel lie one row stride apart: keep that stride (and its
        # multiples) off multiples of 4 KiB, where loads falsely wait for stores
        wpad = out.shape[1]
        while True:
            near = False
            for cc in range(1, nacc):
                off = (cc * wpad * 8) % 4096
                near = near or off < 256 or off > 4096 - 256
            if not near:
                break
            wpad += 1
        nwork = _imax(1, _imin(nworkers, nb))
        # one worker's buffers each, allocated here (with the GIL) and freed below
        SS = <Scratch *>calloc(nwork, sizeof(Scratch))
        if SS == NULL:
            raise MemoryError("the projection kernel's band buffers")
        for wk in range(nwork):
            SS[wk].acc = <double *>calloc(band_h * nacc * wpad, sizeof(double))
            SS[wk].hrow = <double *>malloc(C * maxrows * maxw * sizeof(double))
            SS[wk].ri = <idx *>malloc(6 * band_h * sizeof(idx))
            SS[wk].rb = <double *>malloc(3 * band_h * sizeof(double))
            SS[wk].runl = <idx *>malloc(_imax(2 * P * L * K, 1) * sizeof(idx))
            if (SS[wk].acc == NULL or SS[wk].hrow == NULL or SS[wk].ri == NULL
                    or SS[wk].rb == NULL or SS[wk].runl == NULL):
                raise MemoryError("the projection kernel's band buffers")
            SS[wk].runr = SS[wk].runl + P * L * K
            for KK in range(P * L * K):
                SS[wk].runl[KK] = vmin[KK]
                SS[wk].runr[KK] = vmin[KK]
            SS[wk].ry0 = SS[wk].ri + band_h
            SS[wk].ry1 = SS[wk].ri + 2 * band_h
            SS[wk].rjl = SS[wk].ri + 3 * band_h
            SS[wk].rjr = SS[wk].ri + 4 * band_h
            SS[wk].rwy = SS[wk].rb + band_h
            SS[wk].rsy = SS[wk].rb + 2 * band_h
        # pass 2: the bands go to whichever thread is free (a core taken by another job
        # slows one thread, not the render); each is rendered in that thread's buffers
        for bi in prange(nb, nogil=True, num_threads=nwork, schedule="dynamic"):
            _blend_band(bi * band_h, _imin(h, (bi + 1) * band_h), image, centres, bounds,
                        ps, ys, mu_y, half_y, pov_y, sign, aperture, jc0, xoff, ncand,
                        ic0, ic1, lrow0, lrow1, T, vfirst, vlast, vmin, SS[threadid()], nacc,
                        wpad, maxrows, maxw, out, wsum, var, want_var, gain, gain_step,
                        gain_min, cut, clip, mweight)
    finally:
        if SS != NULL:
            for wk in range(nwork):
                free(SS[wk].acc)
                free(SS[wk].hrow)
                free(SS[wk].ri)
                free(SS[wk].rb)
                free(SS[wk].runl)
            free(SS)
        free(T.tdu2)
        free(T.twx)
        free(T.ta)
        free(T.tsx)
        free(T.tx0)
        free(T.tx1)
        free(vfirst)
        free(vlast)
        free(vmin)
        free(lrow0)
        free(lrow1)
