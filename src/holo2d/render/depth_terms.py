"""The pieces of DBe's depth estimation (thesis §3.3.2) that work in the X plane.

* the data term ``e_d`` (:func:`data_terms`): the variance of the samples a
  candidate patch size maps together across the micro-images, computed by the
  shared projection kernel, from the sensor samples still free;
* the samples the labelled pixels account for (:func:`owned_samples`), which
  Algorithm 1 leaves out of the later rounds;
* the candidate labels (:func:`label_values`), the contrast-sensitive
  smoothness weights (:func:`contrast_weights`) and the Bayer colour masks
  (:func:`bayer_masks`).

The labelling itself (threshold schedule, graph cuts) is in
:mod:`holo2d.patches.depth_labels`; the method in :mod:`holo2d.render.depth`.
"""
from __future__ import annotations

import dataclasses
import math
import warnings

import numba
import numpy as np

from holo2d.camera import LightField, light_field
from holo2d.errors import InputError
from holo2d.render.projection import patch_centre_offset, project_blend

__all__ = ["bayer_masks", "luma_light_field", "label_values", "data_terms", "owned_samples",
           "contrast_weights", "normalise_data_terms", "data_scale", "BAYER_PATTERNS", "CAP"]

#: 2 x 2 colour filter arrays, read row by row from the raw image's pixel (0, 0)
BAYER_PATTERNS = ("RGGB", "BGGR", "GRBG", "GBRG")
#: truncation of the data term, in units of its typical spread over the labels
CAP = 4.0


def bayer_masks(shape, pattern: str = "RGGB", camera=None) -> np.ndarray:
    """Which colour each pixel of a pre-processed Bayer mosaic carries.

    ``pattern`` is the 2 x 2 colour filter array read row by row from the
    *raw* image's pixel (0, 0), as :data:`holo2d.synth.BAYER_PATTERN`
    records it.  The camera's crop window (Eq. 7) and 180° rotation (Eq. 8)
    move the pattern's phase in the pre-processed image; they are undone
    here.

    Parameters
    ----------
    shape : (H, W)
        The pre-processed image.
    pattern : {'RGGB', 'BGGR', 'GRBG', 'GBRG'}
    camera : Camera, optional
        Its ``crop`` and ``rotate180`` (none: the image is the raw).

    Returns
    -------
    (H, W, 3) float32 array of 0 / 1: R, G, B masks.

    Examples
    --------
    >>> bayer_masks((2, 2))[..., 0]
    array([[1., 0.],
           [0., 0.]], dtype=float32)
    """
    pattern = str(pattern).upper()
    if pattern not in BAYER_PATTERNS:
        raise InputError(f"unknown Bayer pattern {pattern!r}; choose one of {', '.join(BAYER_PATTERNS)}")
    h, w = int(shape[0]), int(shape[1])
    i = np.arange(h)[:, None]
    j = np.arange(w)[None, :]
    up, left, flip = 0, 0, False
    if camera is not None:
        up, _, left, _ = camera.crop
        flip = camera.rotate180
    if flip:
        ri, rj = up + h - 1 - i, left + w - 1 - j
    else:
        ri, rj = up + i, left + j
    cell = (ri % 2) * 2 + (rj % 2)                       # index into the pattern string
    colour = np.array(["RGB".index(ch) for ch in pattern])[cell]
    return np.stack([(colour == c) for c in range(3)], axis=-1).astype(np.float32)


def luma_light_field(lf: LightField, bayer) -> LightField:
    """The light field the data term is computed on.

    Gray and RGB images as they are (:func:`data_terms` takes their luma).
    A Bayer mosaic (``bayer`` names its pattern): its 2 x 2 box average,
    which holds one R, two G and one B sample at every position, i.e. a
    luminance ``(R + 2G + B) / 4`` whatever the pattern's phase, so that the
    data term and the patch matching do not depend on the parity of a
    disparity; it is blurred by one pixel (and shifted by half a pixel,
    the same in every micro-image), which neither minds.
    """
    if bayer is None:
        return lf
    img = lf.image
    pad = np.pad(img, ((0, 1), (0, 1)), mode="edge")
    box = 0.25 * (pad[:-1, :-1] + pad[1:, :-1] + pad[:-1, 1:] + pad[1:, 1:])
    return light_field(box.astype(np.float32), lf.camera)


def label_values(coarse: np.ndarray, samples: int, max_labels: int = 16) -> np.ndarray:
    """The candidate patch sizes (depth labels) of DBe.

    The range is the coarse depth map's (DMe's, per micro-image) from its
    0.5 % to its 99.5 % quantile, so that an isolated false match does not
    widen it, extended by 1.5 samples each side and clipped to the patch
    sizes the data term can test, ``[2, 0.45 n]`` (two or more views per
    axis, SPEC §3).  The step is 1 sample, or coarser so that there are at
    most ``max_labels`` labels.

    Examples
    --------
    >>> label_values(np.array([[6.0, 9.5], [13.0, 8.0]]), 36)
    array([ 5.,  6.,  7.,  8.,  9., 10., 11., 12., 13., 14.])
    """
    c = np.asarray(coarse, np.float64)
    c = c[np.isfinite(c)]
    n = int(samples)
    lo_lim, hi_lim = 2.0, max(2.0, 0.45 * n)
    if c.size == 0:
        lo, hi = lo_lim, hi_lim
    else:
        q_lo, q_hi = np.quantile(c, [0.005, 0.995])
        lo = min(max(lo_lim, q_lo - 1.5), hi_lim)
        hi = max(min(hi_lim, q_hi + 1.5), lo)
    lo, hi = math.ceil(lo - 1e-9), math.floor(hi + 1e-9)
    count = hi - lo + 1
    if count <= max_labels:
        return np.arange(lo, hi + 1, dtype=np.float64)
    return np.linspace(lo, hi, int(max_labels))


