"""Depth labels for the depth-based methods of thesis §3.3 (DMe and DBe).

Two estimators, both fully automatic:

* :func:`coarse_depth_map` — DMe's *coarse grain depth map* (§3.3.1,
  "Disparity Estimation", Georgiev & Lumsdaine): an ``m x m`` patch at each
  micro-image's centre + PoV is matched by cross-correlation against every
  horizontal position in the left neighbour (``K_x``) and every vertical
  position in the neighbour below (``K_y``); ``K = (K_x + K_y) / 2`` is the
  micro-image's patch size.  The NCC series come from the shared
  :func:`holo2d.patches.similarity_map` (one template size, thesis Eq. 9-11).
* :func:`iterative_labels` — DBe's per-pixel labelling (§3.3.2, Algorithm 1,
  Fig. 3.23): labels are fixed round by round under a growing confidence
  threshold ``k_j`` (:func:`threshold_schedule`), each round solved by graph
  cuts (:func:`graph_cut_labels`, alpha-expansion of PyMaxflow).  The data
  term itself (the multi-view variance) is computed by the projection kernel,
  in :mod:`holo2d.render.depth`.

Choices where the thesis is silent are listed in each function and in
``docs/depth_methods.md``; they are tested in ``tests/test_depth_methods.py``.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from holo2d.errors import InputError
from holo2d.medians import nanmedian
from holo2d.patches.similarity import NEIGHBOURS, similarity_map

__all__ = ["dme_template_size", "series_peak", "match_disparity", "fill_unreliable",
           "coarse_depth_map", "CoarseDepth", "threshold_schedule", "graph_cut_labels",
           "iterative_labels", "Labelling", "truncated_linear", "MIN_NCC", "AGREE"]

#: a match whose peak NCC is below this is unreliable (on the Eq. 9 scale, whose
#: maximum is ``(n - 1) / n``: 0.96 for a 5 x 5 patch)
MIN_NCC = 0.5
#: K_x and K_y further apart than this (samples) do not describe one scene element
AGREE = 1.5


# ------------------------------------------------------------------ DMe (§3.3.1)
def dme_template_size(samples: int) -> int:
    """The side ``m`` of DMe's centre patch for micro-images of ``samples`` samples.

    The thesis leaves ``m`` open (§3.3.1 step 1).  The rule: the largest odd
    integer ``<= samples / 5``, at least 3.  A patch of size ``m`` at
    disparity ``q`` must fit inside the neighbour, ``q + m / 2 <= n / 2``
    (SPEC §3); real cameras reach ``M / n`` of about 0.4, which leaves
    ``m <= 0.2 n``.  The largest such ``m`` gives the most reliable NCC.

    Examples
    --------
    >>> dme_template_size(28), dme_template_size(36), dme_template_size(75)
    (5, 7, 15)
    """
    n = int(samples)
    if n < 5:
        raise InputError(f"micro-images of {n} samples are too small for DMe's patch matching "
                         "(at least 5 samples are needed)")
    return max(3, 2 * int(math.floor((n / 5 - 1) / 2)) + 1)


def series_peak(series: np.ndarray, subpixel: bool = True):
    """Best match of NCC series over disparity ``q``: position, value, and whether it is inside.

    Parameters
    ----------
    series : (..., Q) array
        NCC against the neighbour at each disparity ``q``; NaN where the lookup
        does not exist (flat template, missing neighbour, patch beyond the
        neighbour).
    subpixel : bool
        Refine the integer maximum by the vertex of the parabola through it
        and its two neighbours (at most half a sample).

    Returns
    -------
    q : (...) float64 array
        The disparity of the best cross-correlation (NaN where no value is valid).
    peak : (...) float64 array
        The NCC there (NaN where none).
    interior : (...) bool array
        The maximum is not at the first or last valid ``q`` and the series has
        at least 3 valid values: a maximum at an end of the search range is
        "out of range" (the match may lie beyond it).

    Examples
    --------
    >>> q, v, ok = series_peak(np.array([0.1, 0.4, 0.9, 0.4, 0.2]))
    >>> float(q), float(v), bool(ok)
    (2.0, 0.9, True)
    """
    s = np.asarray(series, np.float64)
    valid = np.isfinite(s)
    Q = s.shape[-1]
    qs = np.arange(Q)
    count = valid.sum(axis=-1)
    filled = np.where(valid, s, -np.inf)
    pos = np.argmax(filled, axis=-1)
    peak = np.take_along_axis(filled, pos[..., None], axis=-1)[..., 0]
    first = np.where(valid, qs, Q).min(axis=-1)
    last = np.where(valid, qs, -1).max(axis=-1)
    interior = (count >= 3) & (pos > first) & (pos < last)
    q = pos.astype(np.float64)
    if subpixel and Q >= 3:
        lo = np.take_along_axis(filled, np.clip(pos - 1, 0, Q - 1)[..., None], axis=-1)[..., 0]
        hi = np.take_along_axis(filled, np.clip(pos + 1, 0, Q - 1)[..., None], axis=-1)[..., 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            den = lo - 2 * peak + hi
            delta = np.where(interior & (den < 0), 0.5 * (lo - hi) / den, 0.0)
        q = q + np.clip(np.nan_to_num(delta), -0.5, 0.5)
    none = count == 0
    q = np.where(none, np.nan, q)
    peak = np.where(none, np.nan, peak)
    return q, peak, interior


def match_disparity(lf, pov=(0.0, 0.0), m: int | None = None, subpixel: bool = True,
                    min_ncc: float = MIN_NCC):
    """``K_x`` and ``K_y`` of thesis §3.3.1 (steps 1-3), with their reliability.

    The ``m x m`` patch at each micro-image's centre + PoV is compared by NCC
    (Eq. 9-11, :func:`holo2d.patches.similarity_map` with the single template
    size ``m``) with the patch at every horizontal position of the left
    neighbour and every vertical position of the neighbour below; ``K_x`` and
    ``K_y`` are the disparities of the best cross-correlations.

    Border micro-images have no left (or lower) neighbour: the right (upper)
    one is searched instead, the same disparity seen from the other side.

    Parameters
    ----------
    lf : LightField
    pov : (x, y)
        Point of view (upright frame): the patch sits at ``c_k + pov``
        (``c_k - pov`` on inverted cameras).
    m : int, optional
        Patch side; default :func:`dme_template_size` of the micro-image size.
    subpixel : bool
        Parabolic refinement of each maximum (:func:`series_peak`).
    min_ncc : float
        A maximum below this is unreliable.

    Returns
    -------
    k : (2, L, K) float64 array
        ``K_x`` and ``K_y`` in samples (NaN where no lookup exists).
    peak : (2, L, K) float64 array
        Their NCC.
    reliable : (2, L, K) bool array
        Finite, interior maximum (not at an end of the search range) with
        ``peak >= min_ncc``.
    """
    ny, nx = lf.samples
    m = dme_template_size(min(nx, ny)) if m is None else int(m)
    sim = similarity_map(lf, pov, (m,)).astype(np.float64)     # (L, K, 4, Q): r = neighbour
    up, down, left, right = (NEIGHBOURS.index(a) for a in ("up", "down", "left", "right"))

    def pick(primary, fallback):
        s = sim[:, :, primary]
        missing = ~np.isfinite(s).any(axis=-1, keepdims=True)
        return np.where(missing, sim[:, :, fallback], s)

    ks, peaks, oks = [], [], []
    for series in (pick(left, right), pick(down, up)):
        q, v, interior = series_peak(series, subpixel)
        with np.errstate(invalid="ignore"):
            ok = np.isfinite(q) & interior & (v >= min_ncc)
        ks.append(q)
        peaks.append(v)
        oks.append(ok)
    return np.stack(ks), np.stack(peaks), np.stack(oks)


def fill_unreliable(values: np.ndarray, reliable: np.ndarray, default: float) -> np.ndarray:
    """Replace unreliable entries by the median of their reliable 8 neighbours.

    The fallback that makes DMe automatic (the thesis's DMe needed a human to
    fix its disparity map, §5.1.2): every unreliable micro-image takes the
    median of the reliable values among its 8 adjacent micro-images (fewer at
    the border); entries with no reliable neighbour are filled in later
    passes from the entries filled before them, so a hole grows shut from its
    rim.  With no reliable value at all, everything is ``default``.

    Parameters
    ----------
    values : (L, K) array
    reliable : (L, K) bool array
    default : float

    Returns
    -------
    (L, K) float64 array, finite everywhere.

    Examples
    --------
    >>> v = np.array([[4.0, 4.0, 4.0], [4.0, 99.0, 6.0], [6.0, 6.0, 6.0]])
    >>> ok = v < 50
    >>> fill_unreliable(v, ok, 1.0)[1, 1]
    np.float64(5.0)
    """
    v = np.where(reliable, np.asarray(values, np.float64), np.nan)
    L, K = v.shape
    if not np.isfinite(v).any():
        return np.full((L, K), float(default))
    while not np.isfinite(v).all():
        pad = np.full((L + 2, K + 2), np.nan)
        pad[1:-1, 1:-1] = v
        stack = np.stack([pad[1 + dl:1 + dl + L, 1 + dk:1 + dk + K]
                          for dl in (-1, 0, 1) for dk in (-1, 0, 1) if (dl, dk) != (0, 0)])
        hole = ~np.isfinite(v) & np.isfinite(stack).any(axis=0)
        v[hole] = nanmedian(stack[:, hole], axis=0)      # every column has a finite value
    return v


class CoarseDepth(NamedTuple):
    """DMe's coarse grain depth map (thesis §3.3.1) and how it was obtained."""

    #: (L, K) float64: the patch size of every micro-image (samples)
    patch_map: np.ndarray
    #: (2, L, K) float64: ``K_x`` and ``K_y`` as matched (NaN where none)
    k: np.ndarray
    #: (2, L, K) float64: their peak NCC
    peak: np.ndarray
    #: (L, K) bool: ``K`` came from a reliable match (else from the fallback)
    reliable: np.ndarray
    #: the patch side ``m``
    m: int


