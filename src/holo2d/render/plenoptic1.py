"""Plenoptic 1.0 raws: detection, sub-aperture views and shift-and-add refocusing.

In a plenoptic 1.0 camera (a light-field microscope, a Lytro) the micro-lens
array sits in the main lens's image plane: each micro-image is an image of
the main-lens pupil, and its samples are *angular*, not a patch of the
scene.  One sample per micro-image at the same position (AVe, thesis §3.2.1)
is then a sub-aperture view, and the views' mutual shifts give refocused
images (shift-and-add: Ng et al. 2005, "Light field photography with a
hand-held plenoptic camera", Eq. 2 discretised).  DAPBe's patch sizes mean
nothing there.

:func:`optics_score` tells the two optics apart; :func:`refocus` is the
method registered as ``refocus``.
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.methods import register

__all__ = ["optics_score", "detect_optics", "score_subset", "P1_THRESHOLD", "P1_MAX_SAMPLES",
           "SCORE_MICRO_IMAGES", "SCORE_SAMPLES", "sub_aperture_views",
           "estimate_shift", "refocus", "RefocusResult"]

#: below this :func:`optics_score` a raw is taken as plenoptic 1.0.  Measured with the
#: sources' geometry: lfm_guv 0.14; plenoptic 2.0 captures georgiev_253a 0.35,
#: ii_gn 1.9, ii_girl 17, ii_ms 86, raytrix 130; synthetic plenoptic 2.0 scenes >= 19
P1_THRESHOLD = 0.25

#: and at most this many samples across a micro-image: plenoptic 1.0 cameras have few
#: angular samples (light-field microscopes 10-20, Lytro about 10-14), plenoptic 2.0 ones
#: many (raytrix_r42 30-35, ii_* 40-64, georgiev_253a 75).  A prior, not a measurement: a
#: smooth plenoptic 2.0 scene can score low (a 1200 px crop of georgiev_253a: 0.18), since a
#: light field with refocus shift a is one with patch size 1 / a (docs in the README)
P1_MAX_SAMPLES = 24

#: a view is "lit" (inside the pupil image) when its mean is at least this fraction of the brightest
LIT = 0.5


#: :func:`optics_score` looks at an evenly spread grid of at most this many micro-images
#: (fewer when they are large: about :data:`SCORE_SAMPLES` samples in all), so that it
#: costs milliseconds on any raw.  Every decision measured is unchanged: lfm_guv 0.142
#: and the synthetic scenes (smaller grids) exactly, georgiev_253a 0.350 -> 0.342, while
#: the scores far above the threshold move more (ii_gn 1.9 -> 1.7, ii_ms 86 -> 43)
SCORE_MICRO_IMAGES = 1024
#: the sample budget of the subset (at least 256 micro-images are kept)
SCORE_SAMPLES = 1 << 19


def _gray(lf: LightField) -> np.ndarray:
    return _gray_of(lf.data)


def _gray_of(data: np.ndarray) -> np.ndarray:
    if data.ndim == 5:
        return data.mean(-1, dtype=np.float64)
    return data.astype(np.float64)


def score_subset(grid_shape, samples) -> tuple[np.ndarray, np.ndarray]:
    """The rows and columns of the micro-images :func:`optics_score` looks at.

    An evenly spread grid (both ends included, the grid's aspect kept) of at
    most :data:`SCORE_MICRO_IMAGES` micro-images, fewer for large ones (about
    :data:`SCORE_SAMPLES` samples, never under 256 micro-images); the whole
    grid when it is smaller.  Deterministic: it depends on the shapes only.
    """
    n_l, n_k = int(grid_shape[0]), int(grid_shape[1])
    per = max(1, int(samples[0]) * int(samples[1]))
    count = min(SCORE_MICRO_IMAGES, max(256, SCORE_SAMPLES // per))
    if n_l * n_k <= count:
        return np.arange(n_l), np.arange(n_k)
    rows = min(n_l, max(1, int(round(np.sqrt(count * n_l / n_k)))))
    cols = min(n_k, max(1, count // rows))
    return (np.unique(np.linspace(0, n_l - 1, rows).round().astype(np.intp)),
            np.unique(np.linspace(0, n_k - 1, cols).round().astype(np.intp)))


def optics_score(lf: LightField) -> float:
    """How much the micro-images differ from their common shape (small: plenoptic 1.0).

    Each micro-image ``I_k`` is divided by its mean; ``P`` is the median of
    these normalised micro-images (the pupil image and its vignetting).  The
    score is the median over micro-images of
    ``||I_k / mean(I_k) - P||^2 / ||P - mean(P)||^2``: in plenoptic 1.0 every
    micro-image is the pupil, scaled by the scene's brightness at that
    micro-lens (score << 1); in plenoptic 2.0 each holds a different patch of
    the scene (score >~ 1).  Dark micro-images (mean < 25 % of the median)
    are left out.  Computed on the evenly spread micro-images of
    :func:`score_subset` (all of them on a small grid).
    """
    rows, cols = score_subset(lf.data.shape[:2], lf.data.shape[2:4])
    d = _gray_of(lf.data[np.ix_(rows, cols)])
    d = d.reshape(-1, d.shape[2] * d.shape[3])
    m = d.mean(1)
    keep = m > 0.25 * np.median(m)
    if keep.sum() < 4:
        return float("inf")
    n = d[keep] / m[keep, None]
    p = np.median(n, axis=0)
    spread = float(((p - p.mean()) ** 2).sum())
    if spread <= 1e-12:
        return float("inf")
    return float(np.median(((n - p) ** 2).sum(1) / spread))


def detect_optics(lf: LightField) -> tuple[str, float]:
    """``('p1' | 'p2', score)``: plenoptic 1.0 when :func:`optics_score` is below
    :data:`P1_THRESHOLD` and the micro-images are at most :data:`P1_MAX_SAMPLES` wide.

    Wider micro-images are plenoptic 2.0 whatever their score, which is then
    not computed (``score`` is NaN).
    """
    if max(lf.samples) > P1_MAX_SAMPLES:
        return "p2", float("nan")
    score = optics_score(lf)
    return ("p1" if score < P1_THRESHOLD else "p2"), score


def sub_aperture_views(lf: LightField):
    """All sub-aperture views of a plenoptic 1.0 light field and their pupil weights.

    Returns
    -------
    views : (n_y, n_x, L, K[, C]) float32 array
        ``views[v, u]`` is the image of sample ``(u, v)`` of every micro-image.
    weight : (n_y, n_x) float64 array
        Mean of each view (the pupil image with its vignetting).
    du, dv : 1-D arrays
        Offsets of the samples from the micro-image centre.
    """
    d = lf.data
    axes = (2, 3, 0, 1) + ((4,) if d.ndim == 5 else ())
    views = np.ascontiguousarray(np.transpose(d, axes), dtype=np.float32)
    weight = _gray(lf).mean((0, 1))
    du, dv = lf.sample_offsets()
    return views, weight, du, dv


def _lit_views(lf: LightField, pov):
    views, weight, du, dv = sub_aperture_views(lf)
    lit = weight >= LIT * weight.max()
    if pov is not None and (pov[0] or pov[1]):
        uu, vv = np.meshgrid(du, dv)
        rad = np.sqrt(lit.sum() / np.pi)
        lit &= (uu - pov[0]) ** 2 + (vv - pov[1]) ** 2 <= (rad / 2) ** 2
        if not lit.any():
            raise InputError(f"PoV {tuple(pov)} is outside the lit pupil (radius {rad:.1f} "
                             "samples); use a smaller --pov")
    iv, iu = np.nonzero(lit)
    norm = weight[lit].mean()
    # each view divided by its pupil weight: the vignetting of the pupil image removed
    sel = views[iv, iu] * (norm / weight[iv, iu]).reshape((-1,) + (1,) * (views.ndim - 2))
    return sel.astype(np.float32), du[iu], dv[iv]


def _axis_weights(n: int, shifts: np.ndarray):
    """Bilinear taps of ``out[i] = in[i - s]`` (edge samples repeated), one row per shift."""
    pos = np.clip(np.arange(n)[None, :] - shifts[:, None], 0, n - 1)
    i0 = np.floor(pos).astype(np.intp)
    i1 = np.minimum(i0 + 1, n - 1)
    f = (pos - i0).astype(np.float32)
    return i0, i1, f


def _shift_add(sel, du, dv, alpha):
    """Mean and variance over the views of ``V_{u,v}`` moved by ``alpha * (u, v)``."""
    n, h, w = sel.shape[:3]
    y0, y1, fy = _axis_weights(h, alpha * np.asarray(dv, float))
    x0, x1, fx = _axis_weights(w, alpha * np.asarray(du, float))
    idx = np.arange(n)[:, None, None]
    extra = (None,) * (sel.ndim - 3)
    fy = fy[(slice(None), slice(None), None) + extra]
    fx = fx[(slice(None), None, slice(None)) + extra]
    top = sel[idx, y0[:, :, None], x0[:, None, :]] * (1 - fx) + sel[idx, y0[:, :, None], x1[:, None, :]] * fx
    bot = sel[idx, y1[:, :, None], x0[:, None, :]] * (1 - fx) + sel[idx, y1[:, :, None], x1[:, None, :]] * fx
    moved = top * (1 - fy) + bot * fy
    return moved.mean(0, dtype=np.float64), moved.var(0, dtype=np.float64)


def estimate_shift(lf: LightField, candidates=None, pov=(0.0, 0.0)) -> float:
    """The refocus shift (micro-lenses per sample) that best aligns the lit views.

    The correspondence cue: for each candidate shift ``a`` every view
    ``(u, v)`` is moved by ``a * (u, v)`` micro-lenses and the variance
    across the views is averaged over the image (a border of the largest
    shift left out); the minimum, refined by a parabola through its
    neighbours, is the shift of the main subject.
    """
    sel, du, dv = _lit_views(lf, pov)
    if candidates is None:
        candidates = np.linspace(-1.0, 1.0, 41)
    candidates = np.asarray(candidates, float)
    reach = float(np.abs(candidates).max() * max(np.abs(du).max(), np.abs(dv).max(), 1))
    b = int(np.ceil(reach))
    L, K = sel.shape[1:3]
    if L - 2 * b < 4 or K - 2 * b < 4:
        b = max(0, min(L, K) // 2 - 2)
    cost = []
    for a in candidates:
        _, var = _shift_add(sel, du, dv, a)
        var = var[b:L - b, b:K - b] if b else var
        cost.append(float(var.mean()))
    cost = np.asarray(cost)
    i = int(np.argmin(cost))
    if 0 < i < len(cost) - 1:
        c0, c1, c2 = cost[i - 1:i + 2]
        den = c0 - 2 * c1 + c2
        if den > 0:
            step = candidates[i + 1] - candidates[i]
            return float(candidates[i] + 0.5 * (c0 - c2) / den * step)
    return float(candidates[i])


class RefocusResult:
    """A refocused image and the shift used (``.image``, ``.shift``, ``.views``)."""

    def __init__(self, image, shift, views):
        self.image, self.shift, self.views = image, shift, views
        self.patch_map = None


@register("refocus", description="Plenoptic 1.0: shift-and-add of the sub-aperture views "
                                 "(refocused on the main subject unless --shift is given)")
def refocus(lf: LightField, *, pov=(0.0, 0.0), out_height=None, shift=None,
            return_intermediates: bool = False):
    """Shift-and-add refocusing of a plenoptic 1.0 light field.

    ``E(k, l) = mean_{(u, v) lit} V_{u,v}(k + a u, l + a v)``: the
    sub-aperture views ``V`` (one sample per micro-image, each divided by its
    pupil weight) moved by ``a`` micro-lenses per sample of angular offset
    and averaged (Ng et al. 2005, Eq. 2 discretised).  ``a = 0`` focuses on
    the micro-lens plane; ``shift=None`` takes ``a`` from
    :func:`estimate_shift` (the main subject).

    Parameters
    ----------
    lf : LightField
        A plenoptic 1.0 light field.
    pov : (x, y)
        Centre of the synthetic aperture in samples; away from (0, 0) only
        the lit views within half the pupil radius of it are used (a
        narrower aperture, for stereo pairs).
    out_height : int, optional
        Ignored: the native resolution is one pixel per micro-image; the
        caller conditions the size.
    shift : float, optional
        Refocus shift ``a`` in micro-lenses per sample.

    Returns
    -------
    (L, K[, C]) float32 array, or a :class:`RefocusResult` with
    ``return_intermediates``.
    """
    a = estimate_shift(lf, pov=pov) if shift is None else float(shift)
    if not np.isfinite(a):
        raise InputError(f"--shift must be a finite number, got {shift}")
    sel, du, dv = _lit_views(lf, pov)
    mean, _ = _shift_add(sel, du, dv, a)
    image = np.clip(mean, 0.0, 1.0).astype(np.float32)
    if return_intermediates:
        return RefocusResult(image, a, len(sel))
    return image
