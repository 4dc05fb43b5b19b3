"""Lens types of a multi-focus camera (SPEC §2 ``lens_types``): which micro-image is which type.

A multi-focus camera (Raytrix) interleaves several types of micro-lens,
each focused at its own depth; every micro-image belongs to the sub-lattice
of its type (:func:`lens_colour`), and a :class:`LensType` names one member
micro-image of its sub-lattice and the patch size at which it is sharp.
:class:`holo2d.camera.Camera` carries them as ``lens_types``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from holo2d.errors import InputError

__all__ = ["LensType", "lens_colour"]


def _finite_positive(name, value):
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{name} must be a positive finite number of pixels, got {value}; "
                         "give the micro-image pitch, e.g. --pitch 75")
    return value


def lens_colour(k, l, grid: str, n_types: int):
    """The sub-lattice (0 .. n_types - 1) of micro-image (k, l) in a multi-focus grid (SPEC §2).

    The micro-images of ``n_types`` lens types interleave so that no two
    neighbours are alike.  On a hexagonal grid (odd rows shifted by
    ``+pitch_x / 2``) the only such arrangement of three types is the
    three-colouring of the triangular lattice,
    ``(k + 2 (l mod 2)) mod 3``: the six neighbours of every micro-image
    belong to the two other types, and a type's own nearest members lie
    ``sqrt(3) pitch_x`` apart (Raytrix's ``sub_grid_base``).  On a square grid
    ``(k + (n - 1) l) mod n`` keeps the four edge neighbours apart.  Which
    type is which sub-lattice is set by each type's ``offset``
    (:class:`LensType`).  ``k`` and ``l`` broadcast.

    Examples
    --------
    >>> lens_colour(np.arange(4), 0, "hex", 3).tolist(), lens_colour(np.arange(4), 1, "hex", 3).tolist()
    ([0, 1, 2, 0], [2, 0, 1, 2])
    """
    k = np.asarray(k, np.int64)
    l = np.asarray(l, np.int64)
    if n_types <= 1:
        return np.zeros(np.broadcast(k, l).shape, np.int64)
    if grid == "hex":
        if n_types != 3:
            raise InputError(f"a hexagonal grid interleaves 3 lens types (no two neighbours alike), "
                             f"got {n_types}; list 1 or 3 lens_types")
        return np.mod(k + 2 * np.mod(l, 2), 3)
    return np.mod(k + (n_types - 1) * l, n_types)


@dataclass(frozen=True)
class LensType:
    """One type of micro-lens of a multi-focus camera (SPEC §2 ``lens_types``).

    Parameters
    ----------
    offset : (int, int)
        ``(k, l)`` of one micro-image of this type: its position in the
        lattice.  Every micro-image of the same sub-lattice
        (:func:`lens_colour`) is of this type.
    focus_patch : float
        The patch size ``M`` (samples) at which this type is sharpest.  A
        point at patch size ``M`` is blurred by a disc of about
        ``|M - focus_patch|`` raw samples (thin lens).
    depth_range : (float, float), optional
        The type's range of Raytrix virtual depth ``v = pitch / M``
        (RayCalibData ``depth_range``); ``None`` when not known.
    """

    offset: tuple = (0, 0)
    focus_patch: float = 0.0
    depth_range: tuple | None = None

    def __post_init__(self):
        set_ = object.__setattr__
        try:
            off = tuple(int(round(float(o))) for o in self.offset)
        except (TypeError, ValueError):
            raise InputError(f"lens type offset must be 2 integers (k, l), got {self.offset!r}") from None
        if len(off) != 2:
            raise InputError(f"lens type offset must be 2 integers (k, l), got {self.offset!r}")
        set_(self, "offset", off)
        set_(self, "focus_patch", _finite_positive("lens type focus_patch", self.focus_patch))
        if self.depth_range is not None:
            try:
                lo, hi = (float(v) for v in self.depth_range)
            except (TypeError, ValueError):
                raise InputError("lens type depth_range must be 2 virtual depths (min, max), "
                                 f"got {self.depth_range!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
                raise InputError(f"lens type depth_range must satisfy 0 < min < max, got {[lo, hi]}")
            set_(self, "depth_range", (lo, hi))

    def to_dict(self) -> dict:
        d = {"offset": list(self.offset), "focus_patch": self.focus_patch}
        if self.depth_range is not None:
            d["depth_range"] = list(self.depth_range)
        return d


def _lens_types(value, grid: str) -> tuple:
    """Validate a ``lens_types`` list: LensType or dicts, one per sub-lattice."""
    try:
        types = tuple(t if isinstance(t, LensType) else LensType(**dict(t)) for t in value)
    except TypeError as exc:
        raise InputError(f"lens_types must be a list of {{offset, focus_patch[, depth_range]}}, "
                         f"got {value!r} ({exc})") from None
    if len(types) > 1:
        colours = [int(lens_colour(*t.offset, grid, len(types))) for t in types]
        if sorted(colours) != list(range(len(types))):
            raise InputError(f"lens_types offsets {[list(t.offset) for t in types]} do not name "
                             f"{len(types)} different sub-lattices of the {grid} grid; give one "
                             "micro-image (k, l) of each type, no two neighbours")
    return types
