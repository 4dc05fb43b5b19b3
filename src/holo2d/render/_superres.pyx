# cython: boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False, nonecheck=False
"""The compiled core of :mod:`holo2d.render.superres`: the samples and the box-sampling operator.

:func:`collect_samples` places every sample of the listed micro-images at
its virtual-image position (SPEC §3: sample ``s`` of micro-image ``k`` at
patch size ``P`` sees ``X = c_k + sign (s - c_k - off) mu / P``), with the
weight of its distance to the patch centre and of its lens gain.
:func:`box_normal` applies the forward model of those samples, ``A``: a
sensor pixel integrates the virtual image over its footprint, a square of
``mu / P`` X pixels (the box of the synthetic raw's super-sampling and of a
real sensor's pixel), and its adjoint ``A^T``, both through the summed-area
table of the image (exact area integrals of the pixel-constant image).
"""
from libc.math cimport exp, floor

ctypedef Py_ssize_t idx


cdef inline idx _imin(idx a, idx b) noexcept nogil:
    return a if a < b else b


cdef inline idx _imax(idx a, idx b) noexcept nogil:
    return a if a > b else b


def collect_samples(const float[:, :, ::1] image, const double[:, :, ::1] centres,
                    const long long[:, :, ::1] bounds, const long long[::1] item_l,
                    const long long[::1] item_k, const double[::1] item_p,
                    double x0, double y0, double step_x, double step_y, double mu_x, double mu_y,
                    double off_x, double off_y, double sign, double spread, double truncate,
                    const double[::1] gain, double gain_step, double gain_min,
                    float[:, ::1] pos, float[:, ::1] val, long long[::1] item_of):
    """The samples of the listed micro-images at their virtual-image positions (SPEC §3).

    Row ``n`` of ``pos`` gets ``(u, v, hx, hy, w)``: the sample's position in
    output pixels (pixel ``j`` covers ``[j, j + 1)``), the half sides of its
    footprint (one sensor pixel: ``mu / (2 P)`` X pixels, in output pixels)
    and its weight (the Gaussian of its distance to the patch centre, sigma
    ``spread P``, times its lens gain); ``val[n]`` its value divided by the
    gain; ``item_of[n]`` the item it came from.  Samples beyond ``truncate``
    sigma, outside the aperture or off the table are left out.  Returns the
    number of samples written (the arrays must hold every sample of every item).
    """
    cdef idx C = image.shape[2], ng = gain.shape[0], n = 0, t, l, k, iy, ix, c, q
    cdef double p, cx, cy, sx, sy, dx, dy, d2, sig2, g, cut = truncate * truncate
    cdef double hx, hy
    with nogil:
        for t in range(item_p.shape[0]):
            l = item_l[t]
            k = item_k[t]
            p = item_p[t]
            cx = centres[l, k, 0]
            cy = centres[l, k, 1]
            sig2 = spread * p
            sig2 = sig2 * sig2
            hx = 0.5 * mu_x / p / step_x
            hy = 0.5 * mu_y / p / step_y
            for iy in range(bounds[2, l, k], bounds[3, l, k] + 1):
                sy = iy + 0.5 - cy
                dy = sy - off_y
                for ix in range(bounds[0, l, k], bounds[1, l, k] + 1):
                    sx = ix + 0.5 - cx
                    dx = sx - off_x
                    d2 = (dx * dx + dy * dy) / sig2
                    if d2 > cut:
                        continue
                    g = 1.0
                    if ng > 0:
                        q = <idx>((sx * sx + sy * sy) * gain_step)
                        if q >= ng:
                            continue
                        g = gain[q]
                        if g < gain_min:
                            continue
                    pos[n, 0] = <float>((cx + sign * dx * mu_x / p - x0) / step_x)
                    pos[n, 1] = <float>((cy + sign * dy * mu_y / p - y0) / step_y)
                    pos[n, 2] = <float>hx
                    pos[n, 3] = <float>hy
                    pos[n, 4] = <float>(exp(-0.5 * d2) * g)
                    for c in range(C):
                        val[n, c] = <float>(image[iy, ix, c] / g)
                    item_of[n] = t
                    n += 1
    return n


cdef inline void _corner(double a, double b, idx w, idx h, idx *j, idx *i, double *fa,
                         double *fb) noexcept nogil:
    """Cell and fractions of the point (a, b) of the summed-area table (clamped to it)."""
    if a < 0:
        a = 0
    if b < 0:
        b = 0
    if a > w:
        a = w
    if b > h:
        b = h
    j[0] = _imin(<idx>floor(a), w - 1)
    i[0] = _imin(<idx>floor(b), h - 1)
    fa[0] = a - j[0]
    fb[0] = b - i[0]


