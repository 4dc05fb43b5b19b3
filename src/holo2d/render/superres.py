"""Super-resolved all-in-focus rendering: every micro-image sample that sees a point, fused.

RPBe (:mod:`holo2d.render.rpbe`) renders each output pixel from the few
micro-images that see it near their centre, each sample bilinearly
interpolated: at full size a patch of ``P`` samples is magnified by
``mu / P`` (2.5-8x), so fine texture is lost.  Yet a point of patch size
``P`` is seen by about ``0.9 (mu / P)^2`` micro-images, each at its own
sub-pixel phase (docs/superres.md).  This module fuses them, as
multi-frame super-resolution does (Georgiev & Lumsdaine, "Superresolution
with the focused plenoptic camera"):

1. **Depth.**  RPBe's sub-pixel, regularised patch-size map (docs/rpbe.md
   R1-R3).  A micro-image on a depth edge (R6) gives its samples at both
   candidate sizes, ``PS-`` and ``PS+``; the robust weight (step 3) keeps,
   sample by sample, the size its neighbours agree with.
2. **Samples at their exact virtual-image positions** (SPEC §3):
   ``X = c_k + sign (s - c_k - off) mu / P_k`` with the sub-pixel ``P_k``,
   weighted by the Gaussian of their distance to the patch centre
   (``sigma = SPREAD P_k``: every micro-image that sees the point, the
   nearer to its centre the more) and by the lens gain, vignetting
   corrected and the dark gaps left out, as RPBe's R4.
3. **A robust weight.**  Each sample's distance ``d`` (luma) to the RPBe
   image seen through its footprint gives it ``1 / (1 + d^2 / TAU^2)``:
   samples of an occluded layer, or at the wrong one of an edge's two
   sizes, fall out.
4. **The inverse problem.**  A sensor pixel integrates the virtual image
   over its footprint, a square of ``mu / P_k`` X pixels (the sampling
   PSF).  The image ``x`` minimises

       sum_i w_i (A_i x - y_i)^2 + LAM |grad x|^2 + ANCHOR |x - x_RPBe|^2,

   solved by :data:`ITERS` steps of Jacobi-preconditioned conjugate
   gradients from the RPBe image, on luma (the chroma of RPBe is kept and
   the luma change added to every channel).  ``A`` and ``A^T`` are the
   compiled :func:`holo2d.render._superres.box_normal` through the
   image's summed-area table.

The constants were set on one random scene (seed 11, hex, pitch 32); the
benchmark (benchmarks/bench_superres.py) uses other seeds and cameras.
"""
from __future__ import annotations

import numpy as np
from scipy import ndimage

from holo2d.camera import LightField
from holo2d.methods import register
from holo2d.render import _superres
from holo2d.render.projection import _gain_by_r2, patch_centre_offset

__all__ = ["superres", "SuperresResult", "samples", "box_operator", "solve",
           "SPREAD", "TAU", "LAM", "ANCHOR", "ITERS"]

#: the samples' Gaussian weight around the patch centre, in units of the patch size
SPREAD = 1.0
#: the robust weight's scale (luma, [0, 1] units)
TAU = 0.05
#: weight of the gradient penalty
LAM = 0.01
#: weight of the pull towards the RPBe image (holds pixels no sample constrains)
ANCHOR = 0.01
#: conjugate-gradient steps (on the tuning scene: 2 / 4 / 8 / 16 steps gave 23.84 / 23.96 / 23.99 /
#: 24.00 dB; each step costs about one RPBe)
ITERS = 4
#: Rec. 601 luma
LUMA = np.array([0.299, 0.587, 0.114])


class SuperresResult:
    """A super-resolved extraction: ``image``, RPBe's ``rpbe`` result and ``patch_map``."""

    def __init__(self, image, rpbe_result, n_samples):
        self.image = image
        self.rpbe = rpbe_result
        self.patch_map = rpbe_result.patch_map
        self.n_samples = n_samples


def _items(ps, lo, hi, on_edge):
    """``(l, k, P)`` of every micro-image, the depth-edge ones twice (at PS- and PS+)."""
    L, K = ps.shape
    ll, kk = np.mgrid[:L, :K]
    off = ~on_edge
    item_l = np.concatenate([ll[off], ll[on_edge], ll[on_edge]])
    item_k = np.concatenate([kk[off], kk[on_edge], kk[on_edge]])
    item_p = np.concatenate([ps[off], lo[on_edge], hi[on_edge]])
    return (np.ascontiguousarray(item_l, np.int64), np.ascontiguousarray(item_k, np.int64),
            np.ascontiguousarray(item_p, np.float64))


