"""Patch-size optimisation of the disparity matrix (thesis §4.2.2.3, Eq. 18).

Two statistical models flag and replace outliers of ``Disp(k, l)``:

* the **global model** ``Gm = [mean(D) - sigma(D), mean(D) + sigma(D)]`` over
  all micro-images;
* the **local plus global model** ``LGm = Gm U [mean(D'') - sigma(D''),
  mean(D'') + sigma(D'')]`` with ``D''`` the disparities of the 8 adjacent
  micro-images.

Eq. 18 keeps a disparity inside ``Gm`` (branch 1); replaces one outside it by
a disparity ``q`` inside ``LGm`` chosen from its estimator ``theta(k, l, q)``,
local maxima first and then the remaining ``q`` by decreasing similarity
(branch 2); and, when no ``q`` of the estimator lies in ``LGm``, by the local
mean (branch 3).  Finally the patch size is the disparity, ``PS = D``.

Choices where the thesis is open (SPEC §5), tested in
``tests/test_patches_optimise.py``:

* ``sigma`` is Eq. 11's standard deviation (divisor ``n - 1``), globally and
  locally; a local set with a single value has ``sigma = 0``.
* The 8 adjacent micro-images are the 3 x 3 neighbourhood on the ``(L, K)``
  index grid (on a hexagonal grid two of them are second neighbours, 1.3
  pitches away); at the border only the existing ones are used, and NaN
  disparities (micro-images with no valid lookup) are skipped.  All
  micro-images are adjusted from the *input* disparities (no cascading).
* Intervals are closed and ``q`` are the whole disparities where ``theta`` is
  finite.  A local maximum is an interior ``q`` with ``theta(q-1) < theta(q)
  >= theta(q+1)``; the ends of the series are not local maxima (a maximum at
  an end is an "inconsistent" shape, §4.2.2.1).
* The text says all ``q`` are considered "except for the maximum"; since the
  maximum is ``D`` and ``D`` is outside ``Gm``, it can only be in ``LGm`` through
  the local interval, i.e. when the neighbours agree with it.  It is then kept,
  as Eq. 18's ``pos(theta, max(theta n LGm))`` says.
* A NaN disparity is outside ``Gm``; with an all-NaN estimator it takes branch
  3.  A local mean that does not exist (no finite neighbour) falls back to the
  global mean.
* ``PS = D`` is clipped below at 1 sample: a patch size of 0 (``q = 0``,
  infinite depth) cannot be projected (Eq. 19-20 divide by it).
"""
from __future__ import annotations

import numpy as np

__all__ = ["global_model", "local_statistics", "local_maxima", "optimise_patch_sizes",
           "MIN_PATCH_SIZE"]

#: the smallest patch size returned (samples)
MIN_PATCH_SIZE = 1.0


