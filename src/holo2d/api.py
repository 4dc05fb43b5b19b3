"""The functions users call: read, prepare, extract — what the CLI calls too.

The data flow of thesis Fig. 4.1: file -> camera/grid -> pre-processing ->
4D view -> method (patch sizes, projection, blending) -> output conditioning.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from holo2d.camera import Camera, LightField, light_field
from holo2d.errors import InputError
from holo2d.io import read_image, to_float
from holo2d.methods import DEFAULT
from holo2d.methods import get as get_method
from holo2d.output import condition, mirror
from holo2d.preprocess import preprocess

__all__ = ["read", "prepare", "extract", "render", "check_options", "Extraction", "view_povs",
           "detect_camera", "anaglyph", "zero_parallax_shift", "uncertainty_warning",
           "warn_if_uncertain", "warn_if_contradicted", "UNCERTAIN"]

log = logging.getLogger("holo2d")


def read(path) -> np.ndarray:
    """Read a holoscopic image file as float32 [0, 1] (see :func:`holo2d.io.read_image`)."""
    return read_image(path)


def _as_image(image) -> np.ndarray:
    if isinstance(image, (str, bytes)) or hasattr(image, "__fspath__"):
        return read_image(image)
    return to_float(image)


def prepare(image, camera: Camera | None = None, *, owned: bool = False) -> LightField:
    """Pre-process a raw image (thesis §4.2.1) and build its 4D view.

    Parameters
    ----------
    image : array or path
        The raw holoscopic image.
    camera : Camera, optional
        The micro-lens grid.  Without one, it is detected with
        :func:`holo2d.calibrate.calibrate` (future work §7.2.1).
    owned : bool
        ``image`` is a float32 image that :func:`read` returned and that the
        caller hands over: it is used as it is, not converted into a copy (the
        copy of a 6000 x 3996 RGB raw is 0.27 GiB and 0.3-0.6 s).  The 4D view
        may then share its memory; holo2d never writes into it.

    Returns
    -------
    LightField
    """
    if not (owned and isinstance(image, np.ndarray) and image.dtype == np.float32):
        image = _as_image(image)
    if camera is None:
        camera = detect_camera(image)
    camera.validate(image.shape)
    return light_field(preprocess(image, camera), camera)


#: below this calibration confidence the detected grid is reported as uncertain
#: (a warning, not an error: ii_ms, detected right, scores 0.89; wrong grids on
#: images of a few micro-images score 0.25-0.75, see docs/calibration.md)
UNCERTAIN = 0.9


def uncertainty_warning(camera: Camera, confidence: float) -> str | None:
    """The warning for a detected grid of ``confidence`` below :data:`UNCERTAIN`, else None.

    The one rule ``holo2d extract`` and ``holo2d calibrate`` both apply
    (:func:`warn_if_uncertain`).
    """
    if confidence >= UNCERTAIN:
        return None
    return (f"warning: the detected micro-lens grid is uncertain (confidence {confidence:.2f}): "
            f"pitch {camera.pitch_x:.3f} x {camera.pitch_y:.3f} px, {camera.grid}, "
            f"{'inverted' if camera.inverted else 'upright'}; check it with "
            "'holo2d calibrate RAW --json' or give --pitch / --camera")


def warn_if_uncertain(result) -> None:
    """Log :func:`uncertainty_warning` of a calibration result (``.camera``, ``.confidence``)."""
    text = uncertainty_warning(result.camera, result.confidence)
    if text is not None:
        log.warning("%s", text)


def warn_if_contradicted(result) -> None:
    """Log the one-line warning of a given pitch that the raw contradicts (it is still used)."""
    bad = result.diagnostics.get("contradicted")
    if bad:
        log.warning("warning: the given pitch %.3f px does not fit the raw, which shows %.3f px; "
                    "the given pitch is used (check --pitch / the camera file)", bad["pitch_x"], bad["measured"])


def detect_camera(image: np.ndarray, given=None, white=None) -> Camera:
    """The micro-lens grid of ``image`` by :func:`holo2d.calibrate.calibrate`, logged.

    ``given`` (camera keys, e.g. ``{"pitch_x": 74.7}``) is a prior: held
    fixed, the rest detected; ``white`` is a white image of the same camera.
    What was given and what was detected is logged (``-v``).  A detection
    whose confidence is below :data:`UNCERTAIN` is reported as a warning
    that names the grid found and how to check or override it
    (:func:`warn_if_uncertain`), and the other candidate the image supports
    best with the options that choose it.
    """
    from holo2d.calibrate import calibrate

    cal = calibrate(image, white=white, given=given)
    d = cal.diagnostics
    if d.get("given"):
        log.info("camera given: %s; detected: %s", ", ".join(d["given"]),
                 ", ".join(d["detected"]) or "nothing")
    log.info("detected camera: %s (confidence %.2f)", cal.camera.to_dict(), cal.confidence)
    warn_if_contradicted(cal)
    warn_if_uncertain(cal)
    alt = d.get("family", {}).get("alternative")
    if cal.confidence < UNCERTAIN and alt:
        log.warning("warning: the other candidate grid is pitch %.3f x %.3f px, %s; choose it with %s",
                    alt["pitch_x"], alt["pitch_y"], alt["grid"], alt["option"])
    return cal.camera

def check_options(method: str, patch=None, **options) -> dict:
    """The parameters ``method`` is called with; InputError for a missing or foreign one.

    Cheap (no image needed): the command line calls it before reading anything.
    """
    m = get_method(method)
    params = dict(options)
    if m.takes_patch:
        if patch is None:
            raise InputError(f"method '{method}' needs a patch size; give --patch M "
                             f"(the focus plane, in samples) or use --method {DEFAULT}")
        params["patch"] = float(patch)
    elif patch is not None:
        raise InputError(f"method '{method}' chooses its own patch sizes; drop --patch")
    import inspect
    accepted = inspect.signature(m.func).parameters
    if not any(p.kind is inspect.Parameter.VAR_KEYWORD for p in accepted.values()):
        for key in params:
            if key not in accepted:
                raise InputError(f"method '{method}' does not take the option '{key}'; "
                                 f"drop it or choose a method that does")
    return params


@dataclass
class Extraction:
    """An extracted 2D image and what the method reports with it."""

    image: np.ndarray
    method: str
    pov: tuple
    patch: float | None = None
    patch_map: np.ndarray | None = None
    extras: dict = field(default_factory=dict)


def _compile_notice():
    """:func:`holo2d.jit.first_run` for the numba kernels of the holo2d modules imported so far.

    The default path's kernels are compiled at install time (the Cython core)
    and need no notice; methods with numba kernels (the depth methods' data
    terms, the per-pixel gather) compile them on their first run.
    """
    import sys

    from holo2d.jit import first_run

    kernels = [k for name, mod in list(sys.modules.items())
               if name.startswith("holo2d.") and mod is not None
               for k in vars(mod).values() if type(k).__name__ == "CPUDispatcher"]
    return first_run(kernels)


def render(lf: LightField, method: str = DEFAULT, *, pov=(0.0, 0.0), patch=None,
           height: int | None = None, fit: str = "crop", patch_map: bool = False,
           exposure: float = 1.0, flip: str | None = None, focus: float | None = None,
           dof: float | None = None, **options) -> Extraction:
    """Run one method on a 4D view and condition the result (SPEC §6).

    Parameters
    ----------
    lf : LightField
    method : str
        A registered method name (:func:`holo2d.methods.names`).
    pov : (x, y)
        Point of view in micro-image samples.
    patch : float, optional
        Patch size for methods that take one (``sspe``, ``sspbe``).
    height : int or None
        Output height (1080 = the thesis's test condition).  None (default):
        the method's own (native) resolution, but never taller than the
        pre-processed raw.
    fit : {'crop', 'pad', 'none'}
        How to meet the holoscopic image's aspect (thesis §5.1.2).
    patch_map : bool
        Also return the method's patch-size (depth) map where it has one.
    exposure : float
        Gain applied to the extraction before clipping to [0, 1]
        (:func:`holo2d.preprocess.exposure_gain` gives the automatic one);
        1 keeps absolute values.
    flip : {None, 'h', 'v'}
        Mirror the output left-right (``'h'``) or top-bottom (``'v'``), for
        mirrored captures.
    focus, dof : float, optional
        Depth of field (SPEC §3, :func:`holo2d.render.dof.render_dof`): the
        patch size in focus (default the map's median) and the aperture
        ``A``; needs a method with a patch-size map.  None or 0: all in focus.
    **options
        Method parameters (``aperture``, ``views``, ``drift``, ...).
    """
    m = get_method(method)
    params = check_options(method, patch, **options)
    pov = (float(pov[0]), float(pov[1]))
    pmap = None
    if dof and not m.has_patch_map:
        raise InputError(f"--dof needs a patch-size map, which method '{method}' has not; "
                         "use rpbe, dapbe, dme or dbe")
    with _compile_notice():
        if m.has_patch_map and (patch_map or dof):
            res = m.func(lf, pov=pov, out_height=height, return_intermediates=True, **params)
            image, pmap = res.image, res.patch_map
        else:
            image = m.func(lf, pov=pov, out_height=height, **params)
        if dof:
            from holo2d.render.dof import render_dof
            image = render_dof(lf, image, pmap, focus, dof, pov)
        pmap = pmap if patch_map else None
    x0, y0, x1, y1 = lf.extent
    if height is None and image.shape[0] > lf.shape[0]:
        height = int(lf.shape[0])      # native, but never taller than the raw
    image = condition(image, height, (x1 - x0) / (y1 - y0), fit)
    if exposure != 1.0:
        image = np.clip(image * np.float32(exposure), 0.0, 1.0)
    if flip is not None:
        image = mirror(image, flip)
        pmap = None if pmap is None else mirror(pmap, flip)
    return Extraction(image=image, method=method, pov=pov, patch=patch, patch_map=pmap)


def extract(image, camera: Camera | None = None, method: str = DEFAULT, *,
            pov=(0.0, 0.0), patch=None, height: int | None = None, fit: str = "crop",
            **options) -> np.ndarray:
    """Extract a 2D image from a holoscopic image, in one call.

    Parameters
    ----------
    image : array or path
        The raw holoscopic image.
    camera : Camera, optional
        Its micro-lens grid; detected automatically when omitted.
    method : str
        ``'dapbe'`` (all in focus, default), ``'sspbe'``, ``'sspe'``,
        ``'vsbe'``, ``'ave'``, ``'dme'``, ``'dbe'``.
    pov, patch, height, fit, **options
        See :func:`render`.

    Returns
    -------
    (height, width[, 3]) float32 array

    Examples
    --------
    >>> import numpy as np
    >>> from holo2d.camera import Camera
    >>> raw = np.random.default_rng(0).random((60, 90)).astype(np.float32)
    >>> extract(raw, Camera(pitch_x=15), method="sspbe", patch=4, height=40).shape
    (40, 60)
    """
    lf = prepare(image, camera)
    return render(lf, method, pov=pov, patch=patch, height=height, fit=fit, **options).image


def view_povs(stereo: float | None = None, views: tuple[int, int] | None = None,
              spacing: float | None = None, pov=(0.0, 0.0)) -> list[tuple[str, tuple]]:
    """The named PoVs of a stereo pair or a multiview grid.

    ``stereo=B`` gives ``left`` and ``right`` at ``pov -/+ (B/2, 0)``;
    ``views=(rows, cols)`` a grid ``v{r}_{c}`` of PoVs ``spacing`` samples
    apart, centred on ``pov``.
    """
    px, py = float(pov[0]), float(pov[1])
    if stereo is not None:
        b = float(stereo)
        return [("left", (px - b / 2, py)), ("right", (px + b / 2, py))]
    if views is not None:
        rows, cols = views
        step = 1.0 if spacing is None else float(spacing)
        out = []
        for r in range(rows):
            for c in range(cols):
                out.append((f"v{r}_{c}", (px + (c - (cols - 1) / 2) * step,
                                          py + (r - (rows - 1) / 2) * step)))
        return out
    return [("", (px, py))]


def _gray(a: np.ndarray) -> np.ndarray:
    return a.mean(-1) if a.ndim == 3 else a


def zero_parallax_shift(left: np.ndarray, right: np.ndarray, max_fraction: float = 0.15,
                        block: int = 16) -> int:
    """The median horizontal disparity between two views, in pixels.

    Block matching: the views are cut into ``block`` x ``block`` tiles
    (after a box downscale to at most 512 columns); for each textured tile
    the shift ``d`` minimising the mean absolute difference between
    ``left[y, x]`` and ``right[y, x - d]``, ``|d|`` up to ``max_fraction`` of
    the width, is refined by a parabola; the median over tiles is returned
    (rounded, at full resolution).  A point at column ``x`` of the left view
    lies at ``x - d`` in the right one.
    """
    a, b = _gray(np.asarray(left, np.float32)), _gray(np.asarray(right, np.float32))
    f = max(1, int(np.ceil(a.shape[1] / 512)))
    if f > 1:
        h, w = (a.shape[0] // f) * f, (a.shape[1] // f) * f
        a = a[:h, :w].reshape(h // f, f, w // f, f).mean((1, 3))
        b = b[:h, :w].reshape(h // f, f, w // f, f).mean((1, 3))
    h, w = a.shape
    bs = max(4, min(block, h // 2, w // 4))
    reach = max(1, int(max_fraction * w))
    ny, nx = h // bs, w // bs
    if ny < 1 or nx < 1:
        return 0
    cost = np.full((2 * reach + 1, ny, nx), np.inf)
    for i, d in enumerate(range(-reach, reach + 1)):
        diff = np.full((h, w), np.nan, np.float32)
        if d >= 0:
            diff[:, d:] = np.abs(a[:, d:] - b[:, :w - d])
        else:
            diff[:, :w + d] = np.abs(a[:, :w + d] - b[:, -d:])
        tiles = diff[:ny * bs, :nx * bs].reshape(ny, bs, nx, bs)
        n = np.isfinite(tiles).sum((1, 3))
        c = np.nansum(tiles, axis=(1, 3)) / np.maximum(n, 1)
        cost[i] = np.where(n >= bs * bs / 2, c, np.inf)
    texture = a[:ny * bs, :nx * bs].reshape(ny, bs, nx, bs).std((1, 3))
    use = (texture > 0.25 * np.median(texture) + 1e-6) & np.isfinite(cost).any(0)
    if not use.any():
        return 0
    best = np.argmin(cost, axis=0)
    ds = []
    for y, x in zip(*np.nonzero(use)):
        i = best[y, x]
        d = float(i - reach)
        if 0 < i < 2 * reach and np.isfinite(cost[i - 1:i + 2, y, x]).all():
            c0, c1, c2 = cost[i - 1:i + 2, y, x]
            den = c0 - 2 * c1 + c2
            if den > 0:
                d += 0.5 * (c0 - c2) / den
        ds.append(d)
    return int(round(float(np.median(ds)) * f))


def anaglyph(left: np.ndarray, right: np.ndarray, zero_parallax: bool = True) -> np.ndarray:
    """Red-cyan anaglyph: red from the left view, green and blue from the right.

    With ``zero_parallax`` (default) the views are first shifted against each
    other by their median horizontal disparity (:func:`zero_parallax_shift`)
    so that the main subject lies in the screen plane, the comfortable
    setting; the columns that only one view covers are cut, so the anaglyph
    is narrower by ``|d|``.  ``zero_parallax=False`` overlays the views as
    they are.
    """
    def rgb(a):
        return np.repeat(a[..., None], 3, axis=2) if a.ndim == 2 else a
    left, right = rgb(left), rgb(right)
    if zero_parallax:
        d = zero_parallax_shift(left, right)
        w = left.shape[1]
        if 0 < abs(d) < w:
            log.info("anaglyph: views shifted by %d px (%.1f %% of the width) to put the main "
                     "subject at zero parallax; --no-zero-parallax keeps them as they are",
                     d, 100.0 * d / w)
            left, right = (left[:, d:], right[:, :w - d]) if d > 0 else (left[:, :w + d], right[:, -d:])
    out = right.copy()
    out[..., 0] = left[..., 0]
    return out
