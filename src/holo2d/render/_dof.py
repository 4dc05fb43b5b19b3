"""The compiled kernels of :mod:`holo2d.render.dof` (numba, cached on disk).

A disc blur as a stack of horizontal runs read from per-row prefix sums (the
cost grows with the disc's height, not its area), the planes of one depth
layer, a bilinear return from a subsampled blur, and the front-to-back
"over" compositing of one blurred layer.
"""
from __future__ import annotations

import numba
import numpy as np


@numba.njit(parallel=True, cache=True)
def disc_rows(src, ka, fa, kb, fb, weight, ext, out):
    """``out = src`` blurred by a disc given as one horizontal run per row offset.

    Row offset ``dy = i - len(weight) // 2`` adds ``weight[i]`` times the
    integral of row ``y + dy`` over ``[x + a_i, x + b_i)``; with the row
    extended by ``ext`` edge samples on each side, ``x + a_i + ext`` is
    ``x + ka[i] + fa[i]`` (integer and fractional part, the same for every
    ``x``), likewise ``b``.  The sum is normalised by the kernel's area.
    Rows and columns beyond the image repeat its edge.
    """
    h, w, np_ = src.shape
    n = weight.shape[0]
    r = n // 2
    we = w + 2 * ext
    pre = np.empty((h, we + 1, np_))
    for y in numba.prange(h):
        for p in range(np_):
            pre[y, 0, p] = 0.0
        for k in range(we):
            xx = min(max(k - ext, 0), w - 1)
            for p in range(np_):
                pre[y, k + 1, p] = pre[y, k, p] + src[y, xx, p]
    total = 0.0
    for i in range(n):
        total += weight[i] * ((kb[i] + fb[i]) - (ka[i] + fa[i]))
    inv = 1.0 / total
    for y in numba.prange(h):
        acc = np.zeros(np_)
        for x in range(w):
            for p in range(np_):
                acc[p] = 0.0
            for i in range(n):
                yy = min(max(y + i - r, 0), h - 1)
                ja = x + ka[i]
                jb = x + kb[i]
                xa = min(max(ja - ext, 0), w - 1)
                xb = min(max(jb - ext, 0), w - 1)
                wi = weight[i]
                for p in range(np_):
                    acc[p] += wi * (pre[yy, jb, p] + fb[i] * src[yy, xb, p]
                                    - pre[yy, ja, p] - fa[i] * src[yy, xa, p])
            for p in range(np_):
                out[y, x, p] = acc[p] * inv


@numba.njit(parallel=True, cache=True)
def layer_planes(src, labels, j, y0, x0, planes):
    """The planes of depth layer ``j`` on the window at ``(y0, x0)`` of ``planes``' size.

    ``planes[..., :C]`` = the colour where the layer is, ``[..., C]`` its
    mask, ``[..., C + 1]`` its mask or any layer in front (label ``<= j``).
    """
    h, w, _ = planes.shape
    nc = src.shape[2]
    for y in numba.prange(h):
        for x in range(w):
            lab = labels[y0 + y, x0 + x]
            own = 1.0 if lab == j else 0.0
            for c in range(nc):
                planes[y, x, c] = src[y0 + y, x0 + x, c] * own
            planes[y, x, nc] = own
            planes[y, x, nc + 1] = 1.0 if lab <= j else 0.0


@numba.njit(parallel=True, cache=True)
def upsample(small, f, out):
    """Bilinear return of a ``f``-times box-subsampled image (pixel centres aligned)."""
    h, w, np_ = out.shape
    hs, ws, _ = small.shape
    for y in numba.prange(h):
        ty = (y + 0.5) / f - 0.5
        iy = int(np.floor(ty))
        fy = ty - iy
        y_a = min(max(iy, 0), hs - 1)
        y_b = min(max(iy + 1, 0), hs - 1)
        for x in range(w):
            tx = (x + 0.5) / f - 0.5
            ix = int(np.floor(tx))
            fx = tx - ix
            x_a = min(max(ix, 0), ws - 1)
            x_b = min(max(ix + 1, 0), ws - 1)
            for p in range(np_):
                top = small[y_a, x_a, p] * (1.0 - fx) + small[y_a, x_b, p] * fx
                bot = small[y_b, x_a, p] * (1.0 - fx) + small[y_b, x_b, p] * fx
                out[y, x, p] = top * (1.0 - fy) + bot * fy


@numba.njit(parallel=True, cache=True)
def composite_layer(out, acc, blurred, y0, x0, nc, eps):
    """Add one blurred layer behind what ``out`` / ``acc`` hold (front to back).

    ``blurred`` covers the window at ``(y0, x0)``: ``[..., :nc]`` the blurred
    colour-times-mask, ``[..., nc]`` the blurred own mask, ``[..., nc + 1]``
    the blurred coverage (own mask and everything in front).  The layer's
    colour is its normalised blur (colour / own mask, where the mask is above
    ``eps``), its opacity the coverage.
    """
    h, w, _ = blurred.shape
    for y in numba.prange(h):
        for x in range(w):
            own = blurred[y, x, nc]
            if own <= eps:
                continue
            a = min(blurred[y, x, nc + 1], 1.0)
            t = (1.0 - acc[y0 + y, x0 + x]) * a
            if t <= 0.0:
                continue
            for c in range(nc):
                out[y0 + y, x0 + x, c] += t * blurred[y, x, c] / own
            acc[y0 + y, x0 + x] += t


@numba.njit(parallel=True, cache=True)
def nearest_centre(centres, xs, ys, origin, ainv, reach, out):
    """``out[i, j]`` = the flat index of the centre nearest to ``(xs[j], ys[i])``.

    The lattice index is estimated from the grid's affine model
    (``origin``, ``ainv``) and the ``(2 reach + 1)^2`` micro-images around it
    are compared by exact squared distance; of equally near ones the first
    in row-major order is kept.
    """
    n_l, n_k = centres.shape[0], centres.shape[1]
    for i in numba.prange(ys.shape[0]):
        y = ys[i]
        for j in range(xs.shape[0]):
            x = xs[j]
            dx = x - origin[0]
            dy = y - origin[1]
            k0 = int(np.floor(ainv[0, 0] * dx + ainv[0, 1] * dy + 0.5))
            l0 = int(np.floor(ainv[1, 0] * dx + ainv[1, 1] * dy + 0.5))
            best = np.inf
            idx = 0
            for ll in range(max(0, l0 - reach), min(n_l, l0 + reach + 1)):
                for kk in range(max(0, k0 - reach), min(n_k, k0 + reach + 1)):
                    ex = centres[ll, kk, 0] - x
                    ey = centres[ll, kk, 1] - y
                    d = ex * ex + ey * ey
                    if d < best:
                        best = d
                        idx = ll * n_k + kk
            out[i, j] = idx
