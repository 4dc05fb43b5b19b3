"""The lattice fit: pitch, rotation and offset from the lens structure over the whole image.

A grid of tiles, spread from corner to corner, each about ten micro-images
wide, is read at full resolution (block-averaged only where that leaves at
least :data:`_TILE_SAMPLES` samples per pitch).  Two lens-locked features of
each tile are Fourier-transformed at the harmonics of the approximate
lattice (one matrix product per tile and feature):

* the intensity, bright at the lens centres wherever the micro-images
  are vignetted or separated by dark gaps;
* the gradient magnitude across each lattice direction, large on the lens
  boundaries, where the content of one micro-image stops and the next
  begins, whatever the depth; up to :data:`_EDGE_HARMONICS` harmonics of
  these thin lines place them to a small fraction of a pixel.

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

from holo2d.calibrate._gray import _block_gray
from holo2d.calibrate.lattice import _directions, _lattice, _parallel, _recip

#: samples per pitch of the lattice fit (at least): the edges of a coarser gray image alias
#: onto the lens harmonics (on a raw of bare discs, pitch 32: centres 0.15 px off from the
#: edges of 2 px blocks, 0.02 px from those of the pixels; block-averaging the edges of the
#: pixels does not help, the box filter passes what aliases)
_TILE_SAMPLES = 32.0
#: pitches per tile side (about): tiles this large tell the lens harmonics from most of the
#: content repeat ``p +- M`` next to them (``M / p^2`` cycles per px away: a few bins of a tile)
_TILE_PITCHES = 10.0
#: tiles per side, at least and at most
_TILES_MIN, _TILES_MAX = 3, 5
#: ... where the lattice is held (the offset alone: no lever arm for a drift needed, nine
#: tiles of a hundred micro-images each place the centre within a few hundredths of a pixel)
_TILES_HELD = 3
#: harmonics of the boundary lines read per direction (at most)
_EDGE_HARMONICS = 8
#: ... below this frequency (cycles per sample)
_EDGE_MAX_FREQ = 0.3
#: pitches per tile side at most: on larger images the tiles are spread corner to corner with
#: gaps between them (the lever arm of the drift is the image's, the cost a few hundred
#: micro-images per tile)
_TILE_MAX_PITCHES = 16.0
#: a step of the lattice moving no harmonic's phase by more than this (radians) at the far
#: tiles is taken without reading the tiles again (the drift is linear well beyond it)
_REREAD = 0.3


def _specs(A: np.ndarray, grid: str, b: int):
    """What each tile is transformed at: ``[(feature, n, sign), ...]``.

    ``feature`` 0 is the intensity, ``1 + j`` the edges across neighbour
    direction ``j``; ``n`` the harmonic's integer coordinates on the
    reciprocal basis; ``sign`` the sign of the harmonic at the lens centre
    where it is known (+1 / -1), else 0.  The intensity: the first shell
    (positive: bright centres) and the second (either sign: a disc's
    spectrum changes sign between them).  The edges across ``a_j``: the
    harmonics ``m r_j`` of the shortest reciprocal vector parallel to
    ``a_j``, :data:`_EDGE_HARMONICS` of them below :data:`_EDGE_MAX_FREQ` cycles per (block)
    sample (the pixels alias the higher ones onto the lattice); boundaries at ``+- a_j / 2``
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
        for m in range(1, _EDGE_HARMONICS + 1):
            if m * float(np.linalg.norm(r)) * b > _EDGE_MAX_FREQ:
                break
            out.append((1 + j, (m * n[0], m * n[1]), (-1) ** dot if m == 1 else 0))
    return out


def block_for(A: np.ndarray, grid: str, samples: float = _TILE_SAMPLES) -> int:
    """The block size (px) giving at least ``samples`` samples per pitch of lattice ``A``."""
    pitch = min(float(np.linalg.norm(v)) for v in _directions(A, grid))
    return max(1, int(pitch / samples + 1e-6))


