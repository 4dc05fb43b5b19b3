"""Statistics of the evaluation study (thesis §5.2, §5.3, §6.1.1 and §6.2).

Mean opinion scores on the 0-4 ACR scale with their confidence intervals
(thesis Eq. 30-31), the ITU-R BT.500 screening of subjects, the grouping of
thesis Table 6.4, min-max normalisation over a set (thesis §5.2) and the
Pearson / Spearman correlations of Table 6.10 (thesis Eq. 32) with p-values
and bootstrap confidence intervals.

Conventions
-----------
* Votes are arrays of shape ``(n_subjects, n_images)``; ``NaN`` is a missing
  vote (a subject who did not rate that image).  Missing votes are never
  filled in: every statistic of an image uses the votes that exist.
* The ACR scale is 0 (Bad) .. 4 (Excellent), as in the thesis's tables
  (Tables 6.1-6.3 print MOS between 0 and 4).  Votes on the ITU-T P.910
  1..5 scale are shifted by -1.
* Quality orientation: :data:`QUALITY_SIGN` gives +1 for scores where higher
  is better (MOS, AQI, PSNR, SSIM) and -1 where lower is better (NIQE,
  BRISQUE).  holo2d's own reports correlate *oriented* scores, so a positive
  correlation always means "the metric agrees with the reference".  The
  thesis's Table 6.10 does not: see :func:`holo2d.study.thesis.recompute_table_6_10`.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy import stats as _st

from holo2d.errors import InputError

log = logging.getLogger("holo2d.study")

#: ACR category labels, indexed by the 0-4 vote
ACR_LABELS = ("Bad", "Poor", "Fair", "Good", "Excellent")

#: +1 where a higher score is better, -1 where a lower score is better
QUALITY_SIGN = {"mos": 1, "aqi": 1, "hiq": 1, "psnr": 1, "ssim": 1, "niqe": -1, "brisque": -1}

#: vote scales understood by :func:`to_acr_scale`
VOTE_SCALES = ("1-5", "0-4")


# --------------------------------------------------------------------------- votes, MOS, CI

def detect_vote_scale(votes):
    """Tell whether ACR votes are on the 1-5 or the 0-4 scale.

    Parameters
    ----------
    votes : array_like
        Votes, whole numbers; ``NaN`` = missing.

    Returns
    -------
    str
        ``"0-4"`` if a 0 occurs, ``"1-5"`` if a 5 occurs.  Votes that hold
        neither (only 1..4) are ambiguous; they are read as the ITU-T P.910
        1-5 scale that the thesis used (§5.3), with a logged warning.

    Raises
    ------
    InputError
        If both 0 and 5 occur, a vote is outside 0..5 or not a whole number.
    """
    v = _check_votes(votes)
    v = v[~np.isnan(v)]
    has0, has5 = bool(np.any(v == 0)), bool(np.any(v == 5))
    if has0 and has5:
        raise InputError("votes contain both 0 and 5; use one ACR scale, 1-5 or 0-4")
    if has0:
        return "0-4"
    if not has5 and v.size:
        log.warning("votes hold only 1..4: read as the 1-5 ACR scale; "
                    "pass the scale (--scale 0-4) if they are 0-4")
    return "1-5"


def to_acr_scale(votes, scale="auto"):
    """Votes on the 0-4 ACR scale (Bad = 0 .. Excellent = 4).

    Parameters
    ----------
    votes : array_like
        Whole-number votes; ``NaN`` = missing (kept as ``NaN``).
    scale : {"auto", "1-5", "0-4"}
        Scale of ``votes``; ``"auto"`` uses :func:`detect_vote_scale`.

    Returns
    -------
    ndarray of float
        The votes shifted to 0..4.
    """
    v = _check_votes(votes)
    if scale == "auto":
        scale = detect_vote_scale(v)
    if scale not in VOTE_SCALES:
        raise InputError(f"unknown vote scale {scale!r}; use 1-5, 0-4 or auto")
    lo = 1 if scale == "1-5" else 0
    finite = v[~np.isnan(v)]
    if finite.size and (finite.min() < lo or finite.max() > lo + 4):
        raise InputError(f"votes outside the {scale} scale (found {finite.min():g}.."
                         f"{finite.max():g}); give the right scale")
    return v - lo


def _check_votes(votes):
    v = np.asarray(votes, dtype=float)
    finite = v[~np.isnan(v)]
    if np.any(np.isinf(finite)) or np.any(finite != np.round(finite)):
        raise InputError("ACR votes must be whole numbers (1-5 or 0-4); "
                         "leave a missing vote empty")
    if finite.size and (finite.min() < 0 or finite.max() > 5):
        raise InputError(f"ACR vote {finite.min() if finite.min() < 0 else finite.max():g} "
                         "is outside 0..5; votes are 1-5 or 0-4")
    return v


@dataclass(frozen=True)
class MOSResult:
    """MOS of each image with its confidence interval (thesis Eq. 30-31).

    All fields are arrays of shape ``(n_images,)``; an image without votes has
    ``n == 0`` and ``NaN`` statistics, an image with one vote ``NaN`` spread.

    Attributes
    ----------
    mos : mean vote on the 0-4 ACR scale.
    std : sample standard deviation of the votes (``ddof=1``).
    n : number of votes.
    half_width : Student-t half-width, ``t(1 - (1 - confidence)/2, n - 1) * std / sqrt(n)``.
    ci_low, ci_high : ``mos -/+ half_width`` (thesis Eq. 31 with the t half-width).
    epsilon_eq30 : the thesis's Eq. 30 as printed, ``(1 - alpha) * std / sqrt(n)``.
    confidence : the confidence level ``alpha`` (0.95).
    """

    mos: np.ndarray
    std: np.ndarray
    n: np.ndarray
    half_width: np.ndarray
    ci_low: np.ndarray
    ci_high: np.ndarray
    epsilon_eq30: np.ndarray
    confidence: float


def mos_ci(votes, confidence=0.95):
    """Mean opinion score and Student-t confidence interval per image.

    The thesis (§6.1.1, Eq. 30-31) gives the MOS deviation error as

    .. math:: \\varepsilon = \\frac{(1-\\alpha)\\,\\sigma}{\\sqrt{n}},
              \\qquad CI_{95\\%} = [MOS - \\varepsilon, MOS + \\varepsilon]

    with ``alpha = 0.95``.  Read literally, that factor is 0.05: an interval
    about 40 times narrower than a 95 % interval.  The usual forms are
    ``1.96 * S / sqrt(n)`` (ITU-R BT.500, normal approximation) and the
    Student-t half-width ``t(0.975, n-1) * S / sqrt(n)`` used here, which is
    correct for the small samples of a subjective test (2.04 S/sqrt(n) at the
    thesis's n = 32, 2.26 at n = 10).  Both are returned: ``half_width`` (t)
    and ``epsilon_eq30`` (Eq. 30 as printed).  Neither reproduces the thesis's
    printed epsilon column, see ``docs/study.md``.

    Parameters
    ----------
    votes : (n_subjects, n_images) or (n_subjects,) array_like
        Votes on the 0-4 ACR scale (see :func:`to_acr_scale`); ``NaN`` = missing.
    confidence : float
        Confidence level of the interval, 0 < confidence < 1.

    Returns
    -------
    MOSResult

    Examples
    --------
    >>> r = mos_ci([[4], [3], [3], [2]])
    >>> float(r.mos[0]), round(float(r.half_width[0]), 3)
    (3.0, 1.299)
    """
    if not 0 < confidence < 1:
        raise InputError(f"confidence {confidence} must lie between 0 and 1, e.g. 0.95")
    v = np.asarray(votes, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    if v.ndim != 2:
        raise InputError("votes must be a (subjects, images) table")
    n = np.sum(~np.isnan(v), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        total = np.nansum(v, axis=0)
        mos = np.where(n > 0, total / np.maximum(n, 1), np.nan)
        dev2 = np.nansum((v - mos) ** 2, axis=0)
        std = np.where(n > 1, np.sqrt(dev2 / np.maximum(n - 1, 1)), np.nan)
        se = std / np.sqrt(n)
        t = np.where(n > 1, _st.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1)), np.nan)
        half = t * se
        eps30 = (1 - confidence) * se
    return MOSResult(mos=mos, std=std, n=n, half_width=half, ci_low=mos - half,
                     ci_high=mos + half, epsilon_eq30=eps30, confidence=confidence)


# --------------------------------------------------------------------------- BT.500 screening

@dataclass(frozen=True)
class ScreeningResult:
    """Outcome of the ITU-R BT.500 subject screening (:func:`bt500_screening`).

    Attributes
    ----------
    rejected : (n_subjects,) bool, the subjects to discard.
    p, q : (n_subjects,) int, votes above ``mean + k S`` and below ``mean - k S``.
    n_votes : (n_subjects,) int, votes the subject cast (the denominator ``J``).
    share : ``(P + Q) / J``.
    asymmetry : ``|P - Q| / (P + Q)`` (``NaN`` where ``P + Q == 0``).
    normal : (n_images,) bool, images whose vote distribution passed the
        kurtosis test ``2 <= beta2 <= 4`` (``k = 2``; otherwise ``k = sqrt(20)``).
    """

    rejected: np.ndarray
    p: np.ndarray
    q: np.ndarray
    n_votes: np.ndarray
    share: np.ndarray
    asymmetry: np.ndarray
    normal: np.ndarray


def bt500_screening(votes, share_limit=0.05, asymmetry_limit=0.3):
    """Screen out inconsistent subjects by the ITU-R BT.500 procedure.

    ITU-R BT.500 (Annex 2, §2.3.1 in BT.500-13/14), applied to single-stimulus
    (ACR) votes with one presentation per image:

    1. For each image j, the mean ``u_j``, the sample standard deviation
       ``S_j`` and the kurtosis coefficient ``beta2_j = m4 / m2**2`` (``m_x``
       the x-th central moment, population form) of its votes.  The votes
       count as normally distributed if ``2 <= beta2_j <= 4``; then ``k = 2``,
       otherwise ``k = sqrt(20)``.
    2. For each subject i and image j: ``P_i += 1`` if ``u_ij >= u_j + k S_j``,
       ``Q_i += 1`` if ``u_ij <= u_j - k S_j``.
    3. Subject i is rejected if ``(P_i + Q_i) / J_i > 0.05`` **and**
       ``|P_i - Q_i| / (P_i + Q_i) < 0.3``: often far from the others, and in
       both directions.  A subject who is consistently strict or lenient
       (large ``|P - Q|``) is kept.

    Choices where the recommendation assumes complete data: ``J_i`` is the
    number of votes subject i cast (= the number of images when nobody
    skipped one); image statistics use the votes present; an image whose votes
    are all equal (``S_j = 0``) has no outliers and is skipped; the procedure
    is applied once (not iterated).

    Parameters
    ----------
    votes : (n_subjects, n_images) array_like
        Votes on any one scale; ``NaN`` = missing.
    share_limit, asymmetry_limit : float
        The recommendation's 0.05 and 0.3.

    Returns
    -------
    ScreeningResult
    """
    v = np.asarray(votes, dtype=float)
    if v.ndim != 2:
        raise InputError("screening needs a (subjects, images) table of votes")
    present = ~np.isnan(v)
    n = present.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.nansum(v, axis=0) / np.maximum(n, 1)
        d = np.where(present, v - mean, 0.0)
        m2 = (d ** 2).sum(axis=0) / np.maximum(n, 1)
        m4 = (d ** 4).sum(axis=0) / np.maximum(n, 1)
        s = np.sqrt((d ** 2).sum(axis=0) / np.maximum(n - 1, 1))
        beta2 = m4 / m2 ** 2
    normal = (beta2 >= 2) & (beta2 <= 4)
    k = np.where(normal, 2.0, np.sqrt(20.0))
    usable = (n > 1) & (s > 0)
    hi = present & usable & (v >= mean + k * s)
    lo = present & usable & (v <= mean - k * s)
    p, q = hi.sum(axis=1), lo.sum(axis=1)
    n_votes = present.sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(n_votes > 0, (p + q) / np.maximum(n_votes, 1), 0.0)
        asym = np.where(p + q > 0, np.abs(p - q) / (p + q), np.nan)
    rejected = (share > share_limit) & (asym < asymmetry_limit)
    return ScreeningResult(rejected=rejected, p=p, q=q, n_votes=n_votes, share=share,
                           asymmetry=asym, normal=normal)


# --------------------------------------------------------------------------- Table 6.4

def acr_category(mos):
    """ACR category index (0 = Bad .. 4 = Excellent) of MOS values on 0-4.

    The thesis (§6.1.1) groups MOS into Excellent/Good/Fair ("4.0 to 1.50",
    average and above), Poor ("1.50 to 0.50") and Bad ("0.50 to 0.00"): each
    MOS takes the category it rounds to, with halves rounded up
    (1.50 is Fair, 0.50 Poor, 2.50 Good, 3.50 Excellent).

    Parameters
    ----------
    mos : array_like
        MOS on the 0-4 scale.

    Returns
    -------
    ndarray of int
    """
    m = np.asarray(mos, dtype=float)
    if np.any(np.isnan(m)):
        raise InputError("MOS missing for an image: every image needs at least one vote")
    return np.clip(np.floor(m + 0.5), 0, 4).astype(int)


def category_shares(mos, groups):
    """Share of each ACR category per group (thesis Table 6.4).

    Parameters
    ----------
    mos : (n,) array_like
        MOS on the 0-4 scale.
    groups : (n,) sequence of str
        The group (extraction method) of each MOS.

    Returns
    -------
    dict
        ``{group: {"n": count, "Excellent": share, "Good": ..., "Fair": ...,
        "Average and above": ..., "Poor": ..., "Bad": ..., "Below average": ...}}``
        with shares in [0, 1], groups in order of first appearance.
    """
    cat = acr_category(mos)
    groups = list(groups)
    if len(groups) != cat.size:
        raise InputError("one group (method) is needed per MOS value")
    out = {}
    for g in dict.fromkeys(groups):
        c = cat[np.array([x == g for x in groups])]
        row = {"n": int(c.size)}
        for idx in (4, 3, 2):
            row[ACR_LABELS[idx]] = float(np.mean(c == idx))
        row["Average and above"] = float(np.mean(c >= 2))
        for idx in (1, 0):
            row[ACR_LABELS[idx]] = float(np.mean(c == idx))
        row["Below average"] = float(np.mean(c <= 1))
        out[g] = row
    return out


# --------------------------------------------------------------------------- normalisation

def minmax_normalise(values, lower_is_better=False, lo=None, hi=None):
    """Min-max normalisation to [0, 1] over a set (thesis §5.2).

    ``(x - lo) / (hi - lo)``, or ``(hi - x) / (hi - lo)`` for scores where
    lower is better (NIQE, BRISQUE), so that 1 is the best of the set for
    every metric: the form of the thesis's Tables 6.6-6.9 (checked against
    its Table 6.5 in the tests).  ``lo`` and ``hi`` default to the minimum
    and maximum over ``values`` ("the maximum and minimum ratings observed
    for the entire testing set"); MOS is normalised with the scale's limits
    instead, ``lo=0, hi=4``.

    Parameters
    ----------
    values : array_like
        Scores; ``NaN`` is ignored for the limits and stays ``NaN``.
    lower_is_better : bool
        Invert, as for NIQE and BRISQUE.
    lo, hi : float, optional
        Fixed limits.

    Returns
    -------
    ndarray of float
        Normalised scores; all 0.5 if the set has a single distinct value.
    """
    x = np.asarray(values, dtype=float)
    finite = x[~np.isnan(x)]
    if finite.size == 0:
        return np.full(x.shape, np.nan)
    lo = float(finite.min()) if lo is None else float(lo)
    hi = float(finite.max()) if hi is None else float(hi)
    if hi == lo:
        return np.where(np.isnan(x), np.nan, 0.5)
    y = (x - lo) / (hi - lo)
    return 1.0 - y if lower_is_better else y


def oriented(values, metric):
    """Scores in the quality orientation (higher = better): ``QUALITY_SIGN[metric] * values``."""
    try:
        sign = QUALITY_SIGN[metric]
    except KeyError:
        raise InputError(f"unknown score {metric!r}; known: {', '.join(QUALITY_SIGN)}") from None
    return sign * np.asarray(values, dtype=float)


# --------------------------------------------------------------------------- correlations

@dataclass(frozen=True)
class Correlation:
    """Pearson and Spearman correlation of two scores (thesis Eq. 32, Table 6.10).

    ``NaN`` where undefined (fewer than 3 pairs, or a constant score).
    The intervals are paired-bootstrap percentile intervals.
    """

    n: int
    pearson: float
    pearson_p: float
    pearson_ci: tuple
    spearman: float
    spearman_p: float
    spearman_ci: tuple
    n_boot: int

    def as_dict(self):
        """The fields as plain floats, CI bounds as ``*_ci_low`` / ``*_ci_high``."""
        return {"n": self.n, "pearson": self.pearson, "pearson_p": self.pearson_p,
                "pearson_ci_low": self.pearson_ci[0], "pearson_ci_high": self.pearson_ci[1],
                "spearman": self.spearman, "spearman_p": self.spearman_p,
                "spearman_ci_low": self.spearman_ci[0],
                "spearman_ci_high": self.spearman_ci[1], "n_boot": self.n_boot}


def rank(values, ties="average"):
    """Ranks 1..n (thesis §6.2: tied values get the average of their ranks).

    Parameters
    ----------
    values : (n,) array_like
    ties : {"average", "row-order"}
        ``"average"``: tied values share their mean rank, the rule the thesis
        states.  ``"row-order"``: ties are broken by position (first = lower
        rank), as unrounded scores would break them.

    Returns
    -------
    ndarray of float
    """
    method = {"average": "average", "row-order": "ordinal"}.get(ties)
    if method is None:
        raise InputError(f"unknown tie handling {ties!r}; use average or row-order")
    return _st.rankdata(values, method=method).astype(float)


def correlation(x, y, n_boot=2000, confidence=0.95, seed=0, y_ties="average"):
    """Pearson and Spearman correlation with p-values and bootstrap intervals.

    Pearson's coefficient is thesis Eq. 32, ``cov(X, Y) / (sigma_X sigma_Y)``;
    Spearman's is the same formula on ranks, ties averaged (thesis §6.2), both
    with their two-sided p-values from :func:`scipy.stats.pearsonr` /
    :func:`scipy.stats.spearmanr` (t distribution, n - 2 degrees of freedom).
    The intervals come from ``n_boot`` paired resamples of the n pairs drawn
    with a seeded :class:`numpy.random.Generator` (percentile method; resamples
    where either score is constant are dropped, ``n_boot`` counts those kept).

    Parameters
    ----------
    x, y : (n,) array_like
        The reference (e.g. MOS) and the metric.  Pairs with a ``NaN`` are dropped.
    n_boot : int
        Bootstrap resamples; 0 = no intervals (``NaN``).
    confidence : float
        Level of the intervals.
    seed : int
        Seed of the bootstrap generator: the same seed gives the same intervals.
    y_ties : {"average", "row-order"}
        Tie handling of ``y`` in the Spearman point estimate (see :func:`rank`);
        ``x`` ties are always averaged.

    Returns
    -------
    Correlation
    """
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    if x.shape != y.shape:
        raise InputError(f"correlation needs paired scores ({x.size} vs {y.size} values)")
    keep = ~(np.isnan(x) | np.isnan(y))
    x, y = x[keep], y[keep]
    n = int(x.size)
    nan2 = (np.nan, np.nan)
    if n < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return Correlation(n, np.nan, np.nan, nan2, np.nan, np.nan, nan2, 0)
    pr = _st.pearsonr(x, y)
    rx, ry = rank(x), rank(y, y_ties)
    if y_ties == "average":
        sr = _st.spearmanr(x, y)
        s, sp = float(sr.statistic), float(sr.pvalue)
    else:
        sr = _st.pearsonr(rx, ry)
        s, sp = float(sr.statistic), float(sr.pvalue)
    p_ci, s_ci, kept = nan2, nan2, 0
    if n_boot > 0:
        rng = np.random.default_rng(seed)
        idx = rng.integers(0, n, size=(int(n_boot), n))
        bx, by = x[idx], y[idx]
        ok = (np.ptp(bx, axis=1) > 0) & (np.ptp(by, axis=1) > 0)
        bx, by = bx[ok], by[ok]
        kept = int(ok.sum())
        if kept:
            a = (1 - confidence) / 2 * 100
            pb = _rowwise_pearson(bx, by)
            sb = _rowwise_pearson(_st.rankdata(bx, axis=1), _st.rankdata(by, axis=1))
            p_ci = tuple(float(v) for v in np.percentile(pb, [a, 100 - a]))
            s_ci = tuple(float(v) for v in np.percentile(sb, [a, 100 - a]))
    return Correlation(n, float(pr.statistic), float(pr.pvalue), p_ci, s, sp, s_ci, kept)


def _rowwise_pearson(a, b):
    a = a - a.mean(axis=1, keepdims=True)
    b = b - b.mean(axis=1, keepdims=True)
    r = (a * b).sum(axis=1) / np.sqrt((a * a).sum(axis=1) * (b * b).sum(axis=1))
    return np.clip(r, -1.0, 1.0)
