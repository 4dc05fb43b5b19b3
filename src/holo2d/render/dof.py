"""Depth of field on an all-in-focus image (thesis §7.2.1, SPEC §3 last bullet).

An all-in-focus extraction and its patch-size map give, for every output
pixel, the colour of the scene point it shows and that point's patch size
``M`` (its depth, thesis §4.2.2.3).  A lens focused at ``M_f`` with aperture
``A`` spreads the point into a disc of diameter ``A * |M - M_f|`` output
samples at the X plane's resolution (scaled with the output); ``A = 0`` is
all in focus.

The rendering is layered (the usual way of post-capture depth of field):
the map is cut into depth layers narrow enough that the disc's diameter
varies by at most ``tolerance`` samples inside one; each layer's colour and
masks are blurred by its disc and composited front to back with the "over"
operator.  That is what makes it occlusion-aware:

- a layer's colour is its *normalised* blur (the blur of its own pixels
  divided by the blur of its mask), so no colour of another depth enters it,
  and a blurred background next to a sharp foreground shows background
  colours only: no halo across the depth edge;
- a layer's opacity is the blur of its own mask *and* everything in front of
  it (what hides it is where it continues, unseen), so a blurred background
  leaves no dark seam at the occluder; a blurred foreground spreads over
  what lies behind it, as a real lens makes it.

:func:`holo2d.synth.dof_ground_truth` composites the synthetic scene's true
layers each blurred by the same disc (:func:`disc_blur`): the reference the
tests measure this rendering against.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.errors import InputError

__all__ = ["depth_of_field", "render_dof", "disc_blur", "disc_rows", "pixel_patch_sizes", "dof_layers",
           "layer_windows",
           "TOLERANCE", "MAX_LAYERS"]

#: largest spread (output samples) of the disc's diameter inside one depth layer
TOLERANCE = 1.0
#: at most this many depth layers (a wider spread per layer beyond)
MAX_LAYERS = 16
#: a disc wider than this many samples is blurred on an image subsampled to keep it this wide
#: (6 was measured too: no faster at 664 rows on the 1 MP bench raw, the box and return
#: per window costing what the shorter runs save)
_SUBSAMPLE_AT = 12.0


def disc_rows(diameter: float) -> tuple[np.ndarray, np.ndarray]:
    """The disc of ``diameter`` samples as horizontal runs: half-widths and row weights.

    Row ``dy`` (``-R' .. R'`` with ``R' = round(R)``, ``R = diameter / 2``)
    holds the run ``|dx| <= sqrt(R^2 - dy^2)``; its weight is the row's
    share of the disc's height (the outermost rows partly), so that the
    kernel's area is the disc's.  ``diameter <= 1`` is one run narrower than
    a pixel: the identity.

    Examples
    --------
    >>> half, w = disc_rows(3.0)
    >>> half.round(3).tolist(), w.tolist()
    ([1.118, 1.5, 1.118], [1.0, 1.0, 1.0])
    """
    r = max(float(diameter), 1e-6) / 2
    n = int(math.floor(r + 0.5))
    dy = np.arange(-n, n + 1, dtype=np.float64)
    half = np.sqrt(np.maximum(r * r - dy * dy, 0.0))
    weight = np.clip(r + 0.5 - np.abs(dy), 0.0, 1.0)
    keep = (half > 0) & (weight > 0)
    if not keep.any():
        return np.array([r]), np.array([1.0])
    return half[keep], weight[keep]


def disc_blur(image: np.ndarray, diameter: float) -> np.ndarray:
    """``image`` blurred by a uniform disc of ``diameter`` samples (edges repeated).

    The disc is :func:`disc_rows`'s: each row's run is integrated exactly
    (fractional ends included) from prefix sums.

    Parameters
    ----------
    image : (H, W[, P]) array
    diameter : float
        0 (or anything up to 1) leaves the image as it is.

    Returns
    -------
    (H, W[, P]) float32 array

    Examples
    --------
    >>> img = np.zeros((9, 9), np.float32); img[4, 4] = 1
    >>> out = disc_blur(img, 5)
    >>> round(float(out.sum()), 4), bool(out[4, 2] > 0), float(out[0, 0])
    (1.0, True, 0.0)
    """
    from holo2d.render._dof import disc_rows as kernel

    a = np.asarray(image, np.float32)
    if not math.isfinite(float(diameter)) or diameter < 0:
        raise InputError(f"disc diameter must be >= 0, got {diameter!r}")
    if diameter <= 1.0:
        return a.copy()
    flat = a.ndim == 2
    src = np.ascontiguousarray(a[..., None] if flat else a)
    out = np.empty_like(src)
    half, weight = disc_rows(diameter)
    ext = int(math.ceil(half.max())) + 2
    lo = 0.5 - half + ext
    hi = 0.5 + half + ext
    ka, kb = np.floor(lo).astype(np.int64), np.floor(hi).astype(np.int64)
    kernel(src, ka, lo - ka, kb, hi - kb, weight, ext, out)
    return out[..., 0] if flat else out


def _blur_planes(planes: np.ndarray, diameter: float) -> np.ndarray:
    """:func:`disc_blur`, on a subsampled copy for a wide disc (its runs stay short).

    From :data:`_SUBSAMPLE_AT` samples on, the planes are box-averaged by
    ``f = floor(D / _SUBSAMPLE_AT) + 1``, blurred by the disc whose spread
    added to the box's and the bilinear return's gives the disc's (variances
    ``D'^2 / 16 + f^2 / 4 = D^2 / 16``), and scaled back bilinearly: the blur
    is smooth at that scale, so little is lost, and the runs stay short.
    """
    f = _subsample_factor(diameter)
    if f == 1:
        return disc_blur(planes, diameter)
    from holo2d.render._dof import upsample

    h, w, p = planes.shape
    hp, wp = -(-h // f) * f, -(-w // f) * f
    padded = np.pad(planes, ((0, hp - h), (0, wp - w), (0, 0)), mode="edge")
    small = padded.reshape(hp // f, f, wp // f, f, p).mean((1, 3), dtype=np.float32)
    small = disc_blur(small, math.sqrt(max(diameter * diameter - 4.0 * f * f, 1.0)) / f)
    out = np.empty((h, w, p), np.float32)
    upsample(small, f, out)
    return out


def _subsample_factor(diameter: float) -> int:
    """The box factor :func:`_blur_planes` blurs a disc of ``diameter`` samples at (1: none)."""
    return 1 if diameter < _SUBSAMPLE_AT else int(diameter // _SUBSAMPLE_AT) + 1


def layer_windows(own: np.ndarray, diameter: float, f: int = 1, band: int | None = None):
    """The windows one depth layer is blurred in: every pixel its disc reaches, and no other.

    The image is cut into bands of rows; in each band, the columns within the
    disc's reach (``D / 2 + 2 f + 2`` samples) of the layer's pixels form
    runs, and each run is a window's *core*: the pixels the layer is
    composited on.  The window is the core grown by the margin the blur of
    its pixels reads (``D / 2 + 3 f + 2``), on a grid of ``f`` samples from
    the image's origin (the subsampled blur's boxes fall on the same pixels
    whatever the window), clipped to the image.  Cores do not overlap, and a
    core pixel's blur reads only the window, never its edge, unless that edge
    is the image's: each pixel's value depends on the layer and the disc, not
    on the windows, to float rounding (the blur's running sums start at the
    window's edge; the windows themselves depend on the inputs only, so a
    rendering is repeated to the bit).  :func:`depth_of_field` of a sparse
    layer blurs a fraction of the image.

    Returns
    -------
    list of ``((y0, y1, x0, x1), (cy0, cy1, cx0, cx1))``
    """
    h, w = own.shape
    reach = int(math.ceil(diameter / 2)) + 2 * f + 2
    margin = int(math.ceil(diameter / 2)) + 3 * f + 2
    if band is None:
        band = max(64, 4 * margin)
    rows = np.flatnonzero(own.any(1))
    if rows.size == 0:
        return []

    def grid_lo(v):
        return max(0, (v // f) * f)

    def grid_hi(v, n):
        return min(n, -(-v // f) * f)

    out = []
    for b0 in range(max(0, int(rows[0]) - reach) // band * band, min(h, int(rows[-1]) + 1 + reach),
                    band):
        b1 = min(h, b0 + band)
        cols = own[max(0, b0 - reach):min(h, b1 + reach)].any(0)
        if not cols.any():
            continue
        # the columns within reach of the layer: a dilation by ``reach`` (a running count)
        c = np.concatenate([[0], np.cumsum(cols)])
        lo_i = np.clip(np.arange(w) - reach, 0, w)
        hi_i = np.clip(np.arange(w) + reach + 1, 0, w)
        near = (c[hi_i] - c[lo_i]) > 0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], near.view(np.int8), [0]])))
        starts, stops = edges[::2], edges[1::2]
        # runs closer than two margins share one window (their margins would overlap)
        keep = np.concatenate([[True], starts[1:] - stops[:-1] > 2 * margin])
        group = np.cumsum(keep) - 1
        for g in range(group[-1] + 1):
            cx0, cx1 = int(starts[group == g][0]), int(stops[group == g][-1])
            out.append(((grid_lo(b0 - margin), grid_hi(b1 + margin, h),
                         grid_lo(cx0 - margin), grid_hi(cx1 + margin, w)), (b0, b1, cx0, cx1)))
    return out


def dof_layers(patch_map: np.ndarray, focus: float, aperture: float, scale: float = 1.0,
               tolerance: float = TOLERANCE, max_layers: int = MAX_LAYERS):
    """The depth layers of a pixel patch-size map: edges in ``M`` and each layer's disc.

    The map's range is cut into equal layers, as few as keep the disc's
    diameter ``aperture * scale * |M - focus|`` within ``tolerance`` samples
    inside each (at most ``max_layers``).  A layer's disc is that of its
    mean ``M``.

    Returns
    -------
    labels : (H, W) int array
        The layer of every pixel, 0 = the front (largest ``M``).
    diameters : (n,) float array
        The disc diameter of each layer, in output samples.
    """
    m = np.asarray(patch_map, np.float64)
    lo, hi = float(np.nanmin(m)), float(np.nanmax(m))
    spread = aperture * scale * (hi - lo)
    n = int(min(max_layers, max(1, math.ceil(spread / max(tolerance, 1e-6)))))
    edges = np.linspace(lo, hi, n + 1)
    labels = np.clip(np.searchsorted(edges, np.nan_to_num(m, nan=lo), side="right") - 1, 0, n - 1)
    labels = (n - 1) - labels                       # front first
    diameters = np.zeros(n)
    for j in range(n):
        sel = labels == j
        mean = float(m[sel].mean()) if sel.any() else 0.5 * (edges[n - 1 - j] + edges[n - j])
        diameters[j] = aperture * scale * abs(mean - focus)
    return labels, diameters


def depth_of_field(image: np.ndarray, patch_map: np.ndarray, focus: float, aperture: float,
                   *, scale: float = 1.0, tolerance: float = TOLERANCE,
                   max_layers: int = MAX_LAYERS) -> np.ndarray:
    """Render a focal plane and an aperture from an all-in-focus image and its depth.

    Every pixel of patch size ``M`` is spread into a disc of diameter
    ``aperture * scale * |M - focus|`` samples (SPEC §3, thesis §7.2.1),
    occlusion-aware (module docstring): depth layers blurred each by its
    disc, composited front to back.

    Parameters
    ----------
    image : (H, W[, C]) array
        The all-in-focus image (e.g. :func:`holo2d.render.rpbe.rpbe`'s).
    patch_map : (H, W) array
        Patch size ``M`` of every pixel (:func:`pixel_patch_sizes`).
    focus : float
        The patch size in focus, ``M_f``.
    aperture : float
        ``A``: disc diameter per sample of ``|M - M_f|``; 0 = all in focus.
    scale : float
        Output samples per X-plane sample (``h' / h``): the disc scales with
        the output.
    tolerance, max_layers
        See :func:`dof_layers`.

    Returns
    -------
    (H, W[, C]) float32 array

    Examples
    --------
    >>> img = np.zeros((20, 20), np.float32); img[:, 10:] = 1
    >>> pm = np.where(np.arange(20) < 10, 6.0, 12.0) * np.ones((20, 1))
    >>> out = depth_of_field(img, pm, focus=12.0, aperture=1.0)
    >>> float(out[:, 10:].min()), float(out[10, 9]) == 0.0   # sharp front, no halo behind
    (1.0, True)
    """
    from holo2d.render._dof import composite_layer, layer_planes

    img = np.asarray(image, np.float32)
    pm = np.asarray(patch_map, np.float64)
    if pm.shape != img.shape[:2]:
        raise InputError(f"patch-size map of shape {pm.shape} does not match the image "
                         f"{img.shape[:2]}; give one patch size per pixel")
    for name, v in (("aperture", aperture), ("focus", focus), ("scale", scale)):
        if not math.isfinite(float(v)) or (name != "focus" and float(v) < 0):
            raise InputError(f"depth of field: {name} must be a finite number >= 0, got {v!r}")
    if aperture == 0 or not np.isfinite(pm).any():
        return img.copy()
    flat = img.ndim == 2
    src = img[..., None] if flat else img
    h, w, nc = src.shape
    labels, diameters = dof_layers(pm, float(focus), float(aperture), float(scale), tolerance,
                                   max_layers)
    out = np.zeros((h, w, nc), np.float64)
    acc = np.zeros((h, w), np.float64)
    src = np.ascontiguousarray(src)
    labels = np.ascontiguousarray(labels, np.int64)
    for j, d in enumerate(diameters):
        own = labels == j
        if not own.any():
            continue
        f = _subsample_factor(float(d))
        for (y0, y1, x0, x1), (cy0, cy1, cx0, cx1) in layer_windows(own, float(d), f):
            planes = np.empty((y1 - y0, x1 - x0, nc + 2), np.float32)
            layer_planes(src, labels, j, y0, x0, planes)
            blurred = _blur_planes(planes, float(d))
            core = blurred[cy0 - y0:cy1 - y0, cx0 - x0:cx1 - x0]
            composite_layer(out, acc, core, cy0, cx0, nc, 1e-4)
    res = (out / np.maximum(acc, 1e-12)[..., None]).astype(np.float32)
    np.clip(res, 0.0, 1.0, out=res)
    return res[..., 0] if flat else res


def pixel_patch_sizes(lf, patch_map: np.ndarray, shape, pov=(0.0, 0.0), *, refine: bool = True,
                      spread: float | None = None) -> np.ndarray:
    """The patch size of every output pixel from a per-micro-image map.

    An output pixel at ``X`` shows, in an integral projection, the patch of
    the micro-image whose pitch cell holds ``X`` (SPEC §3: each patch is
    magnified to fill its cell around ``c_k``): it takes that micro-image's
    ``M``.  With ``refine``, the micro-images on a depth edge (RPBe's R6,
    :func:`holo2d.render.rpbe.edge_patch_maps`) get, per pixel, the smaller
    or larger ``M`` of their neighbourhood, whichever renders the more
    photo-consistent samples (the lower multi-view variance, thesis §3.3.2):
    the map follows the occluder's outline inside the cell.

    Parameters
    ----------
    lf : LightField
    patch_map : (L, K) array
    shape : (h', w')
        The output's shape.
    pov : (x, y)
    refine : bool
    spread : float, optional
        The blending spread of the renders compared (default RPBe's).

    Returns
    -------
    (h', w') float64 array
    """
    from holo2d.render._dof import nearest_centre
    from holo2d.render.projection import _grid_affine, output_grid

    pm = np.asarray(patch_map, np.float64)
    if pm.shape != lf.grid_shape:
        raise InputError(f"patch map of shape {pm.shape} does not match the "
                         f"{lf.grid_shape} micro-images")
    xs, ys = output_grid(lf, shape)
    origin, _, ainv = _grid_affine(lf)
    idx = np.empty((len(ys), len(xs)), np.int64)
    # the hex rows' shift and the rotation leave the affine estimate within two micro-images
    nearest_centre(np.ascontiguousarray(lf.centres, np.float64), xs, ys, origin,
                   np.ascontiguousarray(ainv), 2, idx)
    out = pm.reshape(-1)[idx]
    if not refine:
        return out
    from holo2d.render.projection import project_blend
    from holo2d.render.rpbe import SPREAD, edge_patch_maps

    lo, hi, on_edge = edge_patch_maps(pm)
    if not on_edge.any():
        return out
    sp = SPREAD if spread is None else float(spread)
    edge_pix = on_edge.reshape(-1)[idx]
    # the variances are needed on the rows that hold edge pixels only: bands of those rows
    # (project_blend's rows give the same numbers as the whole render's)
    chosen = out.copy()
    for r0, r1 in _row_runs(edge_pix.any(1), gap=16):
        _, var_lo = project_blend(lf, lo, pov=pov, out_height=shape[0], aperture=sp,
                                  return_variance=True, rows=(r0, r1))
        _, var_hi = project_blend(lf, hi, pov=pov, out_height=shape[0], aperture=sp,
                                  return_variance=True, rows=(r0, r1))
        band = idx[r0:r1]
        pick = np.where(var_hi <= var_lo, hi.reshape(-1)[band], lo.reshape(-1)[band])
        chosen[r0:r1] = np.where(edge_pix[r0:r1], pick, out[r0:r1])
    return chosen


def _row_runs(rows: np.ndarray, gap: int = 0):
    """``(r0, r1)`` runs of True in ``rows``, runs fewer than ``gap`` apart joined."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], rows.view(np.int8), [0]])))
    runs = []
    for a, b in zip(edges[::2], edges[1::2]):
        if runs and a - runs[-1][1] < gap:
            runs[-1] = (runs[-1][0], int(b))
        else:
            runs.append((int(a), int(b)))
    return runs


def render_dof(lf, image: np.ndarray, patch_map: np.ndarray, focus: float | None,
               aperture: float, pov=(0.0, 0.0)) -> np.ndarray:
    """Depth of field on a method's native output, from its patch-size map.

    ``patch_map`` is one patch size per micro-image (RPBe, DAPBe:
    :func:`pixel_patch_sizes` gives the pixels') or per output pixel; the
    disc scales with the output (``scale = h' / h`` of the X plane).
    ``focus=None`` focuses on the map's median (the main subject).
    """
    from holo2d.render.projection import output_shape

    pm = np.asarray(patch_map, np.float64)
    shape = image.shape[:2]
    if pm.shape != shape:
        pm = pixel_patch_sizes(lf, pm, shape, pov)
    if focus is None:
        focus = float(np.nanmedian(pm))
    scale = shape[0] / output_shape(lf)[0]
    return depth_of_field(image, pm, float(focus), float(aperture), scale=scale)
