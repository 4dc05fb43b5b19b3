"""Stages 1-3: candidate lattices (dominant lattice, cut and edge maps, lens scale, ranking).
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.errors import InputError
from holo2d.calibrate import _numeric as nm
from holo2d.calibrate._params import (
    MIN_PITCH, MIN_SIDE, _ALT_CELLS, _ANGLE_OFF, _ANGLE_STEPS, _COARSE_RATIO, _CUT_CELLS,
    _CUT_ENERGY_MIN, _FAMILY, _FAMILY_COARSE, _HARMONIC_MARGIN, _LAG_RANGE, _LATTICE_PEAKS,
    _LOG_EPS, _PEAK_MIN, _SUB_PEAK, _PROFILE_SAMPLES, _RIVAL, _SAMPLES, _SCALE_RANGE, _SPECTRUM_PIXELS)
from holo2d.calibrate.lattice import (
    _coarser,
    _camera_params, _canonical, _directions, _fit_basis, _parallel, _recip, _regular)
from holo2d.calibrate.spectra import (
    _block_gray, _dtft_peaks, _lattice_angle, _log, _mean_free, _refine_basis, _spectrum, _welch,
    _whitened_log_power)


def _dominant_lattice(a: np.ndarray):
    """The strongest lattices of the image: ``[(basis A, grid, peak strength), ...]``.

    The strongest peak of the whitened Welch spectrum (or its fundamental, if
    a peak sits at a half or a third of it) fixes a direction; the peaks at
    +-60 degrees (hexagonal) or +-90 degrees (square) with a similar radius
    decide the grid.  The result is the regular lattice of the mean radius
    and direction of those first-shell peaks (scenes with several depths
    repeat at several scales along the same directions).  The first is the
    strongest; the others are the distinct families (another grid type, or a
    period outside 0.7-1.4 times theirs) of the candidates scoring at least
    ``_FAMILY`` times as much.
    """
    h, w = a.shape[:2]
    T = min(1024 if h * w < 8e6 else 512, h, w) // 2 * 2
    Lw = _whitened_log_power(_welch(a, T), max(2.0, T / 48))
    c = T // 2
    yy, xx = np.mgrid[-c:T - c, -c:T - c]
    r = np.hypot(yy, xx)
    mask = (r < 5.0) | (r > T / MIN_PITCH) | (yy < 0) | ((yy == 0) & (xx <= 0))
    lw_all = Lw.copy()
    Lw[mask] = Lw[~mask].min()
    pk = nm.peak_local_max(Lw, num_peaks=60)
    if len(pk) == 0:
        raise InputError("no micro-lens grid found in the image (no periodic structure at all); "
                         "give the geometry with --pitch or --camera")
    vals = Lw[pk[:, 0], pk[:, 1]]
    fx, fy = (pk[:, 1] - c) / T, (pk[:, 0] - c) / T
    rad = np.hypot(fx, fy)
    ang = np.degrees(np.arctan2(fy, fx)) % 180.0

    def around(a0, r0, dang, rlo, rhi):
        d = np.abs((ang - a0 + 90.0) % 180.0 - 90.0)
        return np.flatnonzero((d <= dang) & (rad >= rlo * r0) & (rad <= rhi * r0))

    def lattice_at(j1):
        """(score, grid, members) of the lattice through peak j1 (or its fundamental)."""
        for k in (3, 2):  # the peak may be a harmonic
            sub = around(ang[j1], rad[j1] / k, 4.0, 0.94, 1.06)
            if len(sub) and vals[sub].max() > max(_PEAK_MIN, 0.5 * vals[j1]):
                j1 = int(sub[np.argmax(vals[sub])])
                break
        a1, r1 = float(ang[j1]), float(rad[j1])
        best = None
        for grid, offsets in (("square", (90.0,)), ("hex", (60.0, 120.0))):
            tot, mem = 0.0, [(j1, 0.0)]
            for off in offsets:
                sub = around(a1 + off, r1, 8.0, 0.7, 1.43)
                if len(sub):
                    j = int(sub[np.argmax(vals[sub])])
                    tot += float(vals[j])
                    mem.append((j, off))
            ev = tot / len(offsets)
            if best is None or ev > best[0]:
                best = (ev, grid, mem)
        # a lattice repeats: its second harmonic is a peak too
        sub = around(a1, 2 * r1, 3.0, 0.96, 1.04)
        harm = float(vals[sub].max()) if len(sub) else 0.0
        return float(vals[j1]) + best[0] + 0.5 * harm, best[1], best[2], a1

    order = np.argsort(vals)[::-1]
    cands = sorted((lattice_at(int(j)) for j in order[:6]), key=lambda c: -c[0])
    # the next strongest peaks only for a coarse lattice of the other grid type (below)
    extra = [lattice_at(int(j)) for j in order[6:_LATTICE_PEAKS]]
    if len(cands[0][2]) < 2:
        raise InputError("no micro-lens grid found in the image (it is periodic in one direction "
                         "only); give the geometry with --pitch or --camera")

    def basis(grid, mem, a1):
        wts = np.array([max(float(vals[j]), 1e-3) for j, _ in mem])
        dev = np.array([((ang[j] - off - a1 + 90.0) % 180.0) - 90.0 for j, off in mem])
        phi = math.radians(a1 + float(np.average(dev, weights=wts)))
        rr = float(np.average([rad[j] for j, _ in mem], weights=wts))
        offs = (0.0, math.pi / 2) if grid == "square" else (0.0, math.pi / 3)
        B = np.column_stack([rr * np.array([math.cos(phi + o), math.sin(phi + o)]) for o in offs])
        return _recip(B), grid, float(min(vals[j] for j, _ in mem)), 1.0 / rr

    out = []
    first = None
    for sc, grid, mem, a1, more in [c + (False,) for c in cands] + [c + (True,) for c in extra]:
        if len(mem) < 2:
            continue
        fam = _fundamental(lw_all, basis(grid, mem, a1))
        if first is None:
            first = fam
        # a lattice of the other grid type, much coarser than the strongest one, may be the
        # lens grid under a fine texture (its peaks are weaker): it is kept at a lower score
        coarse = grid != first[1] and fam[3] >= _COARSE_RATIO * first[3]
        if (more and not coarse) or sc < (_FAMILY_COARSE if coarse else _FAMILY) * cands[0][0]:
            continue
        # another family: another grid type, or a period the lens-scale search of the others misses
        if all(f[1] != grid or not 0.7 < fam[3] / f[3] < 1.4 for f in out):
            out.append(fam)
    return [f[:3] for f in out]


def _peak_at(Lw: np.ndarray, g: np.ndarray, radius: float = 1.5) -> float:
    """Highest value of a (fftshifted, T x T) whitened spectrum within ``radius`` bins of g."""
    T = Lw.shape[0]
    c = T // 2
    fx, fy = c + g[0] * T, c + g[1] * T
    ri = int(math.ceil(radius))
    ys = np.arange(int(round(fy)) - ri, int(round(fy)) + ri + 1)
    xs = np.arange(int(round(fx)) - ri, int(round(fx)) + ri + 1)
    ok = np.hypot(ys[:, None] - fy, xs[None, :] - fx) <= radius
    sub = Lw[np.clip(ys, 0, T - 1)[:, None], np.clip(xs, 0, T - 1)[None, :]]
    return float(sub[ok].max())


def _fundamental(Lw: np.ndarray, fam):
    """The family ``(A, grid, strength, period)``, or the coarsest lattice of the same grid
    type above it (:func:`holo2d.calibrate.lattice._coarser`) that the spectrum supports.

    The strongest peaks of a lattice need not be its first shell: the spectrum of
    circular micro-images with dark gaps is the disc's, ``J1(2 pi r |g|) / (r |g|)``,
    which nearly vanishes on the first shell of a hexagonal grid when the discs
    almost touch, and then the second shell (a lattice ``sqrt(3)`` times finer,
    turned by 30 degrees) is the strongest.  A coarser lattice is taken where every
    one of its first-shell vectors that ``A``'s lattice lacks is a peak of at least
    ``max(_PEAK_MIN, _SUB_PEAK * strength)``: then ``A``'s lattice misses lens
    harmonics the image shows.
    """
    A, grid, strength, period = fam
    T = Lw.shape[0]
    for _ in range(2):
        for name, C, extra in _coarser(A, grid):
            if not extra or min(np.linalg.norm(g) for g in extra) * T < 5.0:
                continue
            heights = [_peak_at(Lw, g) for g in extra]
            if min(heights) >= max(_PEAK_MIN, _SUB_PEAK * strength):
                A = C        # its peaks (the finer lattice's among them) are the strength
                period = 1.0 / min(float(np.linalg.norm(g)) for g in extra)
                break
        else:
            break
    return A, grid, strength, period


def _invalidate(r: np.ndarray, bottom: int, top: int, right: int, left: int, value=np.inf) -> None:
    """Set margins of r (px per side) to ``value`` (+inf: no residual there)."""
    h, w = r.shape
    if bottom:
        r[h - bottom:] = value
    if top:
        r[:top] = value
    if right:
        r[:, w - right:] = value
    if left:
        r[:, :left] = value


def _cut_map(ell: np.ndarray, v: np.ndarray, lag_range=_LAG_RANGE, smooth: int = 3, vignetting: bool = True):
    """Where the content stops repeating along direction ``v``: the lens boundaries.

    Parameters
    ----------
    ell : (H, W) float32 array
        Log intensity (block-averaged).
    v : (2,) array
        A neighbour vector of the dominant lattice (x, y), px.

    Returns
    -------
    E : (H, W) float32 array
        Large on the lens boundaries facing ``v`` (the cut map).
    V : (H, W) float32 array or None
        The signed log-intensity difference at the best match: content
        cancels, vignetting (``log w(u + M) - log w(u)``) remains (None
        unless ``vignetting``).

    Notes
    -----
    For every integer lag ``L`` along ``v`` over ``lag_range * |v|``, the
    signed differences ``d_L(x) = ell(x + L) - ell(x)`` of two consecutive
    lags bracket a sub-pixel match where their signs differ; the residual of
    the interval ``[L, L + 1]`` is ``min(|d_L|, |d_L+1|)`` where they agree
    and 0 where they do not.  Box-smoothed, its minimum over the lags is the
    forward residual ``r+`` (small where the content of ``x`` is seen again
    one micro-image on) and, seen from ``x + L``, the backward one ``r-``.
    Crossing a lens boundary along ``v``, ``r+`` falls (the pixels just
    before it show content the next micro-image cannot) and ``r-`` rises
    (the pixels just after it show content the previous one could not), so
    ``E = max(0, -dr+/dv) + max(0, dr-/dv)`` peaks on the boundary itself,
    whichever side holds the content.
    """
    h, w = ell.shape
    n = float(np.hypot(*v))
    u = np.asarray(v, float) / n
    lags = []
    for L in range(math.floor(lag_range[0] * n), math.ceil(lag_range[1] * n) + 2):
        lag = (int(round(L * u[1])), int(round(L * u[0])))
        if abs(lag[0]) < h // 2 and abs(lag[1]) < w // 2 and lag != (0, 0) and lag not in lags:
            lags.append(lag)
    fwd = np.full((h, w), np.inf, np.float32)
    bwd = np.full((h, w), np.inf, np.float32)
    vig = np.zeros((h, w), np.float32) if vignetting else None
    for (dy0, dx0), (dy, dx) in zip(lags[:-1], lags[1:]):
        # the pixels that both lags keep inside the image: a rectangle
        y0, y1 = max(0, -dy0, -dy), h - max(0, dy0, dy)
        x0, x1 = max(0, -dx0, -dx), w - max(0, dx0, dx)
        if y1 - y0 < 3 or x1 - x0 < 3:
            continue
        here = ell[y0:y1, x0:x1]
        d0 = ell[y0 + dy0:y1 + dy0, x0 + dx0:x1 + dx0] - here
        d1 = ell[y0 + dy:y1 + dy, x0 + dx:x1 + dx] - here
        a0, a1 = np.abs(d0), np.abs(d1)
        r = np.minimum(a0, a1)
        change = (d0 > 0) != (d1 > 0)
        r[change] = 0.0
        if smooth > 1:
            r = nm.uniform_filter(r, smooth)
        view = fwd[y0:y1, x0:x1]
        if vignetting:
            sg = np.where(a1 < a0, d1, d0)
            sg[change] = 0.0
            if smooth > 1:
                sg = nm.uniform_filter(sg, smooth)
            better = r < view
            vig[y0:y1, x0:x1][better] = sg[better]
        np.minimum(view, r, out=view)
        target = bwd[y0 + dy:y1 + dy, x0 + dx:x1 + dx]
        np.minimum(target, r, out=target)
    # pixels that lack some of the lags get no residual: it would be biased
    my = max(abs(dy) for dy, _ in lags) + smooth
    mx = max(abs(dx) for _, dx in lags) + smooth
    _invalidate(fwd, my * (u[1] > 0), my * (u[1] < 0), mx * (u[0] > 0), mx * (u[0] < 0))
    _invalidate(bwd, my * (u[1] < 0), my * (u[1] > 0), mx * (u[0] < 0), mx * (u[0] > 0))
    if vignetting:
        vig[~np.isfinite(fwd)] = 0.0
    E = np.zeros((h, w), np.float32)
    for r, sign, flip in ((bwd, 1.0, -1), (fwd, -1.0, 1)):
        finite = np.isfinite(r)
        r[~finite] = 0.0
        gy, gx = np.gradient(r)
        e = sign * (u[0] * gx + u[1] * gy)
        np.maximum(e, 0.0, out=e)
        # no derivative across the edge of the valid region (margins + 1 px)
        _invalidate(e, (my + 1) * (flip * u[1] > 0), (my + 1) * (flip * u[1] < 0),
                    (mx + 1) * (flip * u[0] > 0), (mx + 1) * (flip * u[0] < 0), value=0.0)
        E += e
    return E, vig


def _cut_energy(ell: np.ndarray, cuts) -> float:
    """Mean of the cut maps relative to the mean log-intensity gradient.

    Micro-images show different parts of the scene, so their content stops
    matching at the lens boundaries (0.03-0.5 on our real and synthetic
    raws); a periodic texture (a chessboard, a fabric) repeats identically
    from cell to cell and leaves no cuts (below 0.01).
    """
    gy, gx = np.gradient(ell)
    return float(np.mean([float(E.mean()) for E in cuts]) / (float(np.hypot(gx, gy).mean()) + 1e-12))


def _window(ell: np.ndarray, budget: float):
    """(y0, y1, x0, x1): the whole image, or the most textured of nine windows of
    ``budget`` pixels (same aspect), where the content shows the cuts best."""
    h, w = ell.shape
    if h * w <= budget:
        return 0, h, 0, w
    f = math.sqrt(budget / (h * w))
    wh, ww = max(8, int(h * f)), max(8, int(w * f))
    best = None
    for fy in (0.0, 0.5, 1.0):
        for fx in (0.0, 0.5, 1.0):
            y0, x0 = int(fy * (h - wh)), int(fx * (w - ww))
            sd = float(ell[y0:y0 + wh:2, x0:x0 + ww:2].std())
            if best is None or sd > best[0] * (1.05 if (fy, fx) != (0.5, 0.5) else 1.0):
                best = (sd, y0, x0)
    _, y0, x0 = best
    return y0, y0 + wh, x0, x0 + ww


def _profile(F: np.ndarray, u: np.ndarray, binw: float = 0.5, stride: int = 1) -> np.ndarray:
    """Mean of F over lines perpendicular to unit vector u, in bins of ``binw`` px.

    The slow trend is removed and the ends are tapered; ``stride`` samples
    every so many rows (the lines are long, the mean needs few of them).
    """
    F = F[::stride]
    h, w = F.shape
    r = (np.arange(h) * stride + 0.5)[:, None] * u[1] + (np.arange(w) + 0.5)[None, :] * u[0]
    idx = ((r - r.min()) / binw).astype(np.int64).ravel()
    P = np.bincount(idx, weights=F.ravel().astype(np.float64))
    N = np.bincount(idx).astype(np.float64)
    P = np.where(N > 0, P / np.maximum(N, 1.0), 0.0)
    P -= nm.uniform_filter1d(P, max(3, len(P) // 8 | 1))
    return P * np.sqrt(N / N.max()) * np.hanning(len(P) + 2)[1:-1]


def _harmonic_score(P: np.ndarray, binw: float, periods: np.ndarray, nh: int) -> np.ndarray:
    """Harmonic-product score of profile P for each candidate period (px).

    ``sum_n log(1 + |P(n / d)|^2 / noise)`` over harmonics n = 1..nh: a comb
    at period d scores on every harmonic, its multiples (2d, 1.5d) only on
    some.  Powers are read from a zero-padded FFT.
    """
    n = len(P)
    L = nm.next_fast_len(8 * n)
    S = np.abs(nm.rfft(P, L)) ** 2
    f = np.arange(len(S)) / (L * binw)
    noise = float(np.median(S)) + 1e-30
    out = np.zeros(len(periods))
    for k in range(1, nh + 1):
        out += np.log1p(np.interp(k / periods, f, S, right=0.0) / noise)
    return out


def _edge_map(s: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Steps across direction ``u``: ``max(0, |u . grad s| - |u_perp . grad s|) / local mean``.

    The lens boundaries facing ``u`` are lines of sharp steps along ``u``,
    at the same place for every depth.  Subtracting the gradient across
    ``u`` suppresses isotropic texture and the slanted boundaries of
    hexagonal cells; the normalisation by the local mean (box of 5 samples,
    a third of a micro-image on the block-averaged image) removes the
    micro-lens vignetting, which scales the steps near the boundaries,
    without the noise gain of a logarithm in dark corners.
    """
    gy, gx = np.gradient(s)
    m = nm.uniform_filter(s, 5) + np.float32(_LOG_EPS * max(float(s.mean()), 1e-6))
    e = np.abs(u[0] * gx + u[1] * gy) - np.abs(u[0] * gy - u[1] * gx)
    np.maximum(e, 0.0, out=e)
    return e / m


