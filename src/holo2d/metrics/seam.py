"""The patch-seam index: a holoscopy-aware artefact measure (thesis §7.2.2)."""
from __future__ import annotations

import math

import numpy as np

from holo2d.errors import InputError
from holo2d.metrics._input import check_image, check_not_constant

__all__ = ["seam_index", "boundary_cells", "complete_extent", "periodic_seam", "detect_period"]


def _camera_geometry(camera):
    """Read pitch, offset, rotation and grid from any object that has them."""
    try:
        px, py = float(camera.pitch_x), float(camera.pitch_y)
        ox, oy = float(camera.offset_x), float(camera.offset_y)
        rot = float(camera.rotation)
        grid = str(getattr(camera, "grid", "square")).lower()
    except (AttributeError, TypeError, ValueError) as exc:
        raise InputError(f"camera lacks a usable pitch_x, pitch_y, offset_x, offset_y or "
                         f"rotation ({exc}); load it with Camera.load or give all five") from None
    if not all(math.isfinite(v) for v in (px, py, ox, oy, rot)):
        raise InputError("camera geometry has NaN or infinite values; check the camera file")
    if px <= 0 or py <= 0:
        raise InputError(f"camera pitch must be > 0 px, not ({px:g}, {py:g}); "
                         "check the camera file")
    if grid not in ("square", "hex"):
        raise InputError(f"camera grid must be 'square' or 'hex', not '{grid}'")
    return px, py, ox, oy, rot, grid


def _source_shape(source_shape):
    """``(h, w)`` from ``(h, w)`` or an image shape ``(h, w, c)``."""
    try:
        dims = [] if isinstance(source_shape, (str, bytes)) else [int(v) for v in source_shape]
    except (TypeError, ValueError):
        dims = []
    if len(dims) not in (2, 3):
        raise InputError(f"source shape must be (height, width) in pixels, not {source_shape!r}; "
                         "give the pre-processed raw's size")
    h, w = dims[:2]
    if h <= 0 or w <= 0:
        raise InputError(f"source shape must be positive, not {h}x{w} (HxW)")
    return h, w


def _extent(extent, h, w):
    if extent is None:
        return 0.0, 0.0, float(w), float(h)
    try:
        x0, y0, x1, y1 = (float(v) for v in extent)
    except (TypeError, ValueError):
        raise InputError(f"extent must be (x0, y0, x1, y1), not {extent!r}") from None
    if not all(math.isfinite(v) for v in (x0, y0, x1, y1)) or x1 <= x0 or y1 <= y0:
        raise InputError(f"extent ({x0:g}, {y0:g}, {x1:g}, {y1:g}) is empty or not finite; "
                         "give x0 < x1 and y0 < y1")
    return x0, y0, x1, y1


def complete_extent(camera, source_shape) -> tuple:
    """X-plane region ``(x0, y0, x1, y1)`` of the complete micro-images' cells.

    It is the region holo2d's renderers extract (``LightField.extent``): the
    union of the pitch cells around the centres of the micro-images that lie
    wholly inside the pre-processed image.  Needs a camera with a
    ``centres(shape)`` method, such as :class:`holo2d.camera.Camera`.
    """
    h, w = _source_shape(source_shape)
    px, py, *_ = _camera_geometry(camera)
    c = np.asarray(camera.centres((h, w)))
    return (float(c[..., 0].min() - px / 2), float(c[..., 1].min() - py / 2),
            float(c[..., 0].max() + px / 2), float(c[..., 1].max() + py / 2))


