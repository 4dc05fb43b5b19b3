"""The depth-based extraction methods of thesis §3.3: DMe and DBe, fully automated.

* :func:`dme` — disparity-map based extraction (§3.3.1, Georgiev &
  Lumsdaine): a coarse depth map, one patch size per micro-image, from
  patch matching with the left and lower neighbours
  (:func:`holo2d.patches.depth_labels.coarse_depth_map`); each
  micro-image's patch cut at its own size (module 3), magnified to the
  largest patch size (module 4) and tiled (module 5).
* :func:`dbe` — depth blending with demosaicing (§3.3.2, Lumsdaine &
  Georgiev): a patch-size (depth) label for every pixel of the X plane from
  the multi-view variance data term, assigned by Algorithm 1 (Fig. 3.23:
  growing confidence threshold, graph cuts per round,
  :func:`holo2d.patches.depth_labels.iterative_labels`); then the integral
  projection of every pixel at its own depth and per-channel blending
  (:func:`holo2d.render.projection.project_blend`); on a Bayer raw each
  colour is blended from its own samples only, which demosaics in the
  projection (§3.3.2 "Demosaicing").

Both take the PoV like the other methods (upright frame, SPEC §3) and expose
their depth output (``return_intermediates=True``: ``.patch_map``).  The
choices made where the thesis is vague are in ``docs/depth_methods.md``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.methods import register
from holo2d.patches.depth_labels import (MIN_NCC, coarse_depth_map, iterative_labels,
                                         truncated_linear)
from holo2d.render.depth_terms import (CAP, bayer_masks, contrast_weights, data_scale, data_terms,
                                       label_values, luma_light_field, normalise_data_terms,
                                       owned_samples)
from holo2d.render.projection import (check_pov, output_grid, output_shape, patch_centre_offset,
                                      project_blend)

__all__ = ["dme", "dbe", "DmeResult", "DbeResult", "magnify_patches", "tile_patches",
           "place_tiles", "project_per_channel", "DEPTH_SAMPLES_PER_ROW"]

#: default depth-grid resolution of DBe: grid pixels per micro-image row
DEPTH_SAMPLES_PER_ROW = 6


# ===================================================================== DMe
@dataclass(frozen=True, eq=False)
class DmeResult:
    """A DMe extraction and its intermediates (thesis Fig. 3.18).

    Attributes
    ----------
    image : (h', w'[, C]) float32 array
        The reconstruction: the tiles placed in the X plane (:func:`place_tiles`).
    mosaic : (L * T, K * T[, C]) float32 array
        The tiles side by side in grid order (module 5 as printed,
        :func:`tile_patches`); ``T`` = :attr:`tile`.
    patch_map : (L, K) float64 array
        The coarse depth map as patch sizes (module 2).
    k : (2, L, K) float64 array
        ``K_x`` and ``K_y`` as matched (NaN where no match exists).
    peak : (2, L, K) float64 array
        Their peak NCC.
    reliable : (L, K) bool array
        False where the patch size came from the fallback (median of neighbours).
    m : int
        The side of the matched centre patch.
    tile : int
        The largest patch size, to which every patch is magnified (module 4).
    pov : (float, float)
    """

    image: np.ndarray
    mosaic: np.ndarray
    patch_map: np.ndarray
    k: np.ndarray
    peak: np.ndarray
    reliable: np.ndarray
    m: int
    tile: int
    pov: tuple


def _bilinear_rows(data: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``data[k, v(k, t), ...]`` interpolated along axis 1 at fractional rows ``v``."""
    n = data.shape[1]
    v = np.clip(v, 0.0, n - 1.0)
    v0 = np.minimum(np.floor(v).astype(np.intp), n - 1)
    v1 = np.minimum(v0 + 1, n - 1)
    a = (v - v0).astype(np.float32)
    kk = np.arange(data.shape[0])[:, None]
    a = a.reshape(a.shape + (1,) * (data.ndim - 2))
    return data[kk, v0] * (1 - a) + data[kk, v1] * a