def coarse_depth_map(lf, pov=(0.0, 0.0), m: int | None = None, subpixel: bool = True,
                     min_ncc: float = MIN_NCC, agree: float = AGREE) -> CoarseDepth:
    """DMe's patch-size map (thesis §3.3.1, steps 1-4), with the automatic fallback.

    ``K = (K_x + K_y) / 2`` where both matches are reliable and agree within
    ``agree`` samples; where they disagree (an occlusion edge between the
    two neighbours) the match with the higher NCC; where only one is
    reliable, that one; where none is, :func:`fill_unreliable` (median of the
    reliable 8 neighbours).  The result is clipped to the patches that fit
    the micro-image at this PoV (``1 <= K <= n - 2 |pov|``).

    Parameters
    ----------
    lf, pov, m, subpixel, min_ncc
        See :func:`match_disparity`.
    agree : float
        Largest ``|K_x - K_y|`` (samples) averaged as the thesis says.

    Returns
    -------
    CoarseDepth
    """
    k, peak, ok = match_disparity(lf, pov, m, subpixel, min_ncc)
    ny, nx = lf.samples
    m = dme_template_size(min(nx, ny)) if m is None else int(m)
    both = ok[0] & ok[1]
    with np.errstate(invalid="ignore"):
        agreeing = both & (np.abs(k[0] - k[1]) <= agree)
        better_x = np.nan_to_num(peak[0], nan=-2) >= np.nan_to_num(peak[1], nan=-2)
    single = np.where(ok[0] & (~ok[1] | better_x), k[0], k[1])
    value = np.where(agreeing, 0.5 * (k[0] + k[1]), single)
    reliable = ok[0] | ok[1]
    default = 0.25 * min(nx, ny)
    ps = fill_unreliable(value, reliable, default)
    limit = max(1.0, min(nx - 2 * abs(float(pov[0])), ny - 2 * abs(float(pov[1]))))
    ps = np.clip(ps, 1.0, limit)
    return CoarseDepth(ps, k, peak, reliable, m)


