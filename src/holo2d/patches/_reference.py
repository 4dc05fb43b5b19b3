"""The first, straightforward NumPy version of the patch-size chain (thesis §4.2.2).

Kept as an executable specification: the tests check the compiled
:func:`holo2d.patches.similarity_map` against it, and the benchmark
(``benchmarks/bench_dapbe.py``) reports the speed-up over it.  It computes
the luminance of every sample, then for every lookup ``r`` and disparity ``q``
gathers the template and search patches of all micro-images at once and
evaluates Eq. 9-11 literally (means, ``n - 1`` standard deviations).
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField
from holo2d.patches.similarity import FLAT_STD, luminance, lookup_geometry, neighbours

__all__ = ["similarity_map_reference"]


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