def data_terms(lf: LightField, values, free=None, pov=(0.0, 0.0), depth_height=None,
               aperture: float = 1.0, return_means: bool = False):
    """The multi-view data term ``e_d`` of every X-plane pixel and label (thesis §3.3.2).

    "Given a certain depth, the algorithm utilizes the variance of the
    corresponding pixels among micro-images as the data term."  For a
    candidate patch size ``M`` the corresponding pixels of an X-plane
    position are the sensor samples that the projection at ``M`` puts there,
    one position in every micro-image that sees it (Eq. 20 inverted, the
    shared kernel :func:`~holo2d.render.projection.project_blend`).  Their
    luminance variance is ``e_d``: at the true depth the views agree and it
    is the noise, at a wrong depth they show different scene points.

    Only the ``free`` sensor samples count (Algorithm 1: the samples of
    pixels labelled in an earlier round are no longer involved).  The
    weights are the kernel's: the Gaussian of each view (Eq. 26) times the
    bilinear weights of the sensor pixels around the position it reads
    (Eq. 23-25) times ``free``; so ``e_d`` is the weighted variance of those
    sensor pixels, from one run of the kernel per label on the 3-channel
    image ``(Y f, Y^2 f, f)`` (normalised convolution)::

        E[Y] = K(Y f) / K(f),   e_d = K(Y^2 f) / K(f) - E[Y]^2

    Parameters
    ----------
    lf : LightField
        Gray or RGB (the luminance is ITU-R BT.601 luma); for a Bayer raw,
        :func:`luma_light_field`.
    values : (P,) array
        Candidate patch sizes.
    free : (H, W) bool array, optional
        The sensor samples still in the computation (default all).
    pov : (x, y)
    depth_height : int, optional
        The X-plane grid the data term is computed on (``h_d`` lines, Eq. 21).
    aperture : float
        Gaussian spread in units of ``M`` (1 = Eq. 26).
    return_means : bool
        Also return ``E[Y]``, the blended luminance at each label.

    Returns
    -------
    variance : (h_d, w_d, P) float32 array
        NaN where no free sample is left.
    means : (h_d, w_d, P) float32 array, only with ``return_means``
    """
    y = lf.image if lf.image.ndim == 2 else _luma(lf.image)
    f = np.ones(y.shape, np.float32) if free is None else np.asarray(free, np.float32)
    img = np.stack([y * f, y * y * f, f], axis=-1).astype(np.float32)
    mlf = dataclasses.replace(lf, image=img)
    vals = np.asarray(values, np.float64)
    out = means = None
    for i, m in enumerate(vals):
        e = project_blend(mlf, float(m), pov=pov, out_height=depth_height, aperture=aperture)
        if out is None:
            out = np.empty(e.shape[:2] + (vals.size,), np.float32)
            means = np.empty(e.shape[:2] + (vals.size,), np.float32)
        den = e[..., 2]
        ok = den > 1e-3
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = e[..., 0] / den
            var = e[..., 1] / den - mean * mean
        out[..., i] = np.where(ok, np.maximum(var, 0.0), np.nan)
        means[..., i] = np.where(ok, mean, 0.0)
    return (out, means) if return_means else out


def _luma(image: np.ndarray) -> np.ndarray:
    """ITU-R BT.601 luma of an RGB image (the channel mean otherwise)."""
    if image.shape[-1] == 3:
        return (image @ np.array([0.299, 0.587, 0.114], np.float32)).astype(np.float32)
    return image.mean(-1).astype(np.float32)


@numba.njit(parallel=True, cache=True)
def _owned_kernel(H, W, centres, bounds, labels, values, ext, pov_x, pov_y, sign, mu_x, mu_y,
                  out):  # pragma: no cover - compiled
    L, K = centres.shape[0], centres.shape[1]
    h_d, w_d = labels.shape
    x0, y0, x1, y1 = ext[0], ext[1], ext[2], ext[3]
    sx = w_d / (x1 - x0)
    sy = h_d / (y1 - y0)
    P = values.shape[0]
    for l in numba.prange(L):
        for k in range(K):
            cx = centres[l, k, 0]
            cy = centres[l, k, 1]
            for i in range(bounds[2, l, k], bounds[3, l, k] + 1):
                dv = i + 0.5 - cy - pov_y
                for j in range(bounds[0, l, k], bounds[1, l, k] + 1):
                    du = j + 0.5 - cx - pov_x
                    for p in range(P - 1, -1, -1):      # nearest (largest M) first
                        # Eq. 20: where this sample lands at patch size values[p]
                        X = cx + sign * du * mu_x / values[p]
                        Y = cy + sign * dv * mu_y / values[p]
                        a = int(math.floor((X - x0) * sx))
                        b = int(math.floor((Y - y0) * sy))
                        if 0 <= a < w_d and 0 <= b < h_d and labels[b, a] == p:
                            out[i, j] = p
                            break