def _lens_scale(ell: np.ndarray, s: np.ndarray, A: np.ndarray, grid: str):
    """Find the lens lattice among ``A / t`` (A: the dominant lattice, block px).

    ``ell`` is the log intensity and ``s`` the intensity (block-averaged).
    Two lens-locked features are scored per direction: the cut map
    (:func:`_cut_map`, where the content stops repeating) and the
    normalised directional gradient (:func:`_edge_map`, the steps of the
    boundary lines).  Each gives a harmonic score over candidate periods
    (:func:`_harmonic_score`, normalised by its median); their sum picks the
    lens period.  The cut map is robust to content edges that repeat at the
    content period, the edge map to vignetting and noise (which swamp the
    residuals of the cut map) and to smooth content.  All directions are
    turned by one angle (within 2 degrees, the sharpest summed comb): both
    the lens grid and the dominant lattice are regular.  Periods scoring
    within ``_RIVAL`` of the best are told apart by :func:`_comb_snr`.
    Returns (t per direction, the unit normal of the lens boundaries per
    direction, cut maps per direction, info).
    """
    B = _recip(A)
    ts = np.arange(_SCALE_RANGE[0], _SCALE_RANGE[1] + 1e-9, 0.001)
    scores = {"cut": [], "edge": []}
    dirs = _directions(A, grid)
    geo = []
    for v in dirs:
        u = v / np.linalg.norm(v)
        d = 1.0 / np.linalg.norm(_parallel(B, v)[0])
        geo.append((u, d))

    def score(F, u, d, nh, stride=1):
        H = _harmonic_score(_profile(F - F.mean(), u, stride=stride), 0.5, d * ts, nh)
        return H / max(float(np.median(H)), 1e-12)

    maps, edges, nhs, strides = [], [], [], []
    for v, (u, d) in zip(dirs, geo):
        E, _ = _cut_map(ell, v, vignetting=False)
        maps.append(E)
        edges.append(_edge_map(s, u))
        nhs.append(int(np.clip(d / 3, 2, 8)))
        strides.append(max(1, int(round(E.size / _PROFILE_SAMPLES))))

    def rotated(da):
        """Every direction turned by ``da`` degrees, and its cut and edge scores."""
        c, sn = math.cos(math.radians(da)), math.sin(math.radians(da))
        out = []
        for (u, d), E, G, nh, stride in zip(geo, maps, edges, nhs, strides):
            ur = np.array([c * u[0] - sn * u[1], sn * u[0] + c * u[1]])
            out.append((ur, score(E, ur, d, nh, stride), score(G, ur, d, nh, stride)))
        return out

    # the comb is sharp only along the exact direction: the dominant lattice's
    # may be a few tenths of a degree off on small images, and up to 2 degrees
    # on slanted scenes (the content repeat varies with depth and direction).
    # The lens grid is regular and so is the dominant lattice (:func:`_regular`):
    # one turn for all the directions, found on their summed combs
    best = None
    coarse = sorted(0.5 * np.arange(-_ANGLE_STEPS, _ANGLE_STEPS + 1.0), key=abs)
    for step in (0.5, 0.125):
        centre = 0.0 if best is None else best[0]
        for da in (coarse if step == 0.5 else centre + step * np.array([-1.0, 1.0])):
            parts = rotated(da)
            H = sum(He + Hg for _, He, Hg in parts)
            # another turn only if its comb is clearly sharper (not noise),
            # one of more than a degree only if much sharper
            need = 1.3 if abs(da) > 1.2 else (1.1 if best is not None and best[0] == 0.0 else 1.0)
            if best is None or H.max() > best[1].max() * need:
                best = (da, H, parts)
    angles = [best[0]] * len(dirs)
    for j, (ur, He, Hg) in enumerate(best[2]):
        geo[j] = (ur, geo[j][1])
        scores["cut"].append(He)
        scores["edge"].append(Hg)
    cut = np.sum(scores["cut"], axis=0)
    total = cut + np.sum(scores["edge"], axis=0)
    rivals = _rival_scales(ts, total)
    # without any maximum inside the range (a flat or monotonic score) the best end, whose
    # prominence (about 1) then says how little it is worth
    i = rivals[0] if rivals else int(np.argmax(total))
    if len(rivals) > 1:
        # nearly equal combs at unrelated scales: the 2D harmonics decide (:func:`_comb_snr`)
        snr = [_comb_snr(maps, edges, [(u, d * ts[k]) for u, d in geo]) for k in rivals]
        i = rivals[int(np.argmax(snr))]
    t = float(ts[i])
    # each direction on its own, within 2 % (anisotropic grids)
    per = []
    near = np.flatnonzero(np.abs(ts / t - 1) <= 0.02)
    for j in range(len(maps)):
        Hj = scores["cut"][j] + scores["edge"][j]
        per.append(float(ts[near[np.argmax(Hj[near])]]))
    info = {"t": t, "per_direction": per, "prominence": float(_prominence(ts, total, i)),
            "angles": [round(float(a), 3) for a in angles],
            "score": float(total[i]) / len(dirs),
            "prominence_cut": float(_prominence(ts, cut, i)), "evidence": "cut+edge",
            "prominence_total": float(_prominence(ts, total, i))}
    return per, [u for u, _ in geo], maps, info


