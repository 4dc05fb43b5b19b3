"""Compiled kernels of the synthetic camera: raw rendering and ground-truth compositing.

The layers of a :class:`~holo2d.synth.Scene` are packed into flat buffers so
that one compiled signature serves every scene:

``lf[i] = (origin_x, origin_y, scale, M)`` (float64) and
``li[i] = (tex_offset, tex_h, tex_w, alpha_offset, m_offset, class_offset)``
(int64), with ``alpha_offset = -1`` for an opaque layer and ``m_offset = -1``
for a layer of constant patch size ``M``; ``cbuf`` holds per-layer
``(h + 1, w + 1)`` uint8 classes of the bilinear alpha cells.  Texture coordinates are ``t = (X - origin) / scale``
with texel centres at ``i + 0.5`` (SPEC §1); lookups are bilinear and clamp at
the texture's border.

The camera is ``cam = (offset_x, offset_y, pitch_x, pitch_y, cos, sin, hex,
y_scale, mu_x, mu_y, sign)`` with ``sign = +1`` upright and ``-1`` inverted.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# fixed-point iterations for layers whose patch size varies over X
_MAX_ITER = 16
_TOL = 1e-6


@njit(cache=True, inline="always")
def _bilinear_taps(h, w, tx, ty):
    """The 4 taps (clamped to the ``h x w`` grid) and weights of bilinear sampling at t.

    Pixel centres are at half-integers (SPEC §1): t = (0.5, 0.5) is pixel (0, 0).
    """
    fx = tx - 0.5
    fy = ty - 0.5
    x0 = math.floor(fx)
    y0 = math.floor(fy)
    ix0 = min(max(int(x0), 0), w - 1)
    ix1 = min(max(int(x0) + 1, 0), w - 1)
    iy0 = min(max(int(y0), 0), h - 1)
    iy1 = min(max(int(y0) + 1, 0), h - 1)
    return ix0, ix1, iy0, iy1, fx - x0, fy - y0


@njit(cache=True, inline="always")
def _bilinear1(buf, off, h, w, tx, ty):
    ix0, ix1, iy0, iy1, ax, ay = _bilinear_taps(h, w, tx, ty)
    r0 = off + iy0 * w
    r1 = off + iy1 * w
    top = buf[r0 + ix0] * (1.0 - ax) + buf[r0 + ix1] * ax
    bot = buf[r1 + ix0] * (1.0 - ax) + buf[r1 + ix1] * ax
    return top * (1.0 - ay) + bot * ay


@njit(cache=True, inline="always")
def _accumulate(buf, off, h, w, nc, tx, ty, wgt, acc):
    ix0, ix1, iy0, iy1, ax, ay = _bilinear_taps(h, w, tx, ty)
    w00 = wgt * (1.0 - ax) * (1.0 - ay)
    w01 = wgt * ax * (1.0 - ay)
    w10 = wgt * (1.0 - ax) * ay
    w11 = wgt * ax * ay
    p00 = off + (iy0 * w + ix0) * nc
    p01 = off + (iy0 * w + ix1) * nc
    p10 = off + (iy1 * w + ix0) * nc
    p11 = off + (iy1 * w + ix1) * nc
    for c in range(nc):
        acc[c] += w00 * buf[p00 + c] + w01 * buf[p01 + c] + w10 * buf[p10 + c] + w11 * buf[p11 + c]


@njit(cache=True, inline="always")
def _m_at(i, x, y, lf, li, mbuf):
    if li[i, 4] < 0:
        return lf[i, 3]
    return _bilinear1(mbuf, li[i, 4], li[i, 1], li[i, 2],
                      (x - lf[i, 0]) / lf[i, 2], (y - lf[i, 1]) / lf[i, 2])


@njit(cache=True, inline="always")
def _covered(i, tx, ty, li, abuf, cbuf):
    """Layer i covers texture position t: bilinear alpha >= 0.5.

    ``cbuf`` classifies every bilinear cell (its 4 taps all >= 0.5: 1, all
    < 0.5: 0, else 2), so the interpolation is only done on mask edges.
    """
    off = li[i, 3]
    if off < 0:
        return True
    h = li[i, 1]
    w = li[i, 2]
    fx = tx - 0.5
    fy = ty - 0.5
    x0 = min(max(math.floor(fx), -1.0), w - 1.0)
    y0 = min(max(math.floor(fy), -1.0), h - 1.0)
    cls = cbuf[li[i, 5] + (int(y0) + 1) * (w + 1) + int(x0) + 1]
    if cls == 1:
        return True
    if cls == 0:
        return False
    return _bilinear1(abuf, off, h, w, tx, ty) >= 0.5


@njit(cache=True, inline="always")
def _m_grad(i, x, y, lf, li, mbuf):
    """Bilinear M of layer i at X and its gradient (per X pixel)."""
    off = li[i, 4]
    h = li[i, 1]
    w = li[i, 2]
    sc = lf[i, 2]
    ix0, ix1, iy0, iy1, ax, ay = _bilinear_taps(h, w, (x - lf[i, 0]) / sc, (y - lf[i, 1]) / sc)
    v00 = mbuf[off + iy0 * w + ix0]
    v01 = mbuf[off + iy0 * w + ix1]
    v10 = mbuf[off + iy1 * w + ix0]
    v11 = mbuf[off + iy1 * w + ix1]
    top = v00 * (1.0 - ax) + v01 * ax
    bot = v10 * (1.0 - ax) + v11 * ax
    gx = ((v01 - v00) * (1.0 - ay) + (v11 - v10) * ay) / sc
    gy = (bot - top) / sc
    return top * (1.0 - ay) + bot * ay, gx, gy


@njit(cache=True, inline="always")
def _solve_m(i, bx, by, qx, qy, lf, li, mbuf, m0):
    """Patch size M of layer i at X = b + q / M.

    Constant layers return their M.  Where M varies, ``M = m(b + q / M)`` is
    solved by Newton's method on ``g(M) = M - m(b + q / M)``, with
    ``g'(M) = 1 + grad(m) . q / M^2`` (exact for the bilinear map inside a
    texel), starting from ``m0`` (the previous sample's solution) or, when
    ``m0 <= 0``, from ``m(b)``.
    """
    if li[i, 4] < 0:
        return lf[i, 3]
    m = m0 if m0 > 0 else _m_at(i, bx, by, lf, li, mbuf)
    for _ in range(_MAX_ITER):
        v, gx, gy = _m_grad(i, bx + qx / m, by + qy / m, lf, li, mbuf)
        r = m - v
        if abs(r) < _TOL:
            return m
        d = 1.0 + (gx * qx + gy * qy) / (m * m)
        mn = m - (r / d if d > 0.1 else r)
        if mn < 0.5 * m:  # stay positive: damp far steps
            mn = 0.5 * m
        m = mn
    return m


@njit(cache=True, inline="always")
def _colour(hx, hy, cam, ncolour):
    """Sub-lattice of the cell centred at grid position (hx, hy) (the cell centre minus
    the offset, rotated into grid axes): :func:`holo2d.camera.lens_colour`."""
    l = int(math.floor(hy / cam[3] + 0.5))
    shift = 0.5 * cam[2] if (cam[6] != 0.0 and (l & 1) == 1) else 0.0
    k = int(math.floor((hx - shift) / cam[2] + 0.5))
    if cam[6] != 0.0:
        return (k + 2 * (l & 1)) % ncolour
    return (k + (ncolour - 1) * l) % ncolour


@njit(cache=True, inline="always")
def _cell(sx, sy, cam):
    """Centre (cx, cy) of the cell holding s, and s - c in grid coordinates."""
    rx = sx - cam[0]
    ry = sy - cam[1]
    px = cam[2]
    py = cam[3]
    ct = cam[4]
    st = cam[5]
    gx = ct * rx + st * ry
    gy = -st * rx + ct * ry
    if cam[6] == 0.0:
        hx = math.floor(gx / px + 0.5) * px
        hy = math.floor(gy / py + 0.5) * py
    else:
        l0 = math.floor(gy / py)
        best = np.inf
        hx = 0.0
        hy = 0.0
        for dl in range(2):
            l = l0 + dl
            shift = 0.5 * px if (int(l) & 1) == 1 else 0.0
            kx = math.floor((gx - shift) / px + 0.5) * px + shift
            ddx = gx - kx
            ddy = (gy - l * py) * cam[7]
            d2 = ddx * ddx + ddy * ddy
            if d2 < best:
                best = d2
                hx = kx
                hy = l * py
    cx = cam[0] + ct * hx - st * hy
    cy = cam[1] + st * hx + ct * hy
    return cx, cy, gx - hx, gy - hy


@njit(cache=True, inline="always")
def _shade(cx, cy, dx, dy, cam, lf, li, tex, abuf, cbuf, mbuf, nc, wgt, acc, warm, kx, ky, jx, jy, ttx, tty):
    """Add ``wgt`` x the front-most covered layer seen by sensor offset d from c.

    ``kx[i], ky[i] = sign * mu / (M_i * scale_i)`` for constant layers (texels
    per sensor sample).  ``jx >= 0``: square unrotated grid, the texture
    coordinates of constant layers come from the per-axis tables
    ``ttx[i, jx], tty[i, jy]``.  ``warm[i]`` carries layer i's last solved M
    along a row (the start guess for continuous-depth layers).
    """
    qx = cam[10] * dx * cam[8]
    qy = cam[10] * dy * cam[9]
    for i in range(lf.shape[0]):
        if li[i, 4] < 0:
            if jx >= 0:
                tx = ttx[i, jx]
                ty = tty[i, jy]
            else:
                isc = 1.0 / lf[i, 2]
                tx = (cx - lf[i, 0]) * isc + dx * kx[i]
                ty = (cy - lf[i, 1]) * isc + dy * ky[i]
        else:
            m = _solve_m(i, cx, cy, qx, qy, lf, li, mbuf, warm[i])
            warm[i] = m
            isc = 1.0 / lf[i, 2]
            tx = (cx + qx / m - lf[i, 0]) * isc
            ty = (cy + qy / m - lf[i, 1]) * isc
        if not _covered(i, tx, ty, li, abuf, cbuf):
            continue
        _accumulate(tex, li[i, 0], li[i, 1], li[i, 2], nc, tx, ty, wgt, acc)
        return


@njit(cache=True)
def _axis_table(n, start, ss, off, pitch):
    """Cell centre and offset of every sub-sample along one axis (square, unrotated grid)."""
    c = np.empty(n * ss)
    d = np.empty(n * ss)
    for j in range(n * ss):
        s = start + (j + 0.5) / ss
        cc = off + math.floor((s - off) / pitch + 0.5) * pitch
        c[j] = cc
        d[j] = s - cc
    return c, d


# no fast-math: it let LLVM reassociate the sample sums and fuse multiply-adds as each CPU's
# vector units suit, so the same scene could render to other bytes on another machine (or
# from another compile); SPEC §6 asks for the same output from the same input.  It costs
# about a fifth more time on hexagonal grids.
@njit(cache=True, parallel=True)
def render_kernel(out, x0, y0, ss, cam, lf, li, tex, abuf, cbuf, mbuf, vig, aper, ax, ay,
                  colour=-1, ncolour=1):
    """Render the sensor image ``out[r, c, :]`` (pixel (c, r) spans x0 + c .. x0 + c + 1).

    ``colour >= 0``: only the sub-samples of cells of that sub-lattice (of
    ``ncolour``, :func:`holo2d.camera.lens_colour`) are shaded, the others add
    nothing, so one render per lens type sums to the multi-focus image.

    ``ss x ss`` samples per pixel on a regular sub-grid (box filter of the
    pixel area); ``vig`` and ``aper`` weight a sample by its normalised radius
    ``rho^2 = (g_x / ax)^2 + (g_y / ay)^2`` in grid coordinates.  On square
    unrotated grids the cell of each sub-sample, and the texture coordinates
    of constant-M layers, separate into per-axis tables.
    """
    nh, nw, nc = out.shape
    nl = lf.shape[0]
    inv = 1.0 / (ss * ss)
    aper2 = aper * aper
    shaped = aper > 0.0 or vig > 0.0
    kx = np.zeros(nl)
    ky = np.zeros(nl)
    for i in range(nl):
        if li[i, 4] < 0:
            kx[i] = cam[10] * cam[8] / (lf[i, 3] * lf[i, 2])
            ky[i] = cam[10] * cam[9] / (lf[i, 3] * lf[i, 2])
    aligned = cam[6] == 0.0 and cam[5] == 0.0 and cam[4] == 1.0
    tcx, tdx = _axis_table(nw, x0, ss, cam[0], cam[2])
    tcy, tdy = _axis_table(nh, y0, ss, cam[1], cam[3])
    ttx = np.empty((nl, nw * ss))
    tty = np.empty((nl, nh * ss))
    for i in range(nl):
        for j in range(nw * ss):
            ttx[i, j] = (tcx[j] - lf[i, 0]) / lf[i, 2] + tdx[j] * kx[i]
        for j in range(nh * ss):
            tty[i, j] = (tcy[j] - lf[i, 1]) / lf[i, 2] + tdy[j] * ky[i]
    for r in prange(nh):
        acc = np.zeros(nc)
        warm = np.zeros(nl)
        for col in range(nw):
            for c in range(nc):
                acc[c] = 0.0
            for b in range(ss):
                sy = y0 + r + (b + 0.5) / ss
                jy = r * ss + b
                for a in range(ss):
                    jx = -1
                    if aligned:
                        jx = col * ss + a
                        cx = tcx[jx]
                        gdx = tdx[jx]
                        cy = tcy[jy]
                        gdy = tdy[jy]
                        dx = gdx
                        dy = gdy
                    else:
                        sx = x0 + col + (a + 0.5) / ss
                        cx, cy, gdx, gdy = _cell(sx, sy, cam)
                        dx = sx - cx
                        dy = sy - cy
                    wgt = inv
                    if colour >= 0:
                        ex = cx - cam[0]
                        ey = cy - cam[1]
                        if _colour(cam[4] * ex + cam[5] * ey, -cam[5] * ex + cam[4] * ey,
                                   cam, ncolour) != colour:
                            continue
                    if shaped:
                        rho2 = (gdx / ax) ** 2 + (gdy / ay) ** 2
                        if aper > 0.0 and rho2 > aper2:
                            continue
                        if vig > 0.0:
                            wgt = inv * max(0.0, 1.0 - vig * rho2)
                            if wgt == 0.0:
                                continue
                    _shade(cx, cy, dx, dy, cam, lf, li, tex, abuf, cbuf, mbuf, nc, wgt, acc, warm,
                           kx, ky, jx, jy, ttx, tty)
            for c in range(nc):
                out[r, col, c] = acc[c]


@njit(cache=True, inline="always")
def _composite(x, y, povx, povy, mux, muy, lf, li, tex, abuf, cbuf, mbuf, nc, acc):
    """GT at X: first covered layer of T_i(X + pov * mu / M_i) (SPEC §4)."""
    qx = povx * mux
    qy = povy * muy
    for i in range(lf.shape[0]):
        m = _solve_m(i, x, y, qx, qy, lf, li, mbuf, 0.0)
        px = x + qx / m
        py = y + qy / m
        tx = (px - lf[i, 0]) / lf[i, 2]
        ty = (py - lf[i, 1]) / lf[i, 2]
        if not _covered(i, tx, ty, li, abuf, cbuf):
            continue
        _accumulate(tex, li[i, 0], li[i, 1], li[i, 2], nc, tx, ty, 1.0, acc)
        return m, i
    return np.nan, -1


@njit(cache=True, parallel=True)
def composite_grid(vals, mvals, layer, x0, y0, povx, povy, mux, muy, lf, li, tex, abuf, cbuf, mbuf):
    """Ground truth at the pixel centres ``(x0 + c + .5, y0 + r + .5)``.

    ``mvals`` and ``layer`` (M and layer index per pixel) are filled when they
    have the shape of ``vals[..., 0]``, and ignored otherwise.
    """
    nh, nw, nc = vals.shape
    maps = mvals.shape[0] == nh and mvals.shape[1] == nw
    for r in prange(nh):
        acc = np.zeros(nc)
        y = y0 + r + 0.5
        for col in range(nw):
            for c in range(nc):
                acc[c] = 0.0
            m, i = _composite(x0 + col + 0.5, y, povx, povy, mux, muy, lf, li, tex, abuf, cbuf, mbuf, nc, acc)
            for c in range(nc):
                vals[r, col, c] = acc[c]
            if maps:
                mvals[r, col] = m
                layer[r, col] = i


@njit(cache=True)
def composite_points(xs, ys, povx, povy, mux, muy, lf, li, tex, abuf, cbuf, mbuf, nc):
    """Ground-truth patch size and layer index at arbitrary X points."""
    n = xs.shape[0]
    mvals = np.empty(n)
    layer = np.empty(n, dtype=np.int64)
    acc = np.zeros(nc)
    for j in range(n):
        m, i = _composite(xs[j], ys[j], povx, povy, mux, muy, lf, li, tex, abuf, cbuf, mbuf, nc, acc)
        mvals[j] = m
        layer[j] = i
    return mvals, layer