def magnify_patches(lf: LightField, patch_map, pov=(0.0, 0.0), size: int | None = None) -> np.ndarray:
    """Patch selection and magnification, thesis §3.3.1 modules 3-4.

    Micro-image ``k``'s patch of side ``PS_k`` (its own patch size) centred
    at ``c_k + pov`` (``c_k - pov`` inverted) is resampled to ``size x
    size`` samples by bilinear interpolation inside the micro-image: output
    sample ``j`` sits at ``c_k + o + (j + 1/2 - size/2) PS_k / size`` along
    each axis.  So every patch is magnified by ``size / PS_k`` to the common
    size; a patch with ``PS_k = size`` is read at the positions SSPe uses
    (:func:`holo2d.render.texture.patch_samples`).  Inverted micro-images
    are read rotated by 180° (flipped), as SSPe does.

    Parameters
    ----------
    lf : LightField
    patch_map : (L, K) array
        Patch sizes (samples, fractional allowed, each fitting the
        micro-image at this PoV).
    pov : (x, y)
    size : int, optional
        The common tile size; default ``ceil(max(patch_map))``, the largest
        patch (§3.3.1 module 4).

    Returns
    -------
    (L, K, size, size[, C]) float32 array

    Notes
    -----
    The samples are interpolated from the 4D view ``lf.data``: exactly the
    sensor samples on a pixel-aligned grid; on a fractional or rotated grid
    the view is itself a bilinear resampling, so this is a second one.
    """
    ps = np.asarray(patch_map, np.float64)
    L, K = lf.grid_shape
    if ps.shape != (L, K):
        raise InputError(f"patch map of shape {ps.shape} does not match the {(L, K)} micro-images")
    if not np.isfinite(ps).all() or (ps <= 0).any():
        raise InputError("patch sizes must be positive and finite")
    size = int(math.ceil(ps.max() - 1e-9)) if size is None else int(size)
    if size < 1:
        raise InputError(f"tile size must be >= 1, got {size}")
    ny, nx = lf.samples
    ox, oy = patch_centre_offset(lf, pov)
    t = (np.arange(size) + 0.5 - size / 2) / size                     # (T,)
    data = lf.data if lf.data.ndim == 5 else lf.data[..., None]
    out = np.empty((L, K, size, size, data.shape[-1]), np.float32)
    for l in range(L):
        u = (nx - 1) / 2 + ox + ps[l, :, None] * t[None, :]           # (K, T)
        v = (ny - 1) / 2 + oy + ps[l, :, None] * t[None, :]
        rows = _bilinear_rows(data[l], v)                             # (K, T, nx, C)
        cols = _bilinear_rows(rows.transpose(0, 2, 1, 3), u)          # (K, T_u, T_v, C)
        out[l] = cols.transpose(0, 2, 1, 3)
    if lf.camera.inverted:
        out = out[:, :, ::-1, ::-1]
    out = np.ascontiguousarray(out)
    return out[..., 0] if lf.data.ndim == 4 else out


def tile_patches(patches: np.ndarray, grid: str = "square") -> np.ndarray:
    """Tiling, thesis §3.3.1 module 5: the patches side by side.

    Parameters
    ----------
    patches : (L, K, T, T[, C]) array
    grid : {'square', 'hex'}
        On a hexagonal grid the odd rows of micro-images are shifted by half a
        pitch, so their tiles are shifted by ``round(T / 2)``; the half tile
        left uncovered at a row's end repeats the nearest ``round(T / 2)``
        columns of that row.

    Returns
    -------
    (L * T, K * T[, C]) array (``K * T + round(T / 2)`` wide on a hex grid).
    """
    p = patches if patches.ndim == 5 else patches[..., None]
    L, K, T, _, C = p.shape
    out = p.transpose(0, 2, 1, 3, 4).reshape(L, T, K * T, C)
    s = int(round(T / 2))
    if grid == "hex" and L > 1 and s > 0:
        wide = np.empty((L, T, K * T + s, C), out.dtype)
        wide[0::2, :, :K * T] = out[0::2]
        wide[0::2, :, K * T:] = out[0::2, :, -s:]       # even rows: repeat the end tile's edge
        wide[1::2, :, s:] = out[1::2]
        wide[1::2, :, :s] = out[1::2, :, :s]            # odd rows: repeat the first tile's edge
        out = wide
    out = out.reshape(L * T, -1, C)
    return out[..., 0] if patches.ndim == 4 else out


