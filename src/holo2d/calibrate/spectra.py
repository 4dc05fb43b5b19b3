"""Spectra of the calibration: whitened power, lattice peaks, the DTFT at chosen frequencies.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate import _numeric as nm
from holo2d.calibrate._gray import _block_gray  # noqa: F401 -- used by the stages
from holo2d.calibrate._params import _LOG_EPS, _TAPER
from holo2d.calibrate.lattice import _first_shell, _fit_basis


def tukey(n: int, alpha: float) -> np.ndarray:
    """The Tukey (tapered cosine) window of ``n`` points, as ``scipy.signal.windows.tukey``
    (symmetric; here so that the calibration does not import ``scipy.signal``)."""
    if n <= 1:
        return np.ones(max(n, 0))
    if alpha <= 0:
        return np.ones(n)
    x = np.linspace(0.0, 1.0, n)
    w = np.ones(n)
    edge = alpha / 2.0
    lo, hi = x < edge, x > 1.0 - edge
    w[lo] = 0.5 * (1 + np.cos(np.pi * (2 * x[lo] / alpha - 1)))
    w[hi] = 0.5 * (1 + np.cos(np.pi * (2 * x[hi] / alpha - 2 / alpha + 1)))
    return w


def _log(s: np.ndarray) -> np.ndarray:
    """Log intensity: vignetting and content add instead of multiplying."""
    return np.log(s + np.float32(_LOG_EPS * max(float(s.mean()), 1e-6)))


def _whitened_log_power(P: np.ndarray, sigma: float) -> np.ndarray:
    """Log power minus its local (Gaussian) mean: lattice peaks stand out of the 1/f background."""
    L = np.log(P + P.mean() * 1e-9 + 1e-30).astype(np.float32)
    return L - nm.gaussian_filter_wrap(L, sigma, truncate=3.0)


def _welch(a: np.ndarray, T: int) -> np.ndarray:
    """Mean power spectrum (fftshifted, T x T) of up to 3 x 3 Hann-windowed tiles."""
    h, w = a.shape[:2]
    ys = np.unique(np.linspace(0, h - T, max(1, min(3, h // T))).astype(int))
    xs = np.unique(np.linspace(0, w - T, max(1, min(3, w // T))).astype(int))
    win = np.hanning(T).astype(np.float32)
    win2 = np.outer(win, win)
    P = np.zeros((T, T), np.float64)
    for y in ys:
        for x in xs:
            t = _block_gray(a[y:y + T, x:x + T], 1)
            P += np.abs(nm.fft2((t - t.mean()) * win2)) ** 2
    return np.fft.fftshift(P)


def _spectrum(a: np.ndarray) -> np.ndarray:
    """Whitened log power (unshifted) of the Hann-windowed, mean-free image."""
    h, w = a.shape
    win = np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)
    P = np.abs(nm.fft2((a - a.mean()) * win)) ** 2
    return _whitened_log_power(P, max(2.0, min(h, w) / 64))


def _subpixel(c: np.ndarray, iy: int, ix: int):
    """Parabolic sub-sample offsets (dy, dx) of the maximum of c at (iy, ix)."""
    def para(a, b, d):
        den = a - 2 * b + d
        return 0.0 if not np.isfinite(den) or den >= 0 else float(np.clip(0.5 * (a - d) / den, -0.5, 0.5))
    h, w = c.shape
    dy = para(c[iy - 1, ix], c[iy, ix], c[iy + 1, ix]) if 0 < iy < h - 1 else 0.0
    dx = para(c[iy, ix - 1], c[iy, ix], c[iy, ix + 1]) if 0 < ix < w - 1 else 0.0
    return dy, dx


def _refine_peak(Lw: np.ndarray, g: np.ndarray, rel: float) -> np.ndarray:
    """Strongest peak of a whitened (unshifted) spectrum within ``rel * |g|`` of g."""
    h, w = Lw.shape
    fx, fy = g[0] * w, g[1] * h
    r = max(1.5, rel * math.hypot(fx, fy))
    ri = int(math.ceil(r))
    ys = np.arange(int(round(fy)) - ri, int(round(fy)) + ri + 1)
    xs = np.arange(int(round(fx)) - ri, int(round(fx)) + ri + 1)
    sub = Lw[ys[:, None] % h, xs[None, :] % w]
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    sub = np.where(np.hypot(yy - fy, xx - fx) <= r, sub, -np.inf)
    iy, ix = np.unravel_index(np.argmax(sub), sub.shape)
    dy, dx = _subpixel(sub, iy, ix)
    return np.array([(xs[ix] + dx) / w, (ys[iy] + dy) / h])


def _refine_basis(Lw: np.ndarray, B: np.ndarray, rel: float) -> np.ndarray:
    """Least-squares reciprocal basis from the first-shell peaks of Lw found near B's."""
    vecs = [(_refine_peak(Lw, B @ np.asarray(n, float), rel), n, 1.0) for n in _first_shell(B)]
    return _fit_basis(vecs)


