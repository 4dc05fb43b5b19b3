"""The shared integral-projection and Gaussian-blending kernel (SSPBe and DAPBe).

One kernel renders both Georgiev & Lumsdaine's rendering with blending
(SSPBe, thesis §3.2.4: one patch size for all micro-images) and the
proposed DAPBe (thesis §4.2.3-4.2.5: one patch size ``PS_k`` per
micro-image).  Module by module:

* integral projection (§4.2.3, Eq. 19-20 as read in SPEC §3): sample ``s`` of
  micro-image ``k`` lands on the X plane at
  ``P = c_k + (s - c_k - pov) * mu / PS_k`` (upright) or
  ``P = c_k - (s - c_k + pov) * mu / PS_k`` (inverted);
* scaling (§4.2.4, Eq. 21-22): the X plane (the extent of the complete
  micro-images at the pre-processed image's resolution) maps to an output of
  height ``h'`` and width ``w' = w / h * h'``;
* interpolation and blending (§4.2.5, Eq. 23-28): every output position
  takes, from each micro-image whose projection covers it, the bilinear
  sample inside that micro-image (Eq. 23-25), weighted by a Gaussian of
  spread ``sigma = aperture * PS_k`` around the patch centre (Eq. 26), and
  the weighted mean (Eq. 27-28).

Both kernels use Eq. 20 inverted: for an output position X the sample of
micro-image k that projects there is ``s = c_k + pov + (X - c_k) PS_k / mu``
(upright; ``c_k - pov - (X - c_k) PS_k / mu`` inverted), so no scattered
sample positions are ever stored.  With one patch size per micro-image
(SSPBe, DAPBe) the kernel is a scatter (:func:`_blend_kernel_scatter`): the
offset ``s - c_k`` then splits into a part that depends on the output column
only and one that depends on the output row only, so the Gaussian's and the
bilinear sampling's terms are tabulated per column and per row of each
micro-image's footprint, and the inner loop is a few multiply-adds.  With a
patch size per output pixel (``pixel_patch_size``, DBe) it is a gather over
the micro-images within reach of each output pixel
(:func:`_blend_kernel_gather`).  Both evaluate the same expressions and sum
every pixel's micro-images in the same order; they agree to float rounding
(the weight is ``exp(a) exp(b)`` in one, ``exp(a + b)`` in the other).

PoV convention (SPEC §3-§4): ``pov = (x, y)`` is in micro-image samples in
the upright frame: for inverted micro-images the patch sits at ``c_k - pov``
on the sensor (the micro-image is read rotated by 180°), so that a given PoV
shows the scene from the same side, ``GT(X) = T(X + pov * mu / M)``, whatever
the optics.

Samples with a Gaussian weight below ``exp(-4.5)`` (beyond 3 sigma) are left
out; their share of the weight sum is below 1.1 %, and it bounds the work per
output pixel to the micro-images within ``3 * aperture + 1`` pitches.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError

__all__ = ["project_blend", "output_shape", "output_grid", "patch_centre_offset", "check_pov"]

_TRUNCATE = 3.0
# below this many (output pixel, micro-image) candidates the scatter kernel runs serially
_SERIAL_PAIRS = 500_000


def output_shape(lf: LightField, out_height=None) -> tuple[int, int]:
    """Output ``(h', w')`` for the X-plane extent of ``lf`` (thesis Eq. 21)."""
    x0, y0, x1, y1 = lf.extent
    if out_height is None:
        return max(1, int(round(y1 - y0))), max(1, int(round(x1 - x0)))
    h = int(out_height)
    if h < 1:
        raise InputError(f"output height must be >= 1, got {out_height}")
    return h, max(1, int(round((x1 - x0) / (y1 - y0) * h)))


def output_grid(lf: LightField, shape) -> tuple[np.ndarray, np.ndarray]:
    """X-plane positions of the output pixel centres (Eq. 22 inverted)."""
    x0, y0, x1, y1 = lf.extent
    h, w = shape
    xs = x0 + (np.arange(w) + 0.5) * (x1 - x0) / w
    ys = y0 + (np.arange(h) + 0.5) * (y1 - y0) / h
    return xs, ys


def patch_centre_offset(lf: LightField, pov) -> tuple[float, float]:
    """Sensor offset of the patch centre from ``c_k`` for a PoV (SPEC §3).

    ``+pov`` for upright micro-images, ``-pov`` for inverted ones (read in
    the upright frame).
    """
    return lf.camera.patch_offset(pov)


def check_pov(lf, pov):
    """Refuse a PoV outside the micro-image (one line naming the limit)."""
    ny, nx = lf.samples
    if not (np.isfinite(pov[0]) and np.isfinite(pov[1])):
        raise InputError(f"PoV must be finite, got {pov}")
    if abs(pov[0]) > nx / 2 or abs(pov[1]) > ny / 2:
        raise InputError(f"PoV {tuple(pov)} lies outside the micro-image (|x| <= {nx / 2:g}, "
                         f"|y| <= {ny / 2:g}); choose a smaller --pov")


def _patch_array(lf, patch_size) -> np.ndarray:
    L, K = lf.grid_shape
    ps = np.broadcast_to(np.asarray(patch_size, dtype=np.float64), (L, K))
    if not np.isfinite(ps).all() or (ps <= 0).any():
        raise InputError("patch sizes must be positive and finite; check --patch")
    return np.ascontiguousarray(ps)


@numba.njit(parallel=True, cache=True)
def _blend_kernel_gather(image, centres, bounds, ps, ps_pix, xs, ys, grid_origin, grid_inv,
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


@numba.njit(cache=True)
def _weighted_row(acc, ii, jo, n, C, wy, twx, o, hrow, h0, h1, s0, b, tsx, sy, gain, gain_step,
                  gain_min, want_var):
    """One row of one micro-image's footprint, weighted by the lens-aperture model.

    For a sample with Gaussian weight ``w`` (Eq. 26), bilinear value ``v``
    (Eq. 23-25) and lens gain ``g`` at its sensor offset ``(sx, sy)`` from
    the micro-image centre (``gain`` tabulated over ``r^2``, ``1 /
    gain_step`` apart): the sample counts with weight ``w g`` and value
    ``v / g`` (vignetting corrected), i.e. ``acc += w v`` and
    ``wsum += w g``; samples with ``g < gain_min`` (outside the lens
    aperture) are left out (docs/rpbe.md Eq. R4).  ``want_var``: also the
    weighted sum of squares ``w g (v / g)^2`` of the corrected values.
    """
    ng = gain.shape[0]
    ob = 1 - b
    sy2 = sy * sy
    ws = acc[ii, C, jo:jo + n]
    for t in range(n):
        sx = tsx[o + t]
        q = int((sx * sx + sy2) * gain_step)
        if q >= ng:
            continue
        g = gain[q]
        if g < gain_min:
            continue
        wgt = wy * twx[o + t]
        j = jo + t
        st = s0 + t
        sq = 0.0
        for c in range(C):
            v = ob * hrow[c, h0, st] + b * hrow[c, h1, st]
            acc[ii, c, j] += wgt * v
            sq += v * v
        ws[t] += wgt * g
        if want_var:
            acc[ii, C + 1, j] += wgt * sq / g


@numba.njit(cache=True)
def _blend_band(r0, r1, image, centres, bounds, ps, ys, mu_y, half_y, pov_y, sign, aperture,
                jc0, xoff, ncand, ic0, ic1, lrow0, lrow1, tdu2, twx, ta, tx0, tx1,
                vfirst, vlast, vmin, acc, hrow, out, wsum, var, tsx, gain, gain_step, gain_min):
    """Output rows ``r0 <= i < r1`` of :func:`_blend_kernel_scatter`.

    With a lens ``gain`` table (non-empty) the samples are blended by
    :func:`_weighted_row` instead (the lens-aperture weights of
    :mod:`holo2d.render.rpbe`); without one the expressions are exactly the
    thesis's Eq. 23-28.

    ``acc`` (the band's sums) is zero on entry and is left zero.
    """
    H = image.shape[0]
    C = image.shape[2]
    L, K = ps.shape
    w = out.shape[1]
    want_var = var.shape[0] > 0
    cut = _TRUNCATE * _TRUNCATE
    nr = r1 - r0
    ri = np.empty(nr, np.int64)
    ry0 = np.empty(nr, np.int64)
    ry1 = np.empty(nr, np.int64)
    rjl = np.empty(nr, np.int64)
    rjr = np.empty(nr, np.int64)
    rb = np.empty(nr)
    rwy = np.empty(nr)
    rsy = np.empty(nr)
    weighted = gain.shape[0] > 0
    for l in range(L):
        if lrow1[l] < r0 or lrow0[l] >= r1:
            continue
        for k in range(K):
            first = vfirst[l, k]
            if first < 0:
                continue
            i_lo = max(ic0[l, k], r0)
            i_hi = min(ic1[l, k], r1 - 1)
            if i_lo > i_hi:
                continue
            last = vlast[l, k]
            m = vmin[l, k]
            o = xoff[l, k]
            p = ps[l, k]
            cy = centres[l, k, 1]
            sig = aperture * p
            sig2 = sig * sig
            ylo = bounds[2, l, k]
            yhi = bounds[3, l, k]
            dm2 = tdu2[o + m]
            # the rows of the band that micro-image (k, l) reaches: dv, y part of the
            # weight and of the bilinear sampling, and the run of columns within 3 sigma
            nrow = 0
            ymn = H
            ymx = -1
            ul = ncand[l, k]
            ur = -1
            jl = m
            jr = m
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
                if (tdu2[o + jl] + dv2) / sig2 > cut:
                    jl += 1
                    while (tdu2[o + jl] + dv2) / sig2 > cut:
                        jl += 1
                else:
                    while jl > first and not (tdu2[o + jl - 1] + dv2) / sig2 > cut:
                        jl -= 1
                if (tdu2[o + jr] + dv2) / sig2 > cut:
                    jr -= 1
                    while (tdu2[o + jr] + dv2) / sig2 > cut:
                        jr -= 1
                else:
                    while jr < last and not (tdu2[o + jr + 1] + dv2) / sig2 > cut:
                        jr += 1
                fy = cy + sy - 0.5
                y0 = int(math.floor(fy))
                rb[nrow] = fy - y0
                rsy[nrow] = sy
                y1 = min(max(y0 + 1, ylo), yhi)
                y0 = min(max(y0, ylo), yhi)
                ry0[nrow] = y0
                ry1[nrow] = y1
                rwy[nrow] = math.exp(-0.5 * (dv2 / sig2))  # y part of Eq. 26
                rjl[nrow] = jl
                rjr[nrow] = jr
                ri[nrow] = i - r0
                ymn = min(ymn, y0)
                ymx = max(ymx, y1)
                ul = min(ul, jl)
                ur = max(ur, jr)
                nrow += 1
            if nrow == 0:
                continue
            nw = ur - ul + 1
            # Eq. 23-24: the sensor rows in use, interpolated along x at every column
            for y in range(ymn, ymx + 1):
                yy = y - ymn
                if C == 3:
                    for t in range(nw):
                        q = o + ul + t
                        x0 = tx0[q]
                        x1 = tx1[q]
                        a = ta[q]
                        hrow[0, yy, t] = (1 - a) * image[y, x0, 0] + a * image[y, x1, 0]
                        hrow[1, yy, t] = (1 - a) * image[y, x0, 1] + a * image[y, x1, 1]
                        hrow[2, yy, t] = (1 - a) * image[y, x0, 2] + a * image[y, x1, 2]
                else:
                    for t in range(nw):
                        q = o + ul + t
                        x0 = tx0[q]
                        x1 = tx1[q]
                        a = ta[q]
                        for c in range(C):
                            hrow[c, yy, t] = (1 - a) * image[y, x0, c] + a * image[y, x1, c]
            # Eq. 25-27: y interpolation and the weighted sums, row by row
            jbase = jc0[l, k]
            for r in range(nrow):
                ii = ri[r]
                jl = rjl[r]
                n = rjr[r] - jl + 1
                wy = rwy[r]
                b = rb[r]
                ob = 1 - b
                wx = twx[o + jl:o + jl + n]
                s0 = jl - ul
                jo = jbase + jl
                h0 = ry0[r] - ymn
                h1 = ry1[r] - ymn
                ws = acc[ii, C, jo:jo + n]
                if weighted:
                    _weighted_row(acc, ii, jo, n, C, wy, twx, o + jl, hrow, h0, h1, s0, b,
                                  tsx, rsy[r], gain, gain_step, gain_min, want_var)
                elif want_var:
                    sq = acc[ii, C + 1, jo:jo + n]
                    for t in range(n):
                        wgt = wy * wx[t]
                        for c in range(C):
                            val = ob * hrow[c, h0, s0 + t] + b * hrow[c, h1, s0 + t]
                            acc[ii, c, jo + t] += wgt * val
                            sq[t] += wgt * val * val
                        ws[t] += wgt
                elif C == 3:
                    t0 = hrow[0, h0, s0:s0 + n]
                    t1 = hrow[1, h0, s0:s0 + n]
                    t2 = hrow[2, h0, s0:s0 + n]
                    b0 = hrow[0, h1, s0:s0 + n]
                    b1 = hrow[1, h1, s0:s0 + n]
                    b2 = hrow[2, h1, s0:s0 + n]
                    d0 = acc[ii, 0, jo:jo + n]
                    d1 = acc[ii, 1, jo:jo + n]
                    d2 = acc[ii, 2, jo:jo + n]
                    for t in range(n):
                        wgt = wy * wx[t]
                        d0[t] += wgt * (ob * t0[t] + b * b0[t])
                        d1[t] += wgt * (ob * t1[t] + b * b1[t])
                        d2[t] += wgt * (ob * t2[t] + b * b2[t])
                        ws[t] += wgt
                else:
                    for c in range(C):
                        top = hrow[c, h0, s0:s0 + n]
                        bot = hrow[c, h1, s0:s0 + n]
                        dst = acc[ii, c, jo:jo + n]
                        for t in range(n):
                            dst[t] += (wy * wx[t]) * (ob * top[t] + b * bot[t])
                    for t in range(n):
                        ws[t] += wy * wx[t]
    for ii in range(nr):  # Eq. 27-28, and the buffer back to zero
        i = r0 + ii
        wt = acc[ii, C]
        for j in range(w):
            wsum[i, j] = wt[j]
        for c in range(C):
            src = acc[ii, c]
            for j in range(w):
                out[i, j, c] = src[j] / wt[j] if wt[j] > 0 else 0.0
        if want_var:
            for j in range(w):
                if wt[j] > 0:
                    m2 = 0.0
                    for c in range(C):
                        m2 += acc[ii, c, j] * acc[ii, c, j]
                    var[i, j] = max(0.0, (acc[ii, C + 1, j] - m2 / wt[j]) / (wt[j] * C))
        acc[ii] = 0.0


@numba.njit(parallel=True, cache=True)
def _blend_kernel_scatter(image, centres, bounds, ps, xs, ys, mu_x, mu_y, half_x, half_y,
                          pov_x, pov_y, sign, aperture, jc0, xoff, ncand, ic0, ic1, band_h,
                          nworkers, out, wsum, var, gain, gain_step, gain_min):
    """One patch size per micro-image: each micro-image scattered over its footprint.

    With ``PS_k`` fixed per micro-image, ``du`` (so the x part of the Gaussian
    and of the bilinear sampling) depends on the output column only, ``dv``
    on the output row only.  Pass 1 tabulates the column terms of every
    micro-image once (``du^2``, ``exp(-du^2 / 2 sigma^2)``, ``x0``, ``x1``,
    ``a``); pass 2 hands out bands of output rows, and for every micro-image
    reaching into a band interpolates its sensor rows in use along x once,
    then blends row by row with ``w = wy[i] * wx[j]`` and
    ``val = (1 - b) top + b bottom`` (:func:`_blend_band`).  The 3-sigma cut
    ``(du^2 + dv^2) / sigma^2 <= 9``, the cell test and the bilinear samples
    are the gather's own expressions on the same numbers; only the weight is
    ``exp(a) exp(b)`` instead of ``exp(a + b)``.  Every output pixel sums
    its micro-images in (l, k) order whatever the band height or the
    thread count, so the result does not depend on either.
    """
    C = image.shape[2]
    L, K = ps.shape
    h = ys.shape[0]
    want_var = var.shape[0] > 0
    cut = _TRUNCATE * _TRUNCATE
    ntab = 0
    maxw = 1
    maxrows = 2
    for l in range(L):
        for k in range(K):
            ntab = max(ntab, xoff[l, k] + ncand[l, k])
            maxw = max(maxw, ncand[l, k])
            maxrows = max(maxrows, bounds[3, l, k] - bounds[2, l, k] + 1)
    tdu2 = np.empty(ntab)
    twx = np.empty(ntab)
    ta = np.empty(ntab)
    tx0 = np.empty(ntab, np.int64)
    tx1 = np.empty(ntab, np.int64)
    tsx = np.empty(ntab)
    vfirst = np.empty((L, K), np.int64)
    vlast = np.empty((L, K), np.int64)
    vmin = np.empty((L, K), np.int64)
    # pass 1: the column terms of every micro-image, on its candidate columns
    for l in numba.prange(L):
        for k in range(K):
            p = ps[l, k]
            cx = centres[l, k, 0]
            sig = aperture * p
            sig2 = sig * sig
            xlo = bounds[0, l, k]
            xhi = bounds[1, l, k]
            o = xoff[l, k]
            j0 = jc0[l, k]
            first = -1
            last = -2
            best = -1
            bestv = np.inf
            for t in range(ncand[l, k]):
                du = sign * (xs[j0 + t] - cx) * p / mu_x  # Eq. 20 inverted
                du2 = du * du
                tdu2[o + t] = du2
                sx = pov_x + du
                tsx[o + t] = sx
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
                x0 = int(math.floor(fx))
                ta[o + t] = fx - x0
                tx1[o + t] = min(max(x0 + 1, xlo), xhi)
                tx0[o + t] = min(max(x0, xlo), xhi)
                twx[o + t] = math.exp(-0.5 * (du2 / sig2))  # x part of Eq. 26
            vfirst[l, k] = first
            vlast[l, k] = last
            vmin[l, k] = best
    # output rows reached by each row of micro-images
    lrow0 = np.empty(L, np.int64)
    lrow1 = np.empty(L, np.int64)
    for l in range(L):
        lrow0[l] = h
        lrow1[l] = -1
        for k in range(K):
            if vfirst[l, k] >= 0 and ic0[l, k] <= ic1[l, k]:
                lrow0[l] = min(lrow0[l], ic0[l, k])
                lrow1[l] = max(lrow1[l], ic1[l, k])
    nacc = C + 2 if want_var else C + 1
    nb = (h + band_h - 1) // band_h
    # the sums of one pixel lie one row stride apart: keep that stride (and its
    # multiples) off multiples of 4 KiB, where loads falsely wait for stores
    wpad = out.shape[1]
    while True:
        near = False
        for c in range(1, nacc):
            off = (c * wpad * 8) % 4096
            near = near or off < 256 or off > 4096 - 256
        if not near:
            break
        wpad += 1
    nwork = min(nworkers, nb)
    # pass 2: worker wk renders bands wk, wk + nwork, ... in one accumulation buffer
    for wk in numba.prange(nwork):
        acc = np.zeros((band_h, nacc, wpad))
        hrow = np.empty((C, maxrows, maxw))
        for bi in range(wk, nb, nwork):
            _blend_band(bi * band_h, min(h, (bi + 1) * band_h), image, centres, bounds, ps, ys,
                        mu_y, half_y, pov_y, sign, aperture, jc0, xoff, ncand, ic0, ic1, lrow0,
                        lrow1, tdu2, twx, ta, tx0, tx1, vfirst, vlast, vmin, acc, hrow, out,
                        wsum, var, tsx, gain, gain_step, gain_min)


def _candidate_range(centre, lo0, step, n, mu, half, off, sign, sig, ps):
    """Conservative index range ``[first, last]`` of the output positions along one axis
    that a micro-image can reach: ``|du| <= 3 sigma`` and ``|off + du| <= half``."""
    dlo = np.maximum(-_TRUNCATE * sig, -half - off)
    dhi = np.minimum(_TRUNCATE * sig, half - off)
    if sign > 0:
        plo, phi = centre + dlo * mu / ps, centre + dhi * mu / ps
    else:
        plo, phi = centre - dhi * mu / ps, centre - dlo * mu / ps
    first = np.clip(np.floor((plo - lo0) / step - 0.5) - 1, 0, n - 1).astype(np.int64)
    last = np.clip(np.ceil((phi - lo0) / step - 0.5) + 1, 0, n - 1).astype(np.int64)
    last = np.where(dlo <= dhi, last, first - 1)
    return first, last


def _grid_affine(lf: LightField):
    """Origin and 2x2 matrix A with c_kl ~= origin + A @ (k, l) over the lf indices."""
    c = lf.centres
    L, K = lf.grid_shape
    origin = c[0, 0]
    ax = (c[0, -1] - c[0, 0]) / (K - 1) if K > 1 else np.array([lf.camera.pitch_x, 0.0])
    if L > 1:
        # average row step (hex rows alternate their shift: average it out)
        ay = (c[-1, 0] - c[0, 0]) / (L - 1)
    else:
        ay = np.array([0.0, lf.camera.pitch_y])
    A = np.array([[ax[0], ay[0]], [ax[1], ay[1]]], dtype=np.float64)
    return np.asarray(origin, np.float64), A, np.linalg.inv(A)


_EMPTY1 = np.zeros(0)
#: resolution of the lens-gain table the kernel reads, in squared sensor samples
_R2_STEP = 0.25


def _gain_by_r2(table, step, gmin):
    """The radial gain ``table`` (``step`` apart in r) resampled over ``r^2``.

    The kernel reads ``g[int(r^2 / _R2_STEP)]`` (no square root per sample);
    returns ``(g, 1 / _R2_STEP, gmin)``.
    """
    table = np.asarray(table, np.float64)
    rmax = (table.size - 1) * step
    r2 = np.arange(int(rmax * rmax / _R2_STEP) + 1) * _R2_STEP
    g = np.interp(np.sqrt(r2), np.arange(table.size) * step, table)
    return np.ascontiguousarray(g), 1.0 / _R2_STEP, float(gmin)


def _render(lf: LightField, ps, ps_pix, pov, shape, aperture, want_var, gather=False,
            lens_gain=None, include=None):
    """Run a kernel on checked inputs; ``(out (h', w', C), wsum, var)``.

    ``gather=False`` (one patch size per micro-image, ``ps``) runs
    :func:`_blend_kernel_scatter`; ``gather=True`` runs the per-output-pixel
    :func:`_blend_kernel_gather`, needed for ``ps_pix`` (a non-empty
    ``(h', w')`` array) and kept as the scatter's independent check and
    benchmark baseline on ``ps`` alone (``ps_pix`` of shape ``(0, 0)``).
    """
    xs, ys = output_grid(lf, shape)
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    mu_x, mu_y = (float(m) for m in lf.camera.mu)
    ox, oy = (float(o) for o in patch_centre_offset(lf, pov))
    sign = -1.0 if lf.camera.inverted else 1.0
    C = image.shape[-1]
    out = np.zeros(tuple(shape) + (C,), np.float32)
    wsum = np.zeros(shape, np.float32)
    var = np.zeros(shape if want_var else (0, 0), np.float32)
    centres = np.ascontiguousarray(lf.centres)
    bounds = np.ascontiguousarray(lf.bounds)
    half_x, half_y = lf.camera.pitch_x / 2, lf.camera.pitch_y / 2
    if gather:
        origin, A, Ainv = _grid_affine(lf)
        # reach in grid units: |X - c_k| <= 3 sigma mu / PS = 3 aperture mu, plus slack for
        # the hex row shift and the rotation of the affine index estimate
        reach_l = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_y + 0.05
        reach_k = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_x + 0.05
        if lf.camera.grid == "hex":
            reach_k += 0.5
            reach_l += 0.5
        reach_k += abs(math.sin(math.radians(lf.camera.rotation))) * reach_l
        _blend_kernel_gather(image, centres, bounds, ps, ps_pix, xs, ys, origin, Ainv, mu_x, mu_y,
                             half_x, half_y, ox, oy, sign, aperture, reach_k, reach_l, out, wsum,
                             var)
        return out, wsum, var
    ex0, ey0, ex1, ey1 = lf.extent
    sig = aperture * ps
    jc0, jc1 = _candidate_range(centres[..., 0], ex0, (ex1 - ex0) / shape[1], shape[1],
                                mu_x, half_x, ox, sign, sig, ps)
    ic0, ic1 = _candidate_range(centres[..., 1], ey0, (ey1 - ey0) / shape[0], shape[0],
                                mu_y, half_y, oy, sign, sig, ps)
    ncand = np.maximum(jc1 - jc0 + 1, 0)
    if include is not None:  # the other micro-images reach no output pixel
        ncand = np.where(include, ncand, 0)
    xoff = (np.cumsum(ncand.ravel()) - ncand.ravel()).reshape(ncand.shape)
    # bands of output rows whose sums (float64, C + 1 or C + 2 per pixel) stay in a core's
    # L2 cache (~0.75 MiB); the result depends on neither this nor the thread count
    band_h = int(max(8, min(64, (3 << 18) // (8 * (C + 1 + want_var) * shape[1]))))
    threads = numba.get_num_threads()
    # a small render runs on this thread: waking the others costs more than it saves
    # on a busy machine (milliseconds per parallel loop)
    small = float((ncand * np.maximum(ic1 - ic0 + 1, 0)).sum()) < _SERIAL_PAIRS
    if small:
        numba.set_num_threads(1)
    try:
        gain, step, gmin = (_EMPTY1, 1.0, 0.0) if lens_gain is None else _gain_by_r2(*lens_gain)
        _blend_kernel_scatter(image, centres, bounds, ps, xs, ys, mu_x, mu_y, half_x, half_y, ox,
                              oy, sign, aperture, jc0, xoff, ncand, ic0, ic1, band_h,
                              1 if small else threads, out, wsum, var, gain, step, gmin)
    finally:
        if small:
            numba.set_num_threads(threads)
    return out, wsum, var


def project_blend(lf: LightField, patch_size, pov=(0.0, 0.0), out_height=None,
                  aperture: float = 1.0, return_weights: bool = False,
                  pixel_patch_size=None, return_variance: bool = False, lens_gain=None,
                  micro_images=None):
    """Render the X plane by integral projection and Gaussian blending.

    Implements thesis Eq. 19-28 (with SPEC §3's reading of Eq. 19-20).

    Parameters
    ----------
    lf : LightField
        The 4D view of the pre-processed image.
    patch_size : float or (L, K) array
        One patch size for all micro-images (SSPBe) or one per micro-image
        (DAPBe's patch-size map); fractional values are allowed.
    pov : (x, y)
        Point of view in micro-image samples (upright frame).
    out_height : int, optional
        Output height ``h'``; the width follows the X-plane aspect (Eq. 21).
        Default: the X plane's own resolution.
    aperture : float
        Effective aperture: the Gaussian spread in units of the patch size
        (``sigma = aperture * PS_k``; 1 = thesis Eq. 26).  Larger values blend
        more of each micro-image (shallower depth of field).
    return_weights : bool
        Also return the per-pixel weight sum ``w_t`` (Eq. 28); 0 = no sample.
    pixel_patch_size : (h', w') array, optional
        A patch size per *output* pixel instead of per micro-image: every
        output position X is rendered at its own depth (DBe's per-pixel
        projection, thesis §3.3.2); ``patch_size`` is then ignored.
    return_variance : bool
        Also return the weighted variance of the samples blended into each
        output pixel (mean over channels): the multi-view photo-consistency
        data term of a candidate depth (DBe, thesis §3.3.2).
    lens_gain : (table, step, gain_min), optional
        The lens-aperture model as a radial gain profile: ``table[i]`` is
        the relative gain at ``r = i * step`` sensor samples from the
        micro-image centre (linear in between; beyond the table = no
        light).  Samples count with weight ``w g`` and value ``v / g``;
        samples with ``g < gain_min`` are left out
        (:func:`holo2d.aperture.radial_gain`; docs/rpbe.md Eq. R4).  Left
        out, the kernel is exactly the thesis's Eq. 23-28.
    micro_images : (L, K) bool array, optional
        Blend only these micro-images (default all): a partial blend, whose
        weighted sums add to another's (RPBe's depth edges, docs/rpbe.md
        R6).  One patch size per micro-image only.

    Returns
    -------
    image : (h', w'[, C]) float32 array
    weights : (h', w') float32 array, only with ``return_weights``
    variance : (h', w') float32 array, only with ``return_variance``

    Examples
    --------
    >>> import numpy as np
    >>> from holo2d.camera import Camera, light_field
    >>> lf = light_field(np.full((40, 60), 0.25, np.float32), Camera(pitch_x=10))
    >>> img = project_blend(lf, 4.0, out_height=20)
    >>> img.shape, round(float(img.mean()), 4)
    ((20, 30), 0.25)
    """
    check_pov(lf, pov)
    aperture = float(aperture)
    if not (aperture > 0 and math.isfinite(aperture)):
        raise InputError(f"aperture must be positive, got {aperture}")
    shape = output_shape(lf, out_height)
    if pixel_patch_size is not None:
        ps_pix = np.ascontiguousarray(pixel_patch_size, dtype=np.float64)
        if ps_pix.shape != shape:
            raise InputError(f"pixel_patch_size must have the output shape {shape}, got {ps_pix.shape}")
        if not np.isfinite(ps_pix).all() or (ps_pix <= 0).any():
            raise InputError("patch sizes must be positive and finite")
        ps = np.ones(lf.grid_shape)
    else:
        ps_pix = np.zeros((0, 0))
        ps = _patch_array(lf, patch_size)
    if (lens_gain is not None or micro_images is not None) and pixel_patch_size is not None:
        raise InputError("lens_gain and micro_images need one patch size per micro-image")
    if micro_images is not None:
        micro_images = np.asarray(micro_images, bool)
        if micro_images.shape != lf.grid_shape:
            raise InputError(f"micro_images must be an {lf.grid_shape} mask, got "
                             f"{micro_images.shape}")
    if lens_gain is not None:
        table, step, gmin = lens_gain
        lens_gain = (np.ascontiguousarray(table, np.float64), float(step), float(gmin))
    out, wsum, var = _render(lf, ps, ps_pix, pov, shape, aperture, return_variance,
                             gather=pixel_patch_size is not None, lens_gain=lens_gain,
                             include=micro_images)
    result = out[..., 0] if lf.image.ndim == 2 else out
    if not (return_weights or return_variance):
        return result
    extra = (result,) + ((wsum,) if return_weights else ()) + ((var,) if return_variance else ())
    return extra