def place_tiles(lf: LightField, patches: np.ndarray, out_height=None) -> np.ndarray:
    """Tiling in the X plane: each output pixel from the tile of the micro-image it lies in.

    A tile of ``T`` samples spans its micro-image's cell of ``mu`` X pixels
    (Eq. 20: the patch of size ``PS_k`` maps onto ``mu``), so output position
    ``X`` reads tile ``k`` (the micro-image with the nearest centre, in units
    of ``mu``: the pitch cells of a square grid, the hexagons of a hexagonal
    one) at ``j = (X - c_k) T / mu + (T - 1) / 2``, bilinearly inside the
    tile.  On a square, unrotated grid with ``pitch_x = pitch_y`` this is
    :func:`tile_patches` resampled to the output grid; on hexagonal, rotated
    or elliptical grids it puts every tile where its micro-image sees.

    Parameters
    ----------
    lf : LightField
    patches : (L, K, T, T[, C]) array
        The magnified patches (:func:`magnify_patches`).
    out_height : int, optional
        Output height (Eq. 21); default the X plane's resolution.

    Returns
    -------
    (h', w'[, C]) float32 array
    """
    from scipy.spatial import cKDTree

    p = patches if patches.ndim == 5 else patches[..., None]
    L, K, T, _, C = p.shape
    shape = output_shape(lf, out_height)
    xs, ys = output_grid(lf, shape)
    cam = lf.camera
    mu = np.asarray(cam.mu, np.float64)
    c = lf.centres
    if cam.grid == "square" and cam.rotation == 0.0:
        # the cells are a separable grid: nearest column per x, nearest row per y
        k = np.clip(np.rint((xs - c[0, 0, 0]) / cam.pitch_x), 0, K - 1).astype(np.intp)
        l = np.clip(np.rint((ys - c[0, 0, 1]) / cam.pitch_y), 0, L - 1).astype(np.intp)
        idx = l[:, None] * K + k[None, :]
        jx = ((xs - c[0, k, 0]) * (T / mu[0]) + (T - 1) / 2)[None, :]
        jy = ((ys - c[l, 0, 1]) * (T / mu[1]) + (T - 1) / 2)[:, None]
    else:
        X = np.stack(np.meshgrid(xs, ys), axis=-1)
        _, idx = cKDTree(c.reshape(-1, 2) / mu).query(X / mu)
        d = (X - c.reshape(-1, 2)[idx]) * (T / mu) + (T - 1) / 2
        jx, jy = d[..., 0], d[..., 1]

    def split(j):
        j = np.clip(j, 0.0, T - 1.0)
        j0 = np.minimum(np.floor(j).astype(np.intp), T - 1)
        return j0, np.minimum(j0 + 1, T - 1), (j - j0).astype(np.float32)[..., None]

    x0, x1, ax = split(jx)
    y0, y1, ay = split(jy)
    flat = p.reshape(L * K, T, T, C)
    top = flat[idx, y0, x0] * (1 - ax) + flat[idx, y0, x1] * ax
    bottom = flat[idx, y1, x0] * (1 - ax) + flat[idx, y1, x1] * ax
    out = np.ascontiguousarray(top * (1 - ay) + bottom * ay, dtype=np.float32)
    return out[..., 0] if patches.ndim == 4 else out


@register("dme", has_patch_map=True,
          description="DMe (§3.3.1): coarse depth map, per-micro-image patches magnified and tiled")
