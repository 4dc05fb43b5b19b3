"""The lens aperture: radius of the lit disc of each micro-image and its vignetting profile.

Circular micro-lens apertures leave dark gaps between the micro-images; the
lit disc ends where the lens ends.  Both are read on the *mean micro-image*:
the raw (or white image) around up to ``_APERTURE_CELLS`` complete
micro-images, every pixel binned by its exact distance from its
micro-image's centre (no interpolation; the content of the scene averages
out).  The radial profile ``I(r)`` is flat or falls slowly inside the disc
(vignetting) and drops sharply at its rim to the dark level of the gap.

The keys are those of :class:`holo2d.camera.Camera` (docs/conventions.md):
``aperture_radius`` (px, where the profile crosses half-way from the
brightest ring to the gap) and ``vignetting`` (the gain relative to the
brightest ring at ``rho = r / aperture_radius = i / (n - 1)``).  A raw whose
micro-images fill their cells (no dark gap, or only the slow fall of
vignetting into the corners) gets no aperture model (``None``, ``()``).
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate._params import _APERTURE_CELLS, _GAP_BLUR, _GAP_DARK, _GAP_EDGE, _PROFILE_POINTS
from holo2d.calibrate.lattice import _directions, _lattice
from holo2d.aperture import mean_micro_image, radial_profile
from holo2d.camera import Camera, light_field


def mean_profile(image: np.ndarray, camera: Camera, step: float = 0.5, cells: int = _APERTURE_CELLS):
    """Radial profile of the mean micro-image: ``(r, I(r), inscribed)``.

    ``image`` is the pre-processed raw (offsets of ``camera`` refer to it;
    gray or RGB).  The mean micro-image of :func:`holo2d.aperture.mean_micro_image`
    over the complete micro-images of a central window holding about
    ``cells`` of them, in rings of ``step`` (:func:`holo2d.aperture.radial_profile`);
    ``r`` are the ring centres out to the inscribed radius of the cell (half
    the nearest-neighbour distance) or, on square grids, to the corners of
    the cell.
    """
    h, w = image.shape[:2]
    area = abs(float(np.linalg.det(_lattice(camera.pitch_x, camera.pitch_y, 0.0, camera.grid))))
    f = min(1.0, math.sqrt(cells * area / (h * w)))
    ch, cw = min(h, max(int(h * f), int(3 * camera.pitch_y) + 2)), min(w, max(int(w * f), int(3 * camera.pitch_x) + 2))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    cam = camera.replace(offset_x=camera.offset_x - x0, offset_y=camera.offset_y - y0, crop=(0, 0, 0, 0),
                         aperture_radius=None, vignetting=())
    window = image[y0:y0 + ch, x0:x0 + cw]
    if window.ndim == 3:
        window = window.mean(axis=2)
    prof = radial_profile(mean_micro_image(light_field(window.astype(np.float32), cam)), step)
    A = _lattice(camera.pitch_x, camera.pitch_y, camera.rotation, camera.grid)
    inscribed = 0.5 * min(float(np.linalg.norm(v)) for v in _directions(A, camera.grid))
    r = (np.arange(prof.size) + 0.5) * step
    keep = np.isfinite(prof) & ((r <= inscribed) | (camera.grid == "square"))
    return r[keep], prof[keep], inscribed


def aperture_model(image: np.ndarray, camera: Camera, points: int = _PROFILE_POINTS):
    """The lens-aperture model of a camera, measured on ``image``.

    Returns ``(aperture_radius or None, vignetting, info)``.  A dark gap is
    found where the mean micro-image (:func:`mean_profile`) falls below
    ``_GAP_DARK`` of its brightest ring before the cell boundary, within a
    rim of at most ``_GAP_EDGE`` of the inscribed radius or ``_GAP_BLUR`` px
    (20 to 80 % of the drop): a lens edge, not the slow fall of vignetting.  The radius is
    where the profile crosses half-way between the brightest ring and the
    dark level; the profile is sampled at ``rho = i / (points - 1)`` of it,
    inside the rim's blur, relative to the brightest ring.
    """
    r, prof, inscribed = mean_profile(image, camera)
    info = {"radius": None}
    if len(prof) < 6:
        return None, (), dict(info, reason="too few samples")
    top = float(prof.max())
    i_top = int(np.argmax(prof))
    dark = float(prof[i_top:].min())
    info.update(gap=round(dark / top, 3) if top > 0 else None, inscribed=round(inscribed, 3))
    if top <= 0 or dark > _GAP_DARK * top:
        return None, (), dict(info, reason="no dark gap")
    # the rim: the steepest fall after the brightest ring (vignetting lowers the lit
    # level there, so a half-way level would sit inside the rim)
    fall = -np.gradient(prof, r)
    fall[:i_top] = -np.inf
    j = int(np.argmax(fall))
    d = 0.0
    if 0 < j < len(fall) - 1 and np.isfinite(fall[j - 1]):
        den = fall[j - 1] - 2 * fall[j] + fall[j + 1]
        d = float(np.clip(0.5 * (fall[j - 1] - fall[j + 1]) / den, -0.5, 0.5)) if den < 0 else 0.0
    radius = float(r[j] + d * (r[1] - r[0]))
    lit = float(np.interp(radius - 2.0, r, prof))
    if dark > _GAP_DARK * lit:
        return None, (), dict(info, reason="no dark gap at the rim")

    def crossing(f):
        """First radius beyond 2 px inside the rim where the profile falls below f of the drop."""
        level = dark + f * (lit - dark)
        below = np.flatnonzero((r >= radius - 2.0) & (prof < level))
        if not len(below):
            return inscribed
        k = int(below[0])
        if k == 0:
            return float(r[0])
        a, b = prof[k - 1], prof[k]
        return float(r[k - 1] + (a - level) / (a - b) * (r[k] - r[k - 1]))

    r80, r20 = crossing(0.8), crossing(0.2)
    info.update(edge_width=round(r20 - r80, 3))
    if r20 - r80 > max(_GAP_EDGE * inscribed, _GAP_BLUR):
        return None, (), dict(info, reason="a slow fall (vignetting), no lens rim")
    inner = max(r[0], r80 - 0.5)
    rho = np.linspace(0.0, 1.0, points)
    gains = np.interp(np.minimum(rho * radius, inner), r, prof) / top
    gains = np.clip(gains, 0.01, 1.0)
    info.update(radius=round(radius, 3), profile=[round(float(g), 3) for g in gains])
    return float(radius), tuple(round(float(g), 4) for g in gains), info