# ------------------------------------------------------------------ DBe (§3.3.2)
def threshold_schedule(best: np.ndarray, rounds: int = 2, first: float = 0.5) -> np.ndarray:
    """The growing confidence thresholds ``k_j`` of Algorithm 1 (thesis Fig. 3.23).

    The thesis gives no values.  Here ``k_j`` is the quantile
    ``first + (1 - first) (j - 1) / (rounds - 1)`` of the pixels' best data
    term: the first round takes the most confident half of the pixels, and
    the last threshold is the largest data term, so every pixel has a label
    after ``rounds`` rounds.  Quantiles make the schedule independent of the
    image's contrast and noise level.

    Parameters
    ----------
    best : array
        Every pixel's smallest data term over the labels.
    rounds : int
        Number of rounds ``J`` (>= 1).
    first : float
        Share of the pixels below ``k_1`` (0 < first <= 1).

    Returns
    -------
    (rounds,) float64 array, non-decreasing; the last entry is ``max(best)``.

    Examples
    --------
    >>> threshold_schedule(np.arange(101.0), rounds=3)
    array([ 50.,  75., 100.])
    """
    rounds = int(rounds)
    if rounds < 1:
        raise InputError(f"DBe needs at least one labelling round, got {rounds}")
    if not 0 < first <= 1:
        raise InputError(f"the first round's share must be in (0, 1], got {first}")
    b = np.asarray(best, np.float64)
    b = b[np.isfinite(b)]
    if b.size == 0:
        return np.full(rounds, np.inf)
    if rounds == 1:
        return np.array([b.max()])
    qs = first + (1.0 - first) * np.arange(rounds) / (rounds - 1)
    k = np.quantile(b, np.clip(qs, 0, 1))
    k[-1] = b.max()
    return np.maximum.accumulate(k)