def box_normal(const double[:, :, ::1] sat, const float[:, ::1] pos, const float[::1] wts,
               const float[:, ::1] target, double[:, :, ::1] grad, double[:, ::1] resid):
    """One pass of the box-sampling operator A and its adjoint (module docstring of superres).

    ``sat`` (h + 1, w + 1, C) is the summed-area table of an image x; sample
    ``n`` sees the mean of x over its footprint ``[u - hx, u + hx] x [v - hy,
    v + hy]`` (``pos[n]``), the exact area integral of the pixel-constant
    image, read from the table bilinearly at its four corners.  With
    ``r = wts (A x - target)`` (``target`` empty: ``r = wts A x``), ``grad``
    (h + 1, w + 1, C, zero on entry) gets the corner terms of ``A^T r``, whose
    reversed cumulative sums are ``A^T r`` itself; ``resid[n]`` gets
    ``A x - target`` (if not empty).
    """
    cdef idx h = sat.shape[0] - 1, w = sat.shape[1] - 1, C = sat.shape[2], n, c, s
    cdef idx ja, ia, jb, ib
    cdef double u, v, hx, hy, a0, a1, b0, b1, area, fa0, fb0, fa1, fb1, pred, r, wt
    cdef double cw[4]
    cdef idx cj[4]
    cdef idx ci[4]
    cdef double sg[4]
    cdef bint has_t = target.shape[0] > 0, has_r = resid.shape[0] > 0
    if C > 8:
        raise ValueError("at most 8 channels")
    cdef idx q, jj, ii
    cdef double wq, fa, fb, s0, t00, t01, t10, t11
    cdef double pv[8]
    with nogil:
        for n in range(pos.shape[0]):
            wt = wts[n]
            if wt <= 0:
                continue
            u = pos[n, 0]
            v = pos[n, 1]
            hx = pos[n, 2]
            hy = pos[n, 3]
            a0 = u - hx
            a1 = u + hx
            b0 = v - hy
            b1 = v + hy
            if a0 < 0:
                a0 = 0
            if b0 < 0:
                b0 = 0
            if a1 > w:
                a1 = w
            if b1 > h:
                b1 = h
            area = (a1 - a0) * (b1 - b0)
            if area <= 1e-9:
                continue
            # the four corners: (a1, b1) +, (a0, b1) -, (a1, b0) -, (a0, b0) +
            _corner(a1, b1, w, h, &cj[0], &ci[0], &fa, &fb)
            cw[0] = fa
            sg[0] = fb
            _corner(a0, b1, w, h, &cj[1], &ci[1], &fa, &fb)
            cw[1] = fa
            sg[1] = fb
            _corner(a1, b0, w, h, &cj[2], &ci[2], &fa, &fb)
            cw[2] = fa
            sg[2] = fb
            _corner(a0, b0, w, h, &cj[3], &ci[3], &fa, &fb)
            cw[3] = fa
            sg[3] = fb
            for c in range(C):
                pv[c] = 0.0
            for q in range(4):
                jj = cj[q]
                ii = ci[q]
                fa = cw[q]
                fb = sg[q]
                s0 = 1.0 if (q == 0 or q == 3) else -1.0
                t00 = s0 * (1 - fa) * (1 - fb)
                t01 = s0 * fa * (1 - fb)
                t10 = s0 * (1 - fa) * fb
                t11 = s0 * fa * fb
                for c in range(C):
                    pv[c] += (t00 * sat[ii, jj, c] + t01 * sat[ii, jj + 1, c]
                              + t10 * sat[ii + 1, jj, c] + t11 * sat[ii + 1, jj + 1, c])
            for c in range(C):
                pred = pv[c] / area
                if has_t:
                    pred = pred - target[n, c]
                if has_r:
                    resid[n, c] = pred
                pv[c] = wt * pred / area
            for q in range(4):
                jj = cj[q]
                ii = ci[q]
                fa = cw[q]
                fb = sg[q]
                s0 = 1.0 if (q == 0 or q == 3) else -1.0
                t00 = s0 * (1 - fa) * (1 - fb)
                t01 = s0 * fa * (1 - fb)
                t10 = s0 * (1 - fa) * fb
                t11 = s0 * fa * fb
                for c in range(C):
                    grad[ii, jj, c] += t00 * pv[c]
                    grad[ii, jj + 1, c] += t01 * pv[c]
                    grad[ii + 1, jj, c] += t10 * pv[c]
                    grad[ii + 1, jj + 1, c] += t11 * pv[c]
