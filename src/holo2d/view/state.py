"""The viewer's state: one raw, calibrated and analysed once, rendered on demand.

Every view is the numbers ``holo2d extract`` writes for the same options
(:meth:`Viewer.command` gives that command line): the method's native render
at the view's height, depth of field on it (:func:`holo2d.render.dof.render_dof`'s
steps), the output conditioning (SPEC §6) and the exposure gain, in that order.
What a control change needs again is cached: per PoV the all-in-focus render
and its pixel patch-size map, so that a focus or aperture change only re-runs
the depth-of-field compositing.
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

#: the viewer's method choice -> the registered method
METHODS = {"default": "rpbe", "dapbe": "dapbe", "sspbe": "sspbe", "refocus": "refocus"}
#: views are rendered at most this tall (the screen's size; zoom shows it larger)
DISPLAY_HEIGHT = 720
_CACHE = 24


@dataclass(frozen=True)
class ViewParams:
    """What the page asks for."""

    method: str = "default"
    focus: float | None = None
    pov_x: float = 0.0
    pov_y: float = 0.0
    aperture: float = 0.0
    stereo: str = "none"          # none | anaglyph | side-by-side
    baseline: float = 4.0
    preview: bool = False         # depth of field at half resolution: the quick first answer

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
        # the numbers the command line carries (printed with %g): the same pixels
        g = lambda v: None if v is None else float(f"{float(v):g}")  # noqa: E731
        return ViewParams(self.method, g(self.focus), g(self.pov_x), g(self.pov_y),
                          g(self.aperture), self.stereo, g(self.baseline), bool(self.preview))


class Viewer:
    """A raw's 4D view, camera and caches; :meth:`render` gives a view's image.

    Parameters
    ----------
    raw : path
        The holoscopic image.
    camera : path, optional
        Camera TOML; without it the grid is detected (:func:`holo2d.api.detect_camera`).
    height : int, optional
        The views' height (default the X plane's, at most :data:`DISPLAY_HEIGHT`).
    """

    def __init__(self, raw, camera=None, height: int | None = None):
        from holo2d import api
        from holo2d.camera import Camera
        from holo2d.preprocess import exposure_gain, white_point

        self.raw = Path(raw)
        self.camera_path = None if camera is None else Path(camera)
        image = api.read(self.raw)
        cam = Camera.load(self.camera_path) if self.camera_path else api.detect_camera(image)
        self.gain = exposure_gain(image, white=white_point(image))
        self.lf = api.prepare(image, cam, owned=True)
        self.raw_preview = _preview(image, cam)
        del image
        from holo2d.render.projection import output_shape
        native = output_shape(self.lf)[0]
        self.height = int(height) if height else min(native, DISPLAY_HEIGHT)
        self.lock = threading.Lock()
        self._renders: OrderedDict = OrderedDict()
        self._maps: OrderedDict = OrderedDict()
        pm = self._render("rpbe", (0.0, 0.0), None)[1]
        self.m_range = (float(np.nanmin(pm)), float(np.nanmax(pm)))
        self.default_focus = float(np.nanmedian(pm))

    # ------------------------------------------------------------ info
    @property
    def pov_limit(self) -> float:
        ny, nx = self.lf.samples
        return float(min(nx, ny)) / 2 - 1

    def info(self) -> dict:
        cam = self.lf.camera
        return {"raw": self.raw.name, "height": self.height, "m_range": self.m_range,
                "focus": self.default_focus, "pov_limit": self.pov_limit,
                "pitch": [cam.pitch_x, cam.pitch_y], "grid": cam.grid,
                "micro_images": list(self.lf.grid_shape[::-1]), "methods": list(METHODS)}

    # ------------------------------------------------------------ rendering
    def _render(self, method: str, pov, patch):
        """The method's native render at the view height and its per-micro-image map (cached)."""
        from holo2d import api

        key = (method, pov, patch)
        hit = self._renders.get(key)
        if hit is not None:
            self._renders.move_to_end(key)
            return hit
        m = api.get_method(method)
        params = api.check_options(method, patch)
        if m.has_patch_map:
            res = m.func(self.lf, pov=pov, out_height=self.height, return_intermediates=True,
                         **params)
            out = (res.image, res.patch_map)
        else:
            out = (m.func(self.lf, pov=pov, out_height=self.height, **params), None)
        self._renders[key] = out
        while len(self._renders) > _CACHE:
            self._renders.popitem(last=False)
        return out

    def pixel_map(self, method: str, pov) -> np.ndarray:
        """The pixel patch-size map of a method's render at ``pov`` (cached)."""
        from holo2d.render.dof import pixel_patch_sizes

        key = (method, pov)
        hit = self._maps.get(key)
        if hit is None:
            image, pm = self._render(method, pov, None)
            hit = pm if pm.shape == image.shape[:2] else pixel_patch_sizes(
                self.lf, pm, image.shape[:2], pov)
            self._maps[key] = hit
            while len(self._maps) > _CACHE:
                self._maps.popitem(last=False)
        return hit

    def _one(self, p: ViewParams, pov) -> np.ndarray:
        from holo2d.output import condition
        from holo2d.render.dof import depth_of_field
        from holo2d.render.projection import output_shape

        method = METHODS[p.method]
        patch = self.focus_of(p) if method == "sspbe" else None
        image, pm = self._render(method, pov, patch)
        if p.aperture > 0 and pm is not None:
            pix = self.pixel_map(method, pov)
            scale = image.shape[0] / output_shape(self.lf)[0]
            if p.preview and min(image.shape[:2]) >= 64:
                image = _half_dof(image, pix, self.focus_of(p), p.aperture, scale)
            else:
                image = depth_of_field(image, pix, self.focus_of(p), p.aperture, scale=scale)
        x0, y0, x1, y1 = self.lf.extent
        image = condition(image, self.height, (x1 - x0) / (y1 - y0), "crop")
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
                return self._one(p, (p.pov_x, p.pov_y))
            (_, left), (_, right) = api.view_povs(p.baseline, None, None, (p.pov_x, p.pov_y))
            a, b = self._one(p, left), self._one(p, right)
        if p.stereo == "side-by-side":
            return np.concatenate([a, b], axis=1)
        return api.anaglyph(a, b, True)

    def depth_at(self, p: ViewParams, x: float, y: float) -> float:
        """The patch size at view position ``(x, y)`` (fractions of the width and height)."""
        p = p.checked(self)
        with self.lock:
            pix = self.pixel_map("rpbe", (p.pov_x, p.pov_y))
        h, w = pix.shape
        r = min(h - 1, max(0, int(y * h)))
        c = min(w - 1, max(0, int(x * w)))
        v = float(pix[r, c])
        return v if np.isfinite(v) else self.default_focus

    def patch_map_view(self, p: ViewParams) -> np.ndarray:
        """The patch-size map as a colour picture (viridis, with its scale) at the view's size."""
        from holo2d.output import patch_map_image

        p = p.checked(self)
        method = METHODS[p.method] if METHODS[p.method] in ("rpbe", "dapbe") else "rpbe"
        with self.lock:
            image, pm = self._render(method, (p.pov_x, p.pov_y), None)
        return patch_map_image(pm, image.shape[:2])

    # ------------------------------------------------------------ reproduction
    def command(self, p: ViewParams, out: str = "view.png") -> str:
        """The ``holo2d extract`` command line that writes this view's pixels."""
        p = p.checked(self)
        method = METHODS[p.method]
        args = ["holo2d", "extract", str(self.raw), "-o", out]
        if self.camera_path:
            args += ["--camera", str(self.camera_path)]
        args += ["--method", method]
        if method == "sspbe":
            args += ["--patch", f"{self.focus_of(p):g}"]
        if (p.pov_x, p.pov_y) != (0.0, 0.0):
            args += [f"--pov={p.pov_x:g},{p.pov_y:g}"]
        if p.aperture > 0 and method in ("rpbe", "dapbe"):
            args += ["--focus", f"{self.focus_of(p):g}", "--dof", f"{p.aperture:g}"]
        args += ["--height", str(self.height)]
        if p.stereo != "none":
            args += ["--stereo", f"{p.baseline:g}",
                     "--anaglyph" if p.stereo == "anaglyph" else "--side-by-side"]
        return shlex.join(args)


def _half_dof(image, pix, focus, aperture, scale):
    """Depth of field computed at half resolution and scaled back: a quarter of the work.

    The page shows it while the full-resolution view (the one downloads and
    the command line reproduce) is rendered.
    """
    from holo2d.render.dof import depth_of_field

    h, w = (image.shape[0] // 2) * 2, (image.shape[1] // 2) * 2
    small = image[:h, :w].reshape(h // 2, 2, w // 2, 2, *image.shape[2:]).mean((1, 3))
    pm = pix[:h:2, :w:2]
    out = depth_of_field(small, pm, focus, aperture, scale=scale / 2)
    full = image.copy()
    full[:h, :w] = np.repeat(np.repeat(out, 2, axis=0), 2, axis=1)
    return full


def _preview(image: np.ndarray, camera, height: int = DISPLAY_HEIGHT) -> np.ndarray:
    """The raw, box-scaled to at most ``height`` rows, with the detected grid drawn on it.

    Each micro-image's pitch cell is outlined in yellow and its centre marked in red
    (the grid of SPEC §2, pre-processing's crop included).
    """
    from PIL import Image, ImageDraw

    from holo2d.preprocess import preprocess

    pre = preprocess(image, camera)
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
