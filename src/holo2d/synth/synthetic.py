"""``synthesize``: a named scene rendered by a camera, with its ground truth at hand."""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.synth.render import (BAYER_PATTERN, depth_edge_mask, extent, ground_truth,
                                 patch_size_map, preprocessed_shape, render_raw)
from holo2d.synth.layers import Scene
from holo2d.synth.catalogue import build_scene

__all__ = ["Synthetic", "synthesize", "default_shape", "DEFAULT_PITCH", "DEFAULT_MICRO_IMAGES"]

#: pitch of the default camera, ``Camera(pitch_x=DEFAULT_PITCH)``
DEFAULT_PITCH = 36.0
#: ``(K, L)`` complete micro-images of the default raw image (columns, rows)
DEFAULT_MICRO_IMAGES = (10, 8)

RENDER_OPTIONS = ("vignetting", "aperture", "defocus", "focus", "noise", "poisson", "bayer", "prefilter")


def default_shape(camera: Camera, micro_images=DEFAULT_MICRO_IMAGES) -> tuple[int, int]:
    """The smallest raw ``(H, W)`` holding ``K x L`` complete micro-images from (0, 0).

    With the default offset (pitch / 2) and an integer pitch this is a whole
    number of micro-images, so the X extent is the full image.
    """
    k, l = (int(v) for v in micro_images)
    if k < 1 or l < 1:
        raise InputError(f"micro_images must be positive (K, L), got {micro_images!r}")
    ny, nx = camera.samples
    cx, cy = camera.centre(np.arange(k)[None, :], np.arange(l)[:, None])
    cx, cy = np.broadcast_arrays(cx, cy)
    w = math.ceil(float(cx.max()) + nx / 2 - 1e-6)
    h = math.ceil(float(cy.max()) + ny / 2 - 1e-6)
    up, down, left, right = camera.crop
    return h + up + down, w + left + right


