"""``hiq``: a no-reference quality index made for 2D extractions (thesis §7.2.2).

The thesis found that NIQE, BRISQUE and AQI cannot reliably rate 2D
extractions, and proposed (§7.2.2) a metric that is sensitive to the
distortions extractions actually have.  ``hiq`` measures those distortions
(:func:`hiq_features`) and maps them to an estimate of the SSIM the image
would have against its all-in-focus ground truth, with small boosted
regression trees learnt by scikit-learn on rendered scenes of six content
sources and three camera families (``tools/train_hiq.py``, which derives the
scenes from its master seed; the model is ``data/hiq_model.npz``, NumPy node
arrays).  Higher is better; about 0-1 like SSIM.
"""
from __future__ import annotations

import functools

import numpy as np
from scipy import ndimage

from holo2d.errors import InputError
from holo2d.metrics._input import check_image, check_not_constant
from holo2d.metrics._matlab import im2uint8
from holo2d.metrics._model import _path
from holo2d.metrics.seam import _boundary_phase, detect_period, periodic_seam, PROMINENCE_MIN

__all__ = ["hiq", "hiq_features", "FEATURE_NAMES", "MIN_SIZE", "WORK_HEIGHT"]

#: images are rated at about this height (an integer block-mean reduction of
#: larger ones), so that a 1080-line output of a large raw and a small
#: synthetic extraction are measured at a similar scale
WORK_HEIGHT = 320
#: the smallest image hiq rates (two 16 x 16 sharpness blocks each way)
MIN_SIZE = 32
_BLOCK = 16
_GHOST_LAGS = 24
#: bump when the features change (the training cache is keyed by it)
FEATURE_VERSION = 4
_ECHO_LAGS = 40
#: quefrencies (px) of the cepstral echo features, split into near and far shifts
_CEPS_NEAR, _CEPS_FAR = (2, 8), (9, 24)
#: lags (px) of the edge-echo features, against lag 1
_EDGE_NEAR, _EDGE_FAR = (2, 4), (5, 16)