def _rival_scales(ts: np.ndarray, score: np.ndarray, rel: float = _RIVAL, n: int = 3) -> list:
    """Indices of up to ``n`` local maxima of ``score`` within ``rel`` of its
    best one and more than 3 % apart (the best first).

    Only maxima inside the range count: a score still rising at an end of
    the searched periods is no comb of that period (it was a 1.65 times
    coarser "lens grid" on an upright plane scene).
    """
    peaks = [int(k) for k in nm.peak_local_max(score[:, None])[:, 0]
             if 0 < k < len(score) - 1]
    out = []
    top = max((score[k] for k in peaks), default=0.0)
    for k in sorted(peaks, key=lambda k: -score[k]):
        if score[k] < rel * top or len(out) == n:
            break
        if all(abs(ts[k] / ts[j] - 1) > 0.03 for j in out):
            out.append(k)
    return out


def _comb_snr(cut_maps, edge_maps, geo, fmax: float = 0.42, nmax: int = 8) -> float:
    """How clearly the lens-locked maps repeat at given periods: mean ``log(1 + SNR)``.

    ``geo`` holds per direction the unit normal ``u`` of the boundaries and
    the period ``d`` (samples) to test.  Every harmonic ``n u / d`` up to
    ``fmax`` cycles per sample (at most ``nmax``) of the cut and edge maps
    is located as a 2D peak (:func:`_dtft_peaks`, free to move a bin and a
    half: no direction search needed) and its SNR against the background
    around it read; the mean over all harmonics of both maps and all
    directions compares periods on the same frequency band: twice the
    period has half its harmonics in noise, and half the period only the
    even harmonics (which can score as well where those are the strong
    ones: the rivals it decides between are not harmonics of each other).
    """
    vals = []
    for E, G, (u, d) in zip(cut_maps, edge_maps, geo):
        g = np.asarray(u, float) / d
        ns = [n for n in range(1, nmax + 1) if n / d <= fmax]
        for F in (E, G):
            Fw = _mean_free(F)
            vals += [math.log1p(snr) for _, _, snr in _dtft_peaks(Fw, [n * g for n in ns], iters=6)]
    return float(np.mean(vals)) if vals else 0.0


