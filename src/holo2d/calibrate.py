"""Automatic detection of the micro-image structure (calibration).

``calibrate(raw)`` estimates the :class:`~holo2d.camera.Camera` of a raw
holoscopic image from the image alone, or from a white (flat-field) image:
the pitch in x and y to a small fraction of a pixel, the grid offset and
rotation, square or hexagonal grid, the window of complete micro-images
(``crop``) and whether the micro-images are inverted.  This is the first
future-work item of the thesis (§7.2.1); §6.1.1 shows what imperfect
geometry does to an extraction.

The trap
--------
The periodogram (or autocorrelation) of a raw image shows *two* lattices
with the same directions: the lens grid, pitch ``p``, and the distance at
which the *content* repeats, ``p + M`` for inverted and ``p - M`` for
upright micro-images (``M`` the patch size of SPEC §3, which changes with
depth).  With dark borders or strong vignetting the lens grid dominates; on
images without them (Raytrix, integral images on a black background) the
content repeat dominates and is *not* the pitch.  So the lens grid is
measured on what the lenses themselves leave in the image, and the content
repeat only gives the lattice directions, a cross-check, and the sign of the
disparity (the inversion).

Method
------
1. **Dominant lattice.**  Peaks of the whitened Welch power spectrum
   (:func:`skimage.feature.peak_local_max`) give the directions and the grid
   type (peaks 90 or 60 degrees apart) and a coarse period, lens or content
   (:func:`_dominant_lattice`); distinct candidate lattices scoring nearly as
   well (another grid type or period: large hexagonal pitches, textures
   finer than the micro-images) are kept.  Per candidate the image is
   block-averaged to about 14 samples per micro-image and the lattice
   direction refined on the angular profile of its spectrum.
2. **Lens-locked maps.**  The cut map (:func:`_cut_map`): content repeats
   from one micro-image to the next except within ``M`` of a lens boundary;
   for every pixel the best match over a range of lags along a lattice
   direction (0.6-1.5 times the dominant period, so each depth finds its
   own) leaves a residual that falls to zero just after each lens boundary
   and rises from zero just before the next one; the positive parts of
   those two derivatives mark the boundaries themselves, whatever the
   content and the depth.  The edge map (:func:`_edge_map`): the steps
   across the direction, normalised by the local mean (vignetting) --
   robust where vignetting and noise swamp the residuals of the cut map.
3. **Lens scale.**  Projected on each lattice direction (turned together
   by up to 2 degrees: slanted scenes repeat along tilted directions), both
   maps are combs at the lens period; their harmonic scores over candidate
   periods of 0.62-1.65 times the dominant one, summed, pick it
   (:func:`_lens_scale`); near-equal rivals are told apart by their 2D
   harmonics (:func:`_comb_snr`).  Of several candidate lattices, each
   scored on as many of its own micro-images, the one with the strongest
   comb wins (a coarser one at a whole multiple of the period unless clearly
   weaker, :func:`_ranked`).
4. **Refinement.**  Each harmonic of the lens lattice along each direction
   is located as the peak of the 2D Fourier transform of three lens-locked
   features (the gradient inside the cut strips, the edge map, the log
   intensity), read without a Hann window so that the peaks stay narrow
   next to the content repeat.  Per feature a robust mean over the
   harmonics and its standard error; the features are combined by inverse
   variance (:func:`_combine`: the log intensity counts on smooth,
   vignetted scenes and hardly on textured ones).  A least-squares fit of
   the reciprocal basis gives pitch and rotation; one pitch for all
   directions unless they measurably differ (:func:`_regularise`).
5. **Offset.**  The symmetry axes of the boundary lines (cut lines or edge
   map, whichever is the clearer) along each direction
   (:func:`_symmetry`, :func:`_offset`).
6. **Inversion.**  The cross-power spectra of neighbouring micro-images (the
   mean micro-image divided out) are summed; the peak is the content shift
   ``M`` between neighbours, forward (positive) for inverted micro-images.
7. **Crop.**  The window of complete micro-images
   (:func:`holo2d.preprocess.complete_window`).

The camera returned uses float centres (SPEC §2): pitch, offset and rotation
are not rounded; :func:`holo2d.camera.light_field` resamples the complete
micro-images once on that grid.  Coordinates follow SPEC §1 (continuous,
pixel centres at ``i + 0.5``).
"""
from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass, field

import click
import numpy as np
import scipy.fft as sfft
from scipy import ndimage as ndi
from scipy.signal.windows import tukey
from skimage.feature import peak_local_max

from holo2d._cli_common import common_options
from holo2d.camera import Camera
from holo2d.errors import InputError

__all__ = ["Calibration", "calibrate", "calibrate_command"]

log = logging.getLogger("holo2d.calibrate")