def _reduce(g: np.ndarray, f: int) -> np.ndarray:
    """Block mean by an integer factor ``f`` (the image cropped to whole blocks)."""
    if f <= 1:
        return g
    h, w = (g.shape[0] // f) * f, (g.shape[1] // f) * f
    return g[:h, :w].reshape(h // f, f, w // f, f).mean(axis=(1, 3))


def _periodic_features(g: np.ndarray) -> list:
    """Seams/blocking and honeycomb/vignetting patterns at the pitch the image shows.

    Along each axis: the pitch of the gradient profile (:func:`detect_period`),
    its prominence, the seam contrast at that pitch (differences across the
    found boundaries over the others) and the share of the image's variance
    in the mean intensity pattern folded on the pitch (a vignetting or
    honeycomb pattern repeats with the micro-images; a natural image folded on
    any pitch averages out).
    """
    h, w = g.shape
    d_h = np.abs(np.diff(g, axis=1))
    d_v = np.abs(np.diff(g, axis=0))
    var = float(g.var()) + 1e-12
    feats = []
    for sums, inten in ((d_h.sum(axis=0), g.mean(axis=0)), (d_v.sum(axis=1), g.mean(axis=1))):
        period, prom = detect_period(sums, 4.0, min(h, w) / 4.0)
        if np.isfinite(period) and prom >= PROMINENCE_MIN:
            _, mask = _boundary_phase(sums, period)
            seam = float(sums[mask].mean() / (sums[~mask].mean() + 1e-12))
            phase = np.floor(np.mod(np.arange(inten.size), period) / period
                             * max(2, int(round(period)))).astype(np.int64)
            cnt = np.bincount(phase)
            means = np.bincount(phase, inten) / np.maximum(cnt, 1)
            pattern = float(np.sum(cnt * (means - inten.mean()) ** 2) / inten.size / var)
        else:
            seam, pattern = 1.0, 0.0
        feats += [np.log(seam), np.log1p(max(prom, 0.0)), np.log(pattern + 1e-6)]
    return feats


def _seam_index_feature(g: np.ndarray) -> list:
    """The periodic seam index (:func:`holo2d.metrics.seam.periodic_seam`), log, at most 1000.

    Its pitch search (up to an eighth of the shorter side, refined period and
    phase) finds the seams of single-patch extractions on staggered (hex)
    grids where the per-axis search of :func:`_periodic_features` (up to a
    quarter, whole period) can lock onto another repetition.
    """
    return [float(np.log(min(periodic_seam(g)["index"], 1e3)))]


def _sharpness_features(g: np.ndarray) -> list:
    """Blur against the image's own sharpest regions, and global detail energy.

    Per 16 x 16 block ``r = mean |I - G1 I| / mean |G1 I - G2 I|`` (the finest
    band over the next one, Gaussians of sigma 1 and 2: contrast cancels);
    textured blocks (band energy above the image's 30th percentile) give the
    90th percentile, the median and their ratio (blur relative to the sharpest
    regions), and the share of blocks below half the 90th percentile; the
    same one octave coarser (sigma 1-2 over 2-4); the mean energies of the
    four octave bands (sigma 0-1, 1-2, 2-4, 4-8), gradient, Laplacian and
    contrast.
    """
    g1 = ndimage.gaussian_filter(g, 1.0, mode="reflect")
    g2 = ndimage.gaussian_filter(g, 2.0, mode="reflect")
    hi, mid = np.abs(g - g1), np.abs(g1 - g2)
    bh, bw = g.shape[0] // _BLOCK, g.shape[1] // _BLOCK
    blk = lambda a: a[:bh * _BLOCK, :bw * _BLOCK].reshape(bh, _BLOCK, bw, _BLOCK).mean(axis=(1, 3))
    e_hi, e_mid = blk(hi).ravel(), blk(mid).ravel()
    tex = e_mid >= max(np.percentile(e_mid, 30), 1e-4)
    if tex.sum() < 2:
        tex = e_mid >= e_mid.max() * 0.5
    r = e_hi[tex] / (e_mid[tex] + 1e-6)
    p90, med = float(np.percentile(r, 90)), float(np.median(r))
    # the same one octave coarser (sigma 2 over 4): upsampled extractions are soft at sigma 1
    g4 = ndimage.gaussian_filter(g, 4.0, mode="reflect")
    g8 = ndimage.gaussian_filter(g, 8.0, mode="reflect")
    low = np.abs(g2 - g4)
    e_low = blk(low).ravel()
    tex2 = e_low >= max(np.percentile(e_low, 30), 1e-4)
    r2 = e_mid[tex2] / (e_low[tex2] + 1e-6)
    p90b, medb = float(np.percentile(r2, 90)), float(np.median(r2))
    bands = [np.log(float(b.mean()) + 1e-6) for b in (hi, mid, low, np.abs(g4 - g8))]
    gy, gx = np.gradient(g)
    grad = np.hypot(gx, gy)
    lap = np.abs(ndimage.laplace(g))
    return [np.log(p90 + 1e-6), np.log(med + 1e-6), np.log((med + 1e-6) / (p90 + 1e-6)),
            float(np.mean(r < 0.5 * p90)),
            np.log(p90b + 1e-6), np.log(medb + 1e-6), np.log((medb + 1e-6) / (p90b + 1e-6)),
            *bands,
            np.log(float(grad.mean()) + 1e-6), np.log(float(lap.mean()) + 1e-6),
            np.log(float(hi.mean()) + 1e-6) - np.log(float(mid.mean()) + 1e-6),
            np.log(float(g.std()) + 1e-6)]


def _acf(d: np.ndarray, axis: int, lags: int) -> np.ndarray:
    """Normalised autocorrelation of ``d`` along ``axis`` at lags ``0..lags``."""
    d = np.moveaxis(d, axis, -1)
    d = d - d.mean()
    n = d.shape[-1]
    ac = np.array([np.einsum("ij,ij->", d[:, :n - l], d[:, l:]) / (n - l)
                   for l in range(lags + 1)])
    return ac / (ac[0] + 1e-30)


def _ghost_features(g: np.ndarray) -> list:
    """Ghosting and doubled edges: echoes in the autocorrelation of the derivative.

    A doubled edge (two copies of the image a few pixels apart, as projection
    at a wrong patch size or views at a wrong drift give) adds a secondary
    peak at the shift to the autocorrelation of the derivative along that
    axis; a single edge's derivative has none.  Per axis: the largest bump
    ``a(l) - (a(l - 2) + a(l + 2)) / 2`` over lags 3..24 and the largest
    autocorrelation there.
    """
    feats = []
    for axis in (1, 0):
        d = np.diff(g, axis=axis)
        lags = min(_GHOST_LAGS + 2, d.shape[axis] // 3)
        a = _acf(d, axis, lags)
        if lags < 6:
            feats += [0.0, 0.0]
            continue
        l_ = np.arange(3, lags - 1)
        bump = a[l_] - 0.5 * (a[l_ - 2] + a[l_ + 2])
        feats += [float(bump.max()), float(a[3:].max())]
    return feats


def _echo_features(g: np.ndarray) -> list:
    """Repeated content: secondary peaks in the autocorrelation of the band-passed image.

    Extractions at a wrong patch size repeat (SSPe, patch too large) or
    superpose (SSPBe, VSBe) the content of neighbouring micro-images, shifted
    by a fraction of the pitch.  Per Laplacian-of-Gaussian band (sigma 1 and
    2) and axis: the largest autocorrelation at lags 3..40, and the largest
    rise above the running minimum of the lags before it (a natural image's
    band-passed autocorrelation decays and stays near 0).
    """
    feats = []
    for sigma in (1.0, 2.0):
        band = ndimage.gaussian_laplace(g, sigma, mode="reflect")
        for axis in (1, 0):
            lags = min(_ECHO_LAGS, band.shape[axis] // 3)
            a = _acf(band, axis, lags)[3:]
            feats += [float(a.max()), float((a - np.minimum.accumulate(a)).max())]
    return feats


def _cepstrum(g: np.ndarray, axis: int, n_q: int) -> np.ndarray:
    """Power cepstrum of the derivative along ``axis``, quefrencies ``0..n_q - 1`` px.

    ``c(q) = IDFT(log P)(q)`` with ``P`` the power spectrum of the
    Hann-windowed derivative along ``axis``, averaged over the lines (Bogert,
    Healy and Tukey 1963).  An echo, ``I(x) + a I(x - s)``, multiplies ``P``
    by ``|1 + a exp(-i w s)|^2``; the logarithm makes that factor additive,
    ``~ 2 a cos(w s)``, a peak at quefrency ``s`` however blurred the image is
    (the blur's smooth spectral envelope stays at the lowest quefrencies).
    """
    d = np.moveaxis(np.diff(g, axis=axis), axis, -1)
    n = d.shape[-1]
    d = (d - d.mean(axis=-1, keepdims=True)) * np.hanning(n)
    p = (np.abs(np.fft.rfft(d, axis=-1)) ** 2).mean(axis=0)
    return np.fft.irfft(np.log(p + 1e-12 * p.max() + 1e-30), n)[:n_q]


def _cepstral_features(g: np.ndarray) -> list:
    """Ghosting and repeated content at small shifts: peaks of the power cepstrum.

    Extractions at a patch size a little off the scene's superpose (SSPBe) or
    repeat (SSPe, patch too large) the content of neighbouring micro-images
    at a shift of a few pixels, close to the width of the image's own
    autocorrelation, where :func:`_ghost_features` sees little.  Per axis
    (:func:`_cepstrum`): the largest bump ``c(q) - (c(q - 1) + c(q + 1)) / 2``
    and the largest ``c(q)`` at near (2-8 px) and far (9-24 px) shifts.
    """
    feats = []
    for axis in (1, 0):
        c = _cepstrum(g, axis, _CEPS_FAR[1] + 2)
        bumps, peaks = [], []
        for lo, hi in (_CEPS_NEAR, _CEPS_FAR):
            q = np.arange(lo, hi + 1)
            bumps.append(float((c[q] - 0.5 * (c[q - 1] + c[q + 1])).max()))
            peaks.append(float(c[q].max()))
        feats += bumps + peaks
    return feats


def _edge_echo_features(g: np.ndarray) -> list:
    """Doubled edges against the image's own edge profile.

    The autocorrelation ``a(l)`` of the gradient magnitude ``|dI/dx|``
    (``|dI/dy|``) falls off over the width of the image's edges; a second
    copy of the edges a few pixels away holds it up.  Per axis: the largest
    ``a(l) / a(1)`` at lags 2-4 and at lags 5-16 (relative to lag 1, so the
    image's sharpness cancels).
    """
    feats = []
    for axis in (1, 0):
        d = np.abs(np.diff(g, axis=axis))
        a = _acf(d, axis, _EDGE_FAR[1])
        for lo, hi in (_EDGE_NEAR, _EDGE_FAR):
            feats.append(float(a[lo:hi + 1].max() / (a[1] + 1e-9)))
    return feats


def _fold_depth(profile: np.ndarray, period: float) -> float:
    """Relative standard deviation of a profile folded on ``period`` (phase bins of ~1 px)."""
    nb = max(2, int(round(period)))
    phase = np.floor(np.mod(np.arange(profile.size), period) / period * nb).astype(np.int64)
    means = np.bincount(phase, profile, nb) / np.maximum(np.bincount(phase, None, nb), 1)
    return float(means.std() / (profile.mean() + 1e-9))


def _detail_period_features(g: np.ndarray) -> list:
    """Detail that rises and falls with the micro-images (blending at a wrong patch size).

    The energy of the finest band, ``|LoG_1 I|``, averaged over rows
    (columns): where the patches are blended at a wrong size, their centres and
    borders differ in sharpness, which repeats at the pitch.  Per axis: the
    prominence of that repetition (:func:`detect_period`) and the relative
    depth of the profile folded on its period.
    """
    h, w = g.shape
    e = np.abs(ndimage.gaussian_laplace(g, 1.0, mode="reflect"))
    feats = []
    for prof in (e.mean(axis=0), e.mean(axis=1)):
        period, prom = detect_period(prof, 4.0, min(h, w) / 4.0)
        if not np.isfinite(period):
            period, prom = 8.0, 0.0
        feats += [np.log1p(max(prom, 0.0)), np.log(_fold_depth(prof, period) + 1e-4)]
    return feats


def _noise_feature(g: np.ndarray) -> list:
    """Noise level, Immerkaer's fast estimate (1996): ``sqrt(pi/2) / 6 mean |I * N|``."""
    k = np.array([[1, -2, 1], [-2, 4, -2], [1, -2, 1]], np.float64)
    r = ndimage.convolve(g, k, mode="reflect")[1:-1, 1:-1]
    return [np.log(np.sqrt(np.pi / 2) / 6.0 * float(np.abs(r).mean()) + 1e-6)]


def _nss_features(g: np.ndarray) -> list:
    """Natural-scene statistics: the 36 BRISQUE features (:mod:`holo2d.metrics._nss`)."""
    from holo2d.metrics.brisque import brisque_features

    f = brisque_features(g * 255.0)
    return [float(v) if np.isfinite(v) else 0.0 for v in f]


FEATURE_NAMES = (
    [f"{k}_{a}" for a in ("x", "y") for k in ("seam", "periodicity", "pattern")]
    + ["seam_index"]
    + ["sharp_p90", "sharp_median", "sharp_ratio", "blurred_share", "sharp2_p90",
       "sharp2_median", "sharp2_ratio", "band_1", "band_2", "band_4", "band_8", "gradient",
       "laplacian", "fine_over_band", "contrast"]
    + [f"{k}_{a}" for a in ("x", "y") for k in ("ghost_bump", "ghost_acf")]
    + [f"echo{s}_{k}_{a}" for s in (1, 2) for a in ("x", "y") for k in ("peak", "rise")]
    + [f"cepstrum_{k}_{a}" for a in ("x", "y")
       for k in ("bump_near", "bump_far", "peak_near", "peak_far")]
    + [f"edge_echo_{k}_{a}" for a in ("x", "y") for k in ("near", "far")]
    + [f"detail_{k}_{a}" for a in ("x", "y") for k in ("periodicity", "depth")]
    + ["noise"]
    + [f"brisque_{i}" for i in range(36)]
)


def _gray(image, what="hiq") -> np.ndarray:
    a = check_image(image)
    h, w = a.shape[:2]
    if h < MIN_SIZE or w < MIN_SIZE:
        raise InputError(f"image is {w}x{h} px, too small for {what}: it needs at least "
                         f"{MIN_SIZE}x{MIN_SIZE} px (two 16x16 sharpness blocks); "
                         "rate a larger image")
    if np.issubdtype(a.dtype, np.floating):
        # im2uint8 for values in [0, 1]: round half up (float32 is exact for k / 255)
        lv = np.floor(a.astype(np.float32) * np.float32(255) + np.float32(0.5))
    else:
        lv = im2uint8(a).astype(np.float32)
    g = (lv.mean(axis=2) if lv.ndim == 3 else lv) / np.float32(255)
    check_not_constant(g, what)
    return g


def hiq_features(image) -> np.ndarray:
    """The features of :func:`hiq` (names in :data:`FEATURE_NAMES`).

    Seams/blocking (also as the periodic seam index) and periodic intensity
    patterns are measured on the image as given (the pitch is found on it); blur, detail that repeats with the
    micro-images, ghosting, repeated content (autocorrelation and cepstral
    echoes, doubled edges), noise and the
    natural-scene statistics on the image reduced by an integer factor to
    about :data:`WORK_HEIGHT` lines.  Gray = mean of the 8-bit levels of the
    channels (``im2uint8``), so an 8-bit PNG read as float rates as its
    ``uint8`` array does.

    Parameters
    ----------
    image : (M, N) or (M, N, 3) array
        uint8/uint16 or float in [0, 1], at least 32 x 32 px.

    Returns
    -------
    (len(FEATURE_NAMES),) float64 array

    Raises
    ------
    InputError
        An image smaller than 32 x 32 px, a constant one, NaN values.
    """
    g = _gray(image)
    f = max(1, g.shape[0] // WORK_HEIGHT)
    small = _reduce(g.astype(np.float64), f)
    if min(small.shape) < MIN_SIZE:
        small = g.astype(np.float64)
    if small.min() == small.max():
        raise InputError("image is constant once reduced to the rating scale; hiq needs "
                         "image structure to rate, check that the right file was given")
    g64 = g.astype(np.float64)
    feats = (_periodic_features(g64) + _seam_index_feature(g64) + _sharpness_features(small) + _ghost_features(small)
             + _echo_features(small) + _cepstral_features(small) + _edge_echo_features(small)
             + _detail_period_features(small) + _noise_feature(small) + _nss_features(small))
    return np.asarray(feats, np.float64)


@functools.lru_cache(maxsize=4)
def load_model(path=None) -> dict:
    """The hiq model: feature names and regression trees (``data/hiq_model.npz``)."""
    src = _path("hiq_model.npz") if path is None else path
    with (src.open("rb") if path is None else open(path, "rb")) as fh:
        with np.load(fh, allow_pickle=False) as d:
            model = {k: np.array(d[k]) for k in d.files}
    names = [str(n) for n in model["names"]]
    if names != list(FEATURE_NAMES):
        raise RuntimeError("holo2d/metrics/data/hiq_model.npz does not match this version's "
                           "features; rebuild it with tools/train_hiq.py")
    return model


def predict_trees(features: np.ndarray, model: dict) -> np.ndarray:
    """Sum of the model's regression trees, times the learning rate, for feature rows.

    Trees are stored as node arrays ``(n_trees, n_nodes)``: ``feature``
    (-1 for a leaf), ``threshold`` (left where ``x < threshold``), ``left``,
    ``right`` and ``value``; every path is at most ``depth`` splits long.
    """
    x = np.atleast_2d(np.asarray(features, np.float64))
    feat, thr = model["feature"], model["threshold"]
    left, right, value = model["left"], model["right"], model["value"]
    n_trees = feat.shape[0]
    t = np.arange(n_trees)[None, :]
    node = np.zeros((x.shape[0], n_trees), np.int64)
    rows = np.arange(x.shape[0])[:, None]
    for _ in range(int(model["depth"])):
        f = feat[t, node]
        go_left = x[rows, np.maximum(f, 0)] < thr[t, node]
        node = np.where(f < 0, node, np.where(go_left, left[t, node], right[t, node]))
    out = float(model["rate"]) * value[t, node].sum(axis=1)
    return out if np.ndim(features) > 1 else out[:1]


def predict(features: np.ndarray, model: dict) -> np.ndarray:
    """The model's SSIM estimate of feature rows ``(n, d)`` (or one row ``(d,)``).

    ``hiq = gain F + intercept`` with ``F`` the boosted trees' sum
    (:func:`predict_trees`) over the model's feature ``columns`` (all
    features when it has none).
    """
    x = np.atleast_2d(np.asarray(features, np.float64))
    if "columns" in model:
        x = x[:, np.asarray(model["columns"], np.int64)]
    out = float(model["gain"]) * predict_trees(x, model) + float(model["intercept"])
    return out if np.ndim(features) > 1 else out[0]


def hiq(image) -> float:
    """hiq, holo2d's no-reference quality index of a 2D extraction: higher is better.

    An estimate of the SSIM (Wang et al. 2004) that the image has against its
    all-in-focus ground truth, from the distortions extractions have
    (:func:`hiq_features`): patch seams and blocking at the pitch the image
    shows, honeycomb and vignetting patterns, blur relative to the image's
    own sharpest regions, ghosting (doubled edges, echoes in the cepstrum),
    noise and natural-scene statistics.  The model (``data/hiq_model.npz``,
    300 regression trees of depth 3) is boosted within each scene on SSIM
    standardised per scene, each scene's offset left free (fixed effects: it
    learns how the extractions of one scene differ, not how scenes differ,
    every scene weighing alike), and then scaled to SSIM
    (``tools/train_hiq.py``; its held-out figures by content source and
    camera family are in docs/metrics.md).  Values lie about in 0-1;
    they are meant to *rank* extractions of one scene (as the thesis ranks
    methods), not to compare different scenes.

    Parameters
    ----------
    image : (M, N) or (M, N, 3) array
        uint8/uint16 or float in [0, 1], at least 32 x 32 px.

    Returns
    -------
    score : float

    Raises
    ------
    InputError
        An image smaller than 32 x 32 px, a constant image, NaN values.

    Notes
    -----
    Thesis §7.2.2 (future work: "a distortion-aware metric for extractions")
    asks for it; it is holo2d's own index, not a published metric.
    """
    return float(predict(hiq_features(image), load_model()))
