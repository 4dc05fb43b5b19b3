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

Both kernels use Eq. 20 inverted: for an output position X the sample of
micro-image k that projects there is ``s = c_k + pov + (X - c_k) PS_k / mu``
(upright; ``c_k - pov - (X - c_k) PS_k / mu`` inverted), so no scattered
sample positions are ever stored.  With one patch size per micro-image
(SSPBe, DAPBe) the kernel is a scatter (``holo2d.render._projection``, the
compiled core: Cython with OpenMP): the
offset ``s - c_k`` then splits into a part that depends on the output column
only and one that depends on the output row only, so the Gaussian's and the
bilinear sampling's terms are tabulated per column and per row of each
micro-image's footprint, and the inner loop is a few multiply-adds.  With a
patch size per output pixel (``pixel_patch_size``, DBe) it is a gather over
the micro-images within reach of each output pixel
(``holo2d.render._gather.blend_gather``, numba).  Both evaluate the same expressions and sum
every pixel's micro-images in the same order; they agree to float rounding
(the weight is ``exp(a) exp(b)`` in one, ``exp(a + b)`` in the other).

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

import numpy as np

from holo2d import threads
from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.render import _projection

__all__ = ["project_blend", "project_blend_edges", "output_shape", "output_grid", "patch_centre_offset", "check_pov"]

_TRUNCATE = 3.0
# below this many (output pixel, micro-image) candidates the scatter kernel runs serially
_SERIAL_PAIRS = 500_000
# the scatter kernel's column tables of one call, at most (renders in slices of rows beyond)
_TABLE_BYTES = 32 << 20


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


def check_pov(lf, pov):
    """Refuse a PoV outside the micro-image (one line naming the limit)."""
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


def _candidate_range(centre, lo0, step, n, mu, half, off, sign, sig, ps, truncate=_TRUNCATE):
    """Conservative index range ``[first, last]`` of the output positions along one axis
    that a micro-image can reach: ``|du| <= truncate sigma`` and ``|off + du| <= half``."""
    dlo = np.maximum(-truncate * sig, -half - off)
    dhi = np.minimum(truncate * sig, half - off)
    if sign > 0:
        plo, phi = centre + dlo * mu / ps, centre + dhi * mu / ps
    else:
        plo, phi = centre - dhi * mu / ps, centre - dlo * mu / ps
    first = np.clip(np.floor((plo - lo0) / step - 0.5) - 1, 0, n - 1).astype(np.int64)
    last = np.clip(np.ceil((phi - lo0) / step - 0.5) + 1, 0, n - 1).astype(np.int64)
    last = np.where(dlo <= dhi, last, first - 1)
    return first, last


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


_EMPTY1 = np.zeros(0)
#: resolution of the lens-gain table the kernel reads, in squared sensor samples
_R2_STEP = 0.25


def _gain_by_r2(table, step, gmin):
    """The radial gain ``table`` (``step`` apart in r) resampled over ``r^2``.

    The kernel reads ``g[int(r^2 / _R2_STEP)]`` (no square root per sample);
    returns ``(g, 1 / _R2_STEP, gmin)``.
    """
    table = np.asarray(table, np.float64)
    rmax = (table.size - 1) * step
    r2 = np.arange(int(rmax * rmax / _R2_STEP) + 1) * _R2_STEP
    g = np.interp(np.sqrt(r2), np.arange(table.size) * step, table)
    return np.ascontiguousarray(g), 1.0 / _R2_STEP, float(gmin)