def owned_samples(lf: LightField, labels: np.ndarray, values, pov=(0.0, 0.0)) -> np.ndarray:
    """Which sensor samples the labelled X-plane pixels account for (Algorithm 1, step 4).

    Sample ``s`` of micro-image ``k`` is *owned* by label ``p`` when the
    projection at patch size ``values[p]`` (Eq. 20) puts it on an X-plane
    grid pixel labelled ``p``: it is that pixel's view in micro-image ``k``.
    "Once the depth of one pixel is decided, it will not be involved in the
    computation anymore" (§3.3.2): the samples it owns are left out of the
    later data terms, so an occluder labelled early no longer raises the
    data term of the background it hides.

    Parameters
    ----------
    lf : LightField
    labels : (h_d, w_d) int array
        Label index of each grid pixel (the X-plane extent at ``h_d`` lines),
        -1 = none yet.
    values : (P,) array
        Patch size of each label, ascending.
    pov : (x, y)

    Returns
    -------
    (H, W) int array: the owning label, -1 for none.  A sample several
    labels claim belongs to the nearest (largest patch size): it occludes
    the others.
    """
    H, W = lf.shape
    out = np.full((H, W), -1, np.intp)
    ox, oy = patch_centre_offset(lf, pov)
    mu_x, mu_y = lf.camera.mu
    _owned_kernel(H, W, np.ascontiguousarray(lf.centres), np.ascontiguousarray(lf.bounds),
                  np.ascontiguousarray(labels, np.intp), np.asarray(values, np.float64),
                  np.asarray(lf.extent, np.float64), float(ox), float(oy),
                  -1.0 if lf.camera.inverted else 1.0, float(mu_x), float(mu_y), out)
    return out


def contrast_weights(guide: np.ndarray, floor: float = 0.05) -> np.ndarray:
    """Contrast-sensitive edge weights ``w_pq`` of the smoothness term.

    ``w_pq = floor + (1 - floor) exp(-beta |I_p - I_q|^2)`` with ``beta = 1 /
    (2 <|I_p - I_q|^2>)`` over the image (Boykov & Jolly 2001): a depth edge
    is cheap where the image has an edge, expensive across a smooth region,
    so labels do not leak from a textured object into an untextured
    neighbour of another depth.

    Parameters
    ----------
    guide : (h, w[, C]) array
        An image of the X plane (here the blend at each pixel's best label).

    Returns
    -------
    (2, h, w) float64 array: weights to the right and lower neighbour (the
    last column / row, which has none, is 1).
    """
    g = np.asarray(guide, np.float64)
    if g.ndim == 2:
        g = g[..., None]
    dx = ((g[:, 1:] - g[:, :-1]) ** 2).sum(-1)
    dy = ((g[1:] - g[:-1]) ** 2).sum(-1)
    mean = (dx.sum() + dy.sum()) / max(1, dx.size + dy.size)
    beta = 1.0 / (2 * mean) if mean > 0 else 0.0
    out = np.ones((2,) + g.shape[:2])
    out[0, :, :-1] = floor + (1 - floor) * np.exp(-beta * dx)
    out[1, :-1, :] = floor + (1 - floor) * np.exp(-beta * dy)
    return out


def data_scale(d: np.ndarray) -> float:
    """The typical spread of the data term over the labels: median of ``mean_l e - min_l e``."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)          # all-NaN pixels
        spread = np.nanmean(d, axis=-1) - np.nanmin(d, axis=-1)
    spread = spread[np.isfinite(spread)]
    s = float(np.median(spread)) if spread.size else 0.0
    if not s > 0:
        s = float(spread.max()) if spread.size and spread.max() > 0 else 1.0
    return s


def normalise_data_terms(d: np.ndarray, scale: float, cap: float) -> np.ndarray:
    """Data term in units of ``scale``, truncated at ``cap`` above the pixel's best.

    ``e' = (min_l e + min(e - min_l e, cap s)) / s`` with ``s`` the typical
    spread (:func:`data_scale`): scale-free (contrast, noise), so one
    smoothness weight fits every image.  The truncation bounds what a label
    can cost above the pixel's best (an occluded view, a wrong label: all
    equally wrong); the pixel's best itself, the confidence Algorithm 1
    thresholds, is kept.  A label with no free sample left (NaN) costs the
    cap.
    """
    best = np.nanmin(np.where(np.isfinite(d), d, np.inf), axis=-1, keepdims=True)
    best = np.where(np.isfinite(best), best, 0.0)
    rel = np.where(np.isfinite(d), np.minimum(d - best, cap * scale), cap * scale)
    return (best + rel) / scale
