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

The kernel is written as a gather: for an output position X the sample of
micro-image k that projects there is ``s = c_k + pov + (X - c_k) PS_k / mu``
(upright; ``c_k - pov - (X - c_k) PS_k / mu`` inverted), which is Eq. 20
inverted, so no scattered sample positions are ever stored.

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

__all__ = ["project_blend", "output_shape", "output_grid", "patch_centre_offset"]

_TRUNCATE = 3.0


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


def _check_pov(lf, pov):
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
def _blend_kernel(image, centres, bounds, ps, ps_pix, xs, ys, grid_origin, grid_inv,
                  mu_x, mu_y, half_x, half_y, pov_x, pov_y, sign, aperture, reach_k, reach_l,
                  out, wsum, var):
    H, W, C = image.shape
    L, K = ps.shape
    per_pixel = ps_pix.shape[0] > 0
    want_var = var.shape[0] > 0
    h = ys.shape[0]
    w = xs.shape[0]
    cut = _TRUNCATE * _TRUNCATE
    for i in numba.prange(h):
        Y = ys[i]
        for j in range(w):
            X = xs[j]
            # approximate grid index of X: inverse of c = origin + A @ (k, l)
            dx = X - grid_origin[0]
            dy = Y - grid_origin[1]
            kf = grid_inv[0, 0] * dx + grid_inv[0, 1] * dy
            lf_ = grid_inv[1, 0] * dx + grid_inv[1, 1] * dy
            acc0 = 0.0
            acc1 = 0.0
            acc2 = 0.0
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
                        if c == 0:
                            acc0 += wgt * val
                        elif c == 1:
                            acc1 += wgt * val
                        else:
                            acc2 += wgt * val
                    wt += wgt
            wsum[i, j] = wt
            if wt > 0:  # Eq. 27-28
                out[i, j, 0] = acc0 / wt
                if C > 1:
                    out[i, j, 1] = acc1 / wt
                if C > 2:
                    out[i, j, 2] = acc2 / wt
                if want_var:
                    m2 = acc0 * acc0 + acc1 * acc1 + acc2 * acc2
                    var[i, j] = max(0.0, (sq - m2 / wt) / (wt * C))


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


def project_blend(lf: LightField, patch_size, pov=(0.0, 0.0), out_height=None,
                  aperture: float = 1.0, return_weights: bool = False,
                  pixel_patch_size=None, return_variance: bool = False):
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
    _check_pov(lf, pov)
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
    xs, ys = output_grid(lf, shape)
    origin, A, Ainv = _grid_affine(lf)
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    mu_x, mu_y = lf.camera.mu
    ox, oy = patch_centre_offset(lf, pov)
    sign = -1.0 if lf.camera.inverted else 1.0
    # reach in grid units: |X - c_k| <= 3 sigma mu / PS = 3 aperture mu, plus slack for
    # the hex row shift and the rotation of the affine index estimate
    reach_l = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_y + 0.05
    reach_k = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_x + 0.05
    if lf.camera.grid == "hex":
        reach_k += 0.5
        reach_l += 0.5
    reach_k += abs(math.sin(math.radians(lf.camera.rotation))) * reach_l
    C = image.shape[-1]
    out = np.zeros(shape + (C,), np.float32)
    wsum = np.zeros(shape, np.float32)
    var = np.zeros(shape if return_variance else (0, 0), np.float32)
    _blend_kernel(image, np.ascontiguousarray(lf.centres), np.ascontiguousarray(lf.bounds), ps,
                  ps_pix, xs, ys, origin, Ainv, float(mu_x), float(mu_y),
                  lf.camera.pitch_x / 2, lf.camera.pitch_y / 2, float(ox), float(oy), sign,
                  aperture, reach_k, reach_l, out, wsum, var)
    result = out[..., 0] if lf.image.ndim == 2 else out
    if not (return_weights or return_variance):
        return result
    extra = (result,) + ((wsum,) if return_weights else ()) + ((var,) if return_variance else ())
    return extra


def project_blend_reference(lf: LightField, patch_size, pov=(0.0, 0.0), out_height=None,
                            aperture: float = 1.0) -> np.ndarray:
    """Straightforward NumPy scatter version of :func:`project_blend` (Eq. 19-28).

    Loops over micro-images and, for each, evaluates its bilinear samples at
    every output position its projection covers.  Kept as the baseline that
    the benchmarks compare against and as an independent check in the tests.
    """
    from holo2d.camera import _bilinear_gather

    _check_pov(lf, pov)
    ps = _patch_array(lf, patch_size)
    shape = output_shape(lf, out_height)
    xs, ys = output_grid(lf, shape)
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    C = image.shape[-1]
    L, K = lf.grid_shape
    mu_x, mu_y = lf.camera.mu
    hx, hy = lf.camera.pitch_x / 2, lf.camera.pitch_y / 2
    ox, oy = patch_centre_offset(lf, pov)
    sign = -1.0 if lf.camera.inverted else 1.0
    acc = np.zeros(shape + (C,), np.float64)
    wt = np.zeros(shape, np.float64)
    for l in range(L):
        for k in range(K):
            p = ps[l, k]
            cx, cy = lf.centres[l, k]
            sig = aperture * p
            jx = np.flatnonzero(np.abs(xs - cx) <= _TRUNCATE * sig * mu_x / p + 1e-9)
            iy = np.flatnonzero(np.abs(ys - cy) <= _TRUNCATE * sig * mu_y / p + 1e-9)
            if jx.size == 0 or iy.size == 0:
                continue
            du, dv = np.meshgrid(sign * (xs[jx] - cx) * p / mu_x, sign * (ys[iy] - cy) * p / mu_y)
            r2 = (du ** 2 + dv ** 2) / sig ** 2
            sx, sy = ox + du, oy + dv
            inside = (np.abs(sx) <= hx) & (np.abs(sy) <= hy) & (r2 <= _TRUNCATE ** 2)
            wgt = np.where(inside, np.exp(-0.5 * r2), 0.0)
            b = lf.bounds[:, l, k]
            vals = _bilinear_gather(image, cx + sx, cy + sy, (b[0], b[2]), (b[1], b[3]))
            acc[iy[:, None], jx[None, :]] += wgt[..., None] * vals
            wt[iy[:, None], jx[None, :]] += wgt
    out = np.where(wt[..., None] > 0, acc / np.maximum(wt, 1e-300)[..., None], 0.0)
    out = out.astype(np.float32)
    return out[..., 0] if lf.image.ndim == 2 else out
