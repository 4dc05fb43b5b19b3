"""holo2d: all-in-focus 2D images from 3D holoscopic (plenoptic 2.0) images.

The data flow follows thesis Fig. 4.1::

    read -> Camera (grid) -> preprocess -> light_field (4D view)
         -> method (patch sizes, integral projection, blending) -> condition

Every name below is loaded on first use, so ``import holo2d`` (and the
command line's start) costs no NumPy, SciPy or numba until something is
computed (docs/benchmarks.md).

Quick start
-----------
>>> import holo2d                                      # doctest: +SKIP
>>> raw = holo2d.read("raw.png")                       # doctest: +SKIP
>>> img = holo2d.extract(raw, holo2d.Camera(pitch_x=75, inverted=True))  # doctest: +SKIP
"""
import os as _os

from holo2d.errors import InputError

__version__ = "0.1.0"

# The compiled core's OpenMP threads sleep when they have no work instead of
# spinning: its parallel regions are few and long, and on a busy machine a
# spinning thread takes the core from the one doing the work (a small
# extraction: 0.99-1.02 s spinning, 0.73-0.76 s sleeping, at a load of 2;
# docs/benchmarks.md).  Read once, when the first compiled module loads; a
# value the user set is kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

#: public name -> (module, attribute); attribute None = the module itself
_LAZY = {
    "extract": ("holo2d.api", "extract"), "prepare": ("holo2d.api", "prepare"),
    "read": ("holo2d.api", "read"), "render": ("holo2d.api", "render"),
    "Camera": ("holo2d.camera", "Camera"), "LightField": ("holo2d.camera", "LightField"),
    "light_field": ("holo2d.camera", "light_field"),
    "read_raycalib": ("holo2d.raycalib", "read_raycalib"),   # Raytrix RayCalibData XML -> Camera
    "read_image": ("holo2d.io", "read_image"), "read_sequence": ("holo2d.io", "read_sequence"),
    "write_image": ("holo2d.io", "write_image"),
    "rpbe": ("holo2d.render.rpbe", "rpbe"),           # the default all-in-focus method
    "dapbe": ("holo2d.render.dapbe", "dapbe"),       # the thesis's method
    "calibrate": ("holo2d.calibrate", "calibrate"),
    "extract_sequence": ("holo2d.sequence", "extract_sequence"),
    "methods": ("holo2d.methods", None), "synth": ("holo2d.synth", None),
    "metrics": ("holo2d.metrics", None),
}

__all__ = ["InputError", *_LAZY]


def __getattr__(name):
    try:
        module, attr = _LAZY[name]
    except KeyError:
        raise AttributeError(f"module 'holo2d' has no attribute {name!r}") from None
    import importlib

    mod = importlib.import_module(module)
    return mod if attr is None else getattr(mod, attr)


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
