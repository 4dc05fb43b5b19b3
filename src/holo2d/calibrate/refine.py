"""Stage 4: refinement of the lens lattice from the harmonics of three lens-locked features.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.errors import InputError
from holo2d.calibrate import _numeric as nm
from holo2d.calibrate._params import (_ANISO_MIN, _COARSE_HARMONICS, _LOG_BIAS, _PIXELS, _PIXELS_COARSE,
                                      _SE_FLOOR)
from holo2d.calibrate.candidates import _edge_map
from holo2d.calibrate.lattice import (
    _camera_params, _canonical, _directions, _fit_basis, _lattice, _parallel, _recip)
from holo2d.calibrate.spectra import _block_gray, _dtft_peaks, _log, _mean_free, _windowed


def _robust_mean(est: np.ndarray, wts: np.ndarray):
    """Weighted mean of frequency estimates without outliers, and its standard error.

    Estimates more than 2.5 weighted standard deviations (of the magnitude)
    from the weighted median are dropped (content leaking onto a harmonic).
    The standard error (relative to ``|g|``) is the weighted scatter of all
    the vectors about that mean (outliers included: a feature whose
    harmonics disagree is suspect) over the square root of the effective
    number kept, with a floor of ``_SE_FLOOR`` for the scatter (one or two
    estimates).
    Returns (mean vector, standard error, number kept).
    """
    mag = np.linalg.norm(est, axis=1)
    o = np.argsort(mag)
    cw = np.cumsum(wts[o])
    med = mag[o][np.searchsorted(cw, cw[-1] / 2)]
    sd = math.sqrt(float(np.sum(wts * (mag - med) ** 2) / wts.sum()))
    keep = np.abs(mag - med) <= max(2.5 * sd, 1e-5 * med)
    e, w = est[keep], wts[keep]
    g = (e * w[:, None]).sum(axis=0) / w.sum()
    # the scatter of all estimates: a feature that needed outliers dropped is suspect
    scatter = float(np.sum(wts * np.sum((est - g) ** 2, axis=1)) / wts.sum()) / float(g @ g)
    n_eff = float(w.sum()) ** 2 / float(np.sum(w * w))
    return g, math.sqrt((scatter + _SE_FLOOR ** 2) / n_eff), int(keep.sum())


def _combine(est, wts, bias=None):
    """Inverse-variance mean over features of their robust means (:func:`_robust_mean`).

    A feature whose harmonics disagree (content leaking onto them: the
    log intensity of a textured scene) gets little weight; one whose
    harmonics agree (the cuts, or the vignetting of an almost uniform
    scene) dominates.  ``bias`` gives per feature a systematic relative
    error that the scatter of its harmonics cannot show (it is added in
    quadrature to the standard error).  Returns (g, total weight ``sum 1 /
    se^2``, number of harmonics used) or None without any estimate.
    """
    bias = bias or [0.0] * len(est)
    parts = [(_robust_mean(np.array(e), np.array(w)), b) for e, w, b in zip(est, wts, bias) if e]
    if not parts:
        return None
    iv = np.array([1.0 / (se ** 2 + b ** 2) for (_, se, _), b in parts])
    g = sum(gi * wi for ((gi, _, _), _), wi in zip(parts, iv)) / iv.sum()
    return g, float(iv.sum()), int(sum(k for (_, _, k), _ in parts))


def _refine_vector(features, g0: np.ndarray, nmax: int, bias=None):
    """Frequency of the lens lattice along one direction from its harmonics.

    ``features`` are mean-free lens-locked images.  Harmonic ``n`` of each
    is located by :func:`_dtft_peaks`, starting from ``n`` times the
    current estimate, which is updated after every batch of harmonics (per
    feature a weighted mean of ``g_n / n``, weights ``n^2 SNR``; harmonics
    with an SNR below 4 are not used; the features combined by
    :func:`_combine`), so the start stays within a fraction of a bin of
    the peak as ``n`` grows; ``bias`` as in :func:`_combine`.  Returns (g,
    weight, harmonics used).
    """
    est = [[] for _ in features]
    wts = [[] for _ in features]
    g = np.asarray(g0, float)
    best = None
    batches = [range(1, 3), range(3, 6), range(6, 11), range(11, 17)]
    for batch in batches:
        ns = [n for n in batch if n <= nmax]
        if not ns:
            break
        for i, Fw in enumerate(features):
            for n, (gn, _, snr) in zip(ns, _dtft_peaks(Fw, [n * g for n in ns])):
                if snr > 4.0 and np.linalg.norm(gn / n - g) < 0.01 * np.linalg.norm(g):
                    est[i].append(gn / n)
                    wts[i].append(n * n * min(snr, 1e4))
        best = _combine(est, wts, bias) or best
        if best is not None:
            g = best[0]
    if best is None:
        return np.asarray(g0, float), 0.0, 0
    return best


def _upsample_to(E: np.ndarray, b_from: int, b_to: int, shape) -> np.ndarray:
    """Nearest-neighbour resampling of a map on the b_from grid to the b_to grid."""
    if b_from == b_to and E.shape == tuple(shape):
        return E
    iy = np.clip(((np.arange(shape[0]) + 0.5) * b_to / b_from).astype(int), 0, E.shape[0] - 1)
    ix = np.clip(((np.arange(shape[1]) + 0.5) * b_to / b_from).astype(int), 0, E.shape[1] - 1)
    return E[iy[:, None], ix[None, :]]


def _refine(s: np.ndarray, A: np.ndarray, grid: str, cuts, b_cut: int, b: int, nmax_cap: int = 16):
    """Refined lens lattice (in block px of ``s``) and its lens-locked features.

    Per neighbour direction ``v`` three features give the harmonics of the
    lens lattice along ``v`` (:func:`_refine_vector`, combined by their
    consistency, :func:`_combine`): the gradient along ``v`` inside the
    (dilated) boundary strips of its cut map (``cuts``, one per direction,
    block size ``b_cut``: the sharp cut between neighbouring micro-images),
    the edge map (:func:`_edge_map`) and the log intensity (vignetting,
    borders, a white image).  Without cut maps (a white image) only the log
    intensity.  The directions are combined by least squares on the
    reciprocal basis and :func:`_regularise`.  Returns (A, B, [(windowed
    cut lines, windowed edge map, integer coordinates of the reciprocal
    vector, harmonics), ...], the windowed log intensity, info).
    """
    B = _recip(A)
    gy, gx = np.gradient(s)
    ell = _log(s)
    ell_w = _windowed(ell)
    ell0 = _mean_free(ell)
    found, info, lines = [], [], []
    for j, v in enumerate(_directions(A, grid)):
        u = v / np.linalg.norm(v)
        g0, n = _parallel(B, v)
        nmax = int(np.clip(0.42 / np.linalg.norm(g0), 1, nmax_cap))
        if cuts is None:
            feats, line = [ell0], (None, None, n, nmax)
        else:
            mask = nm.maximum_filter(_upsample_to(cuts[j], b_cut, b, s.shape), max(3, int(round(5 * b_cut / b)) | 1))
            mask = np.clip(mask / (float(np.percentile(mask, 95)) + 1e-12), 0.0, 1.0)
            cut = np.abs(u[0] * gx + u[1] * gy) * mask
            edge = _edge_map(s, u)
            # the cut lines need no taper: the cut map vanishes at the margins it cannot see
            feats = [_mean_free(cut, 0.0), _mean_free(edge), ell0]
            line = (_windowed(cut), _windowed(edge), n, nmax)
        g, wsum, used = _refine_vector(feats, g0, nmax, None if cuts is None else (0.0, 0.0, _LOG_BIAS))
        found.append((g, n, max(wsum, 1e-9)))
        lines.append(line)
        info.append({"harmonics": used})
    Bn = _regularise(_fit_basis(found), found, grid, info)
    return _canonical(_recip(Bn), grid), Bn, lines, ell_w, info


def _regularise(B: np.ndarray, found, grid: str, info) -> np.ndarray:
    """The regular lattice (one pitch) unless the directions clearly disagree.

    Each direction ``i`` measures the pitch ``p_i = c_i / |g_i|`` (``c_i``
    the length of the reciprocal vector along it in the regular lattice of
    pitch 1: square, or hexagonal with ``p_y = p_x sqrt(3) / 2``), with the
    relative standard error ``1 / sqrt(weight)`` of :func:`_combine`.  When
    the relative spread ``max |p_i / p - 1|`` is below ``max(4 se,
    _ANISO_MIN)`` (``p`` their inverse-variance mean), the lattice of pitch
    ``p`` is returned, its rotation the inverse-variance mean over all the
    directions of their angles (three on hexagonal grids): a camera whose micro-images
    are not measurably elliptical gets one pitch from all directions
    (SPEC §2 allows ``pitch_x != pitch_y``; that is kept where measured).
    ``info`` (one dict per direction) gets the pitch it measured.
    """
    A = _canonical(_recip(B), grid)
    _, _, rot = _camera_params(A, grid)
    k = math.sqrt(3) / 2 if grid == "hex" else 1.0
    B0 = _recip(_lattice(1.0, k, rot, grid))
    ps, ses = [], []
    for (g, _, wt), d in zip(found, info):
        c = float(np.linalg.norm(_parallel(B0, g)[0]))
        ps.append(c / float(np.linalg.norm(g)))
        ses.append(1.0 / math.sqrt(wt))
        d["pitch"] = round(ps[-1], 4)
    ps, ses = np.array(ps), np.array(ses)
    iv = 1.0 / ses ** 2
    p = float((ps * iv).sum() / iv.sum())
    spread = float(np.max(np.abs(ps / p - 1)))
    se = float(np.sqrt(np.max(ses) ** 2 + np.min(ses) ** 2))
    if spread > max(4.0 * se, _ANISO_MIN):
        return B
    # the rotation from every direction (inverse-variance mean of their angles)
    B00 = _recip(_lattice(1.0, k, 0.0, grid))
    dev = []
    for g, _, _ in found:
        g0 = _parallel(B00, g)[0]
        d = math.atan2(g[1], g[0]) - math.atan2(g0[1], g0[0])
        dev.append((d + math.pi / 2) % math.pi - math.pi / 2)
    rot = math.degrees(float((np.array(dev) * iv).sum() / iv.sum()))
    return _recip(_lattice(p, k * p, rot, grid))


def _refined(src: np.ndarray, cand: dict, lens: bool = True, coarse: bool = False):
    """Stage 4 for a candidate (:func:`_candidate`): the refined lens lattice.

    Runs in the candidate's window on at most ``_PIXELS`` pixels
    (block-averaged above); ``lens`` False for a white image (no cut
    maps, the candidate's lattice is the lens grid).  ``coarse``: on at most
    :data:`_PIXELS_COARSE` pixels and the first :data:`_COARSE_HARMONICS`
    harmonics, where the lattice fit over the whole image follows and makes
    the lattice exact (:func:`holo2d.calibrate.pipeline._exact`).  Returns (A, B, boundary
    lines, windowed log intensity, per-direction info, block size, the
    block-averaged window, its origin (x, y) px).  Raises InputError when
    some direction shows no lens harmonic, or all of them fewer than four.
    """
    grid, b, s, As = (cand[k] for k in ("grid", "b", "s", "As"))
    y0, y1, x0, x1 = cand["window"]
    A1, cuts = (cand["A1"], cand["cuts"]) if lens else (As, None)
    Y0, Y1, X0, X1 = y0 * b, y1 * b, x0 * b, x1 * b
    short1 = min(np.linalg.norm(A1[:, 0]), np.linalg.norm(A1[:, 1])) * b
    budget = _PIXELS_COARSE if coarse else _PIXELS
    bp = max(1, min(int(math.ceil(math.sqrt((Y1 - Y0) * (X1 - X0) / budget))), int(short1 / 8)))
    area = (Y1 - Y0) * (X1 - X0)
    if area > 4 * budget and bp < b <= max(1, int(short1 / 8)) and b <= 2 * bp:
        bp = b     # a huge image: the block-averaged one is nearly as fine, reuse it
    sp = s[y0:y1, x0:x1] if bp == b else _block_gray(src[Y0:Y1, X0:X1], bp)
    A2, B2, lines, ell_w, rinfo = _refine(sp, A1 * b / bp, grid, cuts, b, bp,
                                          _COARSE_HARMONICS if coarse else 16)
    harmonics = [x["harmonics"] for x in rinfo]
    if min(harmonics) < 1 or sum(harmonics) < 4:
        px_d = _camera_params(As * b, grid)[0]
        raise InputError("no micro-lens grid found in the image: the periodic structure it has "
                         f"(period {px_d:.1f} px) shows no lens boundaries, vignetting or borders; "
                         "give the geometry with --pitch or --camera")
    return A2, B2, lines, ell_w, rinfo, bp, sp, (X0, Y0)