def boundary_cells(shape, camera, source_shape, extent=None):
    """Micro-image index ``(k, l)`` of every pixel of an extraction.

    Output pixel ``(i, j)`` (centre ``(j + 0.5, i + 0.5)``) sits at
    ``X = (x0 + (j + 0.5) (x1 - x0) / w', y0 + (i + 0.5) (y1 - y0) / h')`` in
    the X plane; for the default extent, the whole source ``(0, 0, w, h)``,
    that is ``((j + 0.5) w / w', (i + 0.5) h / h')`` (SPEC §3: positions scale
    by ``(w'/w, h'/h)``, thesis Eq. 22).  The pixel belongs to the
    micro-image whose centre ``c_kl = offset + R(rotation) (k p_x, l p_y)``
    (hex: odd rows ``+ p_x / 2``) is nearest along the grid axes, i.e. whose
    cell ``c_kl +- pitch / 2`` holds it.

    Parameters
    ----------
    shape : (h', w')
        Size of the extraction.
    camera : object
        With ``pitch_x``, ``pitch_y``, ``offset_x``, ``offset_y``,
        ``rotation`` (degrees) and ``grid`` ('square' | 'hex').
    source_shape : (h, w) or (h, w, c)
        Size of the pre-processed raw image (the X plane).
    extent : (x0, y0, x1, y1), optional
        X-plane region the extraction covers; default the whole source.

    Returns
    -------
    k, l : (h', w') int64 arrays
    """
    px, py, ox, oy, rot, grid = _camera_geometry(camera)
    h, w = _source_shape(source_shape)
    x0, y0, x1, y1 = _extent(extent, h, w)
    hh, ww = int(shape[0]), int(shape[1])
    x = x0 + (np.arange(ww) + 0.5) * ((x1 - x0) / ww) - ox
    y = y0 + (np.arange(hh) + 0.5) * ((y1 - y0) / hh) - oy
    c, s = math.cos(math.radians(rot)), math.sin(math.radians(rot))
    # grid coordinates: R(rotation)^T (X - offset)
    u = c * x[None, :] + s * y[:, None]
    v = -s * x[None, :] + c * y[:, None]
    row = np.floor(v / py + 0.5).astype(np.int64)
    if grid == "hex":
        u = u - (px / 2.0) * (row % 2)
    col = np.floor(u / px + 0.5).astype(np.int64)
    return col, row


