"""RPBe: Robust Patch Blending, holo2d's all-in-focus method beyond the thesis (the default).

DAPBe (thesis chapter 4, :mod:`holo2d.render.dapbe`) with what its own
analysis (§6.1.1, §7.1) and a comparison with TLCT asked for, each part
kept because it earns its place (docs/rpbe.md has the equations R1-R6 and
the ablation):

1. **Sub-pixel patch sizes** (R1): the thesis's similarity map and estimator
   (Eq. 9-16), the disparity refined to the vertex of the parabola through
   the estimator's maximum and its two neighbours, not the whole sample of
   Eq. 17.
2. **A confidence per micro-image and a regularised patch-size map** (R2,
   R3): the estimator's peak height above its median is the confidence; a
   micro-image whose estimator has no interior peak, or too low a
   confidence (flat and smooth regions, where NCC has nothing to match),
   takes the median of its reliable neighbours on the micro-image graph
   (:func:`holo2d.patches.depth_labels.fill_unreliable`), and isolated
   outliers are replaced by the median of their 3 x 3 neighbourhood.
3. **The lens-aperture model** (R4): every sample is weighted by the
   relative gain of its micro-lens and corrected by it; samples outside
   the aperture get no weight (:mod:`holo2d.aperture`).  No dark gap enters
   the blend.  Where the gain stays above :data:`FLAT_GAIN` over the
   blending kernel's reach, the plain (faster) kernel is used.
4. **A narrow blending kernel** (R5): ``sigma = 0.4 PS_k`` instead of
   ``PS_k``: each output pixel blends the micro-images that see it near
   their centre, so a small patch-size error no longer smears the image.
5. **Per-pixel depth choice at depth edges** (R6): a micro-image whose 3 x 3
   neighbourhood spans more than :data:`EDGE` samples of patch size is
   rendered twice, at the smallest and at the largest of them; every output
   pixel it reaches keeps the render whose samples agree best (the lower
   multi-view variance, DBe's data term, thesis §3.3.2), the front surface
   (larger size) on ties.

On a multi-focus camera (SPEC §2 ``lens_types``) the types enter both
halves (docs/rpbe.md T1-T5, :mod:`holo2d.render.lens_types`): same-type
lookups where every type is blurred and a 3 x 3 median off the depth edges
in the patch sizes; type weights, a wider kernel and deconvolution by each
type's disc in the blend.

Steps 1-2 run once per PoV; steps 3-5 use the shared kernel
:func:`holo2d.render.projection.project_blend`.  No depth input and no
per-scene tuning: every constant below was set on synthetic scenes of
seeds that the benchmarks then no longer use (docs/rpbe.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.medians import nanmedian
from holo2d.methods import register

__all__ = ["rpbe", "RpbeResult", "subpixel_patch_sizes", "regularise_patch_sizes", "smooth_patch_sizes",
           "edge_patch_maps", "merge_blends", "choose_by_consistency", "SPREAD", "MIN_CONFIDENCE", "OUTLIER", "EDGE"]

#: Gaussian spread in units of the patch size (R5; DAPBe's Eq. 26 uses 1)
SPREAD = 0.4
#: below this estimator peak height above its median a micro-image is unreliable (R2)
MIN_CONFIDENCE = 0.1
#: a patch size this far (samples) from its 3 x 3 median is an outlier (R3)
OUTLIER = 1.5
#: a 3 x 3 neighbourhood spanning this many samples of patch size is a depth edge (R6)
EDGE = 1.0
#: the blending kernel's reach in units of its spread (R5); a cut at 2.5 sigma saves 15-20 % of
#: the time at the same PSNR but strengthens the pattern at the pitch on square grids (docs/rpbe.md)
TRUNCATE = 3.0
#: a lens gain at least this high over the kernel's reach is treated as flat (R4)
FLAT_GAIN = 0.98
#: blur tolerance (samples) of the lens-type weights on multi-focus cameras
TYPE_TAU = 1.0
#: Gaussian spread on multi-focus cameras: one micro-image in three is sharp, and the
#: sharp ones lie sqrt(3) pitches apart on a hexagonal grid
TYPE_SPREAD = 0.55
#: the share of a deconvolved type blur (T3) that the type weights count as undone (T1)
TYPE_RELIEF = 0.5
#: on multi-focus cameras the regularised map takes the 3 x 3 median wherever the
#: neighbourhood spans at most this many samples (T5): twice R6's depth-edge span
TYPE_SMOOTH = 2.0
#: smallest micro-image (samples across) the NCC search can work in
MIN_SAMPLES = 8


@dataclass(frozen=True, eq=False)
class RpbeResult:
    """An RPBe extraction and its intermediates.

    Attributes
    ----------
    image : (h', w'[, C]) float32 array
    patch_map : (L, K) float64 array
        The regularised sub-pixel patch sizes (R3).
    raw_patch_map : (L, K) float64 array
        The sub-pixel disparity of every micro-image before regularisation
        (R1; NaN where the estimator is all NaN).
    confidence : (L, K) float64 array
        Estimator peak height above its median (R2; 0 where none).
    reliable : (L, K) bool array
    on_edge : (L, K) bool array
        The depth-edge micro-images, rendered at two patch sizes (R6).
    pov : (float, float)
    """

    image: np.ndarray
    patch_map: np.ndarray
    raw_patch_map: np.ndarray
    confidence: np.ndarray
    reliable: np.ndarray
    on_edge: np.ndarray
    pov: tuple

    @property
    def patch_sizes(self) -> np.ndarray:
        """Alias of :attr:`patch_map`."""
        return self.patch_map


def subpixel_patch_sizes(theta: np.ndarray):
    """Sub-pixel disparity and confidence of every micro-image (docs/rpbe.md R1-R2).

    Parameters
    ----------
    theta : (L, K, Q) array
        The spatial similarity estimator of thesis Eq. 16
        (:func:`holo2d.patches.estimator`).

    Returns
    -------
    q : (L, K) float64 array
        Eq. 17's ``argmax`` refined by the parabola through the maximum and
        its two neighbours (R1); NaN where ``theta`` is all NaN.
    confidence : (L, K) float64 array
        ``max theta - median theta`` (R2), 0 where undefined.
    interior : (L, K) bool array
        The maximum is inside the search range (a peak, not a slope).

    Examples
    --------
    >>> th = np.array([[[0.0, 0.2, 0.8, 0.6, 0.1]]])
    >>> q, c, ok = subpixel_patch_sizes(th)
    >>> round(float(q[0, 0]), 3), round(float(c[0, 0]), 2), bool(ok[0, 0])
    (2.25, 0.6, True)
    """
    from holo2d.patches.depth_labels import series_peak

    theta = np.asarray(theta, np.float64)
    q, peak, interior = series_peak(theta, subpixel=True)
    med = nanmedian(theta, axis=-1)  # NaN for an all-NaN series, silently
    with np.errstate(invalid="ignore"):
        conf = np.nan_to_num(peak - med, nan=0.0)
    return q, conf, interior


def _neighbourhoods(a: np.ndarray) -> np.ndarray:
    """The 3 x 3 neighbourhood of every micro-image, ``(L, K, 3, 3)``, edges repeated.

    The border rule of ``scipy.ndimage``'s ``mode="nearest"``: the median,
    minimum and maximum over it are that module's 3 x 3 filters, without
    importing it (a fifth of a second of a small extraction).
    """
    return np.lib.stride_tricks.sliding_window_view(np.pad(a, 1, mode="edge"), (3, 3))


def regularise_patch_sizes(q: np.ndarray, confidence: np.ndarray, interior: np.ndarray,
                           min_confidence: float = MIN_CONFIDENCE, outlier: float = OUTLIER):
    """The regularised patch-size map on the micro-image graph (docs/rpbe.md R2-R3).

    Unreliable micro-images (no interior peak, confidence below
    ``min_confidence``, or no estimate) take the median of their reliable 8
    neighbours, holes growing shut from their rim
    (:func:`holo2d.patches.depth_labels.fill_unreliable`); then a value
    more than ``outlier`` samples from the median of its 3 x 3
    neighbourhood is replaced by that median.  Depth edges survive: a
    median keeps a step between two populated sides.

    Returns
    -------
    patch_map : (L, K) float64 array
    reliable : (L, K) bool array

    Examples
    --------
    >>> q = np.full((4, 4), 6.0); q[1, 1] = 14.0; q[2, 2] = np.nan
    >>> conf = np.full((4, 4), 0.5); ok = np.isfinite(q)
    >>> pm, rel = regularise_patch_sizes(q, conf, ok)
    >>> float(pm[1, 1]), float(pm[2, 2]), bool(rel[2, 2])
    (6.0, 6.0, False)
    """
    from holo2d.patches.depth_labels import fill_unreliable

    q = np.asarray(q, np.float64)
    reliable = np.isfinite(q) & interior & (confidence >= min_confidence)
    default = float(nanmedian(q)) if np.isfinite(q).any() else 1.0
    filled = fill_unreliable(q, reliable, default)
    med = nanmedian(_neighbourhoods(filled), axis=(-2, -1))  # filled: no NaN
    out = np.where(np.abs(filled - med) > outlier, med, filled)
    return out, reliable


def smooth_patch_sizes(patch_map: np.ndarray, span: float = TYPE_SMOOTH) -> np.ndarray:
    """The 3 x 3 median of the patch-size map where it is no depth edge (docs/rpbe.md T5).

    On a multi-focus camera every estimate matches differently blurred
    neighbours and scatters more than through one lens type; a micro-image
    whose 3 x 3 neighbourhood spans at most ``span`` samples takes the
    neighbourhood's median, a wider span (a depth edge) keeps its value.
    ``span <= 0`` returns the map unchanged.

    Examples
    --------
    >>> pm = np.array([[5.0, 5.2, 4.9, 9.0], [5.1, 6.4, 5.0, 9.0], [4.8, 5.0, 5.1, 9.0]])
    >>> smooth_patch_sizes(pm)[1].tolist()
    [5.0, 5.0, 5.0, 9.0]
    """
    pm = np.asarray(patch_map, np.float64)
    if span <= 0:
        return pm
    win = _neighbourhoods(pm)
    wide = win.max(axis=(-2, -1)) - win.min(axis=(-2, -1)) > span
    return np.where(wide, pm, np.median(win, axis=(-2, -1)))


def edge_patch_maps(patch_map: np.ndarray, edge: float = EDGE):
    """The two candidate patch-size maps of the depth-edge micro-images (docs/rpbe.md R6).

    A micro-image is on a depth edge where the patch sizes of its 3 x 3
    neighbourhood span more than ``edge`` samples; there the maps hold the
    smallest and the largest of them, elsewhere both hold ``patch_map``.

    Returns
    -------
    lo, hi : (L, K) float64 arrays
    on_edge : (L, K) bool array

    Examples
    --------
    >>> pm = np.array([[6.0, 6.0, 6.0, 11.0, 11.0, 11.0]])
    >>> lo, hi, on = edge_patch_maps(pm)
    >>> lo.tolist(), hi.tolist()
    ([[6.0, 6.0, 6.0, 6.0, 11.0, 11.0]], [[6.0, 6.0, 11.0, 11.0, 11.0, 11.0]])
    """
    pm = np.asarray(patch_map, np.float64)
    win = _neighbourhoods(pm)
    hi_k = win.max(axis=(-2, -1))
    lo_k = win.min(axis=(-2, -1))
    on_edge = hi_k - lo_k > edge
    return np.where(on_edge, lo_k, pm), np.where(on_edge, hi_k, pm), on_edge


def merge_blends(a, b):
    """Two partial blends of disjoint micro-images as one: ``(image, variance, weight)``.

    ``a`` and ``b`` are ``(image, weight, variance)`` from
    :func:`~holo2d.render.projection.project_blend` with
    ``return_weights=True, return_variance=True``; their weighted sums
    (Eq. 27-28 and the sum of squares) are recovered and added.  (RPBe
    adds the sums themselves, in double precision, in the kernel's band of
    output rows, and makes the choice of :func:`choose_by_consistency` there:
    :func:`holo2d.render.projection.project_blend_edges`.)
    """
    img_a, w_a, v_a = a
    img_b, w_b, v_b = b
    gray = img_a.ndim == 2
    if gray:
        img_a, img_b = img_a[..., None], img_b[..., None]
    C = img_a.shape[-1]
    w_a = w_a.astype(np.float64)
    w_b = w_b.astype(np.float64)
    s1 = img_a * w_a[..., None] + img_b * w_b[..., None]
    s2 = (v_a * w_a * C + (img_a * img_a).sum(-1) * w_a
          + v_b * w_b * C + (img_b * img_b).sum(-1) * w_b)
    w = w_a + w_b
    safe = np.where(w > 0, w, 1.0)
    mean = s1 / safe[..., None]
    var = np.maximum(s2 / safe / C - (mean * mean).sum(-1) / C, 0.0)
    mean = mean.astype(np.float32)
    return (mean[..., 0] if gray else mean), var, w


def choose_by_consistency(img_lo, var_lo, w_lo, img_hi, var_hi, w_hi):
    """Per pixel, the render whose samples agree best (docs/rpbe.md R6).

    Where the two renders differ (a depth-edge micro-image reaches the
    pixel), the one with the lower multi-view variance (DBe's data term,
    thesis §3.3.2) is kept, the front surface (``hi``) on ties; elsewhere
    they are the same image.
    """
    take_hi = (w_hi > 0) & ((var_hi <= var_lo) | (w_lo <= 0))
    if img_lo.ndim == 3:
        take_hi = take_hi[..., None]
    return np.where(take_hi, img_hi, img_lo).astype(np.float32)


@register("rpbe", has_patch_map=True,
          description="RPBe (default): all in focus; sub-pixel, regularised patch sizes, "
                      "lens-aperture weights, narrow occlusion-robust blending")
def rpbe(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
         template_sizes=None, spread: float = SPREAD, lens_aperture: bool = True, subpixel: bool = True, regularise: bool = True,
         edges: bool = True, patch_map=None, edge: float = EDGE, truncate: float = TRUNCATE,
         lens_types=None, type_tau: float = TYPE_TAU, type_spread: float = TYPE_SPREAD,
         type_deconvolve: bool = True, type_same: bool = True, type_smooth: float = TYPE_SMOOTH):
    """Robust Patch Blending: an all-in-focus 2D image (docs/rpbe.md).

    Parameters
    ----------
    lf : LightField
        The 4D view of the pre-processed image.
    pov : (x, y)
        Point of view in micro-image samples (upright frame).
    out_height : int, optional
        Output height (Eq. 21); default the X plane's resolution.
    return_intermediates : bool
        Return an :class:`RpbeResult` instead of the image alone.
    template_sizes : sequence of int, optional
        NCC template sizes; default DAPBe's, scaled to the micro-image.
    spread : float
        Gaussian spread in units of ``PS_k`` (R5).
    lens_aperture : bool
        Weight and correct samples by the lens-aperture model (R4).
    subpixel, regularise : bool
        R1 and R2-R3; off = DAPBe's integer Eq. 17 and Eq. 18 (for the
        ablation in docs/rpbe.md).
    edges : bool
        The per-pixel depth choice at depth edges (R6).
    patch_map : (L, K) array, optional
        Skip the patch-size estimation and render with these.
    edge : float
        The patch-size span of a 3 x 3 neighbourhood beyond which a
        micro-image is on a depth edge (R6).
    truncate : float
        The blending kernel's reach in units of its spread (R5).
    lens_types : bool, optional
        Use the camera's lens types (docs/rpbe.md T1-T3); default: when it
        has more than one.
    type_tau, type_spread : float
        T1's blur tolerance and T2's spread on multi-focus cameras.
    type_deconvolve : bool
        T3: undo each micro-image's type blur at its patch size
        (:func:`holo2d.render.lens_types.deconvolve`) before blending.
    type_same : bool
        T4: where the first estimate lies beyond the nearest focus (every
        type blurred), match against the same-type neighbours as well
        (:func:`holo2d.render.lens_types.with_same_type_lookups`).
    type_smooth : float
        T5: the regularised map takes the median of every 3 x 3
        neighbourhood spanning at most this many samples
        (:func:`smooth_patch_sizes`); 0 turns it off.

    Returns
    -------
    image : (h', w'[, C]) float32 array, or :class:`RpbeResult`

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> raw = np.random.default_rng(0).random((120, 150), np.float32)
    >>> rpbe(light_field(raw, Camera(pitch_x=30)), out_height=60).shape
    (60, 75)
    """
    from holo2d.aperture import radial_gain
    from holo2d.patches import disparity, estimator, optimise_patch_sizes, similarity_map
    from holo2d.render.lens_types import (beyond_foci, deconvolve, resolve as resolve_types,
                                          type_weights, with_same_type_lookups)
    from holo2d.render.projection import project_blend, project_blend_edges

    pov = (float(pov[0]), float(pov[1]))
    if min(lf.samples) < MIN_SAMPLES and patch_map is None:
        raise InputError(f"micro-images of {min(lf.samples)} samples are too small for RPBe's "
                         f"patch matching (at least {MIN_SAMPLES}); use --method sspbe --patch M "
                         "or --method ave")
    if patch_map is not None:
        ps = np.asarray(patch_map, np.float64)
        if ps.shape != lf.grid_shape:
            raise InputError(f"patch map of shape {ps.shape} does not match the "
                             f"{lf.grid_shape} micro-images")
        q = ps
        conf = np.ones(ps.shape)
        reliable = np.ones(ps.shape, bool)
    use_types = resolve_types(lf, lens_types)
    if patch_map is None:
        def patch_sizes(theta):
            if subpixel:
                q, conf, interior = subpixel_patch_sizes(theta)
            else:
                q = disparity(theta)
                conf = np.ones(q.shape)
                interior = np.isfinite(q)
            if regularise:
                ps, reliable = regularise_patch_sizes(q, conf, interior)
                if use_types:
                    ps = smooth_patch_sizes(ps, type_smooth)
            else:
                ps = optimise_patch_sizes(theta, q)
                reliable = np.isfinite(q)
            return q, conf, reliable, np.clip(ps, 1.0, None)

        sim = similarity_map(lf, pov, template_sizes)
        theta = estimator(sim)
        q, conf, reliable, ps = patch_sizes(theta)
        if use_types and type_same:
            far = beyond_foci(lf, ps, type_tau)
            if far.any():
                theta = with_same_type_lookups(lf, sim, theta, far, pov, template_sizes)
                q, conf, reliable, ps = patch_sizes(theta)
    if use_types:
        spread = type_spread
    gain = radial_gain(lf) if lens_aperture else None
    if gain is not None:
        # samples reach r <= truncate sigma = truncate spread PS from the patch centre: where
        # the lens is flat (within 2 %) out to there, the plain kernel serves
        table, step, _ = gain
        reach = truncate * spread * float(ps.max()) + float(np.hypot(*pov)) + 1.0
        if table[:int(reach / step) + 2].min() >= FLAT_GAIN:
            gain = None
    lo, hi, on_edge = edge_patch_maps(ps, edge) if edges else (ps, ps, np.zeros(ps.shape, bool))
    relief = 0.0
    if use_types and type_deconvolve:
        lf = deconvolve(lf, ps)
        relief = TYPE_RELIEF

    # clip: the lens-gain correction (R4) may lift a sample a hair above full scale
    if not on_edge.any():
        image = project_blend(lf, ps, pov=pov, out_height=out_height, aperture=spread,
                              lens_gain=gain, truncate=truncate, clip=True,
                              micro_weights=(type_weights(lf, ps, type_tau, relief)
                                             if use_types else None))
    else:
        # the micro-images off the edges once, those on them at both sizes, each in
        # its own sums, and the choice per pixel, in one pass of the kernel
        weights = (type_weights(lf, np.stack([ps, lo, hi]), type_tau, relief)
                   if use_types else None)
        image = project_blend_edges(lf, ps, lo, hi, on_edge, pov=pov, out_height=out_height,
                                    aperture=spread, lens_gain=gain, truncate=truncate,
                                    clip=True, micro_weights=weights)
    if not return_intermediates:
        return image
    return RpbeResult(image, ps, q, conf, reliable, on_edge, pov)