def dme(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
        m: int | None = None, subpixel: bool = True, min_ncc: float | None = None,
        patch_map=None):
    """Disparity-map based 2D extraction, DMe (thesis §3.3.1), with no manual step.

    1. Disparity estimation (module 2): the coarse depth map of
       :func:`holo2d.patches.depth_labels.coarse_depth_map` — ``K_x`` from
       the left neighbour, ``K_y`` from the one below, ``K = (K_x + K_y) /
       2`` — where a match is unreliable (flat patch, peak NCC below
       ``min_ncc``, maximum at the end of the search range, missing
       neighbour) the median of the reliable 8 neighbours replaces the
       human correction the original method needed;
    2. patch selection and magnification (modules 3-4,
       :func:`magnify_patches`): each patch cut at its own size and
       interpolated to the largest patch size ``T``;
    3. tiling (module 5): every tile over its micro-image's cell of the X
       plane, at the output resolution (:func:`place_tiles`); on a square
       grid that is the side-by-side mosaic (:func:`tile_patches`, kept in
       the intermediates) scaled to the output, and it stays right on
       hexagonal, rotated and elliptical grids.

    Parameters
    ----------
    lf : LightField
    pov : (x, y)
        Point of view in micro-image samples (upright frame): the matched
        patch and the tiles sit at the centre + PoV (§3.3.1, module 2a).
    out_height : int, optional
        Output height (Eq. 21); default the X plane's resolution.
    return_intermediates : bool
        Return a :class:`DmeResult`.
    m : int, optional
        Side of the matched centre patch; default
        :func:`holo2d.patches.depth_labels.dme_template_size` (the largest
        odd integer ``<= n / 5``).
    subpixel : bool
        Parabolic sub-sample refinement of each match.
    min_ncc : float, optional
        Reliability threshold on the peak NCC (default
        :data:`holo2d.patches.depth_labels.MIN_NCC`).
    patch_map : (L, K) array, optional
        Skip the estimation and tile with these patch sizes.

    Returns
    -------
    image : (h', w'[, C]) float32 array
        Or a :class:`DmeResult` with ``return_intermediates=True``.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> raw = np.random.default_rng(0).random((120, 150), np.float32)
    >>> res = dme(light_field(raw, Camera(pitch_x=30)), out_height=60, return_intermediates=True)
    >>> res.image.shape, res.patch_map.shape, res.mosaic.shape == (4 * res.tile, 5 * res.tile)
    ((60, 75), (4, 5), True)
    """
    pov = (float(pov[0]), float(pov[1]))
    check_pov(lf, pov)
    L, K = lf.grid_shape
    if patch_map is not None:
        ps = np.asarray(patch_map, np.float64)
        nan = np.full((2, L, K), np.nan)
        est = (ps, nan, nan, np.ones((L, K), bool), 0)
    else:
        c = coarse_depth_map(lf, pov, m, subpixel, MIN_NCC if min_ncc is None else float(min_ncc))
        est = (c.patch_map, c.k, c.peak, c.reliable, c.m)
    patches = magnify_patches(lf, est[0], pov)
    image = place_tiles(lf, patches, out_height)
    if not return_intermediates:
        return image
    return DmeResult(image, tile_patches(patches, lf.camera.grid), est[0], est[1], est[2], est[3],
                     est[4], patches.shape[2], pov)


# ===================================================================== DBe
@dataclass(frozen=True, eq=False)
class DbeResult:
    """A DBe extraction and its intermediates (thesis Fig. 3.22).

    Attributes
    ----------
    image : (h', w'[, C]) float32 array
        The 2D reconstruction (RGB for a Bayer raw).
    patch_map : (h', w') float64 array
        The patch size (depth) every output pixel was projected at.
    labels : (h_d, w_d) int array
        Label index of every pixel of the depth grid (the X plane at
        ``depth_height`` lines).
    values : (P,) float64 array
        The patch size of each label.
    rounds : (h_d, w_d) int8 array
        The round of Algorithm 1 in which each depth-grid pixel got its label.
    thresholds : (J,) float64 array
        The confidence thresholds ``k_j``.
    coarse : (L, K) float64 array
        DMe's coarse depth map, which fixed the label range.
    pov : (float, float)
    """

    image: np.ndarray
    patch_map: np.ndarray
    labels: np.ndarray
    values: np.ndarray
    rounds: np.ndarray
    thresholds: np.ndarray
    coarse: np.ndarray
    pov: tuple


def _nearest_upsample(labels: np.ndarray, shape) -> np.ndarray:
    """Label grid -> output grid (both span the X-plane extent), nearest cell."""
    h_d, w_d = labels.shape
    h, w = shape
    iy = np.minimum(((np.arange(h) + 0.5) * h_d / h).astype(np.intp), h_d - 1)
    ix = np.minimum(((np.arange(w) + 0.5) * w_d / w).astype(np.intp), w_d - 1)
    return labels[iy[:, None], ix[None, :]]


