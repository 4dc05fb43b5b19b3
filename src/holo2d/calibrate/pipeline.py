"""The calibration pipeline: :func:`calibrate` runs the stages in order.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.calibrate._params import (_GAP_DARK, MIN_SIDE, _ALT_ROTATION, _CONTRADICTED, _PEAK_MIN,
                                      _RIVAL_CLOSE, _CONTRADICTED_CONFIDENCE, _DISAGREE_CONFIDENCE, _DISAGREE_PX,
                                      _FIT_CHECK)
from holo2d.calibrate.aperture import aperture_model
from holo2d.calibrate.exact import _exact, _fit_confidence, _fit_follows
from holo2d.calibrate.lattice import _camera_params, _canonical, _directions, _grid_angle, _lattice, _recip

#: the detection stages, imported on first use (a given lattice needs none of them, nor the
#: spectral libraries they import); module attributes, so that tests can replace them
_STAGES = {"_candidate": "candidates", "_central": "candidates", "_dominant_lattice": "candidates",
           "_ranked": "candidates", "_ambiguity": "confidence", "_coarser_rival": "confidence",
           "_confidence": "confidence", "_family_factor": "confidence", "_rivals": "confidence",
           "_neighbour_shift": "inversion", "_centre": "offset", "_offset": "offset",
           "_refined": "refine", "_block_gray": "spectra", "_log": "spectra"}


def _load_stages() -> None:
    import importlib
    g = globals()
    for name, mod in _STAGES.items():
        if name not in g:
            g[name] = getattr(importlib.import_module("holo2d.calibrate." + mod), name)


def __getattr__(name):
    if name in _STAGES:
        _load_stages()
        return globals()[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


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
        """The SPEC §2 camera keys plus ``confidence`` (``holo2d calibrate --json``), and
        ``lens_types`` (``[]`` for one type) with ``lens_types_confidence``."""
        d = self.camera.to_dict()
        d["confidence"] = round(float(self.confidence), 4)
        if "lens_types" in self.diagnostics:   # the lens types, none for a one-type raw
            d["lens_types"] = d.get("lens_types", [])
            d["lens_types_confidence"] = round(float(self.diagnostics["lens_types"]["confidence"]), 4)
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


#: the camera keys a user can give as a prior (:func:`calibrate`'s ``given``)
GIVEN_KEYS = ("pitch_x", "pitch_y", "offset_x", "offset_y", "rotation", "grid", "inverted", "crop",
              "rotate180", "aperture_radius", "vignetting", "lens_types")


def _given(given) -> dict:
    """The prior as a dict of camera keys (``pitch`` means both pitches), checked."""
    if given is None:
        return {}
    if isinstance(given, Camera):
        return given.to_dict()
    d = {k: v for k, v in dict(given).items() if v is not None}
    if "pitch" in d:
        # both pitches on a square grid; on a hexagonal one (given or detected) p_x sqrt(3) / 2
        p = d.pop("pitch")
        d.setdefault("pitch_x", p)
        if d.get("grid") == "square":
            d.setdefault("pitch_y", p)
    d.pop("confidence", None)
    d.pop("lens_types_confidence", None)
    if not d.get("lens_types", True):
        d.pop("lens_types")
    unknown = sorted(set(d) - set(GIVEN_KEYS))
    if unknown:
        raise InputError(f"unknown camera keys {unknown}; expected some of {list(GIVEN_KEYS)}")
    if ("offset_x" in d) != ("offset_y" in d):
        raise InputError("give both offset_x and offset_y (--offset X,Y), or neither")
    if "pitch_y" in d and "pitch_x" not in d:
        raise InputError("pitch_y needs pitch_x too (--pitch-x); or give --pitch")
    # the values are checked as the camera checks them
    Camera(pitch_x=d.get("pitch_x", 10.0), pitch_y=d.get("pitch_y"), rotation=d.get("rotation", 0.0),
           grid=d.get("grid", "square"), crop=d.get("crop", (0, 0, 0, 0)),
           aperture_radius=d.get("aperture_radius"), vignetting=d.get("vignetting", ()))
    return d


def calibrate(image, white=None, given=None) -> Calibration:
    """Detect the micro-lens grid of a raw holoscopic image.

    Parameters
    ----------
    image : (H, W[, 3]) array
        The raw image (any real dtype; float images in [0, 1] as SPEC §1).
    white : (H, W[, 3]) array, optional
        A white / flat-field image of the same camera: the lens grid is then
        measured on it (its vignetting shows every micro-image) and only the
        inversion on ``image``.
    given : dict or Camera, optional
        What is known of the camera (a prior): any of :data:`GIVEN_KEYS`
        (``pitch`` for both pitches).  Given keys are held fixed and the
        others detected: with a pitch alone, the offset, rotation, grid,
        inversion and aperture are still measured (with the pitch fixed, the
        rotation refined and the offset read on the boundaries of that
        lattice).  A given ``crop`` / ``rotate180`` is applied first and the
        offset refers to that image, as in SPEC §2.

    Returns
    -------
    Calibration
        ``camera`` (``crop`` = window of complete micro-images, offset in the
        cropped image), ``confidence`` in [0, 1] and ``diagnostics``
        (``given`` and ``detected`` list the keys).

    Raises
    ------
    InputError
        The image is too small, constant, or shows no micro-lens grid; or
        the grid is ambiguous (two lattices explain the image about as well:
        the message names both and the option that chooses one).

    Notes
    -----
    See the package docstring for the method and the trap of the content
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
    prior = _given(given)
    a = _check(image)
    src = a
    if white is not None:
        src = _check(white, "white image")
        if src.shape[:2] != a.shape[:2]:
            raise InputError(f"white image is {src.shape[1]}x{src.shape[0]} px but the raw image is "
                             f"{a.shape[1]}x{a.shape[0]} px; give the white image of the same camera")
    raw_shape = a.shape[:2]
    if prior.get("crop") or prior.get("rotate180"):
        from holo2d.preprocess import crop as crop_image
        from holo2d.preprocess import rotate180 as rotate_image
        window = tuple(prior.get("crop", (0, 0, 0, 0)))

        def pre(x):
            x = crop_image(x, window)
            return rotate_image(x) if prior.get("rotate180") else x
        a = _check(pre(a))
        src = a if white is None else _check(pre(src), "white image")
    h, w = a.shape[:2]
    diag: dict = {"shape": [h, w], "given": sorted(prior)}
    # NaN, infinity and constant images are refused on a sparse sample (cheap);
    # the block-averaged image below sees every pixel again
    sample = src[::max(1, h // 512), ::max(1, w // 512)]
    sample = (sample if sample.ndim == 2 else sample.mean(axis=2)).astype(np.float64)
    if not np.isfinite(sample).all():
        raise InputError("image contains NaN or infinite values; replace them before calibration")
    if float(sample.max() - sample.min()) <= 1e-6 * max(1.0, float(np.abs(sample).max())):
        raise InputError("the image is constant: it shows no micro-lens structure to calibrate from")

    if {"pitch_x", "rotation", "grid"} <= set(prior):
        # the lattice is given: nothing of it is re-detected, the offset (where missing) is one
        # fit of the tiles' phases at that lattice
        return _on_the_given_lattice(image, a, src, prior, raw_shape, diag, t_start)
    _load_stages()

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
    if "grid" in prior:
        families = _of_grid(families, prior["grid"])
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
    if "pitch_x" in prior:
        order = _by_pitch(order, prior["pitch_x"])
    t_refine = 0.0
    for n_try, cand in enumerate(order):
        try:
            if not cand["whole"]:
                k = cand["family"]
                cand = dict(_candidate(src, families[k][0], families[k][1], white is None), family=k,
                            evidence=cand["evidence"], whole=True)
            if "pitch_x" in prior or "rotation" in prior:
                cand = _held(cand, prior, white is None)
            t_r = time.perf_counter()
            coarse = _fit_follows(cand, white is None, (h, w))
            try:
                refined = _refined(src, cand, white is None, coarse)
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
    if "pitch_x" in prior:
        diag["lens_scale"] = dict(diag["lens_scale"], evidence="given pitch")
    t2 = time.perf_counter()
    t_f, switched, before = 0.0, None, None
    while True:
        A2, B2, lines, ell_w, rinfo, bp, sp, (X0, Y0) = refined
        px_s, py_s, rot = _camera_params(A2, grid)
        diag["refine"] = {"block": bp, "directions": rinfo}
        # the prior holds: the given pitch and rotation replace the refined ones
        if "pitch_x" in prior:
            px_s = prior["pitch_x"] / bp
            py_s = prior.get("pitch_y", prior["pitch_x"] * (math.sqrt(3) / 2 if grid == "hex" else 1.0)) / bp
        rot = float(prior.get("rotation", rot))
        B2 = _recip(_lattice(px_s, py_s, rot, grid))
        t_r = time.perf_counter()
        family = _rivals(lines, ell_w, _recip(B2), grid)
        t_f += time.perf_counter() - t_r
        if isinstance(before, tuple):
            # refined, the coarser lattice must show about what it promised; else the finer
            # one stays (a content coincidence)
            if family["support"] >= _RIVAL_CLOSE * before[2]:
                break
            refined, cand, switched, before = before[0], before[3], None, "reverted"
            continue
        up = _coarser_rival(family) if "pitch_x" not in prior and before is None else None
        # a turned one only where its cells show dark gaps (where a lens ends): a superstructure
        # of the lenses (the three lens types of a multi-focus array, a sqrt(3) lattice turned
        # by 30 degrees) holds the grid too; twice the lattice (odd harmonics) has none
        if up is not None and up[1] and not _gaps_on(src, sp, up[2], grid, bp, (X0, Y0)):
            up = None
        if up is None:
            break
        # a coarser lattice holding this one shows the harmonics this one lacks: it is the
        # lens grid (this one its second shell, or half of it); refined once more
        key = "A1" if white is None else "As"
        moved = dict(cand, **{key: _canonical(up[2] * bp / cand["b"], grid)})
        t_r = time.perf_counter()
        try:
            again = _refined(src, moved, white is None, _fit_follows(moved, white is None, (h, w)))
        except InputError:
            again = None
        finally:
            t_refine += time.perf_counter() - t_r
        if again is None:
            before = "reverted"
            break
        switched = [round(up[0], 4), up[1], round(_camera_params(up[2], grid)[0] * bp, 3)]
        before = (refined, family, up[3], cand)
        refined, cand = again, moved
    t_r = time.perf_counter()
    diag["family"] = {"support": round(family["support"], 2), "factor": round(_family_factor(family), 3),
                      "switched_to": switched, "reverted": before == "reverted",
                      "rivals": [[round(f, 4), turn, round(_camera_params(R, grid)[0] * bp, 3), round(s, 2),
                                  round(ar, 3), dec, holds] for f, turn, R, s, ar, dec, holds in family["rivals"]]}
    rival = _ambiguity(family) if "pitch_x" not in prior else None
    if rival is not None:
        raise InputError(_ambiguous_message(px_s * bp, grid, rival, bp))
    best = max((r for r in family["rivals"] if r[5]), key=lambda r: r[3], default=None)
    if best is not None:
        diag["family"]["alternative"] = _alternative(best, grid, bp)
    t_f += time.perf_counter() - t_r
    diag["seconds_rivals"] = round(t_f, 3)

    # ---- 5. offset: boundaries (cut lines) or bright centres (intensity)
    if "offset_x" in prior:
        c = np.array([prior["offset_x"], prior["offset_y"]], float)
        diag["offset_from"] = "given"
    else:
        c_s, used = _offset(lines, ell_w, B2, grid, prefer_intensity=white is not None)
        diag["offset_from"] = used
        if c_s is None:
            c_s = _centre(_log(sp), B2, 0.0)
            diag["offset_from"] = "intensity fundamental"
        c = c_s * bp + np.array([X0, Y0], float)
    cam = Camera(pitch_x=px_s * bp, pitch_y=py_s * bp, offset_x=float(c[0]), offset_y=float(c[1]),
                 rotation=rot, grid=grid)
    t_x = time.perf_counter()
    cam = _exact(src, cam, prior, diag)
    t_exact = time.perf_counter() - t_x
    k0, l0, _, _ = cam.complete_range((h, w))
    ox, oy = cam.centre(k0, l0)
    cam = cam.replace(offset_x=ox, offset_y=oy)
    aperture, t_ap0 = None, 0.0
    if "aperture_radius" not in prior:
        t_a = time.perf_counter()
        cam, aperture = _on_the_discs(src, cam, moveable="offset_x" not in prior)
        t_ap0 = time.perf_counter() - t_a
    t3 = time.perf_counter()

    # ---- 6. inversion from the disparity between neighbours
    shifts = _neighbour_shift(a, cam)
    m_est = float(np.mean([sft for sft, _ in shifts]))
    cam = cam.replace(inverted=bool(prior.get("inverted", m_est > 0)))
    diag["disparity"] = {"M": round(abs(m_est), 3), "per_direction": [[round(x, 3), round(y, 3)] for x, y in shifts]}
    content = max(px_d, py_d) if grid == "square" else px_d
    diag["content_repeat_vs_pitch"] = round(content / cam.pitch_x, 4)

    # ---- the lens aperture (the white image where given); 7. crop window of complete micro-images
    cam = _aperture_and_window(cam, prior, raw_shape, diag, lambda: aperture)
    t4 = time.perf_counter()
    diag["seconds"] = {"lattice": round(t2 - t_start - t_refine, 3), "candidates": len(tried),
                       "refine": round(t3 - t2 + t_refine - t_ap0 - t_exact, 3),
                       "lattice_fit": round(t_exact, 3), "inversion_crop": round(t4 - t3, 3),
                       "aperture": round(t_ap0, 3), "total": round(t4 - t_start, 3)}
    implied = {"pitch_y"} if "pitch_x" in prior else set()      # from the grid
    diag["detected"] = [k for k in ("pitch_x", "pitch_y", "offset_x", "offset_y", "rotation", "grid", "inverted",
                                    "aperture_radius", "vignetting") if k not in prior and k not in implied]
    cam = _lens_type_stage(image, cam, prior, diag, t_start)
    conf = _confidence(diag, shifts)
    if diag["fit"].get("disagree_px", 0.0) > _DISAGREE_PX:
        conf = min(conf, _DISAGREE_CONFIDENCE)
    return Calibration(camera=cam, confidence=conf, diagnostics=diag)


def _aperture_and_window(cam: Camera, prior: dict, raw_shape, diag: dict, measure) -> Camera:
    """The lens aperture, given or ``measure()`` (radius, vignetting profile, diagnostics), and
    the crop window of the complete micro-images (thesis Eq. 7) on the raw of ``raw_shape``."""
    from holo2d.preprocess import complete_window
    if "aperture_radius" in prior:
        cam = cam.replace(aperture_radius=prior["aperture_radius"], vignetting=tuple(prior.get("vignetting", ())))
        diag["aperture"] = {"from": "given"}
    else:
        radius, profile, ainfo = measure()
        cam = cam.replace(aperture_radius=radius, vignetting=profile)
        diag["aperture"] = ainfo
    cam = cam.replace(crop=tuple(prior.get("crop", (0, 0, 0, 0))), rotate180=bool(prior.get("rotate180", False)))
    cam = complete_window(cam, raw_shape)
    up, down, left, right = cam.crop
    diag["micro_images"] = list(cam.complete_range((raw_shape[0] - up - down, raw_shape[1] - left - right))[2:])
    return cam


def _lens_type_stage(image, cam: Camera, prior: dict, diag: dict, t_start: float) -> Camera:
    """The lens types of a multi-focus camera (SPEC §2): given, or from the sub-lattices' sharpness."""
    from holo2d.calibrate.lens_types import with_lens_types
    t_l = time.perf_counter()
    cam, diag["lens_types"] = with_lens_types(image, cam, prior)
    diag["seconds"]["lens_types"] = round(time.perf_counter() - t_l, 3)
    diag["seconds"]["total"] = round(time.perf_counter() - t_start, 3)
    return cam


def _given_pitches(prior: dict, grid: str):
    """Pitch x and y of the prior (``pitch_y`` from the grid where not given)."""
    px = float(prior["pitch_x"])
    return px, float(prior.get("pitch_y", px * (math.sqrt(3) / 2 if grid == "hex" else 1.0)))


def _on_the_given_lattice(image, a, src, prior: dict, raw_shape, diag: dict, t_start: float) -> Calibration:
    """The calibration where pitch, rotation and grid are given: used as they are.

    The offset, where it is not given, is measured by :func:`holo2d.calibrate.fit.fit_lattice`
    at the given lattice (the lens structure of tiles spread corner to corner); the inversion
    and the aperture, where not given, as in the full detection.  Where the tiles' phases do
    line up well (coherence below :data:`_FIT_CHECK`: the lattice drifts by a cycle or more
    across the image) or drift by more than :data:`_CONTRADICTED` (relative), the pitch is
    detected without the given one, and one that differs by more than :data:`_CONTRADICTED`
    is reported (``diagnostics["contradicted"]``, both values; the confidence at most
    :data:`_CONTRADICTED_CONFIDENCE`); the given pitch is still used.  The confidence is the agreement of the tiles' phases and
    of the known signs at the centre (:func:`_fit_confidence`).
    """
    grid = prior["grid"]
    px, py = _given_pitches(prior, grid)
    rot = float(prior["rotation"])
    h, w = a.shape[:2]
    conf = 1.0
    t0 = time.perf_counter()
    if "offset_x" in prior:
        c = (float(prior["offset_x"]), float(prior["offset_y"]))
        diag["offset_from"] = "given"
    else:
        from holo2d.calibrate.fit import fit_lattice
        r = fit_lattice(src, px, py, rot, grid, lattice="held")
        c = r["offset"]
        diag["offset_from"] = "lattice fit"
        diag["fit"] = {k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items() if k != "offset"}
        conf = _fit_confidence(r)
        drift = abs(r["measured"][0] / px - 1.0)
        if r["coherence"] < _FIT_CHECK or drift > _CONTRADICTED:
            # the tiles' phases do not line up: the raw's own pitch, from a detection without it
            rest = {k: v for k, v in prior.items() if k not in ("pitch_x", "pitch_y", "crop", "rotate180")}
            try:
                mp = calibrate(a, given=rest).camera.pitch_x
            except InputError:
                mp = float("nan")
            if not abs(mp / px - 1.0) <= _CONTRADICTED:
                diag["contradicted"] = {"pitch_x": round(px, 4), "measured": round(mp, 4),
                                        "coherence": round(r["coherence"], 3)}
                conf = min(conf, _CONTRADICTED_CONFIDENCE)
    cam = Camera(pitch_x=px, pitch_y=py, offset_x=float(c[0]), offset_y=float(c[1]), rotation=rot, grid=grid)
    k0, l0, _, _ = cam.complete_range((h, w))
    ox, oy = cam.centre(k0, l0)
    cam = cam.replace(offset_x=ox, offset_y=oy)
    t1 = time.perf_counter()
    if "inverted" in prior:
        cam = cam.replace(inverted=bool(prior["inverted"]))
        shifts = None
    else:
        from holo2d.calibrate.inversion import _neighbour_shift as shift
        shifts = globals().get("_neighbour_shift", shift)(a, cam)
        m_est = float(np.mean([sft for sft, _ in shifts]))
        cam = cam.replace(inverted=m_est > 0)
        diag["disparity"] = {"M": round(abs(m_est), 3),
                             "per_direction": [[round(x, 3), round(y, 3)] for x, y in shifts]}
    t2 = time.perf_counter()
    measured = cam
    cam = _aperture_and_window(cam, prior, raw_shape, diag, lambda: aperture_model(src, measured))
    t3 = time.perf_counter()
    diag["seconds"] = {"offset": round(t1 - t0, 3), "inversion": round(t2 - t1, 3),
                       "aperture_crop": round(t3 - t2, 3), "total": round(t3 - t_start, 3)}
    implied = set() if "pitch_y" in prior else {"pitch_y"}
    diag["detected"] = [k for k in ("offset_x", "offset_y", "inverted", "aperture_radius", "vignetting")
                        if k not in prior]
    diag["implied"] = sorted(implied)
    cam = _lens_type_stage(image, cam, prior, diag, t_start)
    return Calibration(camera=cam, confidence=float(conf), diagnostics=diag)


def _of_grid(families, grid: str):
    """The candidate families of a given grid type; the strongest family turned into one
    (its row direction and period) where none is."""
    same = [f for f in families if f[1] == grid]
    if same:
        return same
    A, g0, s = families[0]
    px, _, rot = _camera_params(_canonical(A, g0), g0)
    return [(_lattice(px, px * (math.sqrt(3) / 2 if grid == "hex" else 1.0), rot, grid), grid, s)]


def _by_pitch(order, pitch: float):
    """The candidates, those whose lens lattice is within 3 % of the given pitch first."""
    def off(c):
        p = _camera_params(c["A1"] * c["b"], c["grid"])[0] if "A1" in c else _camera_params(
            c["As"] * c["b"], c["grid"])[0]
        return abs(math.log(p / pitch)) > 0.03
    return sorted(order, key=off)


def _held(cand: dict, prior: dict, lens: bool) -> dict:
    """The candidate with the given pitch (and rotation) as the start of the refinement.

    The direction of the detected lens lattice (or of the dominant lattice of a
    white image) is kept where no rotation is given; a given rotation that
    is not the lattice's own (mod 90 or 60 degrees) is taken as the nearest
    turn of it.
    """
    grid, b = cand["grid"], cand["b"]
    key = "A1" if lens else "As"
    px, py, rot = _camera_params(_canonical(cand[key], grid), grid)
    if "pitch_x" in prior:
        px = prior["pitch_x"] / b
        py = prior.get("pitch_y", prior["pitch_x"] * (math.sqrt(3) / 2 if grid == "hex" else 1.0)) / b
    if "rotation" in prior:
        rot = float(prior["rotation"])
    A = _canonical(_lattice(px, py, rot, grid), grid)
    out = dict(cand, **{key: A})
    if not lens:
        out["Bs"] = _recip(A)
    return out


def _alternative(rival, grid: str, bp: int) -> dict:
    """A rival lattice (:func:`holo2d.calibrate.confidence._rivals`) as camera keys and options."""
    f, turn, R, support = rival[:4]
    px, py, rot = _camera_params(R, grid)
    px, py = px * bp, py * bp
    option = f"--pitch {px:.3f} --grid {grid}" + (f" --rotation {rot:.2f}" if turn else "")
    return {"pitch_x": round(px, 3), "pitch_y": round(py, 3), "rotation": round(rot, 3), "grid": grid,
            "support": round(support, 2), "option": option}


def _ambiguous_message(pitch: float, grid: str, rival, bp: int) -> str:
    """The one line of an ambiguity that the image cannot settle."""
    alt = _alternative(rival, grid, bp)
    return (f"the micro-lens grid is ambiguous: a {grid} grid of pitch {pitch:.3f} px and one of "
            f"{alt['pitch_x']:.3f} px (x {rival[0]:.4g}{', turned %g degrees' % rival[1] if rival[1] else ''}) "
            f"explain the image about as well; choose one with --pitch {pitch:.3f} --grid {grid} "
            f"or {alt['option']}")


def _disc_brightness(gray: np.ndarray, cam: Camera, centre, cells: int = 60) -> float:
    """How much brighter ``gray`` is within half the inscribed radius of the lattice points
    through ``centre`` than on the ring of 0.85-1 times it (the dark gap where the discs are
    centred there)."""
    k = cam.replace(offset_x=float(centre[0]), offset_y=float(centre[1]), crop=(0, 0, 0, 0))
    try:
        c = k.centres(gray.shape[:2]).reshape(-1, 2)
    except InputError:
        return -np.inf
    c = c[::max(1, len(c) // cells)]
    A = _lattice(cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid)
    inscribed = 0.5 * min(float(np.linalg.norm(v)) for v in _directions(A, cam.grid))
    m = int(math.ceil(inscribed))
    step = max(1, int(inscribed / 8))          # about 16 x 16 samples of each cell
    dv, du = np.mgrid[-m:m + 1:step, -m:m + 1:step] + 0.5
    r = np.hypot(du, dv)

    def mean(sel):
        xs = np.clip(np.floor(c[:, 0, None] + du[sel][None, :]).astype(int), 0, gray.shape[1] - 1)
        ys = np.clip(np.floor(c[:, 1, None] + dv[sel][None, :]).astype(int), 0, gray.shape[0] - 1)
        return float(gray[ys, xs].mean())
    return mean(r <= 0.5 * inscribed) - mean((r >= 0.85 * inscribed) & (r <= inscribed))


def _on_the_discs(src: np.ndarray, cam: Camera, moveable: bool = True):
    """The camera's centres on the lit discs, and its aperture model (:func:`aperture_model`).

    The boundary lines fix the lattice up to a shift by half their period
    along a direction (a quarter of the pitch on hexagonal grids) or onto a
    hexagon vertex: the points at sixths of the lattice vectors from the
    offset found.  Where the image has dark gaps, a mean micro-image centred
    off its disc shows no gap.  Where the offset found shows none, those
    points and the centre of the bright discs (the phases of the intensity
    at the reciprocal basis, :func:`holo2d.calibrate.offset._centre`) on a
    central window are tried: the point of the highest contrast of disc and
    gap around it (:func:`_disc_brightness`: highest where the discs are
    centred), then the intensity's centre; the first whose mean micro-image
    shows a dark gap is taken (``moveable``).  Returns ``(camera, (radius, profile, info))``.
    """
    _load_stages()
    found = aperture_model(src, cam)
    if found[0] is not None or not moveable:
        return cam, found
    h, w = src.shape[:2]
    A = _lattice(cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid)
    f = min(1.0, math.sqrt(min(2000 * abs(float(np.linalg.det(A))), 4e6) / (h * w)))
    ch, cw = max(MIN_SIDE, int(h * f)), max(MIN_SIDE, int(w * f))
    y0, x0 = (h - ch) // 2, (w - cw) // 2
    # dark gaps cover a tenth of the image or more (discs of 0.95 of half the pitch: 18 % of
    # a hexagonal cell); without so many dark pixels there is nothing to move onto (read on
    # every third pixel and row: cheap)
    lo, hi = np.percentile(_block_gray(src[y0:y0 + ch:3, x0:x0 + cw:3], 1), [10, 75])
    if lo > _GAP_DARK * hi:
        return cam, found
    gray = _block_gray(src[y0:y0 + ch, x0:x0 + cw], 1)
    origin = np.array([x0, y0], float)
    base = np.array([cam.offset_x, cam.offset_y]) - origin
    cands = [base + A @ np.array([i / 6, j / 6]) for i in range(6) for j in range(6) if i or j]
    score = {i: _disc_brightness(gray, cam, c) for i, c in enumerate(cands)}
    # the best symmetry point of the boundaries (precise where one of them is right), else the
    # intensity's centre (where the offset found was no symmetry point of them at all)
    for c in (cands[max(score, key=score.get)], _centre(gray, _recip(A), 0.0)):
        moved = cam.replace(offset_x=float(c[0] + origin[0]), offset_y=float(c[1] + origin[1]))
        k0, l0, _, _ = moved.complete_range((h, w))
        ox, oy = moved.centre(k0, l0)
        moved = moved.replace(offset_x=ox, offset_y=oy)
        got = aperture_model(src, moved)
        if got[0] is not None:
            break
    else:
        return cam, found
    got[2]["moved_onto_the_discs"] = True
    return moved, got


def _gaps_on(src: np.ndarray, sp: np.ndarray, R: np.ndarray, grid: str, bp: int, origin) -> bool:
    """Whether the cells of lattice ``R`` (block px of ``sp``, the refinement's window at
    ``origin`` px) show dark gaps (:func:`aperture_model`), centred by the intensity's phases."""
    _load_stages()
    px, py, rot = _camera_params(R, grid)
    c = _centre(sp, _recip(R), 0.0) * bp + np.asarray(origin, float)
    try:
        cam = Camera(pitch_x=px * bp, pitch_y=py * bp, rotation=rot, grid=grid,
                     offset_x=float(c[0]), offset_y=float(c[1]))
        k0, l0, _, _ = cam.complete_range(src.shape[:2])
        ox, oy = cam.centre(k0, l0)
        return aperture_model(src, cam.replace(offset_x=ox, offset_y=oy))[0] is not None
    except InputError:
        return False
