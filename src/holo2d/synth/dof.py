"""Ground truth for depth of field (SPEC §3 last bullet, §4; thesis §7.2.1).

A lens focused at patch size ``M_f`` with aperture ``A`` spreads a point of
patch size ``M`` into a disc of diameter ``A * |M - M_f|`` X-plane samples.
The ground truth composites the scene's true layers, each seen at the PoV
(``T_i(X + pov * mu / M_i)`` with its coverage, SPEC §4), each blurred by its
own disc (:func:`holo2d.render.dof.disc_blur`), back to front with the "over"
operator: ``out = B(c a) + (1 - B(a)) out``.  Where a layer hides another,
the hidden layer's true texture is used: the reference knows what a
rendering from the all-in-focus image has to guess.

A layer of continuous depth is cut into slices of ``M`` narrow enough that
the disc's diameter varies by at most :data:`SLICE` samples inside one; a
surface does not occlude itself, so its slices' blurs add up (each point
spread over its own disc: ``P = sum B(c a_s)``, ``A = sum B(a_s)``) and the
layer goes over what lies behind with colour ``P / A`` and opacity
``min(A, 1)`` (for one slice, the "over" above).
Beyond the extent of the complete micro-images the image repeats its edge
(the blur's border rule, the same for the rendering it is compared with).
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.synth.layers import Scene
from holo2d.synth.render import _boxes, _composite_box, _out_size, _pov, area_average, extent

__all__ = ["dof_ground_truth", "SLICE"]

#: largest spread of the disc's diameter (X samples) inside one slice of a continuous layer
SLICE = 0.25


def _slices(m: np.ndarray, alpha: np.ndarray, focus: float, aperture: float):
    """``(mask, M)`` slices of one layer, back (smaller M) first."""
    vals = m[alpha]
    lo, hi = float(vals.min()), float(vals.max())
    n = max(1, int(math.ceil(aperture * (hi - lo) / SLICE)))
    if n == 1:
        return [(alpha, float(vals.mean()))]
    edges = np.linspace(lo, hi, n + 1)
    idx = np.clip(np.searchsorted(edges, m, side="right") - 1, 0, n - 1)
    out = []
    for j in range(n):
        sel = alpha & (idx == j)
        if sel.any():
            out.append((sel, float(m[sel].mean())))
    return out


def dof_ground_truth(scene: Scene, camera: Camera, shape, focus: float, aperture: float,
                     pov=(0, 0), out_height: int | None = None) -> np.ndarray:
    """The depth-of-field ground truth of a synthetic scene (module docstring).

    Parameters
    ----------
    scene, camera, shape, pov, out_height
        As for :func:`holo2d.synth.ground_truth`.
    focus : float
        The patch size in focus, ``M_f``.
    aperture : float
        ``A``; 0 gives :func:`holo2d.synth.ground_truth`'s image.

    Returns
    -------
    (h, w[, 3]) float32 array

    Examples
    --------
    >>> from holo2d.synth import SCENES, ground_truth
    >>> scene = SCENES["plane"]((144, 144), 36.0)
    >>> cam = Camera(pitch_x=36)
    >>> m = scene.layers[0].patch_size
    >>> sharp = dof_ground_truth(scene, cam, (144, 144), focus=m, aperture=3.0)
    >>> bool(np.array_equal(sharp, ground_truth(scene, cam, (144, 144))))
    True
    """
    from holo2d.render.dof import disc_blur

    pov = _pov(pov)
    focus, aperture = float(focus), float(aperture)
    if not (math.isfinite(focus) and math.isfinite(aperture) and aperture >= 0):
        raise InputError(f"focus must be finite and aperture >= 0, got {focus!r}, {aperture!r}")
    ext = extent(camera, shape)
    box, inner = _boxes(ext)
    nc = scene.channels
    out = np.zeros((box[3], box[2], nc), np.float64)
    for layer in reversed(scene.layers):            # back to front
        vals, m, lab = _composite_box(Scene((layer,)), camera, box, pov)
        alpha = lab == 0
        if not alpha.any():
            continue
        total = np.zeros((box[3], box[2], nc + 1), np.float64)
        for mask, m_slice in _slices(m, alpha, focus, aperture):
            d = aperture * abs(m_slice - focus)
            a = mask.astype(np.float32)
            planes = np.concatenate([vals * a[..., None], a[..., None]], axis=-1)
            total += disc_blur(planes, d)
        cover = total[..., nc:]
        opacity = np.minimum(cover, 1.0)
        out = opacity * total[..., :nc] / np.maximum(cover, 1e-12) + (1.0 - opacity) * out
    out = out.astype(np.float32)
    if out_height is None:
        out = out[inner]
    else:
        out = area_average(out, box[:2], ext, _out_size(ext, out_height))
    out = np.clip(out, 0.0, 1.0)
    return out[..., 0] if nc == 1 else out