def samples(lf: LightField, items, pov, shape, lens_gain=None, spread: float = SPREAD,
            truncate: float = 3.0):
    """Every sample of the listed micro-images at its virtual-image position (SPEC §3).

    Parameters
    ----------
    lf : LightField
    items : (l, k, P) int, int, float arrays
        The micro-images and the patch size to place each at (one may be
        listed twice, at two sizes).
    pov : (x, y)
    shape : (h', w')
        The output grid over the X-plane extent (thesis Eq. 21-22).
    lens_gain : (table, step, gain_min), optional
        As :func:`holo2d.render.projection.project_blend`.
    spread, truncate : float
        Gaussian weight of the distance to the patch centre, ``sigma =
        spread P``, cut at ``truncate sigma``.

    Returns
    -------
    pos : (n, 5) float32 array
        ``(u, v, hx, hy, w)``: position in output pixels (pixel ``j`` covers
        ``[j, j + 1)``), half sides of the footprint, weight; sorted by row
        and column (the operator's passes then stay in cache).
    val : (n, C) float32 array
        The vignetting-corrected values.
    item : (n,) int64 array
        The item each sample came from.
    """
    item_l, item_k, item_p = items
    h, w = shape
    x0, y0, x1, y1 = lf.extent
    sx, sy = (x1 - x0) / w, (y1 - y0) / h
    mu_x, mu_y = (float(m) for m in lf.camera.mu)
    ox, oy = (float(o) for o in patch_centre_offset(lf, pov))
    sign = -1.0 if lf.camera.inverted else 1.0
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    image = np.ascontiguousarray(image, np.float32)
    b = np.ascontiguousarray(lf.bounds, np.int64)
    n = int(((b[1] - b[0] + 1) * (b[3] - b[2] + 1))[item_l, item_k].sum())
    gain, gstep, gmin = (np.zeros(0), 1.0, 0.0) if lens_gain is None else _gain_by_r2(*lens_gain)
    pos = np.empty((n, 5), np.float32)
    val = np.empty((n, image.shape[-1]), np.float32)
    item = np.empty(n, np.int64)
    m = _superres.collect_samples(image, np.ascontiguousarray(lf.centres), b, item_l, item_k,
                                  item_p, x0, y0, sx, sy, mu_x, mu_y, ox, oy, sign, float(spread),
                                  float(truncate), gain, gstep, gmin, pos, val, item)
    key = (np.clip(np.floor(pos[:m, 1]), -1, h).astype(np.int64) * (w + 2)
           + np.clip(np.floor(pos[:m, 0]), -1, w).astype(np.int64))
    order = np.argsort(key, kind="stable")
    return pos[order], val[order], item[order]


def _sat(x):
    """Summed-area table ``(h + 1, w + 1, C)`` of ``x`` (float64)."""
    h, w, C = x.shape
    s = np.zeros((h + 1, w + 1, C))
    np.cumsum(x, 0, out=s[1:, 1:])
    np.cumsum(s[1:, 1:], 1, out=s[1:, 1:])
    return s


def _adjoint_sums(G):
    """``A^T r`` from the corner terms: sums over ``i' > i, j' > j`` (the SAT's adjoint)."""
    g = np.cumsum(np.cumsum(G[::-1, ::-1], 0), 1)[::-1, ::-1]
    return g[1:, 1:]


def box_operator(x, pos, wts, target=None, want_resid=False):
    """``A^T W (A x - target)`` and, optionally, ``A x - target`` per sample.

    ``A`` is the sampling model (module docstring, step 4): sample ``i``
    sees the mean of the pixel-constant image ``x`` (h', w', C) over its
    footprint ``pos[i]``.  ``target`` omitted: ``A^T W A x``.
    """
    h, w, C = x.shape
    G = np.zeros((h + 1, w + 1, C))
    resid = np.zeros((pos.shape[0] if want_resid else 0, C))
    tgt = np.zeros((0, C), np.float32) if target is None else np.ascontiguousarray(target, np.float32)
    _superres.box_normal(_sat(x), pos, np.ascontiguousarray(wts, np.float32), tgt, G, resid)
    return _adjoint_sums(G), resid