def seam_index(image, camera, source_shape, *, extent=None) -> float:
    """Patch-seam index of an extraction: gradient across micro-lens boundaries vs. elsewhere.

    1 means no seams (the image is as smooth across the boundaries of the
    micro-images as anywhere else); tiled patches that do not join give
    values well above 1 (about 1.5-3 for visibly misaligned patches).

    Parameters
    ----------
    image : (h', w'[, 3]) array
        The 2D extraction; uint8/uint16 or float in [0, 1].  RGB is averaged
        over the channels.
    camera : object
        The camera of the raw image the extraction came from: any object with
        float ``pitch_x``, ``pitch_y``, ``offset_x``, ``offset_y``,
        ``rotation`` (degrees) and ``grid`` ('square' | 'hex'), e.g.
        :class:`holo2d.camera.Camera`.
    source_shape : (h, w) or (h, w, c)
        Size of the pre-processed raw image (after crop and rotation).
    extent : (x0, y0, x1, y1), optional
        The X-plane region the image shows, in pre-processed pixels.  Default
        the whole source ``(0, 0, w, h)`` (SPEC §3); holo2d's renderers show
        the cells of the complete micro-images, :func:`complete_extent`
        (``LightField.extent``), which is the same for a raw whose border
        micro-images are all complete.

    Returns
    -------
    index : float
        ``inf`` when the image changes only across the boundaries.

    Raises
    ------
    InputError
        For a bad camera or source shape, micro-images narrower than 2
        pixels in the extraction, no boundary inside it, a constant image, or
        NaN values.

    Notes
    -----
    In the X plane (SPEC §3) the patch of micro-image ``k`` lands about its
    centre ``c_k``, so whatever its patch size, the seams between patches
    lie on the lines ``c_k +- pitch / 2``; scaled to the output size they are
    the boundaries of :func:`boundary_cells`.  With ``d`` the absolute
    differences of horizontally and vertically adjacent pixels,

    ``seam = mean(d over pairs in different cells) / mean(d over pairs in one cell)``.

    This is the measure that the thesis's future work (§7.2.2) asks for; it
    is holo2d's own, not a published metric.

    Examples
    --------
    >>> from types import SimpleNamespace
    >>> from skimage import data
    >>> cam = SimpleNamespace(pitch_x=16.0, pitch_y=16.0, offset_x=8.0,
    ...                       offset_y=8.0, rotation=0.0, grid="square")
    >>> img = data.grass()
    >>> abs(seam_index(img, cam, img.shape) - 1) < 0.05
    True
    """
    a = check_image(image)
    px, py, *_ = _camera_geometry(camera)
    h, w = _source_shape(source_shape)
    x0, y0, x1, y1 = _extent(extent, h, w)
    g = a.astype(np.float64)
    if g.ndim == 3:
        g = g.mean(axis=2)
    check_not_constant(g, "the seam index")
    hh, ww = g.shape
    size_x, size_y = px * ww / (x1 - x0), py * hh / (y1 - y0)
    if min(size_x, size_y) < 2.0:
        raise InputError(f"micro-images are only {size_x:.2f}x{size_y:.2f} px in this "
                         f"{ww}x{hh} image; the seam index needs at least 2 px per micro-image "
                         "(check --source-shape, or rate a larger extraction)")
    k, l = boundary_cells(g.shape, camera, (h, w), (x0, y0, x1, y1))
    across_h = (k[:, 1:] != k[:, :-1]) | (l[:, 1:] != l[:, :-1])
    across_v = (k[1:, :] != k[:-1, :]) | (l[1:, :] != l[:-1, :])
    d_h = np.abs(np.diff(g, axis=1))
    d_v = np.abs(np.diff(g, axis=0))
    n_across = int(across_h.sum() + across_v.sum())
    n_inside = across_h.size + across_v.size - n_across
    if n_across == 0:
        raise InputError("no micro-lens boundary falls inside the image; check the camera "
                         "and the source shape")
    if n_inside == 0:
        raise InputError("every pixel pair crosses a micro-lens boundary; check the camera "
                         "and the source shape")
    across = (d_h[across_h].sum() + d_v[across_v].sum()) / n_across
    inside = (d_h[~across_h].sum() + d_v[~across_v].sum()) / n_inside
    if inside == 0:
        return float("inf")
    return float(across / inside)


# --------------------------------------------------------------------------- self-detected pitch

