"""The detected lattice made exact over the whole image: the lattice fit's use in the calibration.

The refinement (:mod:`holo2d.calibrate.refine`) reads the lens harmonics on
one window; a pitch error of a few thousandths of a pixel there adds up to
tenths of a pixel across a raw of 100-190 columns.  :func:`_exact` fits the
lattice over tiles spread from corner to corner
(:func:`holo2d.calibrate.fit.fit_lattice`) and decides what of it to keep
(docs/calibration.md, "The lattice fit").
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate._params import (_DISAGREE_PX, _FIT_CELLS, _FIT_COHERENT, _FIT_MOVE,
                                      _FIT_OFFSET)
from holo2d.calibrate.lattice import _camera_params, _lattice
from holo2d.camera import Camera


def _cells(px: float, py: float, shape) -> float:
    """Micro-images across the shorter side of an image of ``shape`` (pitches ``px``, ``py``)."""
    return min(shape[0] / py, shape[1] / px)


def _fit_follows(cand: dict, lens: bool, shape) -> bool:
    """Whether :func:`_exact` will fit the lattice of candidate ``cand`` over the image."""
    px, py, _ = _camera_params(cand["A1" if lens else "As"] * cand["b"], cand["grid"])
    return _cells(px, py, shape) >= _FIT_CELLS


def _exact(src, cam: Camera, prior: dict, diag: dict) -> Camera:
    """The detected lattice made exact by :func:`holo2d.calibrate.fit.fit_lattice` over the
    whole image, where it holds :data:`_FIT_CELLS` micro-images or more across: there a pitch
    error of the refinement (0.004-0.007 px on 6000 x 3996 and 7200 x 5400 raws) adds up to
    tenths of a pixel from one end to the other.

    What is not given of pitch and rotation is fitted from the drift of the lens harmonics'
    phases from tile to tile, at full resolution (one pitch unless the refinement measured
    two), and the offset, where not given, is the fit's centre: of the four points its phases
    allow (modulo half the lattice), the one nearest the detected offset (which of them is the
    centre is the detection's to say: :func:`_on_the_discs`, the boundaries; the fit places it
    to a small fraction of a pixel).  The fit is kept
    where its tiles' phases agree (coherence of at least :data:`_FIT_COHERENT`) and it moves
    the lattice by less than :data:`_FIT_MOVE` (relative) and the centre by less than
    :data:`_FIT_OFFSET` of the pitch; ``diagnostics["fit"]`` says what it found.  On fewer
    micro-images the refinement's single window over the image and the tiles of a few
    micro-images each are of like precision, with independent errors (1 Mpx raws of slanted
    strips and of circular hexagonal micro-images, 22-31 micro-images high: pitch errors of
    0.0003-0.004 px and 0.0001-0.0035 px), and the mean of the two lattices is taken, through
    the fit's centre nearest the middle of the image; where they put some corner's centre more
    than :data:`_DISAGREE_PX` apart (``diagnostics["fit"]["disagree_px"]``), the refined
    lattice stays and the confidence is at most :data:`_DISAGREE_CONFIDENCE`.
    """
    from holo2d.calibrate.fit import fit_lattice, half_lattice_points
    h, w = src.shape[:2]
    cells = _cells(cam.pitch_x, cam.pitch_y, (h, w))
    k = math.sqrt(3) / 2 if cam.grid == "hex" else 1.0
    if "pitch_x" in prior:
        mode = "held" if "rotation" in prior else "rotation"
    elif "rotation" in prior:
        mode = "pitch"
    else:
        mode = "regular" if abs(cam.pitch_y / (k * cam.pitch_x) - 1.0) < 1e-6 else "free"
    r = fit_lattice(src, cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid, lattice=mode)
    info = {"mode": mode, "cells": round(cells, 1), "coherence": round(r["coherence"], 4),
            "sign_margin": round(r["sign_margin"], 3),
            "pitch_x": round(r["pitch_x"], 5), "pitch_y": round(r["pitch_y"], 5),
            "rotation": round(r["rotation"], 5), "tiles": r["tiles"], "block": r["block"]}
    diag["fit"] = info
    moved = max(abs(r["pitch_x"] / cam.pitch_x - 1.0), abs(r["pitch_y"] / cam.pitch_y - 1.0),
                abs(math.radians(r["rotation"] - cam.rotation)))
    if r["coherence"] < _FIT_COHERENT or moved > _FIT_MOVE:
        info["used"] = False
        return cam
    info["used"] = True
    fitted = cam.replace(pitch_x=r["pitch_x"], pitch_y=r["pitch_y"], rotation=r["rotation"])
    if "offset_x" in prior:
        return fitted
    pts = half_lattice_points(r, cam.grid)
    A = _lattice(fitted.pitch_x, fitted.pitch_y, fitted.rotation, fitted.grid)
    here = np.array([cam.offset_x, cam.offset_y])

    def dist(p):
        d = np.linalg.solve(A, p - here)
        return float(np.linalg.norm(A @ (d - np.round(d))))
    near = min(range(len(pts)), key=lambda i: dist(pts[i]))
    info["moved_px"] = round(dist(pts[near]), 3)
    info["signs_agree"] = near == 0
    if dist(pts[near]) > _FIT_OFFSET * min(cam.pitch_x, cam.pitch_y):
        # no point the phases allow is near the detected centre: they do not show the lens
        # centres (content over the lens structure); the detected lattice stays
        info["used"] = False
        return cam
    fitted = fitted.replace(offset_x=float(pts[near][0]), offset_y=float(pts[near][1]))
    if cells >= _FIT_CELLS:
        return fitted
    # fewer micro-images: the mean of the two lattices, through the fit's lens centre nearest
    # the middle of the image (where the fit places it best); how far apart the two put the
    # centres at the corners caps the confidence (:func:`_confidence` of :func:`calibrate`)
    Ad = _lattice(cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid)

    def point(A, o, q):
        """The lattice point of basis A through o nearest q, and its index."""
        n = np.round(np.linalg.solve(A, np.asarray(q, float) - o))
        return o + A @ n, n
    mid, _ = point(A, np.array([fitted.offset_x, fitted.offset_y]), (w / 2, h / 2))
    mid_d, _ = point(Ad, here, mid)
    spread = 0.0
    for q in ((0, 0), (w, 0), (0, h), (w, h)):
        pf, n = point(A, mid, q)
        spread = max(spread, float(np.linalg.norm(pf - (mid_d + Ad @ n))))
    info["disagree_px"] = round(spread, 3)
    if spread > _DISAGREE_PX:
        # one of them is off by a tenth of a pixel or more somewhere: the refined lattice stays
        # (on 24 micro-images across the fit's rotation was 0.04 degrees off on some raws)
        info["used"] = False
        return cam
    info["used"] = "mean with the refinement"
    return cam.replace(pitch_x=0.5 * (cam.pitch_x + fitted.pitch_x), pitch_y=0.5 * (cam.pitch_y + fitted.pitch_y),
                       rotation=0.5 * (cam.rotation + fitted.rotation), offset_x=float(mid[0]),
                       offset_y=float(mid[1]))


def _fit_confidence(fit: dict) -> float:
    """The confidence of an offset fit: how alike the tiles' phases are and how well the known
    signs fit the centre (0 at a coherence of :data:`_FIT_COHERENT` - 0.1, 1 from 0.1 above it;
    1 from a sign margin of 0.5)."""
    coh = float(np.clip((fit["coherence"] - _FIT_COHERENT + 0.1) / 0.2, 0.0, 1.0))
    sign = float(np.clip(fit["sign_margin"] / 0.5, 0.0, 1.0))
    return coh * sign


def centre_error(found: Camera, true: Camera, shape) -> float:
    """The largest distance (px), over ``true``'s micro-image centres from corner to corner, to
    the nearest centre of ``found``'s lattice: how far a calibration puts any micro-image.

    Both cameras may carry a crop; ``found``'s is folded into its offset, so that the two are
    compared on the raw of ``shape`` (that of ``true``'s pre-processed image).

    Examples
    --------
    >>> true = Camera(pitch_x=30, offset_x=15, offset_y=15)
    >>> round(centre_error(true.replace(offset_x=15.2), true, (300, 300)), 3)
    0.2
    """
    f = found.replace(crop=(0, 0, 0, 0), offset_x=found.offset_x + found.crop[2],
                      offset_y=found.offset_y + found.crop[0])
    tc = true.centres(shape).reshape(-1, 2)
    t = math.radians(f.rotation)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    A = R @ np.array([[f.pitch_x, f.pitch_x / 2 if f.grid == "hex" else 0.0], [0.0, f.pitch_y]])
    d = tc - np.array([f.offset_x, f.offset_y])
    n = np.round(np.linalg.solve(A, d.T)).T
    return float(np.max(np.hypot(*(d - (A @ n.T).T).T)))
