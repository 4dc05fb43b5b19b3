"""The lattice fit: pitch, rotation and offset from the lens structure over the whole image.

A grid of tiles, spread from corner to corner, each a few micro-images
wide, is read at full resolution (block-averaged to at least
:data:`_TILE_SAMPLES` samples per pitch).  Two lens-locked features of
each tile are Fourier-transformed at the harmonics of the approximate
lattice (one matrix product per tile):

* the intensity, bright at the lens centres wherever the micro-images
  are vignetted or separated by dark gaps;
* the gradient magnitude, large on the lens boundaries, where the content
  of one micro-image stops and the next begins, whatever the depth.

Neither is a content correlation: the content of neighbouring
micro-images has random phases at the lens harmonics and averages out,
while the lens structure has the same phase in every tile.  A lattice a
little off makes the phase of a harmonic ``g`` drift linearly across the
tiles, ``2 pi (g_true - g) . x_tile``; a weighted least-squares fit of that
drift over all tiles and harmonics (SPEC §2 basis: pitch, rotation) gives
the lattice to a small fraction of the phase noise divided by the width of
the image.  The phases at the image origin give the offset: a micro-image
is point-symmetric about its centre, so its lens harmonics are real there,
positive for the intensity (bright centres) and negative for the gradient
(boundaries half a pitch away); the half-lattice point that fits those
signs best is the centre (:func:`fit_lattice`).
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate.lattice import _directions, _lattice, _parallel, _recip

#: samples per pitch to which the tiles are block-averaged (at least)
_TILE_SAMPLES = 16.0
#: tiles per side of the grid spread over the image
_TILES = 5
#: pitches per tile side
_TILE_PITCHES = 5.0


def _specs(A: np.ndarray, grid: str, b: int):
    """What each tile is transformed at: ``[(feature, n, sign), ...]``.

    ``feature`` 0 is the intensity, ``1 + j`` the edges across neighbour
    direction ``j``; ``n`` the harmonic's integer coordinates on the
    reciprocal basis; ``sign`` the sign of the harmonic at the lens centre
    where it is known (+1 / -1), else 0.  The intensity: the first shell
    (positive: bright centres) and the second (either sign: a disc's
    spectrum changes sign between them).  The edges across ``a_j``: the
    harmonics ``m r_j`` of the shortest reciprocal vector parallel to
    ``a_j``, up to 0.3 cycles per (block) sample; boundaries at ``+- a_j / 2``
    from the centre make the sign of the first ``(-1)^(r_j . a_j)`` (a disc's
    rim, nearer the centre, keeps that sign on the first harmonic only).
    """
    B = _recip(A)
    if grid == "hex":
        first, second = [(1, 0), (0, 1), (1, 1)], [(1, -1), (2, 1), (1, 2)]
    else:
        first, second = [(1, 0), (0, 1)], [(1, 1), (1, -1)]
    out = [(0, n, 1) for n in first] + [(0, n, 0) for n in second]
    for j, a in enumerate(_directions(A, grid)):
        r, n = _parallel(B, a)
        dot = int(round(float(r @ a)))
        for m in range(1, 5):
            if m * float(np.linalg.norm(r)) * b > 0.3:
                break
            out.append((1 + j, (m * n[0], m * n[1]), (-1) ** dot if m == 1 else 0))
    return out


def _tile_windows(shape, A: np.ndarray, tiles: int = _TILES):
    """``(y0, y1, x0, x1)`` of up to ``tiles x tiles`` windows spread corner to corner."""
    h, w = shape
    span = np.abs(A).sum(axis=1)                  # extent of one cell in x and y
    side = int(math.ceil(_TILE_PITCHES * float(max(span))))
    sy, sx = min(side, h), min(side, w)
    ys = np.unique(np.linspace(0, h - sy, tiles).round().astype(int))
    xs = np.unique(np.linspace(0, w - sx, tiles).round().astype(int))
    return [(int(y0), int(y0) + sy, int(x0), int(x0) + sx) for y0 in ys for x0 in xs]


def _gray_block(a: np.ndarray, b: int) -> np.ndarray:
    """Gray, block-averaged tile (float64)."""
    g = a.astype(np.float64) if a.ndim == 2 else a.astype(np.float64).mean(axis=2)
    if b > 1:
        hh, ww = g.shape[0] // b, g.shape[1] // b
        g = g[:hh * b, :ww * b].reshape(hh, b, ww, b).mean(axis=(1, 3))
    return g


def _features(g: np.ndarray, dirs):
    """The intensity and the edges across each direction of a tile, relative to its mean.

    The edges across unit direction ``e``: ``max(0, |d_e g| - |d_perp g|)``,
    the steps of the boundary lines, with the isotropic content suppressed.
    """
    m = float(g.mean())
    m = m if m > 1e-12 else 1.0
    g = g / m
    gy = np.zeros_like(g)
    gx = np.zeros_like(g)
    gy[1:-1] = 0.5 * (g[2:] - g[:-2])
    gx[:, 1:-1] = 0.5 * (g[:, 2:] - g[:, :-2])
    out = [g - 1.0]
    for e in dirs:
        along = np.abs(gx * e[0] + gy * e[1])
        across = np.abs(gx * e[1] - gy * e[0])
        f = np.maximum(along - across, 0.0)
        f[0], f[-1], f[:, 0], f[:, -1] = 0.0, 0.0, 0.0, 0.0
        out.append(f - f[1:-1, 1:-1].mean())
    return out


def tile_spectra(image: np.ndarray, A: np.ndarray, grid: str, tiles: int = _TILES):
    """The features' Fourier coefficients at their harmonics (:func:`_specs`), per tile.

    Returns ``(Z, centres, specs)``: ``Z`` of shape (tiles, len(specs)) in
    absolute pixel coordinates (SPEC §1: pixel centres at ``i + 0.5``), the
    tile centres (x, y) and the specs.
    """
    pitch = min(float(np.linalg.norm(v)) for v in _directions(A, grid))
    b = max(1, int(pitch / _TILE_SAMPLES + 1e-6))
    specs = _specs(A, grid, b)
    B = _recip(A)
    dirs = [a / np.linalg.norm(a) for a in _directions(A, grid)]
    G = np.array([B @ np.array(n, float) for _, n, _ in specs])        # (S, 2) cycles / px
    feat = np.array([f for f, _, _ in specs])
    Z, centres = [], []
    for y0, y1, x0, x1 in _tile_windows(image.shape[:2], A, tiles):
        g = _gray_block(image[y0:y1, x0:x1], b)
        n, m = g.shape
        ys = y0 + b * (np.arange(n) + 0.5)
        xs = x0 + b * (np.arange(m) + 0.5)
        wy = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2
        wx = np.sin(np.pi * (np.arange(m) + 0.5) / m) ** 2
        Ex = np.exp(-2j * np.pi * np.outer(xs, G[:, 0])) * wx[:, None]      # (m, S)
        Ey = np.exp(-2j * np.pi * np.outer(ys, G[:, 1])) * wy[:, None]      # (n, S)
        z = np.empty(len(specs), complex)
        for k, f in enumerate(_features(g, dirs)):
            sel = np.flatnonzero(feat == k)
            if len(sel):
                e = Ex[:, sel]
                z[sel] = np.einsum("is,is->s", Ey[:, sel], (f @ e.real) + 1j * (f @ e.imag))
        Z.append(z)
        centres.append(((x0 + x1) / 2.0, (y0 + y1) / 2.0))
    return np.asarray(Z), np.asarray(centres, float), specs


def _coherence(Z: np.ndarray) -> np.ndarray:
    """|sum of phasors| / sum of moduli over the tiles, per harmonic."""
    return np.abs(Z.sum(axis=0)) / np.maximum(np.abs(Z).sum(axis=0), 1e-300)


def _unwrapped(ph: np.ndarray, xt: np.ndarray) -> np.ndarray:
    """The tiles' phases (T, S) unwrapped along the first row of tiles, then down each column
    (a lattice a little off drifts by less than half a cycle from tile to tile)."""
    ph = _wrap(ph)
    nx = int(np.sum(np.isclose(xt[:, 1], xt[0, 1])))
    if nx < 1 or len(ph) % nx:
        return ph
    g = ph.reshape(len(ph) // nx, nx, -1).copy()
    g[0] = np.unwrap(g[0], axis=0)
    g = np.unwrap(g, axis=0)
    out = g.reshape(ph.shape)
    # back to the branch nearest zero on average
    return out - 2 * np.pi * np.round(np.average(out, axis=0) / (2 * np.pi))[None]


def _wrap(p, period=2 * np.pi):
    return (np.asarray(p) + period / 2) % period - period / 2


def fit_lattice(image: np.ndarray, px: float, py: float, rot: float, grid: str, *,
                lattice: str = "free", tiles: int = _TILES, iters: int = 2) -> dict:
    """Pitch, rotation and offset of the lens lattice from the tiles' phases (module docstring).

    Parameters
    ----------
    image : (H, W[, 3]) array
        The raw (after a given crop / rotation, SPEC §2).
    px, py, rot, grid
        The approximate lattice (SPEC §2: pitch x / y in px, rotation in
        degrees, ``square`` or ``hex``).
    lattice : {"free", "regular", "held"}
        ``free``: pitch x, pitch y and rotation fitted; ``regular``: one pitch
        (``py`` keeps its ratio to ``px``) and the rotation; ``held``: the
        lattice is kept as given and only the offset is measured (the drift
        is still measured, as ``measured``).

    Returns
    -------
    dict
        ``pitch_x``, ``pitch_y``, ``rotation``; ``offset`` (x, y: a lens
        centre, the lattice point of non-negative lattice coordinates
        nearest the origin); ``coherence`` (0-1: how alike the tiles'
        phases are, the weighted mean over the harmonics); ``residual``
        (weighted rms phase residual of the offset, radians);
        ``sign_margin`` (-1..1: how well the known signs fit the centre
        chosen); ``measured`` (pitch x, pitch y, rotation the drift
        implies); ``tiles``.
    """
    params = np.array([px, py, rot], float)
    free = {"free": [0, 1, 2], "regular": [0, 2], "held": [0, 2]}[lattice]
    measured = params.copy()
    for it in range(iters if lattice != "held" else 1):
        A = _lattice(*params, grid)
        Z, xt, specs = tile_spectra(image, A, grid, tiles)
        Kn = np.array([n for _, n, _ in specs], float)
        coh = _coherence(Z)
        ph = _unwrapped(np.angle(Z) - np.angle(Z.sum(axis=0))[None], xt)  # (T, S)
        wts = np.abs(Z) * coh[None] ** 2
        xc = xt - xt.mean(axis=0)

        def gvec(p):
            return (_recip(_lattice(*p, grid)) @ Kn.T).T                   # (S, 2)
        g0 = gvec(params)
        J = []
        for j in free:
            d = np.zeros(3)
            d[j] = 1e-4 * (abs(params[j]) if j < 2 else 1.0)
            if lattice != "free" and j == 0:
                d[1] = d[0] * params[1] / params[0]
            J.append((gvec(params + d) - g0) / d[j])
        T, S = ph.shape
        nf = len(free)
        M = np.zeros((T * S, nf + S))
        for q in range(nf):
            M[:, q] = (2 * np.pi * (xc @ J[q].T)).ravel()                 # (T, S)
        M[np.arange(T * S), nf + np.tile(np.arange(S), T)] = 1.0
        sw = np.sqrt(wts.ravel())
        sol = np.linalg.lstsq(M * sw[:, None], ph.ravel() * sw, rcond=None)[0]
        step = np.zeros(3)
        for q, j in enumerate(free):
            step[j] = sol[q]
        if lattice != "free":
            step[1] = step[0] * params[1] / params[0]
        measured = params + step
        if lattice == "held":
            break
        params = measured
    A = _lattice(*params, grid)
    if lattice != "held":
        Z, xt, specs = tile_spectra(image, A, grid, tiles)
    Kn = np.array([n for _, n, _ in specs], float)
    sign = np.array([s for _, _, s in specs], float)
    coh = _coherence(Z)
    Ssum = Z.sum(axis=0)
    unit = Ssum / np.maximum(np.abs(Ssum), 1e-300)
    wf = coh ** 4
    # lattice coordinates u of the centre: every harmonic is real there, 2 pi n . u = -arg S
    # (mod pi); u modulo the half-lattice from the doubled phases, then the half-lattice point
    # whose known signs fit best
    u, score = _centre_search(unit, Kn, sign, wf)
    res = _wrap(np.angle(unit) + 2 * np.pi * (Kn @ u), np.pi)
    resid = float(np.sqrt(np.sum(wf * res ** 2) / max(float(wf.sum()), 1e-300)))
    o = A @ (u - np.floor(u))
    return {"pitch_x": float(params[0]), "pitch_y": float(params[1]), "rotation": float(params[2]),
            "offset": (float(o[0]), float(o[1])),
            "coherence": float((coh * np.abs(Ssum)).sum() / max(float(np.abs(Ssum).sum()), 1e-300)),
            "residual": resid, "sign_margin": score, "measured": [float(v) for v in measured],
            "tiles": int(len(Z))}


def _centre_search(unit: np.ndarray, Kn: np.ndarray, sign: np.ndarray, wf: np.ndarray):
    """The lattice coordinates ``u`` of the lens centre and the fit of the known signs there.

    Every harmonic is real at the centre (``2 pi n . u = -arg S`` modulo pi) and
    the known signs hold: the best of a grid over the cell on the sum of both,
    refined by Gauss-Newton on the phases modulo pi.
    """
    steps = int(min(128, max(32, 8 * float(np.abs(Kn).max()))))
    t = (np.arange(steps) + 0.5) / steps
    uu = np.stack(np.meshgrid(t, t, indexing="ij"), axis=-1).reshape(-1, 2)
    ph = np.exp(2j * np.pi * (uu @ Kn.T))                    # (P, S)
    fit = np.real(unit[None] * ph)
    obj = (wf * (np.real(unit[None] ** 2 * ph ** 2) + sign * fit)).sum(axis=1)
    u = _refine_u(uu[int(np.argmax(obj))], unit, Kn, wf)
    fitv = np.real(unit * np.exp(2j * np.pi * (Kn @ u)))
    known = wf * np.abs(sign)
    return u, float((known * sign * fitv).sum() / max(float(known.sum()), 1e-300))


def _refine_u(u: np.ndarray, unit: np.ndarray, Kn: np.ndarray, wf: np.ndarray) -> np.ndarray:
    """Gauss-Newton on the phases modulo pi (weights ``wf``), harmonics that agree."""
    sw = np.sqrt(wf)
    for _ in range(4):
        res = _wrap(np.angle(unit) + 2 * np.pi * (Kn @ u), np.pi)
        keep = np.abs(res) < 0.6
        if keep.sum() < 2:
            break
        du = np.linalg.lstsq(2 * np.pi * Kn[keep] * sw[keep, None], -res[keep] * sw[keep], rcond=None)[0]
        u = u + du
    return u
