"""The camera: the micro-lens grid model of SPEC §2, and the 4D light-field view.

A :class:`Camera` is a small immutable description of where the micro-images
lie on the sensor.  Everything else in holo2d stands on it: the centre of
micro-image ``(k, l)`` (column ``k``, row ``l``) is::

    c_kl = offset + R(rotation) @ (k * pitch_x + h_l, l * pitch_y)

with ``h_l = pitch_x / 2`` on odd rows of a hexagonal grid and 0 otherwise, and
``R`` the 2x2 rotation in (x, y) image coordinates (y down, so a positive angle
turns the rows clockwise on screen).  Positions are continuous: pixel ``i``
spans ``[i, i + 1)`` and its centre is ``i + 0.5``.

All positions (``offset`` and the centres) refer to the *pre-processed* image,
i.e. after the crop window (thesis Eq. 7) and the optional 180° rotation
(Eq. 8) have been applied, as the thesis does from §4.2.1.2 on.

The 4D view ``lf[l, k, v, u]`` holds the ``n_y x n_x`` samples of every
*complete* micro-image (``n = floor(pitch)`` per axis), at unit spacing on the
sensor and centred on ``c_kl``: sample ``(u, v)`` sits at
``c_kl + (u - (n_x - 1) / 2, v - (n_y - 1) / 2)``.  Where the grid is aligned
with the pixels (integer pitch, no rotation, square grid, ``offset - n/2``
integer) this is a zero-copy reshape of the image; otherwise the samples are
resampled once, bilinearly.  Unit spacing keeps the meaning of a patch size
``M`` (a disparity in sensor samples) exact; the float centres keep the true
grid, so every method works on fractional, rotated and hexagonal grids with
the same code.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from holo2d.errors import InputError
from holo2d.lenses import LensType, _finite_positive, _lens_types, lens_colour
from holo2d.lightfield import LightField, bilinear_gather, cell_bounds, light_field

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Camera", "LensType", "LightField", "light_field", "cell_bounds", "bilinear_gather",
           "lens_colour"]

GRIDS = ("square", "hex")


@dataclass(frozen=True)
class Camera:
    """The micro-lens grid of a holoscopic camera (SPEC §2).

    Parameters
    ----------
    pitch_x, pitch_y : float
        Micro-image pitch in pixels along a row and between rows.  ``pitch_y``
        defaults to ``pitch_x`` (square) or ``pitch_x * sqrt(3) / 2`` (hex).
    offset_x, offset_y : float, optional
        Continuous position of the centre of micro-image (0, 0) in the
        pre-processed image; default ``pitch / 2``.
    rotation : float
        Angle of the grid's row direction from the image x-axis, degrees.
    grid : {'square', 'hex'}
        Hexagonal grids shift odd rows by ``+pitch_x / 2``.
    inverted : bool
        Micro-image content rotated 180° (Keplerian optics).
    crop : (4,) tuple of int
        ``(up, down, left, right)`` samples removed first (thesis Eq. 7).
    rotate180 : bool
        Rotate the whole cropped image by 180° (thesis Eq. 8).
    aperture_radius : float, optional
        Radius in pixels of the lit disc of each micro-image (circular
        micro-lens apertures with dark gaps between them).  ``None`` (the
        default, and what a TOML file without the key means): no aperture
        model, the whole pitch cell is image.
    vignetting : tuple of float
        Relative gain of the micro-lens across its aperture, sampled at
        ``rho = r / aperture_radius = i / (n - 1)``, ``i = 0 .. n - 1``
        (linear in between; ``()`` = flat).  Only meaningful with
        ``aperture_radius``.  See :meth:`aperture_gain`.
    lens_types : tuple of LensType
        The micro-lens types of a multi-focus camera (SPEC §2); ``()`` (the
        default, and what a file without the key means) is one type, sharp
        everywhere.  See :meth:`lens_type`.

    Examples
    --------
    >>> cam = Camera(pitch_x=10)
    >>> cam.centre(2, 1)
    (25.0, 15.0)
    """

    pitch_x: float
    pitch_y: float | None = None
    offset_x: float | None = None
    offset_y: float | None = None
    rotation: float = 0.0
    grid: str = "square"
    inverted: bool = False
    crop: tuple = (0, 0, 0, 0)
    rotate180: bool = False
    aperture_radius: float | None = None
    vignetting: tuple = ()
    lens_types: tuple = ()

    def __post_init__(self):
        set_ = object.__setattr__
        if self.grid not in GRIDS:
            raise InputError(f"grid must be 'square' or 'hex', got {self.grid!r}")
        px = _finite_positive("pitch_x", self.pitch_x)
        if self.pitch_y is None:
            py = px * math.sqrt(3) / 2 if self.grid == "hex" else px
        else:
            py = _finite_positive("pitch_y", self.pitch_y)
        set_(self, "pitch_x", px)
        set_(self, "pitch_y", py)
        for name, default in (("offset_x", px / 2), ("offset_y", py / 2)):
            value = getattr(self, name)
            value = default if value is None else float(value)
            if not math.isfinite(value):
                raise InputError(f"{name} must be a finite number, got {value}")
            set_(self, name, value)
        rot = float(self.rotation)
        if not math.isfinite(rot) or abs(rot) > 45:
            raise InputError(f"rotation must be a finite angle within ±45 degrees, got {rot}")
        set_(self, "rotation", rot)
        try:
            crop = tuple(int(c) for c in self.crop)
        except (TypeError, ValueError):
            raise InputError(f"crop must be 4 integers (up, down, left, right), got {self.crop!r}") from None
        if len(crop) != 4 or min(crop) < 0:
            raise InputError(f"crop must be 4 non-negative integers (up, down, left, right), got {self.crop!r}")
        set_(self, "crop", crop)
        set_(self, "inverted", bool(self.inverted))
        set_(self, "rotate180", bool(self.rotate180))
        if self.aperture_radius is not None:
            set_(self, "aperture_radius", _finite_positive("aperture_radius", self.aperture_radius))
        try:
            vig = tuple(float(v) for v in self.vignetting)
        except (TypeError, ValueError):
            raise InputError(f"vignetting must be a list of gains, got {self.vignetting!r}") from None
        if vig and (len(vig) < 2 or not all(math.isfinite(v) and 0 < v <= 1.5 for v in vig)):
            raise InputError("vignetting must list at least 2 finite gains in (0, 1.5] from the "
                             f"aperture centre to its rim, got {list(vig)}")
        set_(self, "vignetting", vig)
        set_(self, "lens_types", _lens_types(self.lens_types, self.grid))

    # ----------------------------------------------------------------- geometry
    @property
    def pitch(self) -> float:
        """The mean pitch ``mu`` (the thesis's micro-image size) in pixels."""
        return 0.5 * (self.pitch_x + self.pitch_y)

    @property
    def mu(self) -> tuple[float, float]:
        """``(mu_x, mu_y)``: the scale of the X-plane mapping per axis (SPEC §3).

        ``X = c_k +/- (s - c_k) * mu / M``.  For a square grid this is the pitch
        per axis; for a hexagonal grid every neighbour is ``pitch_x`` away, so
        the mapping is isotropic with ``mu = pitch_x``.  Either way a scene
        element of patch size ``M`` moves by ``M`` samples between adjacent
        micro-images.
        """
        if self.grid == "hex":
            return self.pitch_x, self.pitch_x
        return self.pitch_x, self.pitch_y

    @property
    def samples(self) -> tuple[int, int]:
        """``(n_y, n_x)``: samples per micro-image in the 4D view.

        ``n = floor(pitch)`` (plus a 1e-6 tolerance), so the sample box of a
        micro-image never leaves its pitch cell on a fractional grid.
        """
        return (max(1, int(math.floor(self.pitch_y + 1e-6))),
                max(1, int(math.floor(self.pitch_x + 1e-6))))

    def patch_offset(self, pov) -> tuple[float, float]:
        """Sensor offset of the PoV patch centre from ``c_k`` (docs/conventions.md).

        ``pov`` is read in the upright frame: ``+pov`` on the sensor for
        upright micro-images, ``-pov`` for inverted ones (read rotated by
        180°), so that a PoV shows the scene from the same side whatever the
        optics (SPEC §4's ``GT(X) = T(X + pov * mu / M)``).
        """
        px, py = float(pov[0]), float(pov[1])
        return (-px, -py) if self.inverted else (px, py)

    def aperture_gain(self, du, dv) -> np.ndarray:
        """Relative gain of the micro-lens at sensor offsets ``(du, dv)`` from its centre.

        The lens-aperture model (docs/conventions.md): 0 outside the disc of
        :attr:`aperture_radius`, inside it the :attr:`vignetting` profile
        (linear in ``rho = r / radius``), 1 everywhere without a model.
        ``du`` and ``dv`` broadcast.

        Examples
        --------
        >>> cam = Camera(pitch_x=10, aperture_radius=4, vignetting=(1.0, 0.5))
        >>> cam.aperture_gain(np.array([0.0, 2.0, 4.5]), 0.0).tolist()
        [1.0, 0.75, 0.0]
        """
        du, dv = np.broadcast_arrays(np.asarray(du, np.float64), np.asarray(dv, np.float64))
        if self.aperture_radius is None:
            return np.ones(du.shape)
        rho = np.hypot(du, dv) / self.aperture_radius
        if self.vignetting:
            prof = np.asarray(self.vignetting)
            gain = np.interp(rho, np.linspace(0.0, 1.0, prof.size), prof)
        else:
            gain = np.ones(du.shape)
        return np.where(rho <= 1.0, gain, 0.0)

    def lens_type(self, k, l) -> np.ndarray:
        """Index into :attr:`lens_types` of micro-image (k, l); all 0 for one type.

        Examples
        --------
        >>> cam = Camera(pitch_x=30, grid="hex", lens_types=[
        ...     {"offset": (0, 0), "focus_patch": 6}, {"offset": (1, 0), "focus_patch": 9},
        ...     {"offset": (2, 0), "focus_patch": 12}])
        >>> cam.lens_type(np.arange(4), 1).tolist()
        [2, 0, 1, 2]
        """
        n = len(self.lens_types)
        colour = lens_colour(k, l, self.grid, n)
        if n <= 1:
            return colour
        lut = np.empty(n, np.int64)
        for i, t in enumerate(self.lens_types):
            lut[int(lens_colour(*t.offset, self.grid, n))] = i
        return lut[colour]

    def replace(self, **changes) -> "Camera":
        """A copy with some fields changed (the camera itself is immutable)."""
        return dataclasses.replace(self, **changes)

    def centre(self, k, l):
        """Continuous (x, y) centre of micro-image (k, l); arrays broadcast."""
        k = np.asarray(k, dtype=np.float64)
        l = np.asarray(l, dtype=np.float64)
        gx = k * self.pitch_x
        if self.grid == "hex":
            gx = gx + np.where(np.mod(l, 2) == 1, self.pitch_x / 2, 0.0)
        gy = l * self.pitch_y
        t = math.radians(self.rotation)
        x = self.offset_x + math.cos(t) * gx - math.sin(t) * gy
        y = self.offset_y + math.sin(t) * gx + math.cos(t) * gy
        if x.ndim == 0:
            return float(x), float(y)
        return x, y

    def is_aligned(self) -> bool:
        """True when the 4D view is a zero-copy reshape of the image."""
        ny, nx = self.samples
        return (self.grid == "square" and self.rotation == 0.0
                and self.pitch_x == nx and self.pitch_y == ny
                and float(self.offset_x - nx / 2).is_integer()
                and float(self.offset_y - ny / 2).is_integer())

    def complete_range(self, shape) -> tuple[int, int, int, int]:
        """Index range ``(k0, l0, K, L)`` of the complete micro-images.

        A micro-image is complete when its ``n_y x n_x`` sample box lies inside
        an image of ``shape = (H, W)`` (pre-processed), to within half a pixel.  The result is the
        largest rectangle of (k, l) indices found by trimming the bounding box
        of complete micro-images, so that ``lf[l, k]`` is a full array.
        """
        h, w = int(shape[0]), int(shape[1])
        ny, nx = self.samples
        if nx > w / 2 or ny > h / 2:
            raise InputError(f"pitch {self.pitch_x:g} x {self.pitch_y:g} px is larger than half "
                             f"the {w}x{h} image; check --pitch (it is the micro-image size in pixels)")
        # generous index range covering the image whatever the rotation/offset
        span = (w + h) / min(self.pitch_x, self.pitch_y) + 4
        t = math.radians(self.rotation)
        # inverse rotation of the image corners to grid coordinates
        corners = np.array([[0, 0], [w, 0], [0, h], [w, h]], float) - (self.offset_x, self.offset_y)
        gx = math.cos(t) * corners[:, 0] + math.sin(t) * corners[:, 1]
        gy = -math.sin(t) * corners[:, 0] + math.cos(t) * corners[:, 1]
        k_lo = int(math.floor(gx.min() / self.pitch_x)) - 2
        k_hi = int(math.ceil(gx.max() / self.pitch_x)) + 2
        l_lo = int(math.floor(gy.min() / self.pitch_y)) - 2
        l_hi = int(math.ceil(gy.max() / self.pitch_y)) + 2
        if (k_hi - k_lo) > span * 4 or (l_hi - l_lo) > span * 4:  # pragma: no cover
            raise InputError("impossible grid geometry; check pitch and rotation")
        ks = np.arange(k_lo, k_hi + 1)
        ls = np.arange(l_lo, l_hi + 1)
        cx, cy = self.centre(ks[None, :], ls[:, None])
        x0 = cx - nx / 2
        y0 = cy - ny / 2
        # half a pixel of slack: a grid detected to sub-pixel precision may put a
        # border micro-image a hair outside; its edge samples clamp to the image
        tol = 0.5
        ok = (x0 >= -tol) & (y0 >= -tol) & (x0 + nx <= w + tol) & (y0 + ny <= h + tol)
        if not ok.any():
            raise InputError(f"no complete micro-image of pitch {self.pitch_x:g} px fits the {w}x{h} "
                             "image with this offset; check --pitch, --offset and --crop")
        rows = np.flatnonzero(ok.any(axis=1))
        cols = np.flatnonzero(ok.any(axis=0))
        r0, r1, c0, c1 = rows[0], rows[-1] + 1, cols[0], cols[-1] + 1
        while not ok[r0:r1, c0:c1].all():
            sub = ok[r0:r1, c0:c1]
            bad = {"top": (~sub[0]).sum(), "bottom": (~sub[-1]).sum(),
                   "left": (~sub[:, 0]).sum(), "right": (~sub[:, -1]).sum()}
            side = max(bad, key=bad.get)
            if side == "top":
                r0 += 1
            elif side == "bottom":
                r1 -= 1
            elif side == "left":
                c0 += 1
            else:
                c1 -= 1
        return int(ks[c0]), int(ls[r0]), int(c1 - c0), int(r1 - r0)

    def centres(self, shape) -> np.ndarray:
        """Centres of the complete micro-images, ``(L, K, 2)`` as (x, y)."""
        k0, l0, K, L = self.complete_range(shape)
        k = np.arange(k0, k0 + K)[None, :]
        l = np.arange(l0, l0 + L)[:, None]
        cx, cy = self.centre(k, l)
        return np.stack(np.broadcast_arrays(cx, cy), axis=-1)

    def validate(self, shape) -> None:
        """Check the camera against a raw image of ``shape``; raise InputError."""
        h, w = int(shape[0]), int(shape[1])
        up, down, left, right = self.crop
        if up + down >= h or left + right >= w:
            raise InputError(f"crop window (up {up}, down {down}, left {left}, right {right}) "
                             f"is larger than the {w}x{h} image; reduce --crop")
        self.complete_range((h - up - down, w - left - right))

    # ---------------------------------------------------------------- TOML I/O
    def to_dict(self) -> dict:
        """The SPEC §2 keys, as saved in a camera TOML file."""
        d = {"pitch_x": self.pitch_x, "pitch_y": self.pitch_y,
             "offset_x": self.offset_x, "offset_y": self.offset_y,
             "rotation": self.rotation, "grid": self.grid,
             "inverted": self.inverted, "crop": list(self.crop),
             "rotate180": self.rotate180}
        # the optional lens-aperture keys (SPEC §2): absent = no aperture model
        if self.aperture_radius is not None:
            d["aperture_radius"] = self.aperture_radius
            if self.vignetting:
                d["vignetting"] = list(self.vignetting)
        if self.lens_types:
            d["lens_types"] = [t.to_dict() for t in self.lens_types]
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Camera":
        """Build a camera from SPEC §2 keys (unknown keys are refused)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        extra = set(d) - fields - {"confidence", "pitch", "lens_types_confidence"}
        if extra:
            raise InputError(f"unknown camera keys {sorted(extra)}; expected {sorted(fields)}")
        d = dict(d)
        if "pitch" in d:
            p = d.pop("pitch")
            d.setdefault("pitch_x", p)
            d.setdefault("pitch_y", p)
        d.pop("confidence", None)
        d.pop("lens_types_confidence", None)
        if "pitch_x" not in d:
            raise InputError("camera has no pitch_x; give the micro-image pitch in pixels")
        return cls(**d)

    def save(self, path) -> None:
        """Write the camera as TOML (atomically)."""
        import tomli_w

        from holo2d.io import atomic_write
        atomic_write(path, tomli_w.dumps(self.to_dict()).encode())

    @classmethod
    def load(cls, path) -> "Camera":
        """Read a camera TOML file written by :meth:`save` or by hand."""
        path = Path(path)
        try:
            d = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise InputError(f"cannot read camera file '{path}': file not found") from None
        except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read camera file '{path}': not valid TOML ({exc})") from None
        return cls.from_dict(d)