def truncated_linear(n_labels: int, weight: float, cap: float = 2.0) -> np.ndarray:
    """Smoothness ``V(a, b) = weight * min(|a - b|, cap)`` between label indices.

    A metric (so alpha-expansion applies): neighbouring pixels one label
    apart (a slanted surface) pay little, a depth edge pays at most
    ``weight * cap`` whatever its height.

    Examples
    --------
    >>> truncated_linear(4, 1.0)
    array([[0., 1., 2., 2.],
           [1., 0., 1., 2.],
           [2., 1., 0., 1.],
           [2., 2., 1., 0.]])
    """
    i = np.arange(int(n_labels))
    return float(weight) * np.minimum(np.abs(i[:, None] - i[None, :]), float(cap)).astype(np.float64)


def _pair_terms(V, la, lb, alpha):
    """Expansion-move terms of one pair (Kolmogorov & Zabih 2004).

    With ``x = 1`` meaning "switch to alpha": ``E(x_p, x_q) = E00 + (E10 -
    E00) x_p + (E11 - E10) x_q + C (1 - x_p) x_q`` with ``C = E01 + E10 - E00
    - E11 >= 0`` for a metric ``V``.
    """
    e00 = V[la, lb]
    e01 = V[la, alpha]
    e10 = V[alpha, lb]
    return e10 - e00, -e10, e01 + e10 - e00          # unary p, unary q, pairwise C