def solve(x0, pos, val, lam: float = LAM, anchor: float = ANCHOR, tau: float = TAU,
          iters: int = ITERS, luma: bool = True):
    """The regularised inverse problem of the module docstring (step 3-4), from ``x0``.

    Parameters
    ----------
    x0 : (h', w'[, 3]) array
        The start and anchor (the RPBe image).
    pos, val : arrays
        From :func:`samples`.
    lam, anchor, tau : float
        Gradient penalty, pull towards ``x0``, robust scale (``tau <= 0``:
        no robust weight).
    iters : int
        Preconditioned conjugate-gradient steps.
    luma : bool
        Solve on luma and add its change to every channel (RGB only).

    Returns
    -------
    (h', w'[, 3]) float64 array
    """
    x0 = np.asarray(x0, np.float64)
    gray = x0.ndim == 2
    base = x0[..., None] if gray else x0
    x_start = base
    if luma and base.shape[-1] == 3:
        x_start = (base @ LUMA)[..., None]
        val = (np.asarray(val, np.float64) @ LUMA)[:, None]
    wts = pos[:, 4]
    g, resid = box_operator(x_start, pos, wts, val, want_resid=True)
    if tau > 0:
        wts = wts / (1.0 + (resid ** 2).mean(1) / tau ** 2)
        g, _ = box_operator(x_start, pos, wts, val)
    # Jacobi preconditioner: diag(A^T W A) ~ sum_i w_i overlap / area^2, plus the penalties'
    area = (4.0 * pos[:, 2] * pos[:, 3]).astype(np.float64)
    d, _ = box_operator(np.zeros_like(x_start), pos, wts, -(1.0 / area)[:, None])
    dinv = 1.0 / (np.maximum(d, 0.0) + 4.0 * lam + anchor)

    def normal(p):
        a, _ = box_operator(p, pos, wts)
        return a - lam * ndimage.laplace(p, mode="reflect") + anchor * p

    x = x_start.copy()
    r = -(g - lam * ndimage.laplace(x_start, mode="reflect"))
    z = r * dinv
    p = z.copy()
    rz = float((r * z).sum())
    for _ in range(int(iters)):
        if rz <= 0:
            break
        ap = normal(p)
        pap = float((p * ap).sum())
        if pap <= 0:
            break
        alpha = rz / pap
        x += alpha * p
        r -= alpha * ap
        z = r * dinv
        rz_new = float((r * z).sum())
        p = z + (rz_new / rz) * p
        rz = rz_new
    if x.shape[-1] != base.shape[-1]:
        x = base + (x - x_start)
    return x[..., 0] if gray else x


@register("superres", has_patch_map=True,
          description="super-resolved all in focus: every micro-image sample that sees a point, "
                      "at its sub-pixel position, fused by a regularised inverse problem (slower)")
def superres(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
             spread: float = SPREAD, tau: float = TAU, lam: float = LAM, anchor: float = ANCHOR,
             iters: int = ITERS, patch_map=None):
    """Super-resolved all-in-focus image (module docstring; docs/superres.md).

    Parameters
    ----------
    lf : LightField
    pov : (x, y)
        Point of view in micro-image samples (upright frame, SPEC §3).
    out_height : int, optional
        Output height; default the X plane's resolution (the limit the
        samples support, docs/superres.md).
    return_intermediates : bool
        Return a :class:`SuperresResult`.
    spread, tau, lam, anchor, iters
        :data:`SPREAD`, :data:`TAU`, :data:`LAM`, :data:`ANCHOR`, :data:`ITERS`.
    patch_map : (L, K) array, optional
        Render with these patch sizes instead of RPBe's estimate.

    Returns
    -------
    image : (h', w'[, C]) float32 array, or :class:`SuperresResult`

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> raw = np.random.default_rng(0).random((120, 150), np.float32)
    >>> superres(light_field(raw, Camera(pitch_x=30)), out_height=60).shape
    (60, 75)
    """
    from holo2d.aperture import radial_gain
    from holo2d.render.rpbe import edge_patch_maps, rpbe

    res = rpbe(lf, pov=pov, out_height=out_height, return_intermediates=True, patch_map=patch_map)
    lo, hi, on_edge = edge_patch_maps(res.patch_map)
    shape = res.image.shape[:2]
    pos, val, _ = samples(lf, _items(res.patch_map, lo, hi, on_edge), res.pov, shape,
                          radial_gain(lf), spread)
    if pos.shape[0] == 0:
        image = res.image
    else:
        image = np.clip(solve(res.image, pos, val, lam, anchor, tau, iters), 0.0, 1.0).astype(np.float32)
    if not return_intermediates:
        return image
    return SuperresResult(image, res, int(pos.shape[0]))
