"""DAPBe: Disparity-Assisted Patch Blending, the thesis's all-in-focus method (chapter 4).

The composition of thesis Fig. 4.1 after pre-processing (§4.2.1, done when
the :class:`~holo2d.camera.LightField` is built):

1. micro-image patch-size computation (§4.2.2, :mod:`holo2d.patches`):
   similarity map (Eq. 9-12), estimator and disparity (Eq. 16-17),
   optimisation (Eq. 18), ``PS = D`` — computed for the requested PoV;
2. integral projection (§4.2.3, Eq. 19-20), scaling (§4.2.4, Eq. 21-22),
   interpolation and blending (§4.2.5, Eq. 23-28): the shared kernel
   :func:`holo2d.render.projection.project_blend` with one patch size per
   micro-image.

There is no focus plane to choose: every micro-image is projected at the
scale of the scene element at its centre (+ PoV).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.methods import register

__all__ = ["dapbe", "DapbeResult"]


@dataclass(frozen=True, eq=False)
class DapbeResult:
    """Every intermediate of a DAPBe extraction (thesis Fig. 4.1).

    Attributes
    ----------
    similarity : (L, K, 16, Q) float32 array
        ``Sim(k, l, r, q)``, Eq. 12 (:func:`holo2d.patches.similarity_map`).
    estimator : (L, K, Q) float64 array
        ``theta(k, l, q)``, Eq. 16.
    disparity : (L, K) float64 array
        ``Disp(k, l)``, Eq. 17.
    patch_map : (L, K) float64 array
        The micro-image patch-size matrix ``Patch(k, l)`` after Eq. 18
        (``PS = D``), on the light field's ``(L, K)`` grid.
    branch : (L, K) int8 array
        Which branch of Eq. 18 each micro-image took (1, 2 or 3).
    image : (h', w'[, C]) float32 array
        The all-in-focus 2D image.
    pov : (float, float)
        The point of view the patch sizes and the image are for.
    """

    similarity: np.ndarray
    estimator: np.ndarray
    disparity: np.ndarray
    patch_map: np.ndarray
    branch: np.ndarray
    image: np.ndarray
    pov: tuple

    @property
    def patch_sizes(self) -> np.ndarray:
        """Alias of :attr:`patch_map`."""
        return self.patch_map


@register("dapbe", has_patch_map=True,
          description="DAPBe (ch. 4): all in focus, one patch size per micro-image from NCC disparity")
def dapbe(lf: LightField, *, pov=(0.0, 0.0), out_height=None, return_intermediates: bool = False,
          template_sizes=None, drop_inconsistent: bool = True, aperture: float = 1.0,
          patch_map=None, lens_types: bool = False):
    """Disparity-Assisted Patch Blending (thesis chapter 4): an all-in-focus 2D image.

    Computes a patch size for every micro-image from the image itself
    (§4.2.2, Eq. 9-18, at this PoV) and renders the X plane with them by
    integral projection and Gaussian blending (§4.2.3-4.2.5, Eq. 19-28).

    Parameters
    ----------
    lf : LightField
        The 4D view of the pre-processed image.
    pov : (x, y)
        Point of view in micro-image samples (upright frame, ``(0, 0)`` =
        centre); the patch sizes are recomputed for it (§4.2.2.1).
    out_height : int, optional
        Output height ``h'`` (Eq. 21); default the X plane's resolution.
    return_intermediates : bool
        Return a :class:`DapbeResult` with every intermediate instead of the
        image alone.
    template_sizes : sequence of int, optional
        NCC template sizes; default the thesis's {7, 11, 15, 23} scaled to the
        micro-image size (:func:`holo2d.patches.scaled_template_sizes`).
    drop_inconsistent : bool
        Leave the thesis's "inconsistent" NCC series out of Eq. 16 (default).
    aperture : float
        Gaussian spread in units of ``PS_k`` (1 = thesis Eq. 26).
    patch_map : (L, K) array, optional
        Skip §4.2.2 and render with these patch sizes (e.g. a map computed
        once for several outputs at the same PoV).
    lens_types : bool
        On a multi-focus camera (SPEC §2), weight every micro-image by how
        sharp its lens type is at its patch size
        (:func:`holo2d.render.lens_types.type_weights`); off by default, so
        that the method stays the thesis's.

    Returns
    -------
    image : (h', w'[, C]) float32 array
        Or a :class:`DapbeResult` with ``return_intermediates=True``.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> raw = np.random.default_rng(0).random((120, 150), np.float32)
    >>> dapbe(light_field(raw, Camera(pitch_x=30)), out_height=60).shape
    (60, 75)
    """
    # The numba kernels load here, not at import: ``import holo2d`` and the
    # CLI's start stay free of numba's start-up (docs/benchmarks.md).
    from holo2d.patches import disparity, estimator, optimise_patch_sizes, similarity_map
    from holo2d.render.projection import project_blend

    from holo2d.render.lens_types import resolve, type_weights

    pov = (float(pov[0]), float(pov[1]))
    use_types = resolve(lf, bool(lens_types))
    if patch_map is not None:
        ps = np.asarray(patch_map, np.float64)
        if ps.shape != lf.grid_shape:
            raise InputError(f"patch map of shape {ps.shape} does not match the "
                             f"{lf.grid_shape} micro-images")
        image = project_blend(lf, ps, pov=pov, out_height=out_height, aperture=aperture,
                              micro_weights=type_weights(lf, ps) if use_types else None)
        if not return_intermediates:
            return image
        nan = np.full(lf.grid_shape, np.nan)
        return DapbeResult(np.empty(lf.grid_shape + (0, 0), np.float32),
                           np.empty(lf.grid_shape + (0,)), nan, ps,
                           np.zeros(lf.grid_shape, np.int8), image, pov)
    sim = similarity_map(lf, pov, template_sizes)
    theta = estimator(sim, drop_inconsistent=drop_inconsistent)
    disp = disparity(theta)
    ps, branch = optimise_patch_sizes(theta, disp, return_branch=True)
    image = project_blend(lf, ps, pov=pov, out_height=out_height, aperture=aperture,
                          micro_weights=type_weights(lf, ps) if use_types else None)
    if not return_intermediates:
        return image
    return DapbeResult(sim, theta, disp, ps, branch, image, pov)
