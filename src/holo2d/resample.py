"""The 4D view's bilinear resampling, compiled (thesis §4.2.1; SPEC §2).

On a grid that is not aligned with the pixels (fractional, rotated or
hexagonal), :func:`holo2d.camera.light_field` resamples every micro-image
once at unit spacing around its centre.  :func:`micro_image_samples` does
that per micro-image, in parallel (the compiled core, ``holo2d._resample``),
with the arithmetic of
:func:`holo2d.camera.bilinear_gather` (float32 weights, samples clamped to
the micro-image's own cell), so the result is the same to the bit without
the NumPy version's full-size float64 position arrays.
"""
from __future__ import annotations

import numpy as np

from holo2d import _resample, threads

__all__ = ["micro_image_samples"]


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
    _resample.samples(img, np.ascontiguousarray(centres, np.float64),
                      np.ascontiguousarray(bounds, np.int64), du, dv, out, threads.num_threads())
    return out[..., 0] if gray else out