def _prominence(ts: np.ndarray, score: np.ndarray, i: int | None = None) -> float:
    """Score at ``i`` (default: the best) over the best one more than 3 % away from it."""
    i = int(np.argmax(score)) if i is None else int(i)
    away = np.abs(ts / ts[i] - 1) > 0.03
    return float(score[i] / max(float(score[away].max()), 1e-12)) if away.any() else 1.0


def _candidate(src: np.ndarray, A_dom: np.ndarray, grid: str, lens: bool = True) -> dict:
    """Stages 1-3 for one dominant lattice ``A_dom`` (px) of the image ``src``.

    The image is block-averaged to about ``_SAMPLES`` samples per period,
    the lattice refined on its spectrum (:func:`_refine_basis`,
    :func:`_regular`, :func:`_lattice_angle`); with ``lens``, the cut map
    and the lens scale (:func:`_lens_scale`) give the lens lattice ``A1``
    (block px) and the evidence for it (the harmonic score of the lens
    period per direction).  Raises InputError where the candidate cannot be
    a lens grid (period out of range, no cuts).
    """
    h, w = src.shape[:2]
    A_dom = _canonical(A_dom, grid)
    px0, py0, _ = _camera_params(A_dom, grid)
    short = min(px0, py0 if grid == "square" else px0)
    if short < MIN_PITCH or 3 * max(px0, py0) > min(h, w):
        raise InputError(f"no usable micro-lens grid: the strongest period ({short:.1f} px) is outside "
                         "what this image can show (5 px up to a third of the image); "
                         "give the geometry with --pitch or --camera")
    b = max(1, int(short / _SAMPLES))
    s = _block_gray(src, b)
    if not np.isfinite(s).all():
        raise InputError("image contains NaN or infinite values; replace them before calibration")
    ell = _log(s)
    # the lattice's direction and period from the spectrum of a central part of at most
    # _SPECTRUM_PIXELS samples (a few hundred micro-images across: bins of a thousandth of a
    # cycle per sample; the refinement and the lattice fit make them exact)
    f = min(1.0, math.sqrt(_SPECTRUM_PIXELS / ell.size))
    ch, cw = max(MIN_SIDE, int(ell.shape[0] * f)), max(MIN_SIDE, int(ell.shape[1] * f))
    y0s, x0s = (ell.shape[0] - ch) // 2, (ell.shape[1] - cw) // 2
    Ls = _spectrum(ell[y0s:y0s + ch, x0s:x0s + cw])
    Bs = _refine_basis(Ls, _recip(A_dom / b), rel=0.06)
    Bs = _regular(Bs, grid, _lattice_angle(Ls, math.degrees(math.atan2(Bs[1, 0], Bs[0, 0])), grid, 0.5 * b / short))
    As = _canonical(_recip(Bs), grid)
    y0, y1, x0, x1 = _window(ell, _CUT_CELLS * abs(float(np.linalg.det(As))))
    out = {"grid": grid, "b": b, "s": s, "ell": ell, "Bs": Bs, "As": As, "window": (y0, y1, x0, x1),
           "evidence": 0.0}
    if not lens:
        return out
    ell_r = ell[y0:y1, x0:x1]
    per, normals, cuts, scale = _lens_scale(ell_r, s[y0:y1, x0:x1], As, grid)
    vecs = []
    for v, t, ur, da in zip(_directions(As, grid), per, normals, scale["angles"]):
        g, n = _parallel(Bs, v)
        if abs(da) > _ANGLE_OFF:
            # the dominant lattice's direction is clearly off (a slanted scene): take the comb's
            g = ur * float(np.linalg.norm(g)) * math.copysign(1.0, float(ur @ g))
        vecs.append((g / t, n, 1.0))
    scale["cut_energy"] = _cut_energy(ell_r, cuts)
    if scale["cut_energy"] < _CUT_ENERGY_MIN:
        px_d = _camera_params(As * b, grid)[0]
        raise InputError("no micro-lens grid found in the image: its periodic pattern (period "
                         f"{px_d:.1f} px) repeats identically from cell to cell, with no micro-image "
                         "content cut at lens boundaries; give the geometry with --pitch or --camera")
    out.update(cuts=cuts, scale=scale, A1=_canonical(_recip(_fit_basis(vecs)), grid),
               evidence=float(scale["score"]))
    return out