def _lattice_angle(Lw: np.ndarray, phi0: float, grid: str, fmin: float, span=4.0, step=0.02) -> float:
    """Direction (degrees) of a lattice from the angular profile of its spectrum.

    Every harmonic of every lattice sharing the grid's directions (the lens
    grid and the content repeat at each depth) lies on the lines through the
    origin along the reciprocal directions, so the whitened spectrum summed
    along a ray out to the Nyquist frequency peaks there, with an angular
    resolution of one bin at the largest radius.  ``phi0`` is the coarse
    direction of one reciprocal vector; the grid's other directions (every
    90 or 60 degrees, and the second shell between them) are summed with it.
    """
    h, w = Lw.shape
    pos = np.maximum(Lw - 1.0, 0.0)
    radii = np.arange(fmin, 0.48, 0.5 / max(h, w))
    if grid == "square":
        offs, wts = (0.0, 90.0, 45.0, 135.0), (1.0, 1.0, 0.5, 0.5)
    else:
        offs, wts = tuple(30.0 * k for k in range(6)), (1.0, 0.5) * 3
    thetas = np.arange(phi0 - span, phi0 + span + step / 2, step)
    score = np.zeros_like(thetas)
    for off, wt in zip(offs, wts):
        t = np.radians(thetas + off)[:, None]
        coords = [radii[None, :] * np.sin(t) * h, radii[None, :] * np.cos(t) * w]
        score += wt * nm.bilinear_wrap(pos, coords[0], coords[1]).sum(axis=1)
    i = int(np.argmax(score))
    return float(thetas[i] + _subpixel(score[None, :], 0, i)[1] * step)


def _dtft(Fw: np.ndarray, grids):
    """DTFT of a real image at several small frequency grids, in one pass over it.

    ``grids`` is a list of ``(gx, gy)`` 1D arrays (cycles/px); the result is
    a list of complex arrays of shape ``(len(gy), len(gx))``.  The x sums of
    all grids are one matrix product with the image (pixel centres at
    ``i + 0.5``).
    """
    h, w = Fw.shape
    gxs = np.concatenate([np.asarray(gx, float) for gx, _ in grids])
    ph = 2 * np.pi * np.outer(np.arange(w) + 0.5, gxs)
    K = len(gxs)
    ex = np.empty((w, 2 * K), np.float32)
    ex[:, :K] = np.cos(ph)
    ex[:, K:] = -np.sin(ph)
    m = Fw @ ex
    fx = m[:, :K] + 1j * m[:, K:]
    out, k = [], 0
    ys = np.arange(h) + 0.5
    for gx, gy in grids:
        ey = np.exp(-2j * np.pi * np.outer(ys, np.asarray(gy, float)))
        out.append(ey.T @ fx[:, k:k + len(gx)])
        k += len(gx)
    return out


def _windowed(F: np.ndarray) -> np.ndarray:
    """F minus its mean, times a 2D Hann window (float32)."""
    h, w = F.shape
    wy = np.hanning(h + 2)[1:-1].astype(np.float32)
    wx = np.hanning(w + 2)[1:-1].astype(np.float32)
    return np.ascontiguousarray((F - F.mean()) * wy[:, None] * wx[None, :], dtype=np.float32)


def _mean_free(F: np.ndarray, taper: float | None = None) -> np.ndarray:
    """F minus its mean times a Tukey window (flat top, cosine edges over
    ``taper`` of each side, default ``_TAPER``; float32).

    The lens harmonics are read with nearly the narrowest peaks (least
    overlap with the content repeat nearby, a Hann window doubles their
    width) and little leakage from the image edges.
    """
    h, w = F.shape
    taper = _TAPER if taper is None else taper
    wy = tukey(h, taper).astype(np.float32)
    wx = tukey(w, taper).astype(np.float32)
    return np.ascontiguousarray((F - F.mean()) * wy[:, None] * wx[None, :], dtype=np.float32)


_OFFS = np.array([-1.0, 0.0, 1.0])


#: the background of a peak is read this many quarter bins away
_RING = np.array([-20.0, 20.0])


def _dtft_peaks(Fw: np.ndarray, g0s, iters: int = 3):
    """Peaks of |DTFT| of the windowed image Fw near several frequencies.

    Each start ``g0`` is refined on a 3 x 3 grid of frequencies a quarter of
    a bin apart (a separable parabola on the log magnitude, or a step to the
    best neighbour while the peak is not bracketed).  Returns a list of
    ``(g, Z(g), SNR)``; the SNR is against the mean power five bins away.
    """
    h, w = Fw.shape
    step = np.array([0.25 / w, 0.25 / h])
    gs = [np.asarray(g, float).copy() for g in g0s]
    for _ in range(iters):
        zs = _dtft(Fw, [(g[0] + _OFFS * step[0], g[1] + _OFFS * step[1]) for g in gs])
        for g, z in zip(gs, zs):
            L = np.log(np.abs(z) + 1e-30)
            if L[1, 1] < L.max():
                iy, ix = np.unravel_index(np.argmax(L), L.shape)
                dy, dx = iy - 1.0, ix - 1.0
            else:
                dy, dx = _subpixel(L, 1, 1)
            g += np.array([dx * step[0], dy * step[1]])
    ring = np.array([_RING[0], 0.0, _RING[1]])
    zs = _dtft(Fw, [(g[0] + ring * step[0], g[1] + ring * step[1]) for g in gs])
    out = []
    for g, z in zip(gs, zs):
        a = np.abs(z) ** 2
        edges = (a[1, 0] + a[1, 2] + a[0, 1] + a[2, 1]) / 4
        corners = (a[0, 0] + a[0, 2] + a[2, 0] + a[2, 2]) / 4
        bg = corners + 0.5 * edges    # the edges lie on the lattice's own lines: half weight
        out.append((g, complex(z[1, 1]), float(a[1, 1] / (bg + 1e-30))))
    return out
