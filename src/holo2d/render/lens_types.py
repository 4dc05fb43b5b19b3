"""Multi-focus cameras: how sharp each micro-image's lens type is at a patch size.

A multi-focus camera (SPEC §2 ``lens_types``, e.g. Raytrix) interleaves
micro-lenses of a few types, type ``t`` focused at the patch size ``M_t``.
A scene point of patch size ``M`` is blurred in a type-``t`` micro-image by
a disc of diameter about ``b_t = |M - M_t|`` sensor samples (thin lens).
Rendering uses this twice (docs/rpbe.md, "Multi-focus cameras"):

* **weights** (:func:`type_weights`): a micro-image used at patch size
  ``PS`` counts with ``w = exp(-(b - b*)^2 / (2 tau^2))``, ``b*`` the blur of
  the sharpest type at that ``PS``: the sharpest type gets weight 1, a type
  one focus step blurrier (3 samples on a camera of types 6, 9, 12) about
  ``exp(-4.5) = 0.011``, so a blurred type never mixes in where a
  sharp one sees the same point, and still fills in where none does;
* **depth from the sharp types**: see :mod:`holo2d.render.rpbe`.
"""
from __future__ import annotations

import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError

__all__ = ["focus_map", "type_weights", "has_lens_types", "resolve", "TAU"]

#: the blur (sensor samples) beyond the sharpest type's at which a type's weight falls to
#: exp(-1/2)
TAU = 1.0


def has_lens_types(lf: LightField) -> bool:
    """The camera has more than one lens type (a multi-focus camera)."""
    return len(lf.camera.lens_types) > 1


def resolve(lf: LightField, lens_types) -> bool:
    """The ``lens_types`` option of a method: ``None`` = use them when the camera has them."""
    if lens_types is None:
        return has_lens_types(lf)
    if lens_types and not lf.camera.lens_types:
        raise InputError("lens_types=True needs a camera with lens_types (SPEC §2); "
                         "give --camera with its lens types")
    return bool(lens_types) and bool(lf.camera.lens_types)


def focus_map(lf: LightField) -> np.ndarray:
    """``(L, K)``: the focus patch size ``M_t`` of every micro-image's lens type."""
    foci = np.array([t.focus_patch for t in lf.camera.lens_types], np.float64)
    return foci[lf.lens_types]


def type_weights(lf: LightField, patch_size, tau: float = TAU) -> np.ndarray:
    """Weight of every micro-image at a patch size, by how sharp its type is there.

    ``w = exp(-(b - b*)^2 / (2 tau^2))`` with ``b = |PS - M_t|`` the blur
    diameter (sensor samples) of the micro-image's type at ``PS`` and ``b*``
    the smallest blur of any type at that ``PS`` (SPEC §2 thin-lens defocus).

    Parameters
    ----------
    lf : LightField
        With ``camera.lens_types``.
    patch_size : float or (L, K) or (P, L, K) array
        The patch size each micro-image is rendered at.
    tau : float
        Blur tolerance in samples.

    Returns
    -------
    weights : array of ``patch_size``'s broadcast shape with (L, K), in (0, 1]

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> cam = Camera(pitch_x=10, grid="hex", lens_types=[
    ...     {"offset": (0, 0), "focus_patch": 3}, {"offset": (1, 0), "focus_patch": 4},
    ...     {"offset": (2, 0), "focus_patch": 5}])
    >>> lf = light_field(np.zeros((40, 60), np.float32), cam)
    >>> w = type_weights(lf, 3.0)
    >>> lf.lens_types[0, :3].tolist(), np.round(w[0, :3], 3).tolist()
    ([0, 1, 2], [1.0, 0.411, 0.028])
    """
    foci = np.array([t.focus_patch for t in lf.camera.lens_types], np.float64)
    ps = np.asarray(patch_size, np.float64)
    f = foci[lf.lens_types]
    blur = np.abs(ps - f)
    best = np.min(np.abs(ps[..., None] - foci), axis=-1)
    return np.exp(-0.5 * ((blur - best) / float(tau)) ** 2)
