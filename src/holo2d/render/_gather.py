"""The per-output-pixel gather kernel of :mod:`holo2d.render.projection` (numba).

Serves a patch size per *output* pixel (DBe's per-pixel projection, thesis
§3.3.2) and is the compiled scatter kernel's independent check: the same
expressions of Eq. 19-28, evaluated per output pixel over the micro-images
within reach.  It is compiled by numba on first use (cached on disk), so
the default extraction, which never needs it, does not import numba.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["blend_gather"]

_TRUNCATE = 3.0


@numba.njit(parallel=True, cache=True)
def blend_gather(image, centres, bounds, ps, ps_pix, xs, ys, grid_origin, grid_inv,
                 mu_x, mu_y, half_x, half_y, pov_x, pov_y, sign, aperture, reach_k,
                 reach_l, out, wsum, var):
    """Per output pixel, the micro-images within reach (the first kernel).

    Serves ``pixel_patch_size`` (``ps_pix`` non-empty: the patch size of
    each output pixel); with ``ps`` alone it is the scatter kernel's
    baseline and independent check.  Any number of channels.
    """
    H, W, C = image.shape
    L, K = ps.shape
    per_pixel = ps_pix.shape[0] > 0
    want_var = var.shape[0] > 0
    h = ys.shape[0]
    w = xs.shape[0]
    cut = _TRUNCATE * _TRUNCATE
    for i in numba.prange(h):
        Y = ys[i]
        acc = np.empty(C)
        for j in range(w):
            X = xs[j]
            # approximate grid index of X: inverse of c = origin + A @ (k, l)
            dx = X - grid_origin[0]
            dy = Y - grid_origin[1]
            kf = grid_inv[0, 0] * dx + grid_inv[0, 1] * dy
            lf_ = grid_inv[1, 0] * dx + grid_inv[1, 1] * dy
            acc[:] = 0.0
            sq = 0.0
            wt = 0.0
            p_pix = ps_pix[i, j] if per_pixel else 0.0
            # only micro-images within the Gaussian's reach (3 sigma = 3 aperture pitches)
            for l in range(max(0, int(math.ceil(lf_ - reach_l))),
                           min(L, int(math.floor(lf_ + reach_l)) + 1)):
                for k in range(max(0, int(math.ceil(kf - reach_k))),
                               min(K, int(math.floor(kf + reach_k)) + 1)):
                    p = p_pix if per_pixel else ps[l, k]
                    cx = centres[l, k, 0]
                    cy = centres[l, k, 1]
                    # Eq. 20 inverted: sample offset from the patch centre
                    du = sign * (X - cx) * p / mu_x
                    dv = sign * (Y - cy) * p / mu_y
                    sig = aperture * p
                    r2 = (du * du + dv * dv) / (sig * sig)
                    if r2 > cut:
                        continue
                    # sensor position; it must lie in micro-image (k, l)'s cell
                    sx = pov_x + du
                    sy = pov_y + dv
                    if sx < -half_x or sx > half_x or sy < -half_y or sy > half_y:
                        continue
                    fx = cx + sx - 0.5
                    fy = cy + sy - 0.5
                    x0 = int(math.floor(fx))
                    y0 = int(math.floor(fy))
                    a = fx - x0
                    b = fy - y0
                    xlo = bounds[0, l, k]
                    xhi = bounds[1, l, k]
                    ylo = bounds[2, l, k]
                    yhi = bounds[3, l, k]
                    x1 = min(max(x0 + 1, xlo), xhi)
                    x0 = min(max(x0, xlo), xhi)
                    y1 = min(max(y0 + 1, ylo), yhi)
                    y0 = min(max(y0, ylo), yhi)
                    wgt = math.exp(-0.5 * r2)  # Eq. 26
                    # Eq. 23-25: bilinear inside micro-image (k, l) only
                    for c in range(C):
                        sa = (1 - a) * image[y0, x0, c] + a * image[y0, x1, c]
                        sb = (1 - a) * image[y1, x0, c] + a * image[y1, x1, c]
                        val = (1 - b) * sa + b * sb
                        if want_var:
                            sq += wgt * val * val
                        acc[c] += wgt * val
                    wt += wgt
            wsum[i, j] = wt
            if wt > 0:  # Eq. 27-28
                m2 = 0.0
                for c in range(C):
                    out[i, j, c] = acc[c] / wt
                    m2 += acc[c] * acc[c]
                if want_var:
                    var[i, j] = max(0.0, (sq - m2 / wt) / (wt * C))
