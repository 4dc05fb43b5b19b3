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
   the blend.
4. **A narrow blending kernel** (R5): ``sigma = 0.4 PS_k`` instead of
   ``PS_k``: each output pixel blends the micro-images that see it near
   their centre, so a small patch-size error no longer smears the image.
5. **Occlusion-robust blending** (R6): a second blend in which every
   sample's weight is multiplied by ``exp(-|v - ref|^2 / 2 tau^2)``, ``ref``
   being the first blend: across a depth edge the micro-images projected at
   the other layer's patch size disagree with the consensus and drop out.
6. **Per-pixel patch sizes at depth edges** (R7): where the patch sizes of
   the micro-images around a pixel differ by more than :data:`EDGE`
   samples, the pixel is rendered at the smallest and at the largest of
   them, every micro-image projected at that one size, and keeps the one
   whose samples agree best (the lower multi-view variance, DBe's data
   term, thesis §3.3.2); the front surface (larger size) wins ties.

Steps 1-2 run once per PoV; steps 3-5 are options of the shared kernel
:func:`holo2d.render.projection.project_blend`.  No depth input and no
per-scene tuning: every constant below was set on synthetic scenes of
seeds that the benchmarks then no longer use (docs/rpbe.md).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.methods import register

__all__ = ["rpbe", "RpbeResult", "subpixel_patch_sizes", "regularise_patch_sizes",
           "edge_candidates", "render_edges", "SPREAD", "TAU", "MIN_CONFIDENCE", "OUTLIER", "EDGE"]

