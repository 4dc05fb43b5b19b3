"""Test-only reference code: the first, straightforward NumPy versions of the NCC search and the blend.

:func:`similarity_map_reference` is the patch-size chain (thesis §4.2.2) and
:func:`project_blend_reference` the projection and blending (Eq. 19-28).

Kept as an executable specification: the tests check the compiled
:func:`holo2d.patches.similarity_map` against it, and the benchmark
(``benchmarks/bench_dapbe.py``) reports the speed-up over it.  It computes
the luminance of every sample, then for every lookup ``r`` and disparity ``q``
gathers the template and search patches of all micro-images at once and
evaluates Eq. 9-11 literally (means, ``n - 1`` standard deviations).
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField, bilinear_gather
from holo2d.patches.similarity import FLAT_STD, luminance, lookup_geometry, neighbours
from holo2d.render.projection import (_TRUNCATE, _patch_array, check_pov, output_grid,
                                      output_shape, patch_centre_offset)

__all__ = ["similarity_map_reference", "project_blend_reference"]


def similarity_map_reference(lf: LightField, pov=(0.0, 0.0), template_sizes=None) -> np.ndarray:
    """Same result as :func:`holo2d.patches.similarity_map`, in plain NumPy."""
    geo = lookup_geometry(lf, pov, template_sizes)
    gray = luminance(lf).astype(np.float64)
    nbr = neighbours(lf)
    L, K = lf.grid_shape
    R, Q = geo.valid.shape
    n_s = len(geo.sizes)
    out = np.full((L, K, R, Q), np.nan)
    for r in range(R):
        a = r // n_s
        u0, v0, p = (int(x) for x in geo.template[r])
        n = p * p
        tpl = gray[:, :, v0:v0 + p, u0:u0 + p].reshape(L, K, n)
        sig_t = tpl.std(axis=-1, ddof=1)                        # Eq. 11
        tpl0 = tpl - tpl.mean(axis=-1, keepdims=True)           # Eq. 10
        has = nbr[:, :, a, 0] >= 0
        ln = np.where(has, nbr[:, :, a, 0], 0)
        kn = np.where(has, nbr[:, :, a, 1], 0)
        for q in range(Q):
            if not geo.valid[r, q]:
                continue
            bu, bv = geo.shift_int[r, q]
            fu, fv = geo.shift_frac[r, q]
            su, sv = u0 + bu, v0 + bv

            def patch(du, dv):
                return gray[ln, kn, sv + dv:sv + dv + p, su + du:su + du + p]

            srch = (1 - fu) * (1 - fv) * patch(0, 0)
            if fu > 0:
                srch = srch + fu * (1 - fv) * patch(1, 0)
            if fv > 0:
                srch = srch + (1 - fu) * fv * patch(0, 1)
            if fu > 0 and fv > 0:
                srch = srch + fu * fv * patch(1, 1)
            srch = srch.reshape(L, K, n)
            sig_s = srch.std(axis=-1, ddof=1)
            cov = (tpl0 * (srch - srch.mean(axis=-1, keepdims=True))).sum(axis=-1) / n
            with np.errstate(invalid="ignore", divide="ignore"):
                val = cov / (sig_t * sig_s)                     # Eq. 9
            val = np.where(sig_s < FLAT_STD, 0.0, val)
            val = np.where((sig_t < FLAT_STD) | ~has, np.nan, val)
            out[:, :, r, q] = val
    return out.astype(np.float32)


def project_blend_reference(lf: LightField, patch_size, pov=(0.0, 0.0), out_height=None,
                            aperture: float = 1.0) -> np.ndarray:
    """Straightforward NumPy scatter version of :func:`project_blend` (Eq. 19-28).

    Loops over micro-images and, for each, evaluates its bilinear samples at
    every output position its projection covers.  Kept as the baseline that
    the benchmarks compare against and as an independent check in the tests.
    """
    check_pov(lf, pov)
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
            vals = bilinear_gather(image, cx + sx, cy + sy, (b[0], b[2]), (b[1], b[3]))
            acc[iy[:, None], jx[None, :]] += wgt[..., None] * vals
            wt[iy[:, None], jx[None, :]] += wgt
    out = np.where(wt[..., None] > 0, acc / np.maximum(wt, 1e-300)[..., None], 0.0)
    out = out.astype(np.float32)
    return out[..., 0] if lf.image.ndim == 2 else out