def graph_cut_labels(unary: np.ndarray, smoothness: np.ndarray, weights=None, fixed=None,
                     active=None, init=None, cycles: int = 1) -> np.ndarray:
    """One round of graph-cut labelling (thesis §3.3.2, Algorithm 1 "Perform graph cuts").

    Minimises, over the pixels in the graph,
    ``sum_p D_p(l_p) + sum_{p~q} w_pq V(l_p, l_q)`` on the 4-connected grid
    by alpha-expansion (Boykov, Veksler & Zabih 2001): for every label
    ``alpha`` in turn, the best "keep or switch to alpha" move is one
    minimum cut, computed by PyMaxflow (``maxflow.Graph``, the max-flow of
    Boykov & Kolmogorov 2004).

    Algorithm 1 adds only some pixels to the graph:

    * ``active`` pixels are the graph's nodes, with their data term;
    * ``fixed`` pixels (labelled in an earlier round, ``>= 0``) keep their
      label; their smoothness with an active neighbour becomes a data term
      of that neighbour, so earlier labels act as boundary conditions;
    * other pixels (not yet confident) are not in the graph and impose
      nothing.

    Parameters
    ----------
    unary : (h, w, P) array
        Data term of every label (finite).
    smoothness : (P, P) array
        ``V``; a metric (e.g. :func:`truncated_linear`), so that every
        expansion move is a graph cut.
    weights : (2, h, w) array, optional
        ``w_pq`` of the edge from pixel ``p`` to its right (``[0]``) and lower
        (``[1]``) neighbour (e.g. contrast-sensitive); default 1.
    fixed : (h, w) int array, optional
        Label index already assigned, -1 where none.
    active : (h, w) bool array, optional
        Pixels in the graph (default: all that are not fixed).
    init : (h, w) int array, optional
        Starting labels of the active pixels (default: the data term's argmin).
    cycles : int
        Passes over all labels (stops early when a pass changes nothing).

    Returns
    -------
    (h, w) int array: the active pixels' new labels, ``fixed`` elsewhere
    (-1 where neither).
    """
    import maxflow

    u = np.asarray(unary, np.float64)
    h, w, P = u.shape
    V = np.asarray(smoothness, np.float64)
    if V.shape != (P, P):
        raise ValueError(f"smoothness must be ({P}, {P}), got {V.shape}")
    fixed = np.full((h, w), -1, np.intp) if fixed is None else np.asarray(fixed, np.intp)
    active = (fixed < 0) if active is None else (np.asarray(active, bool) & (fixed < 0))
    wts = np.ones((2, h, w)) if weights is None else np.asarray(weights, np.float64)
    labels = fixed.copy()
    if init is None:
        labels[active] = np.argmin(u[active], axis=-1)
    else:
        labels[active] = np.asarray(init, np.intp)[active]
    n = int(active.sum())
    if n == 0:
        return labels
    idx = np.full((h, w), -1, np.intp)
    idx[active] = np.arange(n)
    ua = u[active]                                           # (n, P)
    # edges between two active pixels (p -> q, right and down), and the
    # edges from an active pixel to a fixed neighbour (either side)
    pairs, borders = [], []
    for axis in (0, 1):
        a = (slice(None), slice(0, -1)) if axis == 0 else (slice(0, -1), slice(None))
        b = (slice(None), slice(1, None)) if axis == 0 else (slice(1, None), slice(None))
        wa = wts[axis][a]
        both = active[a] & active[b]
        pairs.append((idx[a][both], idx[b][both], wa[both]))
        for src, dst in ((a, b), (b, a)):
            m = active[src] & (fixed[dst] >= 0)
            borders.append((idx[src][m], fixed[dst][m], wa[m]))
    pi = np.concatenate([p[0] for p in pairs])
    qi = np.concatenate([p[1] for p in pairs])
    pw = np.concatenate([p[2] for p in pairs])
    bi = np.concatenate([b[0] for b in borders])
    bl = np.concatenate([b[1] for b in borders])
    bw = np.concatenate([b[2] for b in borders])
    cur = labels[active].copy()

    def energy(lab):
        e = ua[np.arange(n), lab].sum()
        e += (pw * V[lab[pi], lab[qi]]).sum()
        return e + (bw * V[lab[bi], bl]).sum()

    best = energy(cur)
    for _ in range(int(cycles)):
        changed = False
        for alpha in range(P):
            # unary: cost of keeping (x = 0) and of switching (x = 1)
            keep = ua[np.arange(n), cur] + np.bincount(bi, bw * V[cur[bi], bl], minlength=n)
            switch = ua[:, alpha] + np.bincount(bi, bw * V[alpha, bl], minlength=n)
            up, uq, c = _pair_terms(V, cur[pi], cur[qi], alpha)
            switch = switch + np.bincount(pi, pw * up, minlength=n) + np.bincount(qi, pw * uq, minlength=n)
            g = maxflow.Graph[float](n, pi.size)
            nodes = g.add_nodes(n)
            g.add_edges(nodes[pi], nodes[qi], pw * c, np.zeros(pi.size))
            low = np.minimum(keep, switch)
            # the sink segment is x = 1: it cuts the source edge, so source cap = cost(x = 1)
            g.add_grid_tedges(nodes, switch - low, keep - low)
            g.maxflow()
            move = g.get_grid_segments(nodes) & (cur != alpha)
            if not move.any():
                continue
            trial = np.where(move, alpha, cur)
            e = energy(trial)
            if e < best - 1e-9 * max(1.0, abs(best)):
                cur, best, changed = trial, e, True
        if not changed:
            break
    labels[active] = cur
    return labels


