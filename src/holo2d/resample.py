"""The 4D view's bilinear resampling, compiled (thesis §4.2.1; SPEC §2).

On a grid that is not aligned with the pixels (fractional, rotated or
hexagonal), :func:`holo2d.camera.light_field` resamples every micro-image
once at unit spacing around its centre.  :func:`micro_image_samples` does
that per micro-image, in parallel, with the arithmetic of
:func:`holo2d.camera.bilinear_gather` (float32 weights, samples clamped to
the micro-image's own cell), so the result is the same to the bit without
the NumPy version's full-size float64 position arrays.
"""
from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["micro_image_samples"]


@numba.njit(parallel=True, cache=True)
def _samples_kernel(image, centres, bounds, du, dv, out):
    L, K = centres.shape[0], centres.shape[1]
    C = image.shape[2]
    one = np.float32(1.0)
    for lk in numba.prange(L * K):
        l = lk // K
        k = lk % K
        xlo, xhi, ylo, yhi = bounds[0, l, k], bounds[1, l, k], bounds[2, l, k], bounds[3, l, k]
        for v in range(dv.shape[0]):
            fy = (centres[l, k, 1] + dv[v]) - 0.5
            y0 = int(math.floor(fy))
            ay = np.float32(fy - y0)
            y1 = min(max(y0 + 1, ylo), yhi)
            y0 = min(max(y0, ylo), yhi)
            for u in range(du.shape[0]):
                fx = (centres[l, k, 0] + du[u]) - 0.5
                x0 = int(math.floor(fx))
                ax = np.float32(fx - x0)
                x1 = min(max(x0 + 1, xlo), xhi)
                x0 = min(max(x0, xlo), xhi)
                for c in range(C):
                    top = image[y0, x0, c] * (one - ax) + image[y0, x1, c] * ax
                    bottom = image[y1, x0, c] * (one - ax) + image[y1, x1, c] * ax
                    out[l, k, v, u, c] = top * (one - ay) + bottom * ay


def micro_image_samples(image: np.ndarray, centres: np.ndarray, bounds: np.ndarray, du, dv):
    """Bilinear samples at ``c_kl + (du, dv)`` of every micro-image, ``(L, K, V, U[, C])``.

    Parameters
    ----------
    image : (H, W[, C]) float32 array
    centres : (L, K, 2) float64 array
    bounds : (4, L, K) int array
        ``x_lo, x_hi, y_lo, y_hi`` of each micro-image's cell
        (:func:`holo2d.camera.cell_bounds`).
    du, dv : (U,) and (V,) arrays
        Sensor offsets from the centre.
    """
    gray = image.ndim == 2
    img = np.ascontiguousarray(image[..., None] if gray else image, np.float32)
    L, K = centres.shape[:2]
    du = np.ascontiguousarray(du, np.float64)
    dv = np.ascontiguousarray(dv, np.float64)
    out = np.empty((L, K, dv.size, du.size, img.shape[2]), np.float32)
    _samples_kernel(img, np.ascontiguousarray(centres, np.float64),
                    np.ascontiguousarray(bounds, np.int64), du, dv, out)
    return out[..., 0] if gray else out
