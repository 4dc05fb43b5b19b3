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
from holo2d.methods import get as get_method
from holo2d.output import condition
from holo2d.preprocess import preprocess

__all__ = ["read", "prepare", "extract", "render", "Extraction", "view_povs", "detect_camera"]

log = logging.getLogger("holo2d")


def read(path) -> np.ndarray:
    """Read a holoscopic image file as float32 [0, 1] (see :func:`holo2d.io.read_image`)."""
    return read_image(path)


def _as_image(image) -> np.ndarray:
    if isinstance(image, (str, bytes)) or hasattr(image, "__fspath__"):
        return read_image(image)
    return to_float(image)


def prepare(image, camera: Camera | None = None) -> LightField:
    """Pre-process a raw image (thesis §4.2.1) and build its 4D view.

    Parameters
    ----------
    image : array or path
        The raw holoscopic image.
    camera : Camera, optional
        The micro-lens grid.  Without one, it is detected with
        :func:`holo2d.calibrate.calibrate` (future work §7.2.1).

    Returns
    -------
    LightField
    """
    image = _as_image(image)
    if camera is None:
        camera = detect_camera(image)
    camera.validate(image.shape)
    return light_field(preprocess(image, camera), camera)


#: below this calibration confidence the detected grid is reported as uncertain
#: (a warning, not an error: ii_ms, detected right, scores 0.89; wrong grids on
#: images of a few micro-images score 0.25-0.75, see docs/calibration.md)
UNCERTAIN = 0.9


def detect_camera(image: np.ndarray) -> Camera:
    """The micro-lens grid of ``image`` by :func:`holo2d.calibrate.calibrate`, logged.

    A detection whose confidence is below :data:`UNCERTAIN` is reported as a
    warning that names the grid found and how to check or override it.
    """
    from holo2d.calibrate import calibrate

    cal = calibrate(image)
    cam = cal.camera
    log.info("detected camera: %s (confidence %.2f)", cam.to_dict(), cal.confidence)
    if cal.confidence < UNCERTAIN:
        log.warning("warning: the detected micro-lens grid is uncertain (confidence %.2f): pitch "
                    "%.3f x %.3f px, %s, %s; check it with 'holo2d calibrate RAW --json' or give "
                    "--pitch / --camera", cal.confidence, cam.pitch_x, cam.pitch_y, cam.grid,
                    "inverted" if cam.inverted else "upright")
    return cam


@dataclass
class Extraction:
    """An extracted 2D image and what the method reports with it."""

    image: np.ndarray
    method: str
    pov: tuple
    patch: float | None = None
    patch_map: np.ndarray | None = None
    extras: dict = field(default_factory=dict)


def render(lf: LightField, method: str = "dapbe", *, pov=(0.0, 0.0), patch=None,
           height: int | None = 1080, fit: str = "crop", patch_map: bool = False,
           **options) -> Extraction:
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
        Output height (1080 = the thesis's test condition); None keeps the
        method's own resolution.
    fit : {'crop', 'pad', 'none'}
        How to meet the holoscopic image's aspect (thesis §5.1.2).
    patch_map : bool
        Also return the method's patch-size (depth) map where it has one.
    **options
        Method parameters (``aperture``, ``views``, ``drift``, ...).
    """
    m = get_method(method)
    params = dict(options)
    if m.takes_patch:
        if patch is None:
            raise InputError(f"method '{method}' needs a patch size; give --patch M "
                             "(the focus plane, in samples) or use --method dapbe")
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
    pov = (float(pov[0]), float(pov[1]))
    pmap = None
    if m.has_patch_map and patch_map:
        res = m.func(lf, pov=pov, out_height=height, return_intermediates=True, **params)
        image, pmap = res.image, res.patch_map
    else:
        image = m.func(lf, pov=pov, out_height=height, **params)
    x0, y0, x1, y1 = lf.extent
    image = condition(image, height, (x1 - x0) / (y1 - y0), fit)
    return Extraction(image=image, method=method, pov=pov, patch=patch, patch_map=pmap)


def extract(image, camera: Camera | None = None, method: str = "dapbe", *,
            pov=(0.0, 0.0), patch=None, height: int | None = 1080, fit: str = "crop",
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


def anaglyph(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """Red-cyan anaglyph: red from the left view, green and blue from the right."""
    def rgb(a):
        return np.repeat(a[..., None], 3, axis=2) if a.ndim == 2 else a
    left, right = rgb(left), rgb(right)
    out = right.copy()
    out[..., 0] = left[..., 0]
    return out