def project_per_channel(lf: LightField, pixel_patch_size, pov=(0.0, 0.0), out_height=None,
                        aperture: float = 1.0, bayer: str | None = None) -> np.ndarray:
    """Integral projection at every pixel's depth and per-channel blending (§3.3.2, modules 3-4).

    Every output pixel is rendered at its own patch size
    (:func:`~holo2d.render.projection.project_blend` with
    ``pixel_patch_size``), each colour channel blended on its own (Eq.
    26-28).  On a Bayer raw that is the thesis's Demosaicing: colour ``c``
    (mask ``m_c``, :func:`~holo2d.render.depth_terms.bayer_masks`) is blended
    from the samples that carry it only,
    ``sum_k g_k B_k(I m_c) / sum_k g_k B_k(m_c)`` (``g_k`` the Gaussian
    weight of micro-image ``k``'s sample, ``B_k`` its bilinear
    interpolation): every view contributes the colour samples it has near
    the position it reads, weighted by their nearness, and the many views
    of a scene point fill in each other's missing colours.  That is the
    ratio of two runs of the shared kernel, on ``I m`` and on ``m``.

    Parameters
    ----------
    lf : LightField
    pixel_patch_size : (h', w') array
        Patch size of every output pixel.
    pov, out_height, aperture
        As for :func:`~holo2d.render.projection.project_blend`.
    bayer : str, optional
        The mosaic's pattern when ``lf`` is a 2-D Bayer raw.

    Returns
    -------
    (h', w'[, C]) float32 array; RGB for a Bayer raw.
    """
    if bayer is None:
        return project_blend(lf, None, pov=pov, out_height=out_height, aperture=aperture,
                             pixel_patch_size=pixel_patch_size)
    masks = bayer_masks(lf.shape, bayer, lf.camera)
    num = project_blend(dataclasses.replace(lf, image=masks * lf.image[..., None]), None, pov=pov,
                        out_height=out_height, aperture=aperture, pixel_patch_size=pixel_patch_size)
    den = project_blend(dataclasses.replace(lf, image=masks), None, pov=pov,
                        out_height=out_height, aperture=aperture, pixel_patch_size=pixel_patch_size)
    ok = den > 1e-4
    out = np.where(ok, num / np.where(ok, den, 1.0), 0.0)
    if not ok.all():
        # a colour without any sample nearby (a very small aperture): the mean of the others
        grey = out.sum(-1, keepdims=True) / np.maximum(ok.sum(-1, keepdims=True), 1)
        out = np.where(ok, out, grey)
    return np.clip(out, 0.0, 1.0).astype(np.float32)


@register("dbe", has_patch_map=True, concurrent=False,  # numba's parallel kernels
          description="DBe (§3.3.2): per-pixel depth by graph cuts, projection at every pixel's depth, "
                      "per-channel blending (demosaicing)")