def _central(src: np.ndarray, A: np.ndarray) -> np.ndarray:
    """The central part of ``src`` holding about ``_ALT_CELLS`` cells of lattice ``A`` (px);
    ``src`` itself when it holds no more."""
    h, w = src.shape[:2]
    f = min(1.0, math.sqrt(_ALT_CELLS * abs(float(np.linalg.det(A))) / (h * w)))
    if f == 1.0:
        return src
    ch, cw = max(MIN_SIDE, int(h * f)), max(MIN_SIDE, int(w * f))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    return src[y0:y0 + ch, x0:x0 + cw]


def _ranked(tried: list) -> list:
    """The candidate lattices (:func:`_candidate`), the most likely lens grid first.

    Best lens evidence first, except that a lattice at a whole multiple
    ``k`` (2 or 3) of the best one's period with the same grid is preferred
    when its evidence is at least ``1 / _HARMONIC_MARGIN`` of the best's:
    the comb of a lens lattice at period ``p`` also scores at ``p / 2`` (its
    even harmonics), and a texture finer than the micro-images is no lens
    grid.  The others follow by evidence (:func:`calibrate` falls back on
    them where the refinement of the first finds no lens harmonics).
    """
    by_evidence = sorted(tried, key=lambda c: -c["evidence"])
    best = by_evidence[0]

    def period(c):
        return _camera_params(c["A1"] * c["b"], c["grid"])[0]

    for c in sorted(tried, key=period, reverse=True):
        r = period(c) / period(best)
        if (c["grid"] == best["grid"] and any(abs(r - k) < 0.12 * k for k in (2, 3))
                and c["evidence"] * _HARMONIC_MARGIN >= best["evidence"]):
            return [c] + [x for x in by_evidence if x is not c]
    return by_evidence
