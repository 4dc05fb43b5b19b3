"""Multi-focus cameras: how sharp each micro-image's lens type is at a patch size.

A multi-focus camera (SPEC §2 ``lens_types``, e.g. Raytrix) interleaves
micro-lenses of a few types, type ``t`` focused at the patch size ``M_t``.
A scene point of patch size ``M`` is blurred in a type-``t`` micro-image by
a disc of diameter about ``b_t = |M - M_t|`` sensor samples (thin lens).
Rendering uses this twice (docs/rpbe.md, "Multi-focus cameras"):

* **weights** (:func:`type_weights`): a micro-image used at patch size
  ``PS`` counts with ``w = exp(-(b - b*)^2 / (2 tau^2))``, ``b*`` the blur of
  the sharpest type at that ``PS``: the sharpest type gets weight 1, a type
  one focus step blurrier (3 samples on a camera of types 6, 9, 12) about
  ``exp(-4.5) = 0.011``, so a blurred type never mixes in where a
  sharp one sees the same point, and still fills in where none does;
* **deconvolution** (:func:`deconvolve`): a micro-image whose type is
  blurred by a disc of at most :data:`DECONV_MAX` samples at its patch size
  (between two foci, or beyond the nearest and farthest focus, where no
  type is sharp) is Wiener-deconvolved by that disc before it is blended;
* **same-type matching** (:func:`with_same_type_lookups`): beyond the
  nearest focus every type is blurred, each differently, and the adjacent
  micro-images (all of other types) match poorly; the second-ring
  neighbours, ``sqrt(3)`` pitches away, are of the reference's own type,
  equally blurred, and their lookups join the estimator there.
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError

__all__ = ["focus_map", "type_weights", "has_lens_types", "resolve", "disc_otf", "deconvolve",
           "beyond_foci", "same_type_ring", "with_same_type_lookups", "TAU", "DECONV_NSR",
           "DECONV_MAX"]

#: the blur (sensor samples) beyond the sharpest type's at which a type's weight falls to
#: exp(-1/2)
TAU = 1.0
#: noise-to-signal power ratio of the Wiener deconvolution by a type's disc
DECONV_NSR = 0.03
#: the largest disc (diameter, sensor samples) a micro-image is deconvolved by; a wider one
#: has its first zero well below the sampling rate and is left as it is (its weight is small)
DECONV_MAX = 3.0
#: a disc narrower than this (sensor samples) is left alone: it changes nothing visible
DECONV_MIN = 0.3


def has_lens_types(lf: LightField) -> bool:
    """The camera has more than one lens type (a multi-focus camera)."""
    return len(lf.camera.lens_types) > 1


def resolve(lf: LightField, lens_types) -> bool:
    """The ``lens_types`` option of a method: ``None`` = use them when the camera has them."""
    if lens_types is None:
        return has_lens_types(lf)
    if lens_types and not lf.camera.lens_types:
        raise InputError("lens_types=True needs a camera with lens_types (SPEC §2); "
                         "give --camera with its lens types")
    return bool(lens_types) and bool(lf.camera.lens_types)


def focus_map(lf: LightField) -> np.ndarray:
    """``(L, K)``: the focus patch size ``M_t`` of every micro-image's lens type."""
    foci = np.array([t.focus_patch for t in lf.camera.lens_types], np.float64)
    return foci[lf.lens_types]


def type_weights(lf: LightField, patch_size, tau: float = TAU, relief: float = 0.0) -> np.ndarray:
    """Weight of every micro-image at a patch size, by how sharp its type is there.

    ``w = exp(-(b - b*)^2 / (2 tau^2))`` with ``b = |PS - M_t|`` the blur
    diameter (sensor samples) of the micro-image's type at ``PS`` and ``b*``
    the smallest blur of any type at that ``PS`` (SPEC §2 thin-lens defocus).

    Parameters
    ----------
    lf : LightField
        With ``camera.lens_types``.
    patch_size : float or (L, K) or (P, L, K) array
        The patch size each micro-image is rendered at.
    tau : float
        Blur tolerance in samples.
    relief : float
        The share of a blur that :func:`deconvolve` undoes (discs of
        :data:`DECONV_MIN` to :data:`DECONV_MAX` samples) counted as gone:
        such a blur counts as ``(1 - relief) b``.  0 for micro-images blended
        as they are.

    Returns
    -------
    weights : array of ``patch_size``'s broadcast shape with (L, K), in (0, 1]

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> cam = Camera(pitch_x=10, grid="hex", lens_types=[
    ...     {"offset": (0, 0), "focus_patch": 3}, {"offset": (1, 0), "focus_patch": 4},
    ...     {"offset": (2, 0), "focus_patch": 5}])
    >>> lf = light_field(np.zeros((40, 60), np.float32), cam)
    >>> w = type_weights(lf, 3.0)
    >>> lf.lens_types[0, :3].tolist(), np.round(w[0, :3], 3).tolist()
    ([0, 1, 2], [1.0, 0.607, 0.135])
    """
    foci = np.array([t.focus_patch for t in lf.camera.lens_types], np.float64)
    ps = np.asarray(patch_size, np.float64)
    f = foci[lf.lens_types]

    def effective(b):
        if not relief:
            return b
        return np.where((b >= DECONV_MIN) & (b <= DECONV_MAX), (1.0 - relief) * b, b)

    blur = effective(np.abs(ps - f))
    best = np.min(effective(np.abs(ps[..., None] - foci)), axis=-1)
    return np.exp(-0.5 * ((blur - best) / float(tau)) ** 2)


