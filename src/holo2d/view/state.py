"""The viewer's state: one raw, calibrated and analysed once, rendered on demand.

Every view is the numbers ``holo2d extract`` writes for the same options
(:meth:`Viewer.command` gives that command line, ``--height`` included): the
method's native render at the view's height, depth of field on it
(:func:`holo2d.render.dof.render_dof`'s steps), the output conditioning
(SPEC §6) and the exposure gain, in that order.

The page asks for each view at the height it shows it at (the screen's
pixels, at most the X plane's), so a view costs what the screen needs.  What
a change needs again is cached:

- per method and PoV, the estimated patch-size map (thesis §4.2.2, RPBe's
  R1-R3): it does not depend on the output's size, so a view at another
  height, or the depth of field on it, only re-renders the projection;
- per method, PoV and height, the render and its pixel patch-size map, so
  that a focus or aperture change only re-runs the depth-of-field
  compositing.

The raw's optics (:func:`holo2d.render.plenoptic1.detect_optics`, the
detection ``holo2d extract`` makes) decide what *refocus* is: on a
plenoptic 1.0 raw the shift-and-add of the sub-aperture views (method
``refocus``); on a focused-plenoptic (2.0) raw the single-focus rendering of
Georgiev and Lumsdaine at the chosen focal plane, SSPBe at patch size ``M``
(thesis §3.2.4), which is what focusing a plenoptic 2.0 image means.
"""
from __future__ import annotations

import logging
import shlex
import threading
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from holo2d.errors import InputError

__all__ = ["Viewer", "ViewParams", "METHODS", "DISPLAY_HEIGHT"]

log = logging.getLogger("holo2d")

#: the viewer's method choices (``refocus`` depends on the optics: :meth:`Viewer.method_of`)
METHODS = {"default": "rpbe", "dapbe": "dapbe", "sspbe": "sspbe", "refocus": "refocus"}
#: views are rendered this tall when the page names no height
DISPLAY_HEIGHT = 720
#: the smallest view height the page may ask for
MIN_HEIGHT = 16
_RENDERS = 24
_MAPS = 8
_ESTIMATES = 64


def _lru(cache: OrderedDict, key, make, size: int):
    hit = cache.get(key)
    if hit is None:
        hit = make()
        cache[key] = hit
        while len(cache) > size:
            cache.popitem(last=False)
    else:
        cache.move_to_end(key)
    return hit


@dataclass(frozen=True)
class ViewParams:
    """What the page asks for (``height`` None: the viewer's default height)."""

    method: str = "default"
    focus: float | None = None
    pov_x: float = 0.0
    pov_y: float = 0.0
    aperture: float = 0.0
    stereo: str = "none"          # none | anaglyph | side-by-side
    baseline: float = 4.0
    height: int | None = None

    def checked(self, viewer: "Viewer") -> "ViewParams":
        if self.method not in METHODS:
            raise InputError(f"unknown method '{self.method}'; choose one of {', '.join(METHODS)}")
        if self.stereo not in ("none", "anaglyph", "side-by-side"):
            raise InputError(f"stereo must be none, anaglyph or side-by-side, got '{self.stereo}'")
        lim = viewer.pov_limit
        for name, v in (("pov_x", self.pov_x), ("pov_y", self.pov_y)):
            if not np.isfinite(v) or abs(v) > lim:
                raise InputError(f"{name} must be within +-{lim:g} samples, got {v}")
        if not np.isfinite(self.aperture) or self.aperture < 0:
            raise InputError(f"aperture must be >= 0, got {self.aperture}")
        if self.focus is not None and not np.isfinite(self.focus):
            raise InputError(f"focus must be a finite patch size, got {self.focus}")
        if self.height is None:
            height = viewer.height
        else:
            height = int(self.height)
            if not MIN_HEIGHT <= height <= viewer.native[0]:
                raise InputError(f"height must be between {MIN_HEIGHT} and the X plane's "
                                 f"{viewer.native[0]} rows, got {self.height}")
        # the numbers the command line carries (printed with %g): the same pixels
        g = lambda v: None if v is None else float(f"{float(v):g}")  # noqa: E731
        return ViewParams(self.method, g(self.focus), g(self.pov_x), g(self.pov_y),
                          g(self.aperture), self.stereo, g(self.baseline), height)