def _tiles_along(n: int, pitch: float, most: int = _TILES_MAX):
    """``(start, stop)`` of the tiles along a side of ``n`` samples (``pitch`` samples): between
    :data:`_TILES_MIN` and :data:`_TILES_MAX` of them, of about :data:`_TILE_PITCHES` pitches
    where they cover the side, at most :data:`_TILE_MAX_PITCHES` and spread from end to end
    (gaps between them) where it is longer."""
    k = int(np.clip(round(n / (_TILE_PITCHES * pitch)), _TILES_MIN, most))
    side = min(n // k, int(_TILE_MAX_PITCHES * pitch))
    starts = np.linspace(0, n - side, k).round().astype(int)
    return [(int(a), int(a) + side) for a in starts]


def _features(g: np.ndarray, dirs):
    """The intensity and the edges across each direction of a gray tile, relative to its mean.

    The edges across unit direction ``e``: ``max(0, |d_e g| - |d_perp g|)``, the steps of
    the boundary lines, with the isotropic content suppressed.
    """
    m = float(g.mean())
    g = g * np.float32(1.0 / (m if m > 1e-12 else 1.0))
    gy = np.zeros_like(g)
    gx = np.zeros_like(g)
    np.subtract(g[2:], g[:-2], out=gy[1:-1])
    np.subtract(g[:, 2:], g[:, :-2], out=gx[:, 1:-1])
    out = [g - np.float32(1.0)]
    for e in dirs:
        along = np.abs(gx * np.float32(e[0]) + gy * np.float32(e[1]))
        along -= np.abs(gx * np.float32(e[1]) - gy * np.float32(e[0]))
        np.maximum(along, 0.0, out=along)
        along[0], along[-1], along[:, 0], along[:, -1] = 0.0, 0.0, 0.0, 0.0
        out.append(along - np.float32(along.mean()))
    return out


def tile_spectra(image: np.ndarray, A: np.ndarray, grid: str, most: int = _TILES_MAX):
    """The features' Fourier coefficients at their harmonics (:func:`_specs`), per tile.

    The tiles (:func:`_tiles_along`) are read one at a time, each Hann-windowed.  Returns ``(Z, centres, specs, block)``: ``Z`` of shape (tiles,
    len(specs)) in absolute pixel coordinates (SPEC §1: pixel centres at ``i + 0.5``), the
    tile centres (x, y, px), the specs and the block size of the Fourier sums.
    """
    b = block_for(A, grid)
    specs = _specs(A, grid, b)
    B = _recip(A)
    dirs = [a / np.linalg.norm(a) for a in _directions(A, grid)]
    G = np.array([B @ np.array(n, float) for _, n, _ in specs])        # (S, 2) cycles / px
    feat = np.array([f for f, _, _ in specs])
    S = len(specs)
    h, w = image.shape[:2]
    pitch = min(float(np.linalg.norm(v)) for v in _directions(A, grid))
    ty = [(y0 * b, y1 * b) for y0, y1 in _tiles_along(h // b, pitch / b, most)]
    tx = _tiles_along(w // b, pitch / b, most)
    m = tx[0][1] - tx[0][0]
    wx = np.sin(np.pi * (np.arange(m) + 0.5) / m) ** 2
    Exs = []
    for x0, _ in tx:
        ph = 2 * np.pi * np.outer(b * (x0 + np.arange(m) + 0.5), G[:, 0])
        Ex = np.empty((m, 2 * S), np.float32)
        Ex[:, :S] = np.cos(ph) * wx[:, None]
        Ex[:, S:] = -np.sin(ph) * wx[:, None]
        Exs.append(Ex)
    Z = []
    for y0, y1 in ty:
        n = (y1 - y0) // b
        ys = y0 + b * (np.arange(n) + 0.5)
        wy = np.sin(np.pi * (np.arange(n) + 0.5) / n) ** 2
        Ey = np.exp(-2j * np.pi * np.outer(ys, G[:, 1])) * wy[:, None]      # (n, S)
        for (x0, x1), Ex in zip(tx, Exs):
            g = _block_gray(image[y0:y0 + n * b, x0 * b:x1 * b], b)
            z = np.empty(S, complex)
            for k, f in enumerate(_features(g, dirs)):
                sel = np.flatnonzero(feat == k)
                if len(sel):
                    r = f @ Ex[:, np.concatenate([sel, S + sel])]
                    z[sel] = np.einsum("ys,ys->s", Ey[:, sel], r[:, :len(sel)] + 1j * r[:, len(sel):])
            Z.append(z)
    centres = np.array([(b * 0.5 * (x0 + x1), 0.5 * (y0 + y1)) for y0, y1 in ty for x0, x1 in tx], float)
    return np.asarray(Z), centres, specs, b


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


def _harmonics(params, grid: str, Kn: np.ndarray) -> np.ndarray:
    """The harmonics ``n`` (rows of ``Kn``) of the lattice ``(px, py, rot)``, cycles / px (S, 2)."""
    return (_recip(_lattice(*params, grid)) @ Kn.T).T


#: the fitted parameters of each kind of fit (0 pitch x, 1 pitch y, 2 rotation); ``regular``
#: and ``held`` keep the ratio of the pitches (``held`` measures the drift only)
_FREE = {"free": [0, 1, 2], "regular": [0, 2], "rotation": [2], "pitch": [0], "held": [0, 2]}


def _drift(Z, xt, Kn, params, grid, free, tied):
    """The step of the lattice parameters that explains the tiles' phase drift (least squares).

    The phase of harmonic ``g`` in tile ``t`` drifts as ``2 pi (g_true - g) . x_t``; the
    Jacobian of ``g`` in the parameters turns that into a linear fit (one constant per
    harmonic), weighted by the tiles' amplitudes.
    """
    ph = _unwrapped(np.angle(Z) - np.angle(Z.sum(axis=0))[None], xt)   # (T, S)
    # harmonics whose phases agree from tile to tile (the lens structure) count; those that
    # the content leaks onto hardly
    wts = np.abs(Z) * _coherence(Z)[None] ** 2
    xc = xt - xt.mean(axis=0)
    g0 = _harmonics(params, grid, Kn)
    J = []
    for j in free:
        d = np.zeros(3)
        d[j] = 1e-4 * (abs(params[j]) if j < 2 else 1.0)
        if tied and j == 0:
            d[1] = d[0] * params[1] / params[0]
        J.append((_harmonics(params + d, grid, Kn) - g0) / d[j])
    T, S = ph.shape
    nf = len(free)
    M = np.zeros((T * S, nf + S))
    for q in range(nf):
        M[:, q] = (2 * np.pi * (xc @ J[q].T)).ravel()
    M[np.arange(T * S), nf + np.tile(np.arange(S), T)] = 1.0
    sw = np.sqrt(wts.ravel())
    sol = np.linalg.lstsq(M * sw[:, None], ph.ravel() * sw, rcond=None)[0]
    step = np.zeros(3)
    for q, j in enumerate(free):
        step[j] = sol[q]
    if tied:
        step[1] = step[0] * params[1] / params[0]
    return step


def fit_lattice(image: np.ndarray, px: float, py: float, rot: float, grid: str, *,
                lattice: str = "free", iters: int = 3) -> dict:
    """Pitch, rotation and offset of the lens lattice from the tiles' phases (module docstring).

    Parameters
    ----------
    image : (H, W[, 3]) array
        The raw (after a given crop / rotation, SPEC §2).
    px, py, rot, grid
        The approximate lattice (SPEC §2: pitch x / y in px, rotation in
        degrees, ``square`` or ``hex``).
    lattice : {"free", "regular", "rotation", "pitch", "held"}
        ``free``: pitch x, pitch y and rotation fitted; ``regular``: one pitch
        (``py`` keeps its ratio to ``px``) and the rotation; ``rotation``: the
        rotation alone (the pitches held); ``pitch``: the pitch alone (the ratio
        kept, the rotation held); ``held``: the lattice is kept as
        given and only the offset is measured (the drift is still measured,
        as ``measured``).
    iters : int
        Fits of the drift at most (each one reading the tiles at the lattice found so far);
        fewer where the last step moves no harmonic's phase by :data:`_REREAD` over the image.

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
        implies); ``tiles``; ``block``.
    """
    params = np.array([px, py, rot], float)
    free = _FREE[lattice]
    tied = lattice in ("regular", "pitch", "held")
    measured = params.copy()
    for it in range(max(1, iters) if lattice != "held" else 1):
        at = params.copy()
        Z, xt, specs, b = tile_spectra(image, _lattice(*at, grid), grid,
                                       _TILES_HELD if lattice == "held" else _TILES_MAX)
        Kn = np.array([n for _, n, _ in specs], float)
        step = _drift(Z, xt, Kn, at, grid, free, tied)
        measured = at + step
        if lattice == "held":
            break
        params = measured
        corner = np.abs(xt - xt.mean(axis=0)).max(axis=0)
        moved = 2 * np.pi * np.abs(_harmonics(params, grid, Kn) - _harmonics(at, grid, Kn)) @ corner
        if float(moved.max()) < _REREAD:
            break
    # the tiles' phasors at the lattice found (the drift of the last reading taken out)
    delta = _harmonics(params, grid, Kn) - _harmonics(at, grid, Kn)
    Z = Z * np.exp(-2j * np.pi * (xt @ delta.T))
    A = _lattice(*params, grid)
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
            "tiles": int(len(Z)), "block": b, "fits": it + 1}


def half_lattice_points(fit: dict, grid: str) -> np.ndarray:
    """The four points (x, y, px) that the fitted phases modulo pi allow as the lens centre:
    the fitted centre and its shifts by half lattice vectors (the doubled phases cannot tell
    them apart; the known signs chose the first, ``fit["sign_margin"]`` says how clearly)."""
    A = _lattice(fit["pitch_x"], fit["pitch_y"], fit["rotation"], grid)
    o = np.asarray(fit["offset"], float)
    return np.array([o + A @ np.array([i / 2, j / 2]) for i in (0, 1) for j in (0, 1)])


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