#: smallest micro-image pitch looked for (px)
MIN_PITCH = 5.0
#: smallest image side (px)
MIN_SIDE = 48
#: samples per micro-image of the block-averaged image of the coarse stages
_SAMPLES = 14.0
#: pixel budget of the refinement stage (larger images are block-averaged)
_PIXELS = 3.0e6
#: micro-images in the window of the cut map (the whole image when it has fewer)
_CUT_CELLS = 2500
#: micro-images of the central crop on which other candidate lattices are compared
_ALT_CELLS = 800
#: fraction of each side tapered by the window of the refinement (:func:`_mean_free`)
_TAPER = 0.15
#: lags of the cut map, in units of the dominant period
_LAG_RANGE = (0.6, 1.5)
#: lens pitch / dominant period scanned by the lens-scale search
_SCALE_RANGE = (0.62, 1.65)
#: whitened log power a lattice peak needs to count as micro-lens structure
_PEAK_MIN = 4.0
#: cut energy (:func:`_cut_energy`) below which a periodic image is a texture, not micro-images
_CUT_ENERGY_MIN = 0.015
#: floor of the relative scatter of the harmonic estimates of one feature (:func:`_robust_mean`)
_SE_FLOOR = 3e-4
#: systematic relative error of the lens frequency read on the log intensity of a raw with
#: content (median 9e-4 on 60 sweep raws, against 5e-5 to 8e-5 for the cut lines and the edge
#: map, whose harmonics scatter as much but agree on the truth): it counts where the boundary
#: features are poor (smooth scenes), not where they are good
_LOG_BIAS = 5e-4
#: relative pitch difference between directions always taken as measurement noise (:func:`_regularise`)
_ANISO_MIN = 5e-4
#: candidate lattices scoring this fraction of the best are tried as well (:func:`_dominant_lattice`)
_FAMILY = 0.85
#: ... and for those of the other grid type at least _COARSE_RATIO times coarser than the strongest
_FAMILY_COARSE = 0.6
_COARSE_RATIO = 1.5
#: strongest spectral peaks through which candidate lattices are built
_LATTICE_PEAKS = 12
#: other candidate lattices are tried only with a rotation within this (degrees; micro-lens arrays are mounted aligned)
_ALT_ROTATION = 10.0
#: boundary features whose symmetry points differ by more than this (periods) disagree (:func:`_offset`)
_PHASE_AGREE = 0.02
#: fewer rows or columns of complete micro-images than this lower the confidence
_FEW_CELLS = 12
#: lens scales whose comb scores within this of the best are told apart by their 2D harmonics
_RIVAL = 0.9
#: evidence ratio a finer candidate lattice needs over one at a multiple of its period (:func:`_ranked`)
_HARMONIC_MARGIN = 1.3
#: the lens-scale search re-tries the direction this many half degrees either side (slanted
#: scenes repeat along directions up to 2 degrees off the lens grid's)
_ANGLE_STEPS = 4
#: a comb direction this far (degrees) from the dominant lattice's replaces it (:func:`_candidate`)
_ANGLE_OFF = 0.75
#: samples of a map read by each profile of the lens-scale search (every so many rows above)
_PROFILE_SAMPLES = 2.5e5
#: offset of the log intensity, relative to the mean
_LOG_EPS = 0.05