def disc_otf(diameter, shape) -> np.ndarray:
    """The optical transfer function of a uniform disc (thin-lens defocus, SPEC §2).

    ``H(rho) = 2 J1(pi b rho) / (pi b rho)`` for a disc of diameter ``b``
    samples at the radial frequency ``rho`` (cycles per sample), on the
    ``numpy.fft.fftfreq`` grid of ``shape``; 1 at ``rho = 0``.

    Parameters
    ----------
    diameter : float or (N,) array
    shape : (n_y, n_x)

    Returns
    -------
    (n_y, n_x) or (N, n_y, n_x) float64 array

    Examples
    --------
    A disc of 3 samples keeps 45 % at a quarter of the sampling rate and
    inverts the contrast at half of it (its first zero is at 0.41):

    >>> h = disc_otf(3.0, (16, 16))
    >>> float(h[0, 0]), round(float(h[0, 4]), 3), round(float(h[0, 8]), 3)
    (1.0, 0.449, -0.12)
    """
    from scipy.special import j1

    ny, nx = shape
    rho = np.hypot(np.fft.fftfreq(ny)[:, None], np.fft.fftfreq(nx)[None, :])
    x = np.pi * np.asarray(diameter, np.float64)[..., None, None] * rho
    safe = np.where(x > 1e-9, x, 1.0)
    return np.where(x > 1e-9, 2.0 * j1(safe) / safe, 1.0)


def deconvolve(lf: LightField, patch_size, nsr: float = DECONV_NSR,
               max_blur: float = DECONV_MAX, skip=None) -> LightField:
    """The light field with each micro-image Wiener-deconvolved by its type's disc.

    A micro-image rendered at patch size ``PS`` whose type is focused at
    ``M_t`` is the scene blurred by a disc of ``b = |PS - M_t|`` samples
    (SPEC §2).  Its pitch cell (``lf.bounds``, mirrored at its borders) is
    filtered by ``G = H (1 + nsr) / (H^2 + nsr)``, ``H`` the disc's
    :func:`disc_otf`: the Wiener filter for a noise-to-signal ratio
    ``nsr``, scaled so that the mean level is kept.  Only discs of
    :data:`DECONV_MIN` to ``max_blur`` samples are undone; a wider one
    loses whole bands (``H`` crosses zero below half the sampling rate) and
    is left as it is.  docs/rpbe.md, "Multi-focus cameras", T3.

    Parameters
    ----------
    lf : LightField
        With ``camera.lens_types``.
    patch_size : (L, K) array
        The patch size each micro-image is rendered at.
    nsr : float
        Wiener noise-to-signal power ratio.
    max_blur : float
        The widest disc (samples) that is undone.
    skip : (L, K) bool array, optional
        Micro-images left as they are.

    Returns
    -------
    LightField
        A new one on a copy of ``lf.image`` (``lf`` is not changed).

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> cam = Camera(pitch_x=16, grid="hex", lens_types=[
    ...     {"offset": (0, 0), "focus_patch": 4}, {"offset": (1, 0), "focus_patch": 6},
    ...     {"offset": (2, 0), "focus_patch": 8}])
    >>> lf = light_field(np.full((64, 96), 0.5, np.float32), cam)
    >>> out = deconvolve(lf, np.full(lf.grid_shape, 5.0))
    >>> bool(np.allclose(out.image, 0.5, atol=1e-5)), out.image is lf.image
    (True, False)
    """
    from holo2d.camera import light_field

    ps = np.asarray(patch_size, np.float64)
    blur = np.abs(ps - focus_map(lf))
    todo = (blur >= DECONV_MIN) & (blur <= max_blur)
    if skip is not None:
        todo &= ~np.asarray(skip, bool)
    image = lf.image if lf.image.ndim == 3 else lf.image[..., None]
    out = image.copy()
    x_lo, x_hi, y_lo, y_hi = lf.bounds
    h = int((y_hi - y_lo).max()) + 1
    w = int((x_hi - x_lo).max()) + 1
    # the cell mirrored to twice its size: the filter's reach (a few samples) stays
    # inside its own micro-image, and the FFT's wrap-around meets mirrored content
    n_y, n_x = 2 * h, 2 * w
    lo, hi = min(0.0, float(image.min())), max(1.0, float(image.max()))
    ls, ks = np.nonzero(todo)
    chunk = 256
    for start in range(0, ls.size, chunk):
        li, ki = ls[start:start + chunk], ks[start:start + chunk]
        stack = np.empty((li.size, n_y, n_x, image.shape[-1]), np.float64)
        cells = []
        for j, (l, k) in enumerate(zip(li, ki)):
            ys = slice(y_lo[l, k], y_hi[l, k] + 1)
            xs = slice(x_lo[l, k], x_hi[l, k] + 1)
            cell = image[ys, xs]
            ch, cw = cell.shape[:2]
            py, px = (n_y - ch) // 2, (n_x - cw) // 2
            stack[j] = np.pad(cell, ((py, n_y - ch - py), (px, n_x - cw - px), (0, 0)),
                              mode="symmetric")
            cells.append((ys, xs, py, px, ch, cw))
        otf = disc_otf(blur[li, ki], (n_y, n_x))
        gain = otf * (1.0 + nsr) / (otf * otf + nsr)
        res = np.fft.ifft2(np.fft.fft2(stack, axes=(1, 2)) * gain[..., None], axes=(1, 2)).real
        for j, (ys, xs, py, px, ch, cw) in enumerate(cells):
            out[ys, xs] = np.clip(res[j, py:py + ch, px:px + cw], lo, hi)
    return light_field(out if lf.image.ndim == 3 else out[..., 0], lf.camera)


