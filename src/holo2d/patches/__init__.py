"""Micro-image patch-size computation (thesis §4.2.2), one module per sub-module.

* :mod:`~holo2d.patches.similarity` — §4.2.2.1, the similarity map
  ``Sim(k, l, r, q)`` (NCC, Eq. 9-12);
* :mod:`~holo2d.patches.disparity` — §4.2.2.2, the estimator ``theta(k, l, q)``
  (Eq. 16) and the disparity ``Disp(k, l)`` (Eq. 17);
* :mod:`~holo2d.patches.optimise` — §4.2.2.3, outlier replacement by the
  Gm / LGm models (Eq. 18) and ``PS = D``.

:func:`patch_sizes` runs the whole chain.
"""
from __future__ import annotations

import numpy as np

from holo2d.patches.disparity import disparity, estimator, inconsistent_series
from holo2d.patches.optimise import optimise_patch_sizes
from holo2d.patches.similarity import scaled_template_sizes, similarity_map

__all__ = ["similarity_map", "estimator", "disparity", "optimise_patch_sizes",
           "patch_sizes", "inconsistent_series", "scaled_template_sizes"]


def patch_sizes(lf, pov=(0.0, 0.0), template_sizes=None, drop_inconsistent=True) -> np.ndarray:
    """The micro-image patch-size matrix of thesis §4.2.2 (Eq. 9-18).

    ``similarity_map`` -> ``estimator`` -> ``disparity`` ->
    ``optimise_patch_sizes``: the patch size ``PS_k`` (in samples, the
    disparity of the micro-image's centre region + PoV between adjacent
    micro-images) of every complete micro-image.

    Parameters
    ----------
    lf : LightField
    pov : (x, y), optional
        Point of view in micro-image samples (upright frame); the patch sizes
        are computed around it, as §4.2.2.1 says.
    template_sizes : sequence of int, optional
        See :func:`similarity_map`.
    drop_inconsistent : bool
        See :func:`estimator`.

    Returns
    -------
    (L, K) float64 array

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> lf = light_field(np.random.default_rng(0).random((120, 120), np.float32), Camera(pitch_x=30))
    >>> patch_sizes(lf).shape
    (4, 4)
    """
    sim = similarity_map(lf, pov, template_sizes)
    theta = estimator(sim, drop_inconsistent=drop_inconsistent)
    return optimise_patch_sizes(theta, disparity(theta))