@dataclass(eq=False)
class Synthetic:
    """A rendered synthetic holoscopic image and its ground truth.

    Attributes
    ----------
    raw : (H, W[, 3]) float32 array
        The raw sensor image (a 2D mosaic when rendered with ``bayer``).
    camera : Camera
        The true geometry (``crop`` set when rendered with a ``border``).
    scene : Scene
    metadata : dict
        Every option of the rendering (JSON-able; written as ``scene.json``).
    """

    raw: np.ndarray
    camera: Camera
    scene: Scene
    metadata: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` of the raw image."""
        return self.raw.shape[:2]

    def gt(self, pov=(0, 0), out_height: int | None = None) -> np.ndarray:
        """Ground-truth 2D image, see :func:`holo2d.synth.ground_truth`."""
        return ground_truth(self.scene, self.camera, self.shape, pov, out_height)

    def patch_map(self, pov=(0, 0), per: str = "micro_image", out_height: int | None = None) -> np.ndarray:
        """Ground-truth patch sizes, ``(L, K)`` per micro-image by default,
        see :func:`holo2d.synth.patch_size_map`."""
        return patch_size_map(self.scene, self.camera, self.shape, pov, per, out_height)

    def dof_gt(self, focus: float, aperture: float, pov=(0, 0),
               out_height: int | None = None) -> np.ndarray:
        """Depth-of-field ground truth, see :func:`holo2d.synth.dof_ground_truth`."""
        from holo2d.synth.dof import dof_ground_truth
        return dof_ground_truth(self.scene, self.camera, self.shape, focus, aperture, pov,
                                out_height)

    def edges(self, pov=(0, 0), width: float = 2.0, out_height: int | None = None) -> np.ndarray:
        """Depth-edge mask, see :func:`holo2d.synth.depth_edge_mask`."""
        return depth_edge_mask(self.scene, self.camera, self.shape, pov, width, out_height)


def synthesize(name: str, *, camera: Camera | None = None, shape=None, seed: int = 0,
               supersample: int = 4, micro_images=DEFAULT_MICRO_IMAGES, border: int = 0,
               **options) -> Synthetic:
    """Render the named scene through a camera: raw image plus ground truth.

    Parameters
    ----------
    name : str
        A key of :data:`holo2d.synth.SCENES` (``plane``, ``three_planes``,
        ``slanted``, ``smooth``, ``periodic``, ``random``).
    camera : Camera, optional
        Default ``Camera(pitch_x=36)`` (square, upright, offset pitch / 2).
    shape : (H, W), optional
        Raw image size before ``border``; default :func:`default_shape` for
        ``micro_images`` (10 x 8 complete micro-images: 288 x 360 px at the
        default pitch, rendered in well under a second).
    seed : int
        Seeds the scene (``random``) and the sensor noise: same seed, same bytes.
    supersample : int
        Sub-samples per pixel and axis (:func:`holo2d.synth.render_raw`).
    micro_images : (K, L)
        Complete micro-images of the default shape.
    border : int
        Incomplete border micro-images: the raw image grows by ``border`` px
        on every side (cut micro-images) and the returned camera's ``crop``
        removes them again (SPEC §2, thesis Eq. 7).
    **options
        Rendering options of :func:`holo2d.synth.render_raw`
        (``vignetting``, ``aperture``, ``defocus``, ``focus``, ``noise``,
        ``poisson``, ``bayer``, ``prefilter``), anything else goes to the
        scene builder (e.g. ``gray=True``, ``patch_size=8`` for ``plane``,
        ``patch_sizes=(14, 10, 6)``, ``m_range=(6, 13)`` for ``slanted``).

    Returns
    -------
    Synthetic

    Examples
    --------
    >>> s = synthesize("three_planes")
    >>> s.raw.shape, s.gt().shape, s.patch_map().shape
    ((288, 360, 3), (288, 360, 3), (8, 10))
    >>> s.gt(out_height=64).shape
    (64, 80, 3)
    """
    camera = Camera(pitch_x=DEFAULT_PITCH) if camera is None else camera
    if not isinstance(camera, Camera):
        raise InputError(f"camera must be a holo2d Camera, got {type(camera).__name__}")
    seed = int(seed)
    b = int(border)
    if b != border or b < 0:
        raise InputError(f"border must be a non-negative number of pixels, got {border!r}")
    defaulted = shape is None
    shape = default_shape(camera, micro_images) if defaulted else tuple(int(v) for v in shape[:2])
    pre = preprocessed_shape(camera, shape)
    if b:
        camera = camera.replace(crop=tuple(c + b for c in camera.crop))
        shape = (shape[0] + 2 * b, shape[1] + 2 * b)
    render_opts = {k: options.pop(k) for k in RENDER_OPTIONS if k in options}
    scene_opts = dict(options)
    mu = 0.5 * sum(camera.mu)
    scene = build_scene(name, pre, mu, seed=seed, margin=b, **scene_opts)
    rng = np.random.default_rng([seed, 0x5EED])
    raw = render_raw(scene, camera, shape, supersample, rng=rng, **render_opts)
    ext = extent(camera, shape)
    grid = camera.centres(pre).shape[:2]
    meta = {
        "scene": name, "description": scene.description, "seed": seed,
        "shape": list(shape), "preprocessed_shape": list(pre), "border": b,
        "micro_images": list(micro_images) if defaulted else None,
        "camera": camera.to_dict(), "mu": list(camera.mu), "supersample": int(supersample),
        "render": {"vignetting": 0.0, "aperture": 0.0, "defocus": 0.0, "focus": None,
                   "noise": 0.0, "poisson": None, "bayer": False, "prefilter": True, **render_opts},
        "bayer_pattern": BAYER_PATTERN if render_opts.get("bayer") else None,
        "scene_options": scene_opts, "extent": list(ext), "grid_shape": [int(grid[0]), int(grid[1])],
        "layers": scene.summary()["layers"], "channels": scene.channels,
        "m_range": list(scene.m_range),
    }
    if meta["render"]["focus"] is None and meta["render"]["defocus"]:
        lo, hi = scene.m_range
        meta["render"]["focus"] = 0.5 * (lo + hi)
    return Synthetic(raw, camera, scene, _jsonable(meta))


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return obj
