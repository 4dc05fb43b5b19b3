"""Image quality metrics of 2D extractions (SPEC §7, thesis §5.2).

No-reference, as published and with the published models, offline:

* :func:`niqe` — NIQE (Mittal, Soundararajan & Bovik 2013), lower is better;
* :func:`brisque` — BRISQUE (Mittal, Moorthy & Bovik 2012), lower is better;
* :func:`aqi` — anisotropic quality index (Gabarda & Cristóbal 2007), higher
  is better.

Full-reference, against a ground truth: :func:`psnr` and :func:`ssim`.
Holoscopy-aware: :func:`seam_index` (patch seams on the micro-lens
boundaries, 1 = none), :func:`periodic_seam` (the same at a pitch the image
shows, no camera needed) and :func:`hiq` (holo2d's no-reference quality
index of extractions, an SSIM estimate learnt on rendered scenes of many
content sources, higher is better).  Raw-referenced:
:func:`reprojection_score` (how well an extraction, re-projected through the
camera model, predicts the raw's micro-images; no training, higher is
better).  :func:`train_niqe` fits NIQE's pristine model on other images;
``niqe(image, model="synthetic")`` and ``brisque(image, model="synthetic")``
use the models retrained on holo2d's synthetic scenes.  :func:`normalise_minmax` maps a set of scores to
[0, 1], as the thesis does before comparing metrics (§5.2).

Every function takes a gray ``(M, N)`` or RGB ``(M, N, 3)`` image, ``uint8``
or float in [0, 1] (SPEC §1), and raises :class:`holo2d.errors.InputError`
with one line naming the problem for input it cannot rate.
"""
from __future__ import annotations

import numpy as np

from holo2d.errors import InputError
from holo2d.metrics.aqi import aqi
from holo2d.metrics.brisque import brisque
from holo2d.metrics.full_reference import psnr, ssim
from holo2d.metrics.hiq import hiq, hiq_features
from holo2d.metrics.niqe import niqe, train_niqe
from holo2d.metrics.reprojection import reprojection_score
from holo2d.metrics.seam import periodic_seam, seam_index

__all__ = ["niqe", "brisque", "aqi", "psnr", "ssim", "seam_index", "periodic_seam", "hiq",
           "hiq_features", "reprojection_score", "train_niqe", "normalise_minmax"]


def normalise_minmax(values) -> np.ndarray:
    """Min-max normalise a set of scores to [0, 1] (thesis §5.2).

    ``(v - min) / (max - min)`` over the set; the direction of the metric is
    kept (for NIQE and BRISQUE 0 is still the best of the set, for AQI the
    worst).  A set whose values are all equal maps to zeros.  Infinite values
    (PSNR of an exact copy) are refused.

    Parameters
    ----------
    values : sequence of float

    Returns
    -------
    normalised : (K,) float64 array

    Examples
    --------
    >>> normalise_minmax([3.0, 5.0, 4.0]).tolist()
    [0.0, 1.0, 0.5]
    """
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    if v.size == 0:
        return v
    if not np.isfinite(v).all():
        raise InputError("cannot normalise scores with NaN or infinite values "
                         "(e.g. the PSNR of an exact copy); leave that image out")
    lo, hi = float(v.min()), float(v.max())
    if hi == lo:
        return np.zeros_like(v)
    return (v - lo) / (hi - lo)