def _render(lf: LightField, ps, ps_pix, pov, shape, aperture, want_var, gather=False,
            lens_gain=None, include=None, rows=None, truncate=_TRUNCATE, choice=None,
            clip=False, weights=None):
    """Run a kernel on checked inputs; ``(out (h', w', C), wsum, var)``.

    ``weights`` (scatter only): ``(P, L, K)``, a factor on every weight of
    micro-image (l, k) in layer z (P = 1, or 3 with ``choice``); 0 leaves it
    out.

    ``choice = (lo, hi, on_edge)`` (scatter only) renders RPBe's depth-edge
    choice in one pass: the micro-images off ``on_edge`` at ``ps``, those on
    it at ``lo`` and at ``hi``, each layer in its own sums; ``out`` only
    (``wsum`` and ``var`` empty).

    ``gather=False`` (one patch size per micro-image, ``ps``) runs
    the compiled scatter kernel (``_projection.blend_scatter``); ``gather=True``
    runs the per-output-pixel gather (``_gather.blend_gather``), needed for ``ps_pix`` (a non-empty
    ``(h', w')`` array) and kept as the scatter's independent check and
    benchmark baseline on ``ps`` alone (``ps_pix`` of shape ``(0, 0)``).
    ``rows = (r0, r1)`` (scatter only): output rows ``r0 <= i < r1`` of the
    ``shape`` render, the same numbers as those rows of the whole one.
    ``clip``: ``out`` clamped to [0, 1] (by the scatter kernel, band by band).
    """
    xs, ys = output_grid(lf, shape)
    r0, r1 = (0, shape[0]) if rows is None else rows
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    mu_x, mu_y = (float(m) for m in lf.camera.mu)
    ox, oy = (float(o) for o in patch_centre_offset(lf, pov))
    sign = -1.0 if lf.camera.inverted else 1.0
    C = image.shape[-1]
    band = (r1 - r0, shape[1])
    out = np.zeros(band + (C,), np.float32)
    wsum = np.zeros(band if choice is None else (0, 0), np.float32)
    var = np.zeros(band if want_var and choice is None else (0, 0), np.float32)
    centres = np.ascontiguousarray(lf.centres)
    bounds = np.ascontiguousarray(lf.bounds)
    half_x, half_y = lf.camera.pitch_x / 2, lf.camera.pitch_y / 2
    if gather:
        origin, A, Ainv = _grid_affine(lf)
        # reach in grid units: |X - c_k| <= 3 sigma mu / PS = 3 aperture mu, plus slack for
        # the hex row shift and the rotation of the affine index estimate
        reach_l = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_y + 0.05
        reach_k = _TRUNCATE * aperture * max(mu_x, mu_y) / lf.camera.pitch_x + 0.05
        if lf.camera.grid == "hex":
            reach_k += 0.5
            reach_l += 0.5
        reach_k += abs(math.sin(math.radians(lf.camera.rotation))) * reach_l
        from holo2d.render._gather import blend_gather  # numba: compiled on first use
        blend_gather(image, centres, bounds, ps, ps_pix, xs, ys, origin, Ainv, mu_x, mu_y,
                     half_x, half_y, ox, oy, sign, aperture, reach_k, reach_l, out, wsum, var)
        if clip:
            np.clip(out, 0.0, 1.0, out=out)
        return out, wsum, var
    ex0, ey0, ex1, ey1 = lf.extent
    if choice is None:
        layers = [(ps, include)]
    else:
        lo, hi, on_edge = choice
        layers = [(ps, ~on_edge), (lo, on_edge), (hi, on_edge)]
        want_var = True
    ps = np.stack([np.ascontiguousarray(pm, np.float64) for pm, _ in layers])
    sig = aperture * ps
    jc0, jc1 = _candidate_range(centres[..., 0], ex0, (ex1 - ex0) / shape[1], shape[1],
                                mu_x, half_x, ox, sign, sig, ps, truncate)
    ic0, ic1 = _candidate_range(centres[..., 1], ey0, (ey1 - ey0) / shape[0], shape[0],
                                mu_y, half_y, oy, sign, sig, ps, truncate)
    ncand = np.maximum(jc1 - jc0 + 1, 0)
    for z, (_, mask) in enumerate(layers):
        if mask is not None:  # the other micro-images reach no output pixel of this layer
            ncand[z][~mask] = 0
    if weights is not None:
        weights = np.ascontiguousarray(weights, np.float64)
        ncand[weights <= 0] = 0
    # bands of output rows whose sums (float64, C + 1 or C + 2 per pixel) stay in a core's
    # L2 cache (~0.75 MiB); the result depends on neither this nor the thread count
    band_h = int(max(8, min(64, (3 << 18) // (8 * len(layers) * (C + 1 + want_var) * shape[1]))))
    gain, step, gmin = (_EMPTY1, 1.0, 0.0) if lens_gain is None else _gain_by_r2(*lens_gain)
    image = np.ascontiguousarray(image, np.float32)
    bounds = np.ascontiguousarray(bounds, np.int64)
    # the kernel tabulates 48 bytes per candidate column of every micro-image in reach:
    # a big render goes in slices of rows whose tables stay within _TABLE_BYTES (the same
    # numbers: a slice is the same rows of the whole render)
    reach = (ic0 <= np.minimum(ic1, r1 - 1)) & (ic1 >= r0)
    nslices = max(1, min(-(-int(48 * ncand[reach].sum()) // _TABLE_BYTES), -(-(r1 - r0) // 64)))
    cuts = np.linspace(r0, r1, nslices + 1).round().astype(int)
    for b0, b1 in zip(cuts[:-1], cuts[1:]):
        # the slice's rows only; a micro-image off the slice gets none, and no column tables
        s_ic0, s_ic1 = np.maximum(ic0 - b0, 0), np.minimum(ic1 - b0, b1 - b0 - 1)
        s_ncand = np.where(s_ic0 <= s_ic1, ncand, 0)
        xoff = (np.cumsum(s_ncand.ravel()) - s_ncand.ravel()).reshape(s_ncand.shape)
        s_jc0, s_ncand, xoff, s_ic0, s_ic1 = (np.ascontiguousarray(a, np.int64)
                                              for a in (jc0, s_ncand, xoff, s_ic0, s_ic1))
        # a small render runs on this thread: waking the others costs more than it saves
        # on a busy machine (milliseconds per parallel loop)
        small = float((s_ncand * np.maximum(s_ic1 - s_ic0 + 1, 0)).sum()) < _SERIAL_PAIRS
        i0, i1 = b0 - r0, b1 - r0
        _projection.blend_scatter(image, centres, bounds, ps, xs, ys[b0:b1], mu_x, mu_y,
                                  half_x, half_y, ox, oy, sign, aperture, s_jc0, xoff, s_ncand,
                                  s_ic0, s_ic1, band_h, 1 if small else threads.num_threads(),
                                  out[i0:i1], wsum[i0:i1] if wsum.size else wsum,
                                  var[i0:i1] if var.size else var, gain, step, gmin, truncate,
                                  clip, weights)
    return out, wsum, var


def _checked(lf, pov, aperture, truncate, out_height, rows, lens_gain):
    """The arguments both blends share, checked: ``(aperture, truncate, shape, rows, lens_gain)``."""
    check_pov(lf, pov)
    aperture = float(aperture)
    if not (aperture > 0 and math.isfinite(aperture)):
        raise InputError(f"aperture must be positive, got {aperture}")
    truncate = float(truncate)
    if not truncate > 0:
        raise InputError(f"truncate must be positive, got {truncate}")
    shape = output_shape(lf, out_height)
    if rows is not None:
        r0, r1 = (int(r) for r in rows)
        if not 0 <= r0 < r1 <= shape[0]:
            raise InputError(f"rows {rows} are not a band of the {shape[0]} output rows")
        rows = (r0, r1)
    if lens_gain is not None:
        table, step, gmin = lens_gain
        lens_gain = (np.ascontiguousarray(table, np.float64), float(step), float(gmin))
    return aperture, truncate, shape, rows, lens_gain


def _checked_weights(lf, weights, layers):
    """``(layers, L, K)`` float64 weights, finite and >= 0."""
    w = np.asarray(weights, np.float64)
    shape = (layers,) + tuple(lf.grid_shape)
    if w.shape != shape[1:] and w.shape != shape:
        raise InputError(f"micro_weights must be an {shape[1:] if layers == 1 else shape} array, "
                         f"got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise InputError("micro_weights must be finite and >= 0")
    return np.ascontiguousarray(np.broadcast_to(w, shape))


def _checked_mask(lf, mask, name):
    mask = np.asarray(mask, bool)
    if mask.shape != lf.grid_shape:
        raise InputError(f"{name} must be an {lf.grid_shape} mask, got {mask.shape}")
    return mask


def project_blend(lf: LightField, patch_size, pov=(0.0, 0.0), out_height=None,
                  aperture: float = 1.0, return_weights: bool = False,
                  pixel_patch_size=None, return_variance: bool = False, lens_gain=None,
                  micro_images=None, rows=None, truncate: float = _TRUNCATE, clip: bool = False,
                  micro_weights=None):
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
    lens_gain : (table, step, gain_min), optional
        The lens-aperture model as a radial gain profile: ``table[i]`` is
        the relative gain at ``r = i * step`` sensor samples from the
        micro-image centre (linear in between; beyond the table = no
        light).  Samples count with weight ``w g`` and value ``v / g``;
        samples with ``g < gain_min`` are left out
        (:func:`holo2d.aperture.radial_gain`; docs/rpbe.md Eq. R4).  Left
        out, the kernel is exactly the thesis's Eq. 23-28.
    micro_images : (L, K) bool array, optional
        Blend only these micro-images (default all): a partial blend, whose
        weighted sums add to another's (RPBe's depth edges, docs/rpbe.md
        R6).  One patch size per micro-image only.
    rows : (int, int), optional
        Render output rows ``r0 <= i < r1`` only (of the ``out_height``
        render): the same numbers as those rows of the whole image, in a
        fraction of its memory, for renders streamed band by band.  One
        patch size per micro-image only.
    truncate : float
        Samples farther than ``truncate * sigma`` from the patch centre get no
        weight (default 3: below 1.1 % of the weight sum is left out).  One
        patch size per micro-image only.
    clip : bool
        Clamp the image to [0, 1] (as :func:`numpy.clip`), in the kernel
        while each band is in cache: a lens-gain correction may lift a sample
        above full scale.
    micro_weights : (L, K) array, optional
        A factor >= 0 on every weight of each micro-image (default 1; 0
        leaves it out): on a multi-focus camera, how sharp its lens type is
        at its patch size (:func:`holo2d.render.lens_types.type_weights`,
        docs/rpbe.md).  One patch size per micro-image only.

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
    aperture, truncate, shape, rows, lens_gain = _checked(lf, pov, aperture, truncate, out_height,
                                                          rows, lens_gain)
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
    if ((lens_gain is not None or micro_images is not None or micro_weights is not None)
            and pixel_patch_size is not None):
        raise InputError("lens_gain, micro_images and micro_weights need one patch size per "
                         "micro-image")
    if pixel_patch_size is not None and truncate != _TRUNCATE:
        raise InputError("truncate needs one patch size per micro-image")
    if rows is not None and pixel_patch_size is not None:
        raise InputError("rows needs one patch size per micro-image")
    if micro_images is not None:
        micro_images = _checked_mask(lf, micro_images, "micro_images")
    if micro_weights is not None:
        micro_weights = _checked_weights(lf, micro_weights, 1)
    out, wsum, var = _render(lf, ps, ps_pix, pov, shape, aperture, return_variance,
                             gather=pixel_patch_size is not None, lens_gain=lens_gain,
                             include=micro_images, rows=rows, truncate=truncate, clip=clip,
                             weights=micro_weights)
    result = out[..., 0] if lf.image.ndim == 2 else out
    if not (return_weights or return_variance):
        return result
    extra = (result,) + ((wsum,) if return_weights else ()) + ((var,) if return_variance else ())
    return extra


def project_blend_edges(lf: LightField, patch_size, lo, hi, on_edge, pov=(0.0, 0.0),
                        out_height=None, aperture: float = 1.0, lens_gain=None, rows=None,
                        truncate: float = _TRUNCATE, clip: bool = False, micro_weights=None):
    """Blend with a per-pixel depth choice at depth edges, in one pass (docs/rpbe.md R6).

    The micro-images off ``on_edge`` are blended at ``patch_size``, those on
    it twice, at ``lo`` and at ``hi``; every output pixel keeps the merge of
    the off-edge sums with the ``lo`` or the ``hi`` sums whose samples agree
    best (the lower multi-view variance, DBe's data term, thesis §3.3.2),
    ``hi`` (the front surface) on ties.  Each of the three layers adds to its
    own sums (Eq. 27-28 and the sum of squares) in the compiled kernel's band
    of output rows, and the choice is made there, so no partial blend is
    ever stored: the numbers of :func:`holo2d.render.rpbe.merge_blends` and
    :func:`holo2d.render.rpbe.choose_by_consistency` on three
    :func:`project_blend` partial blends, in double precision throughout.

    Parameters
    ----------
    lf, patch_size, pov, out_height, aperture, lens_gain, rows, truncate, clip
        As :func:`project_blend` (one patch size per micro-image).
    lo, hi : (L, K) arrays
        The two patch sizes of the depth-edge micro-images.
    on_edge : (L, K) bool array
        The depth-edge micro-images.
    micro_weights : (3, L, K) array, optional
        Factors on the weights of the micro-images at ``patch_size``, at
        ``lo`` and at ``hi`` (as :func:`project_blend`'s, per layer: the
        sharpness of a lens type depends on the patch size it is used at).

    Returns
    -------
    image : (h', w'[, C]) float32 array

    Examples
    --------
    >>> import numpy as np
    >>> from holo2d.camera import Camera, light_field
    >>> lf = light_field(np.full((40, 60), 0.25, np.float32), Camera(pitch_x=10))
    >>> edge = np.zeros(lf.grid_shape, bool); edge[:, 2] = True
    >>> img = project_blend_edges(lf, 4.0, 3.0, 5.0, edge, out_height=20)
    >>> img.shape, round(float(img.mean()), 4)
    ((20, 30), 0.25)
    """
    aperture, truncate, shape, rows, lens_gain = _checked(lf, pov, aperture, truncate, out_height,
                                                          rows, lens_gain)
    ps, lo, hi = (_patch_array(lf, a) for a in (patch_size, lo, hi))
    on_edge = _checked_mask(lf, on_edge, "on_edge")
    if micro_weights is not None:
        micro_weights = _checked_weights(lf, micro_weights, 3)
    out, _, _ = _render(lf, ps, None, pov, shape, aperture, True, lens_gain=lens_gain,
                        rows=rows, truncate=truncate, choice=(lo, hi, on_edge), clip=clip,
                        weights=micro_weights)
    return out[..., 0] if lf.image.ndim == 2 else out