def global_model(disp: np.ndarray) -> tuple[float, float]:
    """The global model ``Gm = [mean - sigma, mean + sigma]`` of the disparities.

    Parameters
    ----------
    disp : (L, K) array
        ``Disp(k, l)``; NaN entries are skipped.

    Returns
    -------
    (low, high) : floats
        NaN, NaN when no disparity is finite.

    Examples
    --------
    >>> global_model(np.array([[2.0, 4.0], [6.0, np.nan]]))
    (2.0, 6.0)
    """
    d = np.asarray(disp, np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return float("nan"), float("nan")
    mean = float(d.mean())
    sigma = float(d.std(ddof=1)) if d.size > 1 else 0.0
    return mean - sigma, mean + sigma


def local_statistics(disp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and Eq. 11 standard deviation of the 8 adjacent disparities.

    Returns
    -------
    mean, sigma : (L, K) float64 arrays
        ``mean`` is NaN where no adjacent disparity is finite; ``sigma`` is 0
        where fewer than two are.

    Examples
    --------
    >>> d = np.array([[1.0, 2.0, 3.0], [4.0, 50.0, 6.0], [7.0, 8.0, 9.0]])
    >>> m, s = local_statistics(d)
    >>> float(m[1, 1]), round(float(s[1, 1]), 4)
    (5.0, 2.9277)
    """
    d = np.asarray(disp, np.float64)
    L, K = d.shape
    pad = np.full((L + 2, K + 2), np.nan)
    pad[1:-1, 1:-1] = d
    stack = np.stack([pad[1 + dl:1 + dl + L, 1 + dk:1 + dk + K]
                      for dl in (-1, 0, 1) for dk in (-1, 0, 1) if (dl, dk) != (0, 0)])
    ok = np.isfinite(stack)
    n = ok.sum(axis=0)
    vals = np.where(ok, stack, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, vals.sum(axis=0) / np.maximum(n, 1), np.nan)
        dev = np.where(ok, stack - mean, 0.0)
        var = (dev ** 2).sum(axis=0) / np.maximum(n - 1, 1)
    sigma = np.where(n > 1, np.sqrt(var), 0.0)
    return mean, sigma


def local_maxima(theta: np.ndarray) -> np.ndarray:
    """Interior local maxima of each estimator series: ``theta(q-1) < theta(q) >= theta(q+1)``.

    Examples
    --------
    >>> local_maxima(np.array([0.5, 0.1, 0.3, 0.3, 0.2, 0.6]))
    array([False, False,  True, False, False, False])
    """
    t = np.asarray(theta, np.float64)
    out = np.zeros(t.shape, bool)
    if t.shape[-1] < 3:
        return out
    mid = t[..., 1:-1]
    with np.errstate(invalid="ignore"):
        out[..., 1:-1] = (mid > t[..., :-2]) & (mid >= t[..., 2:])
    return out


def optimise_patch_sizes(theta: np.ndarray, disp: np.ndarray, return_branch: bool = False):
    """The patch-size matrix ``Patch(k, l)`` of thesis Eq. 18 (§4.2.2.3).

    ::

        Patch(k, l) = Disp(k, l)                      if Disp(k, l) in Gm
                    = pos(theta, max(theta n LGm))    if not, and some q of theta is in LGm
                    = mean(D'')                       otherwise

    where in the second branch the local maxima of ``theta(k, l, .)`` inside
    ``LGm`` are considered first (the highest one wins) and then the remaining
    ``q`` inside ``LGm`` by decreasing ``theta``.  Then ``PS = D``.

    Parameters
    ----------
    theta : (L, K, Q) array
        The estimator of Eq. 16 (:func:`holo2d.patches.estimator`).
    disp : (L, K) array
        ``Disp(k, l)`` of Eq. 17 (:func:`holo2d.patches.disparity`).
    return_branch : bool
        Also return which branch of Eq. 18 each micro-image took.

    Returns
    -------
    patch_size : (L, K) float64 array
        In samples, at least :data:`MIN_PATCH_SIZE`.
    branch : (L, K) int8 array, only with ``return_branch``
        1, 2 or 3.

    Examples
    --------
    >>> theta = np.zeros((3, 3, 12)); theta[..., 5] = 1.0
    >>> theta[1, 1, 11] = 2.0; theta[1, 1, 6] = 1.5   # an outlier with a second peak
    >>> disp = np.full((3, 3), 5.0); disp[1, 1] = 11.0
    >>> optimise_patch_sizes(theta, disp)[1, 1]
    np.float64(6.0)
    """
    theta = np.asarray(theta, np.float64)
    disp = np.asarray(disp, np.float64)
    L, K, Q = theta.shape
    if disp.shape != (L, K):
        raise ValueError(f"disp has shape {disp.shape}, expected {(L, K)}")
    g_lo, g_hi = global_model(disp)
    loc_mean, loc_sigma = local_statistics(disp)
    with np.errstate(invalid="ignore"):
        in_gm = (disp >= g_lo) & (disp <= g_hi)
    # branch 2: candidates q in LGm = Gm U [local mean +/- local sigma]
    q = np.arange(Q, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        in_lgm = (((q >= g_lo) & (q <= g_hi))[None, None, :]
                  | ((q[None, None, :] >= (loc_mean - loc_sigma)[..., None])
                     & (q[None, None, :] <= (loc_mean + loc_sigma)[..., None])))
    cand = in_lgm & np.isfinite(theta)
    peak = cand & local_maxima(theta)
    score_peak = np.where(peak, theta, -np.inf)
    score_any = np.where(cand, theta, -np.inf)
    has_peak = peak.any(axis=-1)
    has_any = cand.any(axis=-1)
    pick = np.where(has_peak, np.argmax(score_peak, axis=-1), np.argmax(score_any, axis=-1))
    # branch 3: local mean (global mean where no finite neighbour)
    finite = disp[np.isfinite(disp)]
    g_mean = float(finite.mean()) if finite.size else float("nan")
    fallback = np.where(np.isfinite(loc_mean), loc_mean, g_mean)
    branch = np.where(in_gm, 1, np.where(has_any, 2, 3)).astype(np.int8)
    out = np.where(branch == 1, disp, np.where(branch == 2, pick.astype(np.float64), fallback))
    if not np.isfinite(out).all():
        # no finite disparity anywhere (e.g. a uniform image): nothing to go by
        out = np.where(np.isfinite(out), out, MIN_PATCH_SIZE)
    out = np.maximum(out, MIN_PATCH_SIZE)
    return (out, branch) if return_branch else out