def detect_period(profile, min_period: float = 4.0, max_period: float | None = None):
    """The period of a repeating pattern in a 1D profile, and how clear it is.

    The profile (e.g. the column sums of the absolute horizontal differences
    of an image, which peak on the seams of tiled patches) is detrended by a
    running mean twice the longest period wide and Hann-windowed; its power
    spectrum (zero-padded 8 times) is whitened by its running median, so that
    a natural image's 1/f fall-off does not count.  Every candidate period
    ``P`` in ``min_period..max_period`` is scored by the harmonic sum of the
    excess whitened power, ``sum_k max(w(k / P) - 5, 0)`` over the harmonics
    below Nyquist, less what whitened noise would give there: a train of
    seams at ``P`` has peaks at every ``k / P``.
    Multiples of the period (whose harmonics include all of it) score as
    high; the shortest period within 90 % of the best score is taken.

    Parameters
    ----------
    profile : (n,) array
    min_period, max_period : float
        Search range in samples; default ``max_period = n / 4``.

    Returns
    -------
    period : float
        ``nan`` when the profile is too short (fewer than 16 samples, or
        fewer than 4 periods of ``min_period``).
    prominence : float
        The harmonic sum of ``period`` (<= 0: no repeating pattern).
    """
    from scipy.ndimage import median_filter, uniform_filter1d

    p = np.asarray(profile, np.float64).ravel()
    n = p.size
    max_period = n / 4.0 if max_period is None else min(float(max_period), n / 4.0)
    if n < 16 or max_period <= min_period:
        return float("nan"), 0.0
    width = int(min(n, max(3, round(2 * max_period))))
    q = (p - uniform_filter1d(p, width, mode="reflect")) * np.hanning(n)
    pad = 8
    nfft = 1 << int(np.ceil(np.log2(pad * n)))
    power = np.abs(np.fft.rfft(q, nfft)) ** 2
    env = median_filter(power, size=(nfft // n) * 24 + 1, mode="nearest")
    excess = np.maximum(power / np.maximum(env, 1e-300) - 5.0, 0.0)
    lo = int(np.ceil(nfft / max_period))
    hi = int(np.floor(nfft / min_period))
    f0 = np.arange(max(lo, 1), hi + 1)                       # fundamentals, in FFT bins
    half = nfft // 2
    kmax = int(half // f0[0])
    k = np.arange(1, kmax + 1)
    idx = k[None, :] * f0[:, None]
    valid = idx < half
    # minus what noise gives: whitened noise power is exponential, mean 1 / ln 2
    chance = np.exp(-5.0 * np.log(2)) / np.log(2)
    score = np.where(valid, excess[np.minimum(idx, half)], 0.0).sum(axis=1) - chance * valid.sum(1)
    top = float(score.max())
    if top <= 0:
        return float(nfft / f0[np.argmax(score)]), 0.0
    # shortest period (largest fundamental) within 90 % of the best
    j = int(np.flatnonzero(score >= 0.9 * top).max())
    return float(nfft / f0[j]), float(score[j])


#: the smallest harmonic sum (:func:`detect_period`) taken for a repeating pattern
PROMINENCE_MIN = 20.0


def _boundary_phase(sums: np.ndarray, period: float, steps: int = 16):
    """Offset ``phi`` whose boundary positions ``round(phi + k period)`` carry the most.

    Returns the offset and the boolean mask of the boundary positions.
    """
    n = sums.size
    best, mask = -np.inf, None
    for phi in np.arange(steps) * (period / steps):
        pos = np.rint(phi + np.arange(0, n / period + 1) * period).astype(np.int64)
        pos = pos[(pos >= 0) & (pos < n)]
        if pos.size == 0:
            continue
        v = sums[pos].mean()
        if v > best:
            best, phi_best = v, phi
            mask = np.zeros(n, bool)
            mask[pos] = True
    return float(phi_best), mask


def _refine(sums: np.ndarray, period: float):
    """Period (within +-10 zero-padded FFT bins, in fifths of a bin) and phase (quarter
    pixels) whose boundary positions carry the largest mean; and their mask.

    The spectral peak fixes the period to a fraction of a bin; over a whole
    image a period off by 0.02 px moves the last boundaries by a pixel.
    """
    n = sums.size
    step = period ** 2 / (8.0 * n) / 5.0       # a fifth of a bin of the 8x zero-padded FFT
    periods = period + step * np.arange(-50, 51)
    phases = np.arange(int(np.ceil(4 * period))) * 0.25
    k = np.arange(int(n / periods.min()) + 2)
    pos = np.rint(phases[None, :, None] + k[None, None, :] * periods[:, None, None]).astype(
        np.int64)
    ok = (pos >= 0) & (pos < n) & (phases[None, :, None] < periods[:, None, None])
    vals = np.where(ok, sums[np.clip(pos, 0, n - 1)], 0.0)
    mean = vals.sum(axis=2) / np.maximum(ok.sum(axis=2), 1)
    i, j = np.unravel_index(np.argmax(mean), mean.shape)
    mask = np.zeros(n, bool)
    mask[pos[i, j][ok[i, j]]] = True
    return float(periods[i]), float(phases[j]), mask


def periodic_seam(image, *, min_period: float = 4.0, max_period: float | None = None) -> dict:
    """The patch-seam index at a pitch the image shows itself (no camera needed).

    The generalisation of :func:`seam_index` for an extraction whose camera is
    unknown: the pitch of periodic artefacts is found along each axis by
    :func:`detect_period` on the column (row) sums of the absolute horizontal
    (vertical) differences; pitch (refined within +-10 bins of the
    zero-padded spectrum) and phase (quarter pixels) are then those whose
    positions ``phase + k pitch`` carry the largest differences, and, as for
    :func:`seam_index`,

    ``seam = mean(d over pairs across the found boundaries) / mean(d over the other pairs)``.

    An axis counts only where it shows a repeating pattern (prominence at
    least :data:`PROMINENCE_MIN`); an image with none along either axis gets
    exactly 1.  Otherwise an image without seams gives about 1.0-1.1 (the
    phase search picks the largest of the offsets), and tiled patches that do
    not join give 1.5 and more (2.2-2.5 for SSPe on the georgiev_253a capture
    at 1080 lines, pitch found 28.4 px).

    Parameters
    ----------
    image : (h, w[, 3]) array
        uint8/uint16 or float in [0, 1]; RGB is averaged over the channels.
    min_period, max_period : float
        Pitch search range in output pixels; default ``4 .. min(h, w) / 8``
        (at least 8 boundaries along the shorter side: over fewer, the
        phase search's largest mean is mostly chance).

    Returns
    -------
    dict
        ``index`` (float), ``pitch_x``, ``pitch_y`` (output pixels; NaN
        for an axis without a repeating pattern), ``phase_x``, ``phase_y``
        (position of the first boundary, between pixel ``phase`` and
        ``phase + 1``), ``prominence_x``, ``prominence_y`` (see
        :func:`detect_period`).

    Raises
    ------
    InputError
        For an image smaller than 16 x 16 px, a constant image or NaN values.

    Examples
    --------
    >>> from skimage import data
    >>> img = data.camera()[:256, :256] / 255.0
    >>> rng = np.random.default_rng(0)
    >>> tiles = np.block([[img[r + rng.integers(-3, 4):][:16, c + rng.integers(-3, 4):][:, :16]
    ...                    for c in range(8, 232, 16)] for r in range(8, 232, 16)])
    >>> s = periodic_seam(tiles)
    >>> round(s["pitch_x"]), round(s["pitch_y"]), s["index"] > 1.5
    (16, 16, True)
    >>> periodic_seam(img)["index"] < 1.1
    True
    """
    a = check_image(image)
    g = a.astype(np.float64)
    if g.ndim == 3:
        g = g.mean(axis=2)
    h, w = g.shape
    if h < 16 or w < 16:
        raise InputError(f"image is {w}x{h} px, too small for the periodic seam index: it "
                         "needs at least 16x16 px; rate a larger image")
    check_not_constant(g, "the periodic seam index")
    d_h = np.abs(np.diff(g, axis=1))
    d_v = np.abs(np.diff(g, axis=0))
    cols, rows = d_h.sum(axis=0), d_v.sum(axis=1)
    out = {}
    across = inside = 0.0
    n_across = n_inside = 0
    for axis, sums, count in (("x", cols, h), ("y", rows, w)):
        top = max_period if max_period is not None else min(h, w) / 8.0
        period, prom = detect_period(sums, min_period, top)
        out[f"prominence_{axis}"] = prom
        if not np.isfinite(period) or prom < PROMINENCE_MIN:
            out[f"pitch_{axis}"] = out[f"phase_{axis}"] = float("nan")
            continue
        period, phase, mask = _refine(sums, period)
        out[f"pitch_{axis}"], out[f"phase_{axis}"] = period, phase
        across += sums[mask].sum()
        inside += sums[~mask].sum()
        n_across += int(mask.sum()) * count
        n_inside += int((~mask).sum()) * count
    if n_across == 0:
        out["index"] = 1.0                      # no repeating pattern along either axis
    elif inside == 0 or n_inside == 0:
        out["index"] = float("inf")
    else:
        out["index"] = float((across / max(n_across, 1)) / (inside / n_inside))
    return out