def dbe(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
        bayer: str | None = None, labels=None, rounds: int = 2, first: float = 0.5,
        smoothness: float = 2.0, depth_height: int | None = None, aperture: float = 1.0,
        cycles: int = 1, exclude: bool = True):
    """Depth blending based 2D extraction, DBe (thesis §3.3.2), with demosaicing.

    1. Depth estimation (module 2), on a grid of the X plane: the candidate
       patch sizes ``M`` (labels, :func:`~holo2d.render.depth_terms.label_values`:
       the range of DMe's coarse depth map); the data term ``e_d`` of every
       grid pixel and label (:func:`~holo2d.render.depth_terms.data_terms`,
       the variance of the samples the label maps together across the
       micro-images); Algorithm 1 (Fig. 3.23,
       :func:`~holo2d.patches.depth_labels.iterative_labels`): round ``j``
       puts the unlabelled pixels whose best ``e_d`` is below the growing
       threshold ``k_j`` into the graph and labels them by graph cuts
       (alpha-expansion; truncated-linear smoothness with contrast-sensitive
       weights), earlier labels staying fixed and the sensor samples they
       own (:func:`~holo2d.render.depth_terms.owned_samples`) leaving the
       later data terms;
    2. integral projection (module 3) of every output pixel at the patch
       size of its nearest grid pixel, and
    3. demosaicing (module 4): per-channel Gaussian blending; on a Bayer raw
       each colour from the samples that carry it only
       (:func:`project_per_channel`).

    Parameters
    ----------
    lf : LightField
        Gray, RGB, or a Bayer mosaic (2-D, with ``bayer``).
    pov : (x, y)
        Point of view (upright frame); the depth map is computed for it (a
        depth map holds for one PoV, §3.3.2).
    out_height : int, optional
        Output height (Eq. 21); default the X plane's resolution.
    return_intermediates : bool
        Return a :class:`DbeResult`.
    bayer : str, optional
        The raw's colour filter array when ``lf`` is a 2-D mosaic (``'RGGB'``,
        ``'BGGR'``, ``'GRBG'`` or ``'GBRG'``, from raw pixel (0, 0), as
        :mod:`holo2d.synth` records it).
    labels : sequence of float, optional
        The candidate patch sizes; default
        :func:`~holo2d.render.depth_terms.label_values`.
    rounds, first : int, float
        Algorithm 1's schedule
        (:func:`~holo2d.patches.depth_labels.threshold_schedule`): ``rounds``
        thresholds, the first one at the ``first`` quantile of the best data
        terms, the last one taking every pixel left.
    smoothness : float
        Weight of the smoothness term, in units of the data term's typical
        spread over the labels.
    depth_height : int, optional
        Lines of the depth grid.  Default :data:`DEPTH_SAMPLES_PER_ROW` per
        micro-image row, at most the output height.
    aperture : float
        Gaussian spread in units of the patch size, for the data term and the
        blending (1 = thesis Eq. 26).
    cycles : int
        Alpha-expansion cycles per round.
    exclude : bool
        Leave the samples of pixels labelled in earlier rounds out of the
        later data terms (Algorithm 1, step 4); ``False`` keeps them.

    Returns
    -------
    image : (h', w'[, C]) float32 array
        Or a :class:`DbeResult` with ``return_intermediates=True``.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> raw = np.random.default_rng(0).random((120, 150), np.float32)
    >>> dbe(light_field(raw, Camera(pitch_x=30)), out_height=60).shape
    (60, 75)
    """
    pov = (float(pov[0]), float(pov[1]))
    check_pov(lf, pov)
    if bayer is not None:
        if lf.image.ndim != 2:
            raise InputError("a Bayer raw is a 2-D mosaic; this image has colour channels "
                             "(drop the Bayer pattern)")
        bayer = str(bayer).upper()
        bayer_masks((2, 2), bayer)                      # validates the name
    L, K = lf.grid_shape
    ny, nx = lf.samples
    luma = luma_light_field(lf, bayer)
    coarse = coarse_depth_map(luma, pov).patch_map
    if labels is None:
        vals = label_values(coarse, min(nx, ny))
    else:
        vals = np.unique(np.asarray(labels, np.float64).ravel())
        if vals.size < 1 or not np.isfinite(vals).all() or (vals <= 0).any():
            raise InputError("DBe's candidate patch sizes must be positive numbers")
    out_shape = output_shape(lf, out_height)
    h_d = min(out_shape[0], DEPTH_SAMPLES_PER_ROW * L) if depth_height is None else int(depth_height)
    if h_d < 1:
        raise InputError(f"depth grid height must be >= 1, got {depth_height}")
    var, means = data_terms(luma, vals, None, pov, h_d, aperture, return_means=True)
    scale = data_scale(var)
    first_terms = normalise_data_terms(var, scale, CAP)
    best = np.argmin(first_terms, axis=-1)
    ii, jj = np.indices(best.shape)
    weights = contrast_weights(means[ii, jj, best])

    def data_term(assigned):
        if assigned is None or not exclude:
            return first_terms
        free = owned_samples(luma, assigned, vals, pov) < 0
        return normalise_data_terms(data_terms(luma, vals, free, pov, h_d, aperture), scale, CAP)

    lab = iterative_labels(data_term, vals.size, truncated_linear(vals.size, float(smoothness)),
                           weights, rounds=rounds, first=first, cycles=cycles)
    pixel_ps = vals[_nearest_upsample(lab.labels, out_shape)]
    image = project_per_channel(lf, pixel_ps, pov, out_height, aperture, bayer)
    if not return_intermediates:
        return image
    return DbeResult(image, pixel_ps, lab.labels, vals, lab.rounds, lab.thresholds, coarse, pov)
