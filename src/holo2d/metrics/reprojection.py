"""Raw-referenced quality of a 2D extraction: how well it predicts the raw's micro-images (SPEC §3).

An extraction is an estimate of the X plane (SPEC §3-§4).  Through the
camera model every micro-image ``k`` is that plane seen about its centre
``c_k`` at the scale ``M / mu`` of the local patch size: sample ``c_k + d``
shows ``X = c_k + q d mu / M`` (``q = +1`` upright, ``-1`` inverted).  So an
extraction can be projected back into each micro-image, and the raw itself
says how good it is: no ground truth and no training.

For each complete micro-image, the patch size is the one at which its
neighbours in the raw agree best (the raw alone decides it, not the
extraction), and the samples within ``radius`` pitches of its centre are
compared with the extraction re-projected at that size: the micro-image's
score is their normalised cross-correlation (gain and offset, i.e.
vignetting and exposure, cancel).  The index is the mean
of the micro-images' scores weighted by their contrast (flat micro-images
say nothing).  A blurred extraction predicts the sharp micro-images
poorly; one assembled from patches of the wrong size (seams, repeated or
missing content) predicts the centre of a micro-image but not the ring
around it, which the re-projection draws from the neighbouring patches.
"""
from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from holo2d.errors import InputError
from holo2d.metrics._input import check_image

__all__ = ["reprojection_score"]


def _gray(a) -> np.ndarray:
    a = np.asarray(a)
    a = a.astype(np.float64) / (np.iinfo(a.dtype).max if np.issubdtype(a.dtype, np.integer) else 1.0)
    return a.mean(axis=2) if a.ndim == 3 else a


def _raw_consistency(raw, cam, c, ms, r, step, q):
    """``(n_M, n_micro)``: how well neighbouring micro-images agree at each patch size (raw only).

    Sample ``s`` of micro-image ``k`` shows the X point that its neighbour
    ``k + v`` (lattice vector ``v``) shows at ``s + v (1 - q M / mu)``; the
    normalised cross-correlation of the two discs (radius ``r``, each moved
    half the shift off its centre), averaged over the neighbours ``+-v`` of
    two lattice vectors.
    """
    g = np.arange(-math.floor(r / step), math.floor(r / step) + 1) * step
    dx, dy = np.meshgrid(g, g)
    keep = dx ** 2 + dy ** 2 <= r * r
    dx, dy = dx[keep], dy[keep]
    t = math.radians(cam.rotation)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    vecs = [(cam.pitch_x, 0.0), (cam.pitch_x / 2, cam.pitch_y) if cam.grid == "hex" else (0.0, cam.pitch_y)]
    vecs = [rot @ np.array(v) for v in vecs]
    vecs += [-v for v in vecs]
    mu = cam.pitch_x
    out = np.zeros((len(ms), len(c)))
    for i, m in enumerate(ms):
        acc = np.zeros(len(c))
        for v in vecs:
            w = v * q * m / mu
            a_x = c[:, :1] + dx[None] + w[0] / 2
            a_y = c[:, 1:] + dy[None] + w[1] / 2
            a = ndimage.map_coordinates(raw, [a_y - 0.5, a_x - 0.5], order=1, mode="nearest")
            b = ndimage.map_coordinates(raw, [a_y + v[1] - w[1] - 0.5, a_x + v[0] - w[0] - 0.5],
                                        order=1, mode="nearest")
            a = a - a.mean(axis=1, keepdims=True)
            b = b - b.mean(axis=1, keepdims=True)
            acc += (a * b).mean(axis=1) / (np.sqrt((a * a).mean(axis=1) * (b * b).mean(axis=1)) + 1e-9)
        out[i] = acc / len(vecs)
    return out