class Viewer:
    """A raw's 4D view, camera and caches; :meth:`render` gives a view's image.

    Parameters
    ----------
    raw : path
        The holoscopic image.
    camera : path, optional
        Camera TOML; without it the grid is detected (:func:`holo2d.api.detect_camera`).
    height : int, optional
        The default views' height (the X plane's, at most :data:`DISPLAY_HEIGHT`).
    step : callable, optional
        Called with the name of each stage as it starts (the progress bar).
    """

    #: the stages :meth:`__init__` reports to ``step`` (the grid's only without a camera)
    STAGES = ("reading the raw", "detecting the micro-lens grid", "building the 4D view",
              "estimating the patch sizes")

    def __init__(self, raw, camera=None, height: int | None = None, step=None):
        from holo2d import api
        from holo2d.camera import Camera
        from holo2d.preprocess import exposure_gain, white_point
        from holo2d.render.plenoptic1 import detect_optics
        from holo2d.render.projection import output_shape

        step = step or (lambda name: None)
        self.raw = Path(raw)
        self.camera_path = None if camera is None else Path(camera)
        step(self.STAGES[0])
        image = api.read(self.raw)
        if self.camera_path:
            cam = Camera.load(self.camera_path)
        else:
            step(self.STAGES[1])
            cam = api.detect_camera(image)
        self.gain = exposure_gain(image, white=white_point(image))
        step(self.STAGES[2])
        self.lf = api.prepare(image, cam, owned=True)
        del image
        self.optics = detect_optics(self.lf)[0]
        self.native = output_shape(self.lf)
        self.height = min(int(height), self.native[0]) if height else min(self.native[0],
                                                                         DISPLAY_HEIGHT)
        self.lock = threading.Lock()
        self._renders: OrderedDict = OrderedDict()
        self._maps: OrderedDict = OrderedDict()
        self._estimates: OrderedDict = OrderedDict()
        self._preview = None
        self._shown = threading.Event()
        if self.optics == "p2":
            step(self.STAGES[3])
            pm = self.patch_map("rpbe", (0.0, 0.0))
            self.m_range = (float(np.nanmin(pm)), float(np.nanmax(pm)))
            self.default_focus = float(f"{float(np.nanmedian(pm)):g}")
        else:   # a plenoptic 1.0 raw has no patch sizes: refocus finds its own plane
            self.m_range = (1.0, float(min(self.lf.samples)))
            self.default_focus = float(f"{sum(self.m_range) / 2:g}")

    # ------------------------------------------------------------ info
    @property
    def pov_limit(self) -> float:
        ny, nx = self.lf.samples
        return float(min(nx, ny)) / 2 - 1

    def info(self) -> dict:
        cam = self.lf.camera
        return {"raw": self.raw.name, "height": self.height, "native": list(self.native),
                "m_range": self.m_range, "focus": self.default_focus,
                "pov_limit": self.pov_limit, "optics": self.optics,
                "default_method": "default" if self.optics == "p2" else "refocus",
                "refocus": "sspbe" if self.optics == "p2" else "refocus",
                "pitch": [cam.pitch_x, cam.pitch_y], "grid": cam.grid,
                "micro_images": list(self.lf.grid_shape[::-1]), "methods": list(METHODS)}

    def method_of(self, p: ViewParams) -> str:
        """The registered method a view runs: *refocus* is SSPBe on a plenoptic 2.0 raw."""
        method = METHODS[p.method]
        if method == "refocus" and self.optics == "p2":
            return "sspbe"
        return method

    # ------------------------------------------------------------ rendering
    def patch_map(self, method: str, pov) -> np.ndarray:
        """The method's patch-size map at ``pov``, one per micro-image (estimated once)."""
        from holo2d import api

        def estimate():
            # the estimate does not depend on the output's size: a small render gives it
            res = api.get_method(method).func(self.lf, pov=pov, out_height=MIN_HEIGHT,
                                              return_intermediates=True)
            return res.patch_map

        return _lru(self._estimates, (method, pov), estimate, _ESTIMATES)

    def _render(self, method: str, pov, patch, height: int) -> np.ndarray:
        """The method's native render at ``height`` (cached): what ``extract`` renders."""
        from holo2d import api

        def make():
            m = api.get_method(method)
            params = api.check_options(method, patch)
            if m.has_patch_map:
                params["patch_map"] = self.patch_map(method, pov)
            return m.func(self.lf, pov=pov, out_height=height, **params)

        return _lru(self._renders, (method, pov, patch, height), make, _RENDERS)

    def pixel_map(self, method: str, pov, height: int) -> np.ndarray:
        """The pixel patch-size map of a method's render at ``pov`` and ``height`` (cached)."""
        from holo2d.render.dof import pixel_patch_sizes
        from holo2d.render.projection import output_shape

        def make():
            shape = output_shape(self.lf, height)
            return pixel_patch_sizes(self.lf, self.patch_map(method, pov), shape, pov)

        return _lru(self._maps, (method, pov, height), make, _MAPS)

    def _one(self, p: ViewParams, pov) -> np.ndarray:
        from holo2d import api
        from holo2d.output import condition
        from holo2d.render.dof import depth_of_field

        method = self.method_of(p)
        if self.optics == "p1" and method in ("rpbe", "dapbe") and min(self.lf.samples) < 8:
            raise InputError(f"a plenoptic 1.0 raw of {min(self.lf.samples)} samples per "
                             "micro-image has no patch sizes to estimate; choose refocus")
        patch = self.focus_of(p) if method == "sspbe" else None
        image = self._render(method, pov, patch, p.height)
        if p.aperture > 0 and api.get_method(method).has_patch_map:
            pix = self.pixel_map(method, pov, p.height)
            scale = image.shape[0] / self.native[0]
            image = depth_of_field(image, pix, self.focus_of(p), p.aperture, scale=scale)
        x0, y0, x1, y1 = self.lf.extent
        image = condition(image, p.height, (x1 - x0) / (y1 - y0), "crop")
        if self.gain != 1.0:
            image = np.clip(image * np.float32(self.gain), 0.0, 1.0)
        return image

    def focus_of(self, p: ViewParams) -> float:
        return float(f"{self.default_focus if p.focus is None else float(p.focus):g}")

    def render(self, p: ViewParams) -> np.ndarray:
        """The view's image, float32 [0, 1] (what ``holo2d extract`` writes for :meth:`command`)."""
        from holo2d import api

        p = p.checked(self)
        with self.lock:
            if p.stereo == "none":
                out = self._one(p, (p.pov_x, p.pov_y))
                self._shown.set()
                return out
            (_, left), (_, right) = api.view_povs(p.baseline, None, None, (p.pov_x, p.pov_y))
            a, b = self._one(p, left), self._one(p, right)
        self._shown.set()
        if p.stereo == "side-by-side":
            return np.concatenate([a, b], axis=1)
        return api.anaglyph(a, b, True)

    def warm(self, wait: float = 30.0) -> None:
        """Load the depth-of-field kernels (numba's start, its cache) once the first view is out.

        The first aperture change then costs its rendering only, not the
        second that loading them takes on a busy machine.  Under the lock: no
        two of numba's parallel kernels run at once.
        """
        from holo2d.render.dof import depth_of_field, pixel_patch_sizes

        self._shown.wait(wait)
        with self.lock:
            if self.optics == "p2":
                pixel_patch_sizes(self.lf, self.patch_map("rpbe", (0.0, 0.0)),
                                  (MIN_HEIGHT, MIN_HEIGHT), (0.0, 0.0))
            img = np.zeros((40, 40, 3), np.float32)
            pm = np.where(np.arange(40) < 20, 1.0, 10.0) * np.ones((40, 1))
            depth_of_field(img, pm, 1.0, 1.0)      # a disc of 9 samples: both blur paths

    def depth_at(self, p: ViewParams, x: float, y: float) -> float:
        """The patch size at view position ``(x, y)`` (fractions of the width and height)."""
        p = p.checked(self)
        if self.optics == "p1":
            return self.default_focus
        method = self.method_of(p)
        method = method if method in ("rpbe", "dapbe") else "rpbe"
        with self.lock:
            pix = self.pixel_map(method, (p.pov_x, p.pov_y), p.height)
        h, w = pix.shape
        r = min(h - 1, max(0, int(y * h)))
        c = min(w - 1, max(0, int(x * w)))
        v = float(pix[r, c])
        return v if np.isfinite(v) else self.default_focus

    def patch_map_view(self, p: ViewParams) -> np.ndarray:
        """The patch-size map as a colour picture (viridis, with its scale) at the view's size."""
        from holo2d.output import patch_map_image
        from holo2d.render.projection import output_shape

        p = p.checked(self)
        if self.optics == "p1":
            raise InputError("a plenoptic 1.0 raw has no patch-size map (its micro-images "
                             "image the pupil); choose another overlay")
        method = self.method_of(p)
        method = method if method in ("rpbe", "dapbe") else "rpbe"
        with self.lock:
            pm = self.patch_map(method, (p.pov_x, p.pov_y))
        return patch_map_image(pm, output_shape(self.lf, p.height))

    @property
    def raw_preview(self) -> np.ndarray:
        """The pre-processed raw with the detected grid drawn on it (made on first use)."""
        with self.lock:
            if self._preview is None:
                self._preview = _preview(self.lf.image, self.lf.camera)
            return self._preview

    # ------------------------------------------------------------ reproduction
    def command(self, p: ViewParams, out: str = "view.png") -> str:
        """The ``holo2d extract`` command line that writes this view's pixels."""
        from holo2d import api

        p = p.checked(self)
        method = self.method_of(p)
        args = ["holo2d", "extract", str(self.raw), "-o", out]
        if self.camera_path:
            args += ["--camera", str(self.camera_path)]
        args += ["--method", method]
        if method == "sspbe":
            args += ["--patch", f"{self.focus_of(p):g}"]
        if (p.pov_x, p.pov_y) != (0.0, 0.0):
            args += [f"--pov={p.pov_x:g},{p.pov_y:g}"]
        if p.aperture > 0 and api.get_method(method).has_patch_map:
            args += ["--focus", f"{self.focus_of(p):g}", "--dof", f"{p.aperture:g}"]
        args += ["--height", str(p.height)]
        if p.stereo != "none":
            args += ["--stereo", f"{p.baseline:g}",
                     "--anaglyph" if p.stereo == "anaglyph" else "--side-by-side"]
        return shlex.join(args)


