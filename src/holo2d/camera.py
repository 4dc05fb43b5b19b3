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


class _Samples:
    """:attr:`LightField.data`: the 4D samples, resampled from the image on first use.

    A light field made with ``data=None`` resamples its micro-images only when
    something reads :attr:`LightField.data` (then keeps them); the default
    method reads them band by band instead (:meth:`LightField.data_bands`), so
    that a 6000 x 3996 raw never holds its 0.27 GiB of 4D samples beside the
    image and the output.  Read by the dataclass as a field without a default.
    """

    def __get__(self, lf, owner=None):
        if lf is None:
            raise AttributeError("data")   # for dataclasses: the field has no default
        data = lf.__dict__["_data"]
        if data is None:
            du, dv = lf.sample_offsets()
            data = lf.sample(du, dv)
            lf.__dict__["_data"] = data
        return data

    def __set__(self, lf, value):
        lf.__dict__["_data"] = value


@dataclass(frozen=True)
class LightField:
    """The 4D view of a pre-processed holoscopic image.

    Attributes
    ----------
    data : (L, K, n_y, n_x[, C]) float32 array
        ``data[l, k, v, u]``: sample (u, v) of micro-image (k, l).  On a grid
        not aligned with the pixels it is resampled from ``image`` when first
        read (:class:`_Samples`); :meth:`data_bands` gives it a band of
        micro-image rows at a time without keeping it.
    centres : (L, K, 2) float64 array
        Continuous (x, y) centre of each micro-image in the pre-processed image.
    camera : Camera
    shape : tuple
        ``(H, W)`` of the pre-processed image: the X plane's resolution.
    image : (H, W[, C]) float32 array
        The pre-processed image itself (``data`` is a view of it when the
        grid is aligned).  Kernels that sample at arbitrary positions read it
        directly, so a fractional grid is interpolated once, not twice.
    bounds : (4, L, K) intp array
        ``x_lo, x_hi, y_lo, y_hi``: the pixel indices whose centres lie inside
        each micro-image's pitch cell; sampling never reads outside them.
    """

    data: np.ndarray = _Samples()
    centres: np.ndarray
    camera: Camera
    shape: tuple
    image: np.ndarray = None
    bounds: np.ndarray = None

    @property
    def grid_shape(self) -> tuple[int, int]:
        """``(L, K)``: rows and columns of complete micro-images."""
        return self.centres.shape[0], self.centres.shape[1]

    @property
    def samples(self) -> tuple[int, int]:
        """``(n_y, n_x)``: samples per micro-image."""
        data = self.__dict__["_data"]
        return self.camera.samples if data is None else (data.shape[2], data.shape[3])

    @property
    def channels(self) -> int:
        data = self.__dict__["_data"]
        if data is None:
            return 1 if self.image.ndim == 2 else self.image.shape[2]
        return 1 if data.ndim == 4 else data.shape[4]

    def data_bands(self, max_bytes: int = 32 << 20, halo: int = 0):
        """The 4D samples a band of micro-image rows at a time, none of them kept.

        Yields ``(l0, l1, h0, data)``: ``data`` holds rows ``h0 <= l < h0 +
        len(data)`` of :attr:`data` (the same numbers), which take in rows ``l0 <=
        l < l1`` and ``halo`` rows on either side (within the grid); the ``l0 ..
        l1`` cover the grid once, in order.  Samples already made (an aligned
        grid's view of the image, or a :attr:`data` that was read) come whole, as
        one band; else each band is resampled (about ``max_bytes`` of samples).
        """
        L, K = self.grid_shape
        data = self.__dict__["_data"]
        if data is not None:
            yield 0, L, 0, data
            return
        from holo2d import _resample, threads
        from holo2d.resample import micro_image_samples

        ny, nx = self.samples
        C = self.channels
        row = K * ny * nx * C * 4
        step = max(1, max_bytes // max(1, row) - 2 * halo)
        du, dv = self.sample_offsets()
        # what the mean micro-image needs of every pass, kept (a few MiB): the next reader of
        # the samples for it (:meth:`row_sums`) need not resample them again
        sums = np.empty((L, ny, nx, C))
        for l0 in range(0, L, step):
            l1 = min(L, l0 + step)
            h0, h1 = max(0, l0 - halo), min(L, l1 + halo)
            band = micro_image_samples(self.image, self.centres[h0:h1], self.bounds[:, h0:h1],
                                       du, dv)
            yield l0, l1, h0, band
            core = band[l0 - h0:l1 - h0]
            _resample.row_sums(core if core.ndim == 5 else core[..., None], sums[l0:l1],
                               threads.num_threads())
        self.__dict__["_row_sums"] = sums

    def row_sums(self) -> np.ndarray:
        """``(L, n_y, n_x, C)`` float64: ``sum_k data[l, k]`` of every row of micro-images.

        The sums of the compiled core (``holo2d._resample.row_sums``, ``k`` in
        order), from the samples of the last pass of :meth:`data_bands` over
        the grid when there was one (a resampled grid is not resampled again).
        """
        sums = self.__dict__.get("_row_sums")
        if sums is not None:
            return sums
        data = self.__dict__["_data"]
        if data is None:
            for _ in self.data_bands():       # the pass keeps them
                pass
            return self.__dict__["_row_sums"]
        from holo2d import _resample, threads

        L, K = self.grid_shape
        V, U = self.samples
        sums = np.empty((L, V, U, self.channels))
        _resample.row_sums(data if data.ndim == 5 else data[..., None], sums,
                           threads.num_threads())
        self.__dict__["_row_sums"] = sums
        return sums

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(x0, y0, x1, y1)``: the X-plane region covered by the complete micro-images.

        Each micro-image covers one pitch cell around its centre in the X
        plane, whatever the patch size (SPEC §3), so the extraction's field of
        view is the union of those cells.
        """
        cam = self.camera
        c = self.centres
        return (float(c[..., 0].min() - cam.pitch_x / 2), float(c[..., 1].min() - cam.pitch_y / 2),
                float(c[..., 0].max() + cam.pitch_x / 2), float(c[..., 1].max() + cam.pitch_y / 2))

    @property
    def lens_types(self) -> np.ndarray:
        """``(L, K)`` int array: the index into ``camera.lens_types`` of each micro-image.

        All zeros for a one-type camera.
        """
        k0, l0, K, L = self.camera.complete_range(self.shape)
        return self.camera.lens_type(np.arange(k0, k0 + K)[None, :], np.arange(l0, l0 + L)[:, None])

    def sample_offsets(self) -> tuple[np.ndarray, np.ndarray]:
        """Offsets ``(du, dv)`` of the samples from the micro-image centre."""
        ny, nx = self.samples
        return np.arange(nx) - (nx - 1) / 2, np.arange(ny) - (ny - 1) / 2

    def sample(self, du, dv) -> np.ndarray:
        """Bilinear samples at ``c_kl + (du, dv)`` in every micro-image.

        ``du`` (length U) and ``dv`` (length V) are sensor offsets from the
        centre; the result is ``(L, K, V, U[, C])``.  One interpolation from
        the pre-processed image, inside each micro-image's cell only.
        """
        from holo2d.resample import micro_image_samples  # compiled; the same numbers as

        # bilinear_gather on the broadcast positions, without their float64 copies
        return micro_image_samples(self.image, self.centres, self.bounds,
                                   np.asarray(du, np.float64), np.asarray(dv, np.float64))

    def micro_images(self):
        """Iterate over ``(k, l, centre, micro_image)`` of the complete micro-images."""
        L, K = self.grid_shape
        for l in range(L):
            for k in range(K):
                yield k, l, self.centres[l, k], self.data[l, k]


def cell_bounds(centres: np.ndarray, camera: Camera, shape) -> np.ndarray:
    """Pixel-index bounds ``(x_lo, x_hi, y_lo, y_hi)`` of each micro-image's pitch cell.

    A pixel belongs to micro-image k when its centre lies in
    ``[c_k - pitch/2, c_k + pitch/2)`` along each axis.
    """
    h, w = int(shape[0]), int(shape[1])
    cx, cy = centres[..., 0], centres[..., 1]
    hx, hy = camera.pitch_x / 2, camera.pitch_y / 2
    return np.stack([np.clip(np.ceil(cx - hx - 0.5), 0, w - 1),
                     np.clip(np.ceil(cx + hx - 0.5) - 1, 0, w - 1),
                     np.clip(np.ceil(cy - hy - 0.5), 0, h - 1),
                     np.clip(np.ceil(cy + hy - 0.5) - 1, 0, h - 1)]).astype(np.intp)


def bilinear_gather(image: np.ndarray, xs: np.ndarray, ys: np.ndarray,
                     lo: tuple, hi: tuple) -> np.ndarray:
    """Bilinear samples of ``image`` at continuous positions (pixel centres at +0.5).

    ``lo``/``hi`` are per-sample bounds (broadcast with ``xs``/``ys``) on the
    pixel indices that may be used: the pixels whose centres lie in the
    micro-image's own cell, so that a sample near a cell border never mixes
    in the neighbouring micro-image (it is extrapolated as a constant there).
    """
    h, w = image.shape[:2]
    fx = xs - 0.5
    fy = ys - 0.5
    x0 = np.floor(fx).astype(np.intp)
    y0 = np.floor(fy).astype(np.intp)
    ax = (fx - x0).astype(np.float32)
    ay = (fy - y0).astype(np.float32)
    xlo, ylo = lo
    xhi, yhi = hi
    x0c = np.clip(x0, xlo, xhi)
    x1c = np.clip(x0 + 1, xlo, xhi)
    y0c = np.clip(y0, ylo, yhi)
    y1c = np.clip(y0 + 1, ylo, yhi)
    if image.ndim == 3:
        ax = ax[..., None]
        ay = ay[..., None]
    top = image[y0c, x0c] * (1 - ax) + image[y0c, x1c] * ax
    bottom = image[y1c, x0c] * (1 - ax) + image[y1c, x1c] * ax
    return (top * (1 - ay) + bottom * ay).astype(np.float32)


def light_field(image: np.ndarray, camera: Camera) -> LightField:
    """The 4D view ``lf[l, k, v, u]`` of a pre-processed holoscopic image.

    Parameters
    ----------
    image : (H, W[, C]) float32 array
        The pre-processed image (crop and rotation already applied, see
        :func:`holo2d.preprocess.preprocess`).
    camera : Camera

    Returns
    -------
    LightField
        A zero-copy view where :meth:`Camera.is_aligned`, else a bilinear
        resampling of each micro-image at unit spacing around its centre,
        made when ``data`` is first read (or a band at a time,
        :meth:`LightField.data_bands`).

    Examples
    --------
    >>> img = np.arange(36, dtype=np.float32).reshape(6, 6)
    >>> lf = light_field(img, Camera(pitch_x=3))
    >>> lf.data.shape, float(lf.data[1, 0, 0, 0])
    ((2, 2, 3, 3), 18.0)
    """
    image = np.asarray(image)
    if image.dtype != np.float32:
        image = image.astype(np.float32)
    h, w = image.shape[:2]
    k0, l0, K, L = camera.complete_range((h, w))
    centres = camera.centres((h, w))
    bounds = cell_bounds(centres, camera, (h, w))
    ny, nx = camera.samples
    lf = LightField(data=None, centres=centres, camera=camera, shape=(h, w), image=image,
                    bounds=bounds)
    if camera.is_aligned():
        x0 = int(round(centres[0, 0, 0] - nx / 2))
        y0 = int(round(centres[0, 0, 1] - ny / 2))
        block = image[y0:y0 + L * ny, x0:x0 + K * nx]
        data = block.reshape((L, ny, K, nx) + image.shape[2:]).swapaxes(1, 2)
        return dataclasses.replace(lf, data=data)
    return lf   # resampled when first read (:attr:`LightField.data`, :meth:`LightField.data_bands`)