class Labelling(NamedTuple):
    """The result of :func:`iterative_labels` (Algorithm 1)."""

    #: (h, w) int: label index of every pixel
    labels: np.ndarray
    #: (h, w) int8: the round (1-based) in which each pixel got its label
    rounds: np.ndarray
    #: (J,) float64: the confidence thresholds ``k_j``
    thresholds: np.ndarray


def iterative_labels(data_term, n_labels: int, smoothness: np.ndarray, weights=None,
                     rounds: int = 2, first: float = 0.5, cycles: int = 1) -> Labelling:
    """Algorithm 1 of thesis §3.3.2 (Fig. 3.23): labels fixed under a growing threshold.

    ::

        for j = 1 .. J:
            e_d = data term of every pixel              (data_term(assigned))
            the graph: unassigned pixels with min_l e_d <= k_j
            graph cuts (alpha-expansion) on it; assign its pixels' labels

    Once a pixel has a label it leaves the computation: it is a fixed
    boundary condition of later graph cuts, and ``data_term`` receives the
    current assignment so that it can leave the assigned pixels' samples out
    of the later data terms (the thesis's reason for the rounds: an occluder
    labelled early no longer spoils the data term of what it hides).  The
    last threshold is the largest data term: every pixel ends with a label.

    Parameters
    ----------
    data_term : callable
        ``data_term(assigned) -> (h, w, P)`` data terms (finite), given the
        ``(h, w)`` label indices assigned so far (-1 = none), or ``None`` in
        the first round.  It is called once per round.
    n_labels : int
    smoothness : (P, P) array
        See :func:`graph_cut_labels`.
    weights : (2, h, w) array, optional
        Edge weights, see :func:`graph_cut_labels`.
    rounds, first
        The threshold schedule ``k_j`` (:func:`threshold_schedule`), from the
        first round's best data term of every pixel.
    cycles : int
        Alpha-expansion cycles per round.

    Returns
    -------
    Labelling
    """
    rounds = int(rounds)
    assigned = when = k = None
    for j in range(rounds):
        d = np.asarray(data_term(assigned), np.float64)
        if d.ndim != 3 or d.shape[-1] != n_labels:
            raise ValueError(f"data term must be (h, w, {n_labels}), got {d.shape}")
        if assigned is None:
            assigned = np.full(d.shape[:2], -1, np.intp)
            when = np.zeros(d.shape[:2], np.int8)
        best = d.min(axis=-1)
        if k is None:
            k = threshold_schedule(best, rounds, first)
        free = assigned < 0
        active = free & ((best <= k[j]) | (j == rounds - 1))
        if not active.any():
            continue
        labels = graph_cut_labels(d, smoothness, weights, fixed=assigned, active=active,
                                  cycles=cycles)
        assigned = np.where(active, labels, assigned)
        when[active] = j + 1
    return Labelling(assigned, when, k)
