"""Disparity estimation from the similarity map (thesis §4.2.2.2).

The 16 NCC series of a micro-image are merged into one *spatial similarity
estimator* ``theta(k, l, q)``, their mean at every disparity ``q`` (Eq. 16),
and the disparity is the position of its maximum (Eq. 17).

Choices where the thesis is open (SPEC §5), tested in
``tests/test_patches_disparity.py``:

* **Inconsistent series.**  The thesis calls a series ``Sim(r, q)``
  inconsistent when it "starts as a decreasing function and/or ends as an
  increasing function" (§4.2.2.1).  Read on the whole series: it is
  inconsistent when its maximum over its valid ``q`` lies at its first valid
  ``q`` (it only decreases from its start: the centres correlate best, which
  no holoscopic image can do) or at its last valid ``q`` (it is still rising
  where the neighbour ends: the match lies beyond the search region, typically
  a large template whose range stops before the true disparity).  A series
  with fewer than 3 valid values cannot show a peak and is inconsistent too.
  Reading the words locally (``Sim(1) < Sim(0)``) would reject about half of
  the valid series of any textured scene, whose NCC far from the match
  fluctuates at random.  Inconsistent series are left out of Eq. 16.
* **Mean over valid lookups.**  Eq. 16 divides by 16; here the mean at ``q``
  is over the consistent series that are valid at ``q`` (missing border
  neighbours, flat templates and ``q`` beyond a neighbour are NaN, SPEC §3).
  A micro-image without any consistent series falls back to the mean of all
  its valid series, and one without any valid series has ``theta = NaN`` and
  ``Disp = NaN`` (the optimisation, Eq. 18, then gives it its neighbours'
  mean).
"""
from __future__ import annotations

import numpy as np

from holo2d.patches import _disparity

__all__ = ["inconsistent_series", "estimator", "disparity"]


def _compiled_dtype(sim: np.ndarray) -> np.ndarray:
    """``sim`` C-contiguous in float32 or float64, the compiled kernels' types.

    Other floating types become float64 (float16 exactly; the kernels compare
    and sum in float64 anyway).
    """
    if sim.dtype not in (np.float32, np.float64):
        sim = sim.astype(np.float64)
    return np.ascontiguousarray(sim)


def inconsistent_series(sim: np.ndarray) -> np.ndarray:
    """Which NCC series are inconsistent (thesis §4.2.2.1, the two cases).

    Parameters
    ----------
    sim : (..., Q) array
        NCC series over disparity ``q``, NaN where a lookup is not valid.

    Returns
    -------
    (...) bool array
        True where the series' maximum lies at its first or last valid ``q``
        (the series "starts decreasing" or "ends increasing"), or where it has
        fewer than 3 valid values (which includes all-NaN series).  Ties go to
        the first maximum.

    Examples
    --------
    >>> inconsistent_series(np.array([[0.1, 0.5, 0.2], [0.9, 0.5, 0.2], [0.1, 0.2, 0.3]]))
    array([False,  True,  True])
    """
    sim = np.asarray(sim)
    if not np.issubdtype(sim.dtype, np.floating):
        sim = sim.astype(np.float64)
    flat = _compiled_dtype(sim.reshape(-1, sim.shape[-1]))
    out = np.empty(flat.shape[0], bool)
    _disparity.inconsistent(flat, out.view(np.uint8))
    return out.reshape(sim.shape[:-1])


def estimator(sim: np.ndarray, drop_inconsistent: bool = True) -> np.ndarray:
    """The spatial similarity estimator ``theta(k, l, q)`` of thesis Eq. 16.

    ``theta(k, l, q) = mean_r Sim(k, l, r, q)`` over the lookups ``r`` that
    are valid at ``q`` (and consistent, see :func:`inconsistent_series`).

    Parameters
    ----------
    sim : (L, K, R, Q) array
        The similarity map of :func:`holo2d.patches.similarity_map`.
    drop_inconsistent : bool
        Leave inconsistent series out (default).  ``False`` gives the plain
        Eq. 16 mean over all valid lookups.

    Returns
    -------
    (L, K, Q) float64 array
        NCC-like values in ``[-1, 1]``; NaN where no lookup is valid at ``q``.

    Examples
    --------
    >>> sim = np.array([[[[0.1, 0.5, 0.2], [0.3, 0.7, 0.0], [0.9, 0.5, 0.2]]]])
    >>> estimator(sim)[0, 0].round(3)
    array([0.2, 0.6, 0.1])
    """
    sim = np.asarray(sim)
    if not np.issubdtype(sim.dtype, np.floating):
        sim = sim.astype(np.float64)
    *lead, R, Q = sim.shape
    flat = _compiled_dtype(sim.reshape(-1, R, Q))
    out = np.empty((flat.shape[0], Q), np.float64)
    # the consistency test and the mean in one pass; micro-images with no consistent
    # series fall back to all valid ones
    _disparity.estimate(flat, drop_inconsistent, out)
    return out.reshape(tuple(lead) + (Q,))


def disparity(theta: np.ndarray) -> np.ndarray:
    """The disparity matrix ``Disp(k, l)`` of thesis Eq. 17.

    ``Disp(k, l) = pos(theta(k, l, q), max theta(k, l, q))``: the disparity
    ``q`` (in samples) where the estimator is largest; the first such ``q`` on
    ties.

    Parameters
    ----------
    theta : (L, K, Q) array
        The estimator of :func:`estimator`.

    Returns
    -------
    (L, K) float64 array
        Whole numbers of samples; NaN where ``theta`` is all NaN.

    Examples
    --------
    >>> disparity(np.array([[[0.2, 0.6, 0.1], [np.nan, np.nan, np.nan]]]))
    array([[ 1., nan]])
    """
    theta = np.asarray(theta, dtype=np.float64)
    ok = np.isfinite(theta).any(axis=-1)
    pos = np.argmax(np.where(np.isfinite(theta), theta, -np.inf), axis=-1)
    return np.where(ok, pos.astype(np.float64), np.nan)