def reprojection_score(image, lf, *, m_range=None, n_patch: int = 24, radius: float = 0.25,
                       match_radius: float = 0.15, depth_weight: float = 0.0,
                       step: float = 1.0, footprint: bool = True) -> float:
    """Raw-referenced score of an extraction of ``lf`` (module docstring): higher is better, at most 1.

    Parameters
    ----------
    image : (H, W[, 3]) array
        The extraction, covering the X extent of the complete micro-images
        (``lf.extent``), as ``holo2d.api.render`` gives it (any height, the
        extent's aspect; before output conditioning to another aspect).
    lf : holo2d.camera.LightField
        The raw's 4D view (``holo2d.api.prepare(raw, camera)``).
    m_range : (float, float), optional
        The patch sizes to try (default ``0.08`` to ``0.5`` pitch, at least 2
        samples).
    n_patch : int
        Candidate patch sizes, geometrically spaced over ``m_range``.
    radius : float
        Radius of the compared disc of each micro-image, in pitches.
    match_radius : float
        Radius of the discs the neighbouring micro-images are matched with
        (:func:`_raw_consistency`), in pitches.
    depth_weight : float
        0 (default): each micro-image's patch size is the one its neighbours
        agree on best, from the raw alone, so that an extraction cannot
        choose the size that suits it (one assembled from patches of one size
        would otherwise match every micro-image's centre at that size);
        ``w > 0``: the size maximising that agreement plus ``w`` times the
        extraction's correlation.
    step : float
        Spacing of the compared samples, in sensor pixels.
    footprint : bool
        Low-pass the extraction, before it is sampled at patch size ``M``,
        by the footprint of one sensor pixel in the X plane: a box of ``mu /
        M`` X pixels, a Gaussian of ``0.29 mu / M`` (``1 / sqrt(12)`` of the
        width).  Point sampling a sharp extraction would alias where the
        sensor averages, and a blurred one would predict the raw better.

    Returns
    -------
    float
        The contrast-weighted mean over the micro-images of the normalised
        cross-correlation between the micro-image and the extraction
        re-projected at its patch size.

    Notes
    -----
    The mapping is SPEC §3's (thesis §4.2.2.3, Eq. 20): sample ``c_k + d``
    sees ``X = c_k + q d mu / M``; the extraction's pixel ``(i, j)`` of an
    ``h x w`` image covers the extent scaled by ``(w / W_X, h / H_X)``
    (thesis Eq. 22).  Settings chosen on the development scenes of
    ``tools/train_hiq.py`` (docs/metrics.md).
    """
    e = _gray(check_image(image))
    raw = _gray(lf.image)
    cam = lf.camera
    x0, y0, x1, y1 = lf.extent
    h, w = e.shape
    pitch = cam.pitch_x
    if m_range is None:
        m_range = (max(2.0, 0.08 * pitch), 0.5 * pitch)
    lo, hi = (float(v) for v in m_range)
    if not (0 < lo <= hi):
        raise InputError(f"m_range must be (low, high) with 0 < low <= high, got {m_range!r}")
    ms = np.geomspace(lo, hi, max(1, int(n_patch))) if hi > lo else np.array([lo])
    r = float(radius) * pitch
    c = lf.centres.reshape(-1, 2)
    # the raw's own pixels (centres at i + 0.5) within r of each centre: no interpolation
    n_r = int(math.ceil(r)) + 1
    g = np.arange(-n_r, n_r + 1, dtype=np.float64)
    gx, gy = (v.ravel() for v in np.meshgrid(g, g))
    bx, by = np.floor(c[:, :1]) + 0.5, np.floor(c[:, 1:]) + 0.5
    dx, dy = bx + gx[None] - c[:, :1], by + gy[None] - c[:, 1:]
    inside = (dx ** 2 + dy ** 2 <= r * r).astype(np.float64)
    n_in = inside.sum(axis=1)
    hh, ww = raw.shape
    rows = np.clip((by + gy[None] - 0.5).astype(np.int64), 0, hh - 1)
    cols = np.clip((bx + gx[None] - 0.5).astype(np.int64), 0, ww - 1)
    obs = raw[rows, cols]

    def centred(a):
        return (a - (a * inside).sum(axis=1, keepdims=True) / n_in[:, None]) * inside

    obs = centred(obs)
    contrast = np.sqrt((obs ** 2).sum(axis=1) / n_in)
    if contrast.sum() <= 0:
        raise InputError("the raw's micro-images are flat: the re-projection score needs "
                         "image structure; check the camera and the raw")
    obs = obs / (contrast[:, None] + 1e-9)
    q = -1.0 if cam.inverted else 1.0
    mux, muy = cam.mu
    agree = _raw_consistency(raw, cam, c, ms, match_radius * pitch, step, q)
    best = np.full(len(c), -1.0)
    joint = np.full(len(c), -np.inf)
    for i, m in enumerate(ms):
        em = e
        if footprint:
            sig = (0.29 * muy / m * h / (y1 - y0), 0.29 * mux / m * w / (x1 - x0))
            if max(sig) > 0.3:
                em = ndimage.gaussian_filter(e, sig, mode="nearest")
        col = (c[:, :1] + q * dx * mux / m - x0) * w / (x1 - x0) - 0.5
        row = (c[:, 1:] + q * dy * muy / m - y0) * h / (y1 - y0) - 0.5
        pred = centred(ndimage.map_coordinates(em, [row, col], order=1, mode="nearest"))
        ncc = (pred * obs).sum(axis=1) / n_in / (np.sqrt((pred ** 2).sum(axis=1) / n_in) + 1e-9)
        j = agree[i] + depth_weight * ncc
        take = j > joint
        joint = np.where(take, j, joint)
        best = np.where(take, ncc, best)
    return float(np.sum(best * contrast) / contrast.sum())