#: Gaussian spread in units of the patch size (R5; DAPBe's Eq. 26 uses 1)
SPREAD = 0.4
#: scale of the occlusion-robust weight, in [0, 1] intensity units (R6)
TAU = 0.06
#: below this estimator peak height above its median a micro-image is unreliable (R2)
MIN_CONFIDENCE = 0.1
#: a patch size this far (samples) from its 3 x 3 median is an outlier (R3)
OUTLIER = 1.5
#: patch sizes around a pixel this far apart (samples) make it a depth-edge pixel (R7)
EDGE = 1.0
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
    first_blend : (h', w'[, C]) float32 array
        The blend before the occlusion-robust pass (R5).
    pov : (float, float)
    """

    image: np.ndarray
    patch_map: np.ndarray
    raw_patch_map: np.ndarray
    confidence: np.ndarray
    reliable: np.ndarray
    first_blend: np.ndarray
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
    (2.3, 0.6, True)
    """
    from holo2d.patches.depth_labels import series_peak

    theta = np.asarray(theta, np.float64)
    q, peak, interior = series_peak(theta, subpixel=True)
    with np.errstate(invalid="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            med = np.nanmedian(theta, axis=-1)
        conf = np.nan_to_num(peak - med, nan=0.0)
    return q, conf, interior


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
    default = float(np.nanmedian(q)) if np.isfinite(q).any() else 1.0
    filled = fill_unreliable(q, reliable, default)
    med = median_filter(filled, size=3, mode="nearest")
    out = np.where(np.abs(filled - med) > outlier, med, filled)
    return out, reliable


def edge_candidates(lf: LightField, patch_map: np.ndarray, shape, edge: float = EDGE):
    """Per output pixel, the smallest and largest patch size around it (docs/rpbe.md R7).

    Each output pixel belongs to the micro-image whose centre is nearest its
    X position; its candidates are the minimum and maximum of
    ``patch_map`` over that micro-image and its 8 grid neighbours.

    Returns
    -------
    lo, hi : (h', w') float64 arrays
        NaN where ``hi - lo <= edge`` (no depth edge near the pixel).
    """
    from scipy.ndimage import maximum_filter, minimum_filter

    from holo2d.render.projection import nearest_micro_image

    hi_k = maximum_filter(patch_map, size=3, mode="nearest").ravel()
    lo_k = minimum_filter(patch_map, size=3, mode="nearest").ravel()
    near = np.flatnonzero(hi_k - lo_k > edge)
    lo = np.full(shape, np.nan)
    hi = np.full(shape, np.nan)
    if near.size == 0:
        return lo, hi
    idx = nearest_micro_image(lf, shape)
    at_edge = np.isin(idx, near)
    lo[at_edge] = lo_k[idx[at_edge]]
    hi[at_edge] = hi_k[idx[at_edge]]
    return lo, hi


def render_edges(lf: LightField, image: np.ndarray, lo: np.ndarray, hi: np.ndarray, pov,
                 out_height=None, spread: float = SPREAD) -> np.ndarray:
    """Re-render the depth-edge pixels at their best candidate patch size (docs/rpbe.md R7).

    Every pixel where ``lo`` is not NaN is projected from all micro-images
    at ``lo`` and at ``hi`` (:func:`~holo2d.render.projection.project_blend`
    with ``pixel_patch_size``); the candidate with the lower multi-view
    variance replaces the pixel, ``hi`` (the front surface) on ties.
    ``out_height`` is the one ``image`` was rendered with.
    """
    from holo2d.render.projection import project_blend

    at = ~np.isnan(lo)
    if not at.any():
        return image
    img_lo, w_lo, v_lo = project_blend(lf, None, pov=pov, out_height=out_height,
                                       aperture=spread, pixel_patch_size=lo,
                                       return_weights=True, return_variance=True)
    img_hi, w_hi, v_hi = project_blend(lf, None, pov=pov, out_height=out_height,
                                       aperture=spread, pixel_patch_size=hi,
                                       return_weights=True, return_variance=True)
    take_hi = at & (w_hi > 0) & ((v_hi <= v_lo) | (w_lo <= 0))
    take_lo = at & ~take_hi & (w_lo > 0)
    out = image.copy()
    out[take_hi] = img_hi[take_hi]
    out[take_lo] = img_lo[take_lo]
    return out


@register("rpbe", has_patch_map=True,
          description="RPBe (default): all in focus; sub-pixel, regularised patch sizes, "
                      "lens-aperture weights, narrow occlusion-robust blending")
def rpbe(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
         template_sizes=None, spread: float = SPREAD, tau: float | None = TAU,
         lens_aperture: bool = True, subpixel: bool = True, regularise: bool = True,
         edges: bool = True, patch_map=None):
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
    tau : float or None
        Scale of the occlusion-robust weights (R6); None = one blend only.
    lens_aperture : bool
        Weight and correct samples by the lens-aperture model (R4).
    subpixel, regularise : bool
        R1 and R2-R3; off = DAPBe's integer Eq. 17 and Eq. 18 (for the
        ablation in docs/rpbe.md).
    edges : bool
        Per-pixel patch sizes at depth edges (R7).
    patch_map : (L, K) array, optional
        Skip the patch-size estimation and render with these.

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
    from holo2d.render.projection import project_blend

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
    else:
        theta = estimator(similarity_map(lf, pov, template_sizes))
        if subpixel:
            q, conf, interior = subpixel_patch_sizes(theta)
        else:
            q = disparity(theta)
            conf = np.ones(q.shape)
            interior = np.isfinite(q)
        if regularise:
            ps, reliable = regularise_patch_sizes(q, conf, interior)
        else:
            ps = optimise_patch_sizes(theta, q)
            reliable = np.isfinite(q)
        ps = np.clip(ps, 1.0, None)
    gain = radial_gain(lf) if lens_aperture else None
    first = project_blend(lf, ps, pov=pov, out_height=out_height, aperture=spread,
                          lens_gain=gain)
    image = first
    if tau is not None:
        image, wsum = project_blend(lf, ps, pov=pov, out_height=out_height, aperture=spread,
                                    lens_gain=gain, reference=first, tau=tau,
                                    return_weights=True)
        # pixels where the robust weights left nothing keep the first blend
        empty = wsum <= 0
        if empty.any():
            image[empty] = first[empty]
    if edges:
        lo, hi = edge_candidates(lf, ps, image.shape[:2])
        image = render_edges(lf, image, lo, hi, pov, out_height, spread)
    if not return_intermediates:
        return image
    return RpbeResult(image, ps, q, conf, reliable, first, pov)
