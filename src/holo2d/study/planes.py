"""The focus planes of a study image and what each method is run with there (thesis §5.1.2).

The thesis chose 1-5 planes of focus per scene (Tables 5.7 and 5.8);
:func:`focus_planes` chooses them from the scene's patch-size distribution,
:func:`extraction_plan` lists the extractions of every method at them.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from holo2d.errors import InputError


@dataclass(frozen=True)
class FocusPlane:
    """A plane of focus chosen from a patch-size distribution.

    Attributes
    ----------
    m : float
        The patch size of the plane, in samples (0.1 sample steps).
    share : float
        Share of the micro-images this plane focuses (their patch size lies
        within the tolerance of ``m`` and no earlier plane took them).
    low, high : float
        Range of those micro-images' patch sizes.
    """

    m: float
    share: float
    low: float
    high: float


def focus_planes(patch_sizes, max_planes=5, tolerance=1.0, coverage=0.9, min_share=0.05):
    """Planes of focus for a scene: the modes of its patch-size distribution.

    The thesis extracted each scene with the texture methods at 1-5 planes
    of focus, one per scene element that could be brought into focus
    (Table 5.8 names them: "Background, Trees, Water Splash, Fountain"), and
    at fewer planes where fewer were viable (Table 5.7).  This is that rule
    made automatic, on the patch sizes ``M`` of the micro-images:

    1. a plane at ``M`` focuses the micro-images with ``|M_k - M| <= tolerance``;
    2. greedily, the next plane is put where it focuses the most micro-images
       not focused yet (candidate positions: the patch sizes themselves, ties
       to the smaller ``M``); the plane is the median of the patch sizes it
       takes, rounded to 0.1 sample;
    3. planes are added until ``coverage`` of the micro-images are focused,
       ``max_planes`` are chosen, or the next plane would focus fewer than
       ``min_share`` of them (too small an element to be a plane of focus).

    A layered scene thus gets one plane per layer (the modes, largest
    first); a continuous depth ramp gets planes spread along it about
    ``2 * tolerance`` apart (like quantiles).  The default tolerance of one
    sample is twice the resolution of SSPe, which rounds ``M`` to whole samples.

    Parameters
    ----------
    patch_sizes : array_like
        Patch sizes, e.g. an ``(L, K)`` map per micro-image; NaN and values
        <= 0 are left out.
    max_planes : int
        At most this many planes (1-5 in the thesis).
    tolerance : float
        Half width, in samples, of the patch sizes one plane focuses.
    coverage : float
        Stop once this share of the micro-images is focused.
    min_share : float
        Smallest share a plane must focus (the first plane is always kept).

    Returns
    -------
    list of FocusPlane
        In order of choice (largest share first).

    Examples
    --------
    >>> [p.m for p in focus_planes([6.1] * 50 + [9.4] * 20 + [13.0] * 10)]
    [6.1, 9.4, 13.0]
    >>> [p.m for p in focus_planes([10.0] * 80)]
    [10.0]
    """
    v = np.asarray(patch_sizes, dtype=np.float64).ravel()
    v = np.sort(v[np.isfinite(v) & (v > 0)])
    if v.size == 0:
        raise InputError("the patch-size map has no valid patch size; cannot choose focus planes")
    max_planes = int(max_planes)
    if max_planes < 1:
        raise InputError(f"the number of focus planes must be >= 1, got {max_planes}")
    tol = float(tolerance)
    free = np.ones(v.size, bool)
    planes = []
    while len(planes) < max_planes and (1 - free.mean()) < coverage - 1e-12:
        cand = v[free]
        # free values within +-tol of each candidate (v is sorted)
        cum = np.concatenate([[0], np.cumsum(free)])
        counts = cum[np.searchsorted(v, cand + tol, "right")] - cum[np.searchsorted(v, cand - tol,
                                                                                      "left")]
        best = int(np.argmax(counts))        # first maximum = smallest M
        if planes and counts[best] < min_share * v.size:
            break
        centre = cand[best]
        take = free & (np.abs(v - centre) <= tol)
        taken = v[take]
        planes.append(FocusPlane(m=round(float(np.median(taken)), 1),
                                 share=float(take.sum() / v.size),
                                 low=float(taken.min()), high=float(taken.max())))
        free &= ~take
    return planes


def vsbe_drift(m, views):
    """The VSBe drift that focuses patch size ``m`` (thesis §3.2.2, Eq. 5).

    The AVe views of VSBe are one sample apart inside the micro-images.  A
    point at patch size ``M`` moves by ``1 / M`` micro-images between
    adjacent views (SPEC §3: ``X = c_k + s * mu / M``), that is by
    ``views / M`` pixels of the views upsampled ``views`` times; the drift
    that stacks it is that shift, rounded to a whole pixel as the method
    requires (the thesis: some depths cannot be brought into focus).

    Examples
    --------
    >>> vsbe_drift(5.0, 5), vsbe_drift(12.0, 5), vsbe_drift(2.5, 5)
    (1, 0, 2)
    """
    return int(math.floor(int(views) / float(m) + 0.5))


def extraction_plan(methods, planes, vsbe_views=5):
    """The extractions of one image: ``(method, param, options, tag)`` per output.

    * ``dapbe`` (and any method that chooses its own patch sizes, e.g.
      ``dme``, ``dbe``): once, ``param = None``;
    * ``ave``: once (one sample per micro-image: no focus), ``param = None``;
    * ``vsbe``: once per distinct drift of the planes (:func:`vsbe_drift`),
      ``param`` = the largest plane of that drift, ``views = vsbe_views``;
    * ``sspe``: once per distinct whole-sample patch size of the planes
      (the method rounds ``M``), ``param`` = that integer;
    * ``sspbe`` (and any other method that takes a patch): at every plane.

    Planes are taken in the order given (largest share first), so a plane
    that adds nothing new to a method (same drift, same rounded ``M``) is
    dropped for that method only, as the thesis's Table 5.7 counts fewer
    VSBe extractions where the drift could not separate the planes.

    Returns
    -------
    list of (str, float or None, dict, str)
        ``tag`` names the output file: ``dapbe``, ``sspbe-M9.4``, ``vsbe-d1``.
    """
    from holo2d.methods import get

    plan = []
    ms = [p.m if isinstance(p, FocusPlane) else float(p) for p in planes]
    for method in methods:
        meta = get(method)
        if method == "vsbe":
            seen = set()
            for m in ms:
                d = vsbe_drift(m, vsbe_views)
                if d not in seen:
                    seen.add(d)
                    plan.append((method, m, {"views": int(vsbe_views), "drift": d},
                                 f"vsbe-d{d}"))
        elif method == "sspe":
            for m in dict.fromkeys(int(round(m)) for m in ms):
                plan.append((method, float(m), {}, f"sspe-M{m}"))
        elif meta.takes_patch:
            for m in dict.fromkeys(ms):
                plan.append((method, m, {}, f"{method}-M{m:g}"))
        else:
            plan.append((method, None, {}, method))
    return plan
