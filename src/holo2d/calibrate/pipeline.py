"""The calibration pipeline: :func:`calibrate` runs the stages in order.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.calibrate._params import MIN_SIDE, _ALT_ROTATION, _PEAK_MIN
from holo2d.calibrate.candidates import _candidate, _central, _dominant_lattice, _ranked
from holo2d.calibrate.confidence import _confidence
from holo2d.calibrate.inversion import _neighbour_shift
from holo2d.calibrate.lattice import _camera_params, _grid_angle
from holo2d.calibrate.offset import _centre, _offset
from holo2d.calibrate.refine import _refined
from holo2d.calibrate.spectra import _block_gray, _log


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