def _preview(pre: np.ndarray, camera, height: int = DISPLAY_HEIGHT) -> np.ndarray:
    """The pre-processed raw, box-scaled to at most ``height`` rows, with the grid drawn on it.

    Each micro-image's pitch cell is outlined in yellow and its centre marked in red
    (the grid of SPEC §2, pre-processing's crop included).
    """
    from PIL import Image, ImageDraw

    f = max(1, int(np.ceil(pre.shape[0] / height)))
    h, w = (pre.shape[0] // f) * f, (pre.shape[1] // f) * f
    small = pre[:h, :w].reshape(h // f, f, w // f, f, *pre.shape[2:]).mean((1, 3))
    if small.ndim == 2:
        small = np.repeat(small[..., None], 3, axis=2)
    pic = Image.fromarray((np.clip(small, 0, 1) * 255 + 0.5).astype(np.uint8))
    draw = ImageDraw.Draw(pic)
    c = camera.centres(pre.shape) / f
    hx, hy = camera.pitch_x / 2 / f, camera.pitch_y / 2 / f
    for x, y in c.reshape(-1, 2):
        draw.rectangle([x - hx, y - hy, x + hx, y + hy], outline=(255, 220, 0))
        draw.point([(x, y)], fill=(255, 0, 0))
    return np.asarray(pic, np.float32) / 255
