# cython: language_level=3, boundscheck=False, wraparound=False, cdivision=True, initializedcheck=False
"""Compiled core of :mod:`holo2d.render.rpbe`: the depth-edge merge and choice (docs/rpbe.md R6).

Per output pixel, the partial blend of the micro-images off the depth edges
(``a``) is merged with each of the two partial blends of the edge
micro-images (``lo``, ``hi``: their weighted sums add, Eq. 27-28 and the sum
of squares), and the merge whose samples agree best (lower multi-view
variance, DBe's data term of thesis §3.3.2) is kept, the front surface
(``hi``) on ties.  The same arithmetic as :func:`holo2d.render.rpbe.merge_blends`
followed by :func:`holo2d.render.rpbe.choose_by_consistency`, fused, one row
per OpenMP task; a pixel that no edge micro-image reaches is the off-edge
blend itself (0 where no micro-image reaches it at all).
"""
from cython.parallel cimport prange
from libc.math cimport INFINITY


def merge_choose(const float[:, :, ::1] img_a, const float[:, ::1] w_a, const float[:, ::1] v_a,
                 const float[:, :, ::1] img_lo, const float[:, ::1] w_lo,
                 const float[:, ::1] v_lo, const float[:, :, ::1] img_hi,
                 const float[:, ::1] w_hi, const float[:, ::1] v_hi, float[:, :, ::1] out,
                 int nthreads):
    """Write into ``out`` (h', w', C) the merged and chosen blend of every pixel."""
    cdef Py_ssize_t h = img_a.shape[0], w = img_a.shape[1], C = img_a.shape[2]
    cdef Py_ssize_t i, j, c, which
    cdef double wa, sa, wb, vb, wt, s2, m2, m, var, best_var, best_w
    cdef float fa, fb
    for i in prange(h, nogil=True, num_threads=nthreads, schedule="static"):
        for j in range(w):
            if w_lo[i, j] <= 0 and w_hi[i, j] <= 0:
                # no edge micro-image reaches the pixel: the blend of the others, as
                # the merges give it ((v wa) / wa is v again in float32), 0 where none
                for c in range(C):
                    out[i, j, c] = img_a[i, j, c]
                continue
            wa = w_a[i, j]
            sa = v_a[i, j] * wa * C
            for c in range(C):
                fa = img_a[i, j, c]
                sa = sa + fa * fa * wa
            best_var = INFINITY
            best_w = 0.0
            for which in range(2):
                if which == 0:
                    wb = w_lo[i, j]
                    vb = v_lo[i, j]
                else:
                    wb = w_hi[i, j]
                    vb = v_hi[i, j]
                wt = wa + wb
                if wt <= 0:
                    continue
                s2 = sa + vb * wb * C
                m2 = 0.0
                for c in range(C):
                    fb = img_lo[i, j, c] if which == 0 else img_hi[i, j, c]
                    s2 = s2 + fb * fb * wb
                    m = (img_a[i, j, c] * wa + fb * wb) / wt
                    m2 = m2 + m * m
                var = s2 / wt / C - m2 / C
                if var < 0.0:
                    var = 0.0
                # the front surface (hi, the second) wins ties
                if which == 0 or var <= best_var or best_w <= 0:
                    best_var = var
                    best_w = wt
                    for c in range(C):
                        fb = img_lo[i, j, c] if which == 0 else img_hi[i, j, c]
                        out[i, j, c] = <float>((img_a[i, j, c] * wa + fb * wb) / wt)