def same_type_ring(lf: LightField) -> bool:
    """The second-ring neighbours of every micro-image are of its own lens type.

    True for three types on the three sub-lattices of a hexagonal grid (the
    Raytrix arrangement, SPEC §2); then
    :func:`holo2d.patches.similarity_map` with ``ring=2`` matches equally
    blurred micro-images.
    """
    from holo2d.patches.similarity import neighbours

    if lf.camera.grid != "hex" or not has_lens_types(lf):
        return False
    nb = neighbours(lf, ring=2)
    ok = nb[..., 0] >= 0
    if not ok.any():
        return False
    t = lf.lens_types
    other = t[np.where(ok, nb[..., 0], 0), np.where(ok, nb[..., 1], 0)]
    return bool(np.all(other[ok] == np.broadcast_to(t[..., None], other.shape)[ok]))


def beyond_foci(lf: LightField, patch_size, tau: float = TAU) -> np.ndarray:
    """``(L, K)`` bool: the patch size lies more than ``tau`` below the nearest focus.

    There every type is blurred by more than ``tau`` samples (SPEC §2), and
    the scene is far enough that the same-type lookups, whose disparity is
    ``sqrt(3) PS`` samples, stay inside the micro-image.
    """
    foci = np.array([t.focus_patch for t in lf.camera.lens_types], np.float64)
    return np.asarray(patch_size, np.float64) < foci.min() - float(tau)


def with_same_type_lookups(lf: LightField, sim: np.ndarray, theta: np.ndarray, where,
                           pov=(0.0, 0.0), template_sizes=None) -> np.ndarray:
    """The estimator (thesis Eq. 16) with the same-type lookups added at ``where``.

    At the micro-images ``where`` (e.g. :func:`beyond_foci`), the 16
    series of the adjacent neighbours (``sim``) and the 16 of the
    second-ring neighbours (``similarity_map(..., ring=2)``, of the same
    lens type when :func:`same_type_ring`) are merged into one estimator;
    elsewhere ``theta`` is kept.  Nothing changes where the second ring is
    not of the reference's type.

    Returns
    -------
    (L, K, Q') float64 array, ``Q'`` the longer of the two series (NaN-padded)
    """
    from holo2d.patches import estimator, similarity_map

    where = np.asarray(where, bool)
    if not where.any() or not same_type_ring(lf):
        return theta
    sim2 = similarity_map(lf, pov, template_sizes, ring=2)
    Q = max(sim.shape[-1], sim2.shape[-1])

    def pad(a):
        if a.shape[-1] == Q:
            return a
        return np.concatenate([a, np.full(a.shape[:-1] + (Q - a.shape[-1],), np.nan, a.dtype)], -1)

    out = pad(np.asarray(theta, np.float64))
    both = np.concatenate([pad(sim[where]), pad(sim2[where])], axis=-2)
    out[where] = estimator(both)
    return out