@dataclass(frozen=True)
class Calibration:
    """The result of :func:`calibrate`.

    Attributes
    ----------
    camera : Camera
        The detected geometry; ``crop`` is the window of complete
        micro-images and the offset refers to the cropped image (SPEC §2).
    confidence : float
        In [0, 1]: how clearly the image shows the lens grid and how well the
        independent estimates agree.  Below about 0.3, check the result
        (e.g. with ``holo2d extract --verbose``) or give the geometry.
    diagnostics : dict
        Intermediate results (JSON-able): the dominant (content-repeat)
        lattice, the lens-scale search, the refinement, the disparity
        between neighbours, timings.
    """

    camera: Camera
    confidence: float
    diagnostics: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The SPEC §2 camera keys plus ``confidence`` (``holo2d calibrate --json``)."""
        d = self.camera.to_dict()
        d["confidence"] = round(float(self.confidence), 4)
        return d


# ============================================================================ input
def _check(image, what="image") -> np.ndarray:
    """The image as an (H, W) or (H, W, 3) real array, or InputError."""
    a = np.asarray(image)
    if a.ndim == 3 and a.shape[2] in (2, 4):  # gray + alpha, RGBA
        a = a[..., :-1]
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[..., 0]
    if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] != 3):
        raise InputError(f"{what} of shape {a.shape} is neither gray (H, W) nor RGB (H, W, 3)")
    if a.dtype == bool:
        a = a.astype(np.float32)
    if not np.issubdtype(a.dtype, np.integer) and not np.issubdtype(a.dtype, np.floating):
        raise InputError(f"{what} must hold real numbers, got dtype {a.dtype}")
    h, w = a.shape[:2]
    if min(h, w) < MIN_SIDE:
        raise InputError(f"{what} is only {w}x{h} px: too small to show a micro-lens grid "
                         f"(calibration needs at least {MIN_SIDE} px per side and several micro-images)")
    return a


def _block_gray(a: np.ndarray, b: int) -> np.ndarray:
    """Gray image block-averaged by ``b`` (float32), fast on large RGB arrays.

    Block ``(i, j)`` covers pixels ``[b i, b i + b) x [b j, b j + b)``, so a
    continuous position in the result is ``1 / b`` times the position in
    the input.
    """
    h, w = a.shape[:2]
    c = 1 if a.ndim == 2 else a.shape[2]
    hh, ww = h // b, w // b
    if a.dtype != np.float32:
        a = a[:hh * b, :ww * b].astype(np.float32)
    a = np.ascontiguousarray(a[:hh * b])
    rows = a.reshape(hh, b, w * c).sum(axis=1) if b > 1 else a.reshape(hh, w * c)
    rows = rows[:, :ww * b * c].reshape(hh, ww, b * c)
    return rows @ np.full(b * c, 1.0 / (b * b * c), np.float32)


def _log(s: np.ndarray) -> np.ndarray:
    """Log intensity: vignetting and content add instead of multiplying."""
    return np.log(s + np.float32(_LOG_EPS * max(float(s.mean()), 1e-6)))


# =================================================================== lattice algebra
# A lattice is a 2 x 2 basis ``A`` (columns: real-space vectors, px); its
# reciprocal basis is ``B = inv(A).T`` (columns, cycles/px), a_i . b_j = delta_ij.

def _lattice(px, py, rot, grid) -> np.ndarray:
    """The basis of SPEC §2: ``R(rot) (px, 0)`` and ``R(rot) (0 or px / 2, py)``."""
    t = math.radians(rot)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return R @ np.array([[px, px / 2 if grid == "hex" else 0.0], [0.0, py]])


def _recip(A: np.ndarray) -> np.ndarray:
    return np.linalg.inv(A).T


def _reduce(A: np.ndarray) -> np.ndarray:
    """Lagrange-Gauss reduction: the shortest basis of the lattice of ``A``."""
    u, v = A[:, 0].copy(), A[:, 1].copy()
    for _ in range(64):
        if u @ u > v @ v:
            u, v = v, u
        m = round(float(u @ v) / float(u @ u))
        if m == 0:
            break
        v = v - m * u
    return np.column_stack([u, v])


def _first_shell(B: np.ndarray, tol=1.12):
    """Integer coordinates of the shortest reciprocal vectors (one of each +- pair)."""
    out = []
    for n1 in range(-2, 3):
        for n2 in range(-2, 3):
            if (n1, n2) > (0, 0):
                out.append(((n1, n2), float(np.hypot(*(B @ (n1, n2))))))
    shortest = min(n for _, n in out)
    return [k for k, n in out if n <= tol * shortest]


def _canonical(A: np.ndarray, grid: str) -> np.ndarray:
    """The basis in the form of SPEC §2 (row vector nearest the x-axis first)."""
    R = _reduce(A)
    u, v = R[:, 0], R[:, 1]
    cands = [u, v, u + v, u - v]
    if grid == "square":
        short = [u, v]
    else:
        shortest = min(np.linalg.norm(c) for c in cands)
        short = [c for c in cands if np.linalg.norm(c) <= 1.2 * shortest]
    short = [c if c[0] > 0 or (c[0] == 0 and c[1] > 0) else -c for c in short]
    row = min(short, key=lambda c: abs(math.atan2(c[1], c[0])))
    perp = np.array([-row[1], row[0]])
    others = [c for c in cands if abs(c @ perp) > 1e-9 * (row @ row)]
    sec = min(others, key=np.linalg.norm)
    if sec @ perp < 0:
        sec = -sec
    if grid == "hex" and sec @ row < 0:
        sec = sec + row          # odd rows shifted by +p_x / 2
    return np.column_stack([row, sec])


def _camera_params(A: np.ndarray, grid: str):
    """``(pitch_x, pitch_y, rotation_deg)`` of a canonical basis.

    The rotation is the mean of the row vector's angle and the second
    vector's (weighted by their lengths), so a small shear of the measured
    lattice splits evenly.
    """
    row, sec = A[:, 0], A[:, 1]
    t1 = math.atan2(row[1], row[0])
    px = float(np.linalg.norm(row))
    rinv = np.array([[math.cos(t1), math.sin(t1)], [-math.sin(t1), math.cos(t1)]])
    local = rinv @ sec
    py = float(local[1])
    nominal = math.atan2(py, px / 2 if grid == "hex" else 0.0)
    t2 = math.atan2(sec[1], sec[0]) - nominal
    dt = (t2 - t1 + math.pi) % (2 * math.pi) - math.pi
    theta = t1 + dt * py / (px + py)
    return px, py, math.degrees(theta)


def _directions(A: np.ndarray, grid: str):
    """Neighbour vectors of a canonical basis: 2 (square) or 3 (hex)."""
    dirs = [A[:, 0], A[:, 1]]
    if grid == "hex":
        dirs.append(A[:, 1] - A[:, 0])
    return dirs


def _parallel(B: np.ndarray, v: np.ndarray):
    """The shortest reciprocal vector (nearly) parallel to ``v``, and its coordinates.

    Projected on a neighbour direction ``v``, any lattice-periodic pattern
    repeats with period ``1 / |g|`` for this ``g`` (``|v|`` on square grids,
    ``|v| / 2`` on hexagonal ones).
    """
    best, closest = None, None
    nv = float(np.linalg.norm(v))
    for m1 in range(-3, 4):
        for m2 in range(-3, 4):
            g = B @ np.array([m1, m2], float)
            ng = float(np.linalg.norm(g))
            if ng == 0 or g @ v <= 0:
                continue
            sine = abs(g[0] * v[1] - g[1] * v[0]) / (ng * nv)
            if closest is None or sine < closest[2]:
                closest = (g, (m1, m2), sine)
            if sine <= 0.05 and (best is None or ng < best[2] - 1e-12):
                best = (g, (m1, m2), ng)
    best = best or closest     # a strongly sheared basis: the best-aligned vector
    return best[0], best[1]


def _fit_basis(vectors) -> np.ndarray:
    """Least-squares reciprocal basis from ``[(g, (n1, n2), weight), ...]``."""
    rows, rhs, wts = [], [], []
    for g, n, wt in vectors:
        for axis in (0, 1):
            row = np.zeros(4)
            row[2 * axis:2 * axis + 2] = n
            rows.append(row)
            rhs.append(g[axis])
            wts.append(math.sqrt(wt))
    w = np.array(wts)
    sol, *_ = np.linalg.lstsq(np.array(rows) * w[:, None], np.array(rhs) * w, rcond=None)
    return sol.reshape(2, 2)


def _regular(B: np.ndarray, grid: str, angle: float | None = None) -> np.ndarray:
    """The regular lattice (square, or hex with ``p_y = p_x sqrt(3) / 2``) nearest B.

    The rotation comes from the directions of the first-shell vectors (or
    from ``angle``, the direction in degrees of B's first column) and the
    scale from their mean length: the content repeat of a scene with several
    depths has the lens grid's directions but another scale per direction.
    """
    A = _canonical(_recip(B), grid)
    Bc = _recip(A)
    k = math.sqrt(3) / 2 if grid == "hex" else 1.0
    B0 = _recip(_lattice(1.0, k, 0.0, grid))

    def deviation(g, n):
        g0 = B0 @ np.asarray(n, float)
        d = math.atan2(g[1], g[0]) - math.atan2(g0[1], g0[0])
        return (d + math.pi / 2) % math.pi - math.pi / 2

    shell = _first_shell(Bc)
    rot = float(np.mean([deviation(Bc @ np.asarray(n, float), n) for n in shell]))
    scale = float(np.mean([np.linalg.norm(Bc @ np.asarray(n, float)) / np.linalg.norm(B0 @ np.asarray(n, float))
                           for n in shell]))
    if angle is not None:
        n1 = np.round(np.linalg.solve(Bc, B[:, 0]))
        rot = deviation(np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))]), n1)
    return _recip(_lattice(1.0 / scale, k / scale, math.degrees(rot), grid))


# =========================================================================== spectra
def _whitened_log_power(P: np.ndarray, sigma: float) -> np.ndarray:
    """Log power minus its local (Gaussian) mean: lattice peaks stand out of the 1/f background."""
    L = np.log(P + P.mean() * 1e-9 + 1e-30).astype(np.float32)
    return L - ndi.gaussian_filter(L, sigma, mode="wrap", truncate=3.0)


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
            P += np.abs(sfft.fft2((t - t.mean()) * win2, workers=-1)) ** 2
    return np.fft.fftshift(P)


def _spectrum(a: np.ndarray) -> np.ndarray:
    """Whitened log power (unshifted) of the Hann-windowed, mean-free image."""
    h, w = a.shape
    win = np.outer(np.hanning(h), np.hanning(w)).astype(np.float32)
    P = np.abs(sfft.fft2((a - a.mean()) * win, workers=-1)) ** 2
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
        score += wt * ndi.map_coordinates(pos, coords, order=1, mode="grid-wrap").sum(axis=1)
    i = int(np.argmax(score))
    return float(thetas[i] + _subpixel(score[None, :], 0, i)[1] * step)


# ================================================================ 1. dominant lattice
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
    Lw[mask] = Lw[~mask].min()
    pk = peak_local_max(Lw, min_distance=1, num_peaks=60, exclude_border=False)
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
        fam = basis(grid, mem, a1)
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


# ====================================================================== 2. cut map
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
            r = ndi.uniform_filter(r, smooth, mode="nearest")
        view = fwd[y0:y1, x0:x1]
        if vignetting:
            sg = np.where(a1 < a0, d1, d0)
            sg[change] = 0.0
            if smooth > 1:
                sg = ndi.uniform_filter(sg, smooth, mode="nearest")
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


# ==================================================================== 3. lens scale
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
    P -= ndi.uniform_filter1d(P, max(3, len(P) // 8 | 1), mode="nearest")
    return P * np.sqrt(N / N.max()) * np.hanning(len(P) + 2)[1:-1]


def _harmonic_score(P: np.ndarray, binw: float, periods: np.ndarray, nh: int) -> np.ndarray:
    """Harmonic-product score of profile P for each candidate period (px).

    ``sum_n log(1 + |P(n / d)|^2 / noise)`` over harmonics n = 1..nh: a comb
    at period d scores on every harmonic, its multiples (2d, 1.5d) only on
    some.  Powers are read from a zero-padded FFT.
    """
    n = len(P)
    L = sfft.next_fast_len(8 * n)
    S = np.abs(sfft.rfft(P, L)) ** 2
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
    m = ndi.uniform_filter(s, 5, mode="nearest") + np.float32(_LOG_EPS * max(float(s.mean()), 1e-6))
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
    peaks = [int(k) for k in peak_local_max(score[:, None], min_distance=1, exclude_border=False)[:, 0]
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


# ===================================================================== 4. refinement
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
    ex = np.empty((w, 2 * K), np.float32, order="F")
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


def _refine(s: np.ndarray, A: np.ndarray, grid: str, cuts, b_cut: int, b: int):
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
        nmax = int(np.clip(0.42 / np.linalg.norm(g0), 1, 16))
        if cuts is None:
            feats, line = [ell0], (None, None, n, nmax)
        else:
            mask = ndi.maximum_filter(_upsample_to(cuts[j], b_cut, b, s.shape), max(3, int(round(5 * b_cut / b)) | 1))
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


# ========================================================================= 5. offset
def _symmetry(Fw: np.ndarray, g: np.ndarray, nmax: int):
    """Where a lattice-periodic pattern along g is symmetric, and how clearly.

    With ``Z_n`` the DTFT at ``n g`` (harmonics with an SNR above 4), a
    pattern symmetric about ``g . x = theta`` has every ``Z_n exp(2 pi i n
    theta)`` real, so ``S(theta) = sum |Z_n|^2 cos(2 (arg Z_n + 2 pi n
    theta))`` peaks at its two symmetry points (a period apart by half); the
    one nearer the maximum of the fold ``sum |Z_n| cos(arg Z_n + 2 pi n
    theta)`` is returned.  All harmonics count and no phase is unwrapped.

    Returns (theta in [0, 1), quality ``Q^4 * harmonics`` with ``Q = S / sum
    |Z_n|^2`` in [-1, 1]); theta is None without two usable harmonics.
    """
    h, w = Fw.shape
    ring = np.array([_RING[0], 0.0, _RING[1]])
    grids = [(n * g[0] + ring * 0.25 / w, n * g[1] + ring * 0.25 / h) for n in range(1, nmax + 1)]
    zs, ns = [], []
    for n, z in zip(range(1, nmax + 1), _dtft(Fw, grids)):
        a = np.abs(z) ** 2
        if a[1, 1] > 4.0 * (a.sum() - a[1, 1]) / 8:
            zs.append(z[1, 1])
            ns.append(n)
    if len(zs) < 2:
        return None, 0.0
    zs, ns = np.array(zs), np.array(ns, float)
    th = np.arange(0.0, 1.0, 1.0 / (40 * ns.max()))
    ph = np.angle(zs)[None, :] + 2 * np.pi * np.outer(th, ns)
    S = (np.abs(zs) ** 2 * np.cos(2 * ph)).sum(axis=1)
    fold = (np.abs(zs) * np.cos(ph)).sum(axis=1)

    def peak(f):
        i = int(np.argmax(f))
        d = _subpixel(np.concatenate([f[-1:], f, f[:1]])[None, :], 0, i + 1)[1]
        return float((th[i] + d * (th[1] - th[0])) % 1.0)

    t_sym, t_fold = peak(S), peak(fold)
    cands = [t_sym, (t_sym + 0.5) % 1.0]
    best = min(cands, key=lambda t: abs((t - t_fold + 0.5) % 1.0 - 0.5))
    q = float(S.max() / (np.abs(zs) ** 2).sum())
    return best, max(q, 0.0) ** 4 * len(ns)


def _offset(lines, ell_w, B: np.ndarray, grid: str, prefer_intensity: bool = False):
    """A micro-image centre (block px) from the boundary lines and the intensity.

    ``lines`` holds per neighbour direction ``(cut lines, edge map, n,
    nmax)``: two windowed images of the lens boundaries facing it (the
    gradient inside the strips of the cut map, and :func:`_edge_map`).  The
    symmetry points (:func:`_symmetry`) give the phase of the centres: the
    boundaries lie half a pitch from the centres on square grids; on
    hexagonal grids, along a neighbour direction, the boundaries repeat at
    half the pitch and include the projections of the centres; the
    intensity (vignetting, borders) is brightest at the centres.  One
    feature serves all directions: of the two boundary images the one with
    the clearer symmetry (summed quality), the intensity only where they are
    missing, or with ``prefer_intensity`` where it is clearer still; of
    the three directions of a hexagonal grid its two clearest.  Where the
    two boundary features disagree in a direction by more than
    ``_PHASE_AGREE`` of a period, the one nearer the intensity's reading
    is taken there.  On
    hexagonal grids this fixes the centre up to a third of the lattice
    (centre or one of two hexagon vertices); the first-shell phases decide
    (the ring of boundaries is weakest, the intensity strongest, at the
    centre).  Returns (centre, the feature used), or (None, None).
    """
    per = {"cuts": [], "edges": [], "intensity": []}
    for Fc, Fe, n, nmax in lines:
        g = B @ np.asarray(n, float)
        for name, F in (("cuts", Fc), ("edges", Fe), ("intensity", ell_w)):
            t, q = _symmetry(F, g, nmax) if F is not None else (None, 0.0)
            if t is not None and name != "intensity" and grid == "square":
                t = (t + 0.5) % 1.0
            per[name].append((g, t, q, len(per[name])))
    # two directions fix the centre: per feature its two clearest (any two of the three
    # hexagonal ones are independent; a square grid needs both of its two)
    usable = {}
    for k, v in per.items():
        v = sorted((x for x in v if x[1] is not None), key=lambda x: -x[2])[:2]
        if len(v) == 2:
            usable[k] = v
    if not usable:
        return None, None
    quality = {k: sum(x[2] for x in v) for k, v in usable.items()}
    boundary = [k for k in ("edges", "cuts") if k in usable]
    name = max(boundary, key=quality.get) if boundary else "intensity"
    if name != "intensity" and "intensity" in usable and prefer_intensity:
        name = "intensity" if quality["intensity"] > quality[name] else name
    used = name

    def gap(a, b):
        return abs((a - b + 0.5) % 1.0 - 0.5)

    eqs = []
    for g, t, _, j in usable[name]:
        # where the two boundary features disagree in a direction, the intensity (the
        # third, independent reading) decides between them
        other = per["cuts" if name == "edges" else "edges"][j][1] if name != "intensity" else None
        t_int = per["intensity"][j][1]
        if (other is not None and t_int is not None and gap(t, other) > _PHASE_AGREE
                and gap(other, t_int) < gap(t, t_int)):
            t = other
        eqs.append((g, t))
    G = np.array([g for g, _ in eqs[:2]])
    c0 = np.linalg.solve(G, np.array([t for _, t in eqs[:2]]))
    if grid == "square":
        return c0, used
    A = _recip(B)
    by_lines = used != "intensity"
    k = 0 if used == "cuts" else 1
    total = sum(x[k] for x in lines) if by_lines else ell_w
    shell = [B @ np.asarray(k, float) for k in _first_shell(B)]
    zs = [complex(z[0, 0]) for z in _dtft(total, [(g[:1], g[1:]) for g in shell])]
    cands = [c0 + k * (A[:, 0] + A[:, 1]) / 3 for k in range(3)]
    val = [sum(np.real(z * np.exp(2j * np.pi * (g @ c))) for z, g in zip(zs, shell)) for c in cands]
    return cands[int(np.argmin(val) if by_lines else np.argmax(val))], used


def _centre(F: np.ndarray, B: np.ndarray, centre_phase: float):
    """A micro-image centre from the phases of F at the reciprocal basis vectors.

    F is lattice-periodic with a cell pattern symmetric about the centre,
    whose first-shell Fourier coefficients have phase ``centre_phase`` (0:
    bright centres, as vignetting and dark borders give), so
    ``g . c = (centre_phase - arg F(g)) / 2 pi (mod 1)``.
    """
    Fw = _windowed(F)
    G = B.T
    th = []
    for z in _dtft(Fw, [(g[:1], g[1:]) for g in G]):
        th.append(((centre_phase - np.angle(complex(z[0, 0]))) / (2 * np.pi)) % 1.0)
    return np.linalg.solve(G, np.array(th))


# ====================================================================== 6. inversion
def _fits(a: np.ndarray, centres: np.ndarray, m: int) -> np.ndarray:
    """Which m x m windows around the centres lie inside the image."""
    h, w = a.shape[:2]
    x0 = np.round(centres[:, 0] - m / 2)
    y0 = np.round(centres[:, 1] - m / 2)
    return (x0 >= 0) & (y0 >= 0) & (x0 + m <= w) & (y0 + m <= h)


def _cells(a: np.ndarray, centres: np.ndarray, m: int) -> np.ndarray:
    """m x m gray samples (whole pixels) around each centre (all inside): (N, m, m)."""
    x0 = np.round(centres[:, 0] - m / 2).astype(int)
    y0 = np.round(centres[:, 1] - m / 2).astype(int)
    yy = y0[:, None, None] + np.arange(m)[None, :, None]
    xx = x0[:, None, None] + np.arange(m)[None, None, :]
    cells = a[yy, xx]
    if cells.ndim == 4:
        cells = cells.astype(np.float32) @ np.full(cells.shape[3], 1.0 / cells.shape[3], np.float32)
    return cells.astype(np.float32, copy=False)


def _neighbour_shift(a: np.ndarray, cam: Camera, max_pairs: int = 300):
    """Content shift between neighbouring micro-images (px), per neighbour direction.

    Micro-images ``k`` and ``k + v`` (v a lattice vector) are cut out
    (central 70 %), divided by the mean micro-image (vignetting), made
    mean-free and Hann-windowed; their normalised cross-power spectra are
    summed over up to ``max_pairs`` pairs and the peak of the inverse
    transform, within half a micro-image, is the shift of the content from
    ``k`` to ``k + v``.  Its component along ``v`` is ``+M`` for inverted and
    ``-M`` for upright micro-images (SPEC §3).  Returns
    ``[(shift along v, peak height), ...]``.
    """
    h, w = a.shape[:2]
    A = _lattice(cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid)
    p = min(np.linalg.norm(A[:, 0]), np.linalg.norm(A[:, 1]))
    m = max(6, int(round(0.7 * p)))
    k0, l0, K, L = cam.complete_range((h, w))
    stride = max(1, int(math.ceil(math.sqrt(K * L / max_pairs))))
    kk, ll = np.meshgrid(np.arange(k0, k0 + K, stride), np.arange(l0, l0 + L, stride))
    base = np.column_stack(cam.centre(kk.ravel(), ll.ravel()))
    win = np.outer(np.hanning(m + 2)[1:-1], np.hanning(m + 2)[1:-1]).astype(np.float32)
    yy, xx = np.mgrid[-m:m, -m:m]
    out = []
    for vec in _directions(A, cam.grid)[:2]:
        both = _fits(a, base, m) & _fits(a, base + vec, m)
        if both.sum() < 2:
            out.append((0.0, 0.0))
            continue
        c0 = _cells(a, base[both], m)
        c1 = _cells(a, base[both] + vec, m)
        flat = 0.5 * (c0.mean(axis=0) + c1.mean(axis=0))
        flat = flat + 0.05 * float(flat.mean()) + 1e-6
        n0 = c0 / flat
        n1 = c1 / flat
        n0 = (n0 - n0.mean(axis=(1, 2), keepdims=True)) * win
        n1 = (n1 - n1.mean(axis=(1, 2), keepdims=True)) * win
        e = np.sqrt((n0 ** 2).sum(axis=(1, 2)) * (n1 ** 2).sum(axis=(1, 2))) + 1e-12
        f0 = sfft.rfft2(n0, s=(2 * m, 2 * m), workers=-1)
        f1 = sfft.rfft2(n1, s=(2 * m, 2 * m), workers=-1)
        cross = (np.conj(f0) * f1 / e[:, None, None]).mean(axis=0)
        cc = np.fft.fftshift(sfft.irfft2(cross, s=(2 * m, 2 * m)))
        cc[np.hypot(yy, xx) > 0.45 * m] = -np.inf
        iy, ix = np.unravel_index(np.argmax(cc), cc.shape)
        dy, dx = _subpixel(cc, iy, ix)
        shift = np.array([ix + dx - m, iy + dy - m], float)
        out.append((float(shift @ (vec / np.linalg.norm(vec))), float(cc[iy, ix])))
    return out


# ======================================================================= candidates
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
    Ls = _spectrum(ell)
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


def _grid_angle(A: np.ndarray, grid: str) -> float:
    """Rotation (degrees) of a lattice, reduced to its symmetry (+-45 square, +-30 hex)."""
    _, _, rot = _camera_params(_canonical(A, grid), grid)
    per = 90.0 if grid == "square" else 60.0
    return (rot + per / 2) % per - per / 2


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


def _refined(src: np.ndarray, cand: dict, lens: bool = True):
    """Stage 4 for a candidate (:func:`_candidate`): the refined lens lattice.

    Runs in the candidate's window on at most ``_PIXELS`` pixels
    (block-averaged above); ``lens`` False for a white image (no cut
    maps, the candidate's lattice is the lens grid).  Returns (A, B, boundary
    lines, windowed log intensity, per-direction info, block size, the
    block-averaged window, its origin (x, y) px).  Raises InputError when
    some direction shows no lens harmonic, or all of them fewer than four.
    """
    grid, b, s, As = (cand[k] for k in ("grid", "b", "s", "As"))
    y0, y1, x0, x1 = cand["window"]
    A1, cuts = (cand["A1"], cand["cuts"]) if lens else (As, None)
    Y0, Y1, X0, X1 = y0 * b, y1 * b, x0 * b, x1 * b
    short1 = min(np.linalg.norm(A1[:, 0]), np.linalg.norm(A1[:, 1])) * b
    bp = max(1, min(int(math.ceil(math.sqrt((Y1 - Y0) * (X1 - X0) / _PIXELS))), int(short1 / 8)))
    area = (Y1 - Y0) * (X1 - X0)
    if area > 4 * _PIXELS and bp < b <= max(1, int(short1 / 8)) and b <= 2 * bp:
        bp = b     # a huge image: the block-averaged one is nearly as fine, reuse it
    sp = s[y0:y1, x0:x1] if bp == b else _block_gray(src[Y0:Y1, X0:X1], bp)
    A2, B2, lines, ell_w, rinfo = _refine(sp, A1 * b / bp, grid, cuts, b, bp)
    harmonics = [x["harmonics"] for x in rinfo]
    if min(harmonics) < 1 or sum(harmonics) < 4:
        px_d = _camera_params(As * b, grid)[0]
        raise InputError("no micro-lens grid found in the image: the periodic structure it has "
                         f"(period {px_d:.1f} px) shows no lens boundaries, vignetting or borders; "
                         "give the geometry with --pitch or --camera")
    return A2, B2, lines, ell_w, rinfo, bp, sp, (X0, Y0)


# ======================================================================= the pipeline
def calibrate(image, white=None) -> Calibration:
    """Detect the micro-lens grid of a raw holoscopic image.

    Parameters
    ----------
    image : (H, W[, 3]) array
        The raw image (any real dtype; float images in [0, 1] as SPEC §1).
    white : (H, W[, 3]) array, optional
        A white / flat-field image of the same camera: the lens grid is then
        measured on it (its vignetting shows every micro-image) and only the
        inversion on ``image``.

    Returns
    -------
    Calibration
        ``camera`` (``crop`` = window of complete micro-images, offset in the
        cropped image), ``confidence`` in [0, 1] and ``diagnostics``.

    Raises
    ------
    InputError
        The image is too small, constant, or shows no micro-lens grid.

    Notes
    -----
    See the module docstring for the method and the trap of the content
    repeat ``p (1 +- M / p)``.

    Examples
    --------
    >>> from holo2d.synth import synthesize
    >>> s = synthesize("three_planes", camera=Camera(pitch_x=31.3), shape=(750, 980))
    >>> cal = calibrate(s.raw)
    >>> round(cal.camera.pitch_x, 1), cal.camera.grid, cal.camera.inverted
    (31.3, 'square', False)
    """
    t_start = time.perf_counter()
    a = _check(image)
    h, w = a.shape[:2]
    src = a
    if white is not None:
        src = _check(white, "white image")
        if src.shape[:2] != (h, w):
            raise InputError(f"white image is {src.shape[1]}x{src.shape[0]} px but the raw image is "
                             f"{w}x{h} px; give the white image of the same camera")
    diag: dict = {"shape": [h, w]}
    # NaN, infinity and constant images are refused on a sparse sample (cheap);
    # the block-averaged image below sees every pixel again
    sample = _block_gray(src[::max(1, h // 512), ::max(1, w // 512)], 1)
    if not np.isfinite(sample).all():
        raise InputError("image contains NaN or infinite values; replace them before calibration")
    if float(sample.max() - sample.min()) <= 1e-6 * max(1.0, float(np.abs(sample).max())):
        raise InputError("the image is constant: it shows no micro-lens structure to calibrate from")

    # ---- 1-3. dominant lattice (lens or content repeat), cut map, lens scale
    families = _dominant_lattice(src)
    strength = families[0][2]
    diag["dominant"] = {"grid": families[0][1], "peak": round(strength, 3)}
    if strength < _PEAK_MIN:
        raise InputError("no micro-lens grid found in the image (no clear periodic micro-image "
                         f"structure: peak {strength:.1f} < {_PEAK_MIN}); give the geometry with "
                         "--pitch or --camera")
    if white is not None:
        families = families[:1]
    families = [f for k, f in enumerate(families) if not k or abs(_grid_angle(f[0], f[1])) <= _ALT_ROTATION]
    several = len(families) > 1
    tried = []
    for k, (A_dom, grid, _) in enumerate(families):
        try:
            # several candidates are compared on central crops of as many of their own
            # micro-images each (comparable evidence, cheap); the winner is redone in full
            part = _central(src, A_dom) if several else src
            c = _candidate(part, A_dom, grid, white is None)
        except InputError:
            if not several:
                raise
            continue
        c["family"], c["whole"] = k, part is src
        tried.append(c)
    if not tried:
        raise InputError("no micro-lens grid found in the image: none of its periodic structures "
                         "shows lens boundaries; give the geometry with --pitch or --camera")
    # the best candidate first; where its refinement finds no lens harmonics (a fine
    # texture that outscored the lens grid), the next
    order = _ranked(tried) if white is None else tried[:1]
    t_refine = 0.0
    for n_try, cand in enumerate(order):
        try:
            if not cand["whole"]:
                k = cand["family"]
                cand = dict(_candidate(src, families[k][0], families[k][1], white is None), family=k,
                            evidence=cand["evidence"], whole=True)
            t_r = time.perf_counter()
            try:
                refined = _refined(src, cand, white is None)
            finally:
                t_refine += time.perf_counter() - t_r
            break
        except InputError:
            if n_try == len(order) - 1:
                raise
    diag["tries"] = n_try + 1
    grid, b, As = cand["grid"], cand["b"], cand["As"]
    px_d, py_d, rot_d = _camera_params(As * b, grid)
    diag["dominant"].update(grid=grid, pitch_x=round(px_d, 3), pitch_y=round(py_d, 3), rotation=round(rot_d, 3),
                            candidates=[[c["grid"], round(_camera_params(c["As"] * c["b"], c["grid"])[0], 3),
                                         round(c["evidence"], 3)] for c in tried])
    diag["lens_scale"] = cand["scale"] if white is None else {"t": 1.0, "evidence": "white image",
                                                              "prominence": float("nan")}
    t2 = time.perf_counter()
    A2, B2, lines, ell_w, rinfo, bp, sp, (X0, Y0) = refined
    px_s, py_s, rot = _camera_params(A2, grid)
    diag["refine"] = {"block": bp, "directions": rinfo}

    # ---- 5. offset: boundaries (cut lines) or bright centres (intensity)
    c_s, used = _offset(lines, ell_w, B2, grid, prefer_intensity=white is not None)
    diag["offset_from"] = used
    if c_s is None:
        c_s = _centre(_log(sp), B2, 0.0)
        diag["offset_from"] = "intensity fundamental"
    c = c_s * bp + np.array([X0, Y0], float)
    cam = Camera(pitch_x=px_s * bp, pitch_y=py_s * bp, offset_x=float(c[0]), offset_y=float(c[1]),
                 rotation=rot, grid=grid)
    k0, l0, _, _ = cam.complete_range((h, w))
    ox, oy = cam.centre(k0, l0)
    cam = cam.replace(offset_x=ox, offset_y=oy)
    t3 = time.perf_counter()

    # ---- 6. inversion from the disparity between neighbours
    shifts = _neighbour_shift(a, cam)
    m_est = float(np.mean([sft for sft, _ in shifts]))
    cam = cam.replace(inverted=bool(m_est > 0))
    diag["disparity"] = {"M": round(abs(m_est), 3), "per_direction": [[round(x, 3), round(y, 3)] for x, y in shifts]}
    content = max(px_d, py_d) if grid == "square" else px_d
    diag["content_repeat_vs_pitch"] = round(content / cam.pitch_x, 4)

    # ---- 7. crop window of complete micro-images
    from holo2d.preprocess import complete_window
    cam = complete_window(cam, (h, w))
    up, down, left, right = cam.crop
    diag["micro_images"] = list(cam.complete_range((h - up - down, w - left - right))[2:])
    t4 = time.perf_counter()
    diag["seconds"] = {"lattice": round(t2 - t_start - t_refine, 3), "candidates": len(tried),
                       "refine": round(t3 - t2 + t_refine, 3), "inversion_crop": round(t4 - t3, 3),
                       "total": round(t4 - t_start, 3)}
    conf = _confidence(diag, shifts)
    return Calibration(camera=cam, confidence=conf, diagnostics=diag)


def _confidence(diag, shifts) -> float:
    """A number in [0, 1] from the independent evidence (see :class:`Calibration`).

    The geometric mean of: the height of the dominant lattice peak (4 to 8),
    the prominence of the lens period in the cut map (1.0 to 1.3), the
    number of lens harmonics the refinement used in its weakest direction
    (1 to 6), and the height and agreement of the neighbour-disparity peaks;
    times ``sqrt(n / _FEW_CELLS)`` where the complete micro-images are only
    ``n < _FEW_CELLS`` rows or columns (a single plane seen by 12 x 9 of
    them gave wrong pitches with all four high).
    """
    c_grid = float(np.clip((diag["dominant"]["peak"] - _PEAK_MIN) / 4.0, 0.05, 1.0))
    scale = diag["lens_scale"]
    prom = scale.get("prominence", float("nan"))
    if scale.get("evidence") == "white image" or not np.isfinite(prom):
        c_lens = 1.0
    else:
        c_lens = float(np.clip((scale.get("prominence_total", prom) - 1.0) / 0.3, 0.05, 1.0))
    c_fit = float(np.clip(min(x["harmonics"] for x in diag["refine"]["directions"]) / 6.0, 0.05, 1.0))
    c_inv = float(np.clip(np.mean([pk for _, pk in shifts]) / 0.4, 0.05, 1.0))
    if len({bool(sft > 0) for sft, _ in shifts}) > 1:
        c_inv *= 0.3
    c_few = math.sqrt(min(1.0, min(diag["micro_images"]) / _FEW_CELLS))
    return float((c_grid * c_lens * c_fit * c_inv) ** 0.25 * c_few)


# ===================================================================== command line
@click.command("calibrate")
@click.argument("raw", type=click.Path(dir_okay=False))
@click.option("--json", "as_json", is_flag=True,
              help="Print the camera (SPEC §2 keys) and its confidence as JSON.")
@click.option("--white", type=click.Path(dir_okay=False), default=None,
              help="White / flat-field image of the same camera: the lens grid is measured on it.")
@click.option("--save-camera", type=click.Path(dir_okay=False), default=None,
              help="Write the detected camera as TOML, for reuse with --camera FILE.")
@common_options
def calibrate_command(raw, as_json, white, save_camera):
    """Detect the micro-lens grid of RAW: pitch, offset, rotation, grid, inversion, crop.

    \b
    Examples:
      holo2d calibrate raw.png
      holo2d calibrate raw.png --json
      holo2d calibrate raw.png --white white.png --save-camera camera.toml
    """
    from holo2d.io import read_image

    image = read_image(raw)
    wimg = read_image(white) if white else None
    result = calibrate(image, white=wimg)
    log.info("calibration diagnostics: %s", json.dumps(result.diagnostics, default=float))
    if save_camera:
        result.camera.save(save_camera)
    if as_json:
        click.echo(json.dumps(result.to_dict()))
        return
    cam = result.camera
    click.echo(f"grid        {cam.grid}")
    click.echo(f"pitch       {cam.pitch_x:.3f} x {cam.pitch_y:.3f} px")
    click.echo(f"rotation    {cam.rotation:.3f} deg")
    click.echo(f"offset      ({cam.offset_x:.2f}, {cam.offset_y:.2f}) px in the cropped image")
    click.echo(f"crop        {list(cam.crop)} (up, down, left, right)")
    click.echo(f"inverted    {'yes' if cam.inverted else 'no'}")
    click.echo(f"confidence  {result.confidence:.2f}")
