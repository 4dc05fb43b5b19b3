"""holo2d: all-in-focus 2D images from 3D holoscopic (plenoptic 2.0) images.

The data flow follows thesis Fig. 4.1::

    read -> Camera (grid) -> preprocess -> light_field (4D view)
         -> method (patch sizes, integral projection, blending) -> condition

Quick start
-----------
>>> import holo2d                                      # doctest: +SKIP
>>> raw = holo2d.read("raw.png")                       # doctest: +SKIP
>>> img = holo2d.extract(raw, holo2d.Camera(pitch_x=75, inverted=True))  # doctest: +SKIP
"""
from holo2d.api import extract, prepare, read, render
from holo2d.camera import Camera, LightField, light_field
from holo2d.errors import InputError
from holo2d.io import read_image, read_sequence, write_image

__version__ = "0.1.0"

__all__ = ["Camera", "LightField", "light_field", "read", "read_image", "read_sequence",
           "write_image", "prepare", "render", "extract", "InputError", "rpbe", "dapbe",
           "calibrate", "methods", "extract_sequence"]


def __getattr__(name):  # lazy: heavy or optional parts load on first use
    if name == "rpbe":  # the default all-in-focus method (a function)
        from holo2d.render.rpbe import rpbe
        return rpbe
    if name == "dapbe":  # the thesis's method: the module holo2d.dapbe (its function: .dapbe)
        import holo2d.dapbe as dapbe
        return dapbe
    if name == "calibrate":
        from holo2d.calibrate import calibrate
        return calibrate
    if name == "extract_sequence":
        from holo2d.sequence import extract_sequence
        return extract_sequence
    if name == "methods":
        import holo2d.methods as methods
        return methods
    if name == "synth":
        import holo2d.synth as synth
        return synth
    if name == "metrics":
        import holo2d.metrics as metrics
        return metrics
    raise AttributeError(f"module 'holo2d' has no attribute {name!r}")
