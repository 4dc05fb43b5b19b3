"""Scene-element similarity between neighbouring micro-images (thesis §4.2.2.1).

For every micro-image (the *reference*, ``I_m^R``) a square *search template
patch* ``P^T`` of size ``p`` is taken at the micro-image centre offset by the
point of view, and slid along the disparity direction inside each of the four
adjacent *search micro-images* (up, down, left, right).  At every disparity
``q`` the normalised cross-correlation (NCC, thesis Eq. 9-11) between ``P^T``
and the same-sized search patch ``P^S(q)`` is stored: ``Sim(k, l, r, q)``
(Eq. 12) for the 16 lookups ``r`` = 4 neighbours x 4 template sizes.

Geometry (SPEC §3).  A scene element of patch size ``M`` seen at sensor offset
``o`` from the centre of the reference appears, in the neighbour whose centre
is ``Delta`` away, at offset ``o - M * e`` for upright micro-images (toward the
reference) and ``o + M * e`` for inverted ones (away from it), with
``e = Delta / mu`` (per axis, ``mu`` = :attr:`holo2d.camera.Camera.mu`; a unit
vector on square and regular hexagonal grids).  The search patch at disparity
``q`` is therefore the template's own position moved by ``-q e`` (upright) or
``+q e`` (inverted), so ``q = 0`` is zero disparity and the NCC peaks at
``q = M``: this is the thesis's two bullets ("toward" and "away from" the
reference, §4.2.2.1) and makes ``q`` directly the patch size (§4.2.2.3).

Choices where the thesis is open (SPEC §5), all tested in
``tests/test_patches_similarity.py``:

* **Neighbours.**  Square grid: up ``(k, l-1)``, down ``(k, l+1)``, left
  ``(k-1, l)``, right ``(k+1, l)``.  Hexagonal grid (odd rows shifted by
  ``+pitch_x / 2``): there is no neighbour straight above, so *up* is the
  upper-left one and *down* the lower-right one (``Delta = -/+ (pitch_x / 2,
  pitch_y)``, rotated with the grid), a point-symmetric pair like the square
  grid's; the search runs along that true centre-to-centre direction, with
  bilinear interpolation where ``q e`` is not a whole number of samples
  (diagonals, rotated grids).  The neighbour of each micro-image is found as
  the complete micro-image whose centre is nearest ``c_k + Delta`` (within a
  quarter pitch), so rotated, fractional and hexagonal grids need no special
  indexing.
* **Border micro-images** use the neighbours they have: the lookups of a
  missing neighbour are NaN.
* **Disparity range.**  ``q`` runs over ``0 .. Q - 1``; a lookup at ``q`` is
  valid when every sample of ``P^S(q)`` (with its bilinear footprint) lies
  inside the neighbour's ``n_y x n_x`` box, which for a central PoV is SPEC
  §3's ``q + p / 2 <= pitch / 2`` (the thesis prints ``q <= M_m / 2 - p``,
  with its template spanning ``0 <= x <= p``; SPEC §3's reading is followed);
  other entries are NaN.  ``Q`` is one more than the largest valid ``q`` of
  any lookup.
* **Template position.**  The template is centred on the micro-image sample
  nearest ``c_k + pov`` (``c_k - pov`` for inverted micro-images, the PoV
  being given in the upright frame as in :mod:`holo2d.render.projection`);
  with an even number of samples per micro-image that is half a sample off
  the centre, which does not change ``q`` because the search patch starts at
  the same offset in the neighbour.  A template that would leave the
  micro-image (extreme PoV) is moved back inside it.
* **Template sizes.**  The thesis's ``p`` in {7, 11, 15, 23} were tuned for
  ~75-sample micro-images; for a micro-image of ``n = min(n_y, n_x)`` samples
  each size becomes ``p * n / 75`` rounded to the nearest odd integer, at
  least 3, and strictly increasing (a size equal to the previous one is
  raised by 2).  See :func:`scaled_template_sizes`.
* **NCC as printed.**  Eq. 9 averages over ``n`` samples while Eq. 11's
  standard deviations divide by ``n - 1``; kept literally, the NCC is
  ``(n - 1) / n`` times the Pearson coefficient (:func:`ncc`).
* **Luminance.**  The NCC is computed on luma (ITU-R BT.601 weights) for RGB
  input, as the thesis searches luminance samples.
* **Flat patches.**  A template with standard deviation below
  :data:`FLAT_STD` carries no disparity information: its whole series is NaN.
  A flat search patch (against a textured template) scores 0.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from holo2d import threads
from holo2d.camera import LightField
from holo2d.errors import InputError
from holo2d.patches import _similarity

__all__ = ["similarity_map", "scaled_template_sizes", "neighbours", "lookup_geometry",
           "LookupGeometry", "luminance", "ncc", "TEMPLATE_SIZES", "NEIGHBOURS", "FLAT_STD"]

#: thesis §4.2.2.1 template sizes, tuned for ~75-sample micro-images
TEMPLATE_SIZES = (7, 11, 15, 23)
#: the micro-image size the thesis tuned ``TEMPLATE_SIZES`` for
REFERENCE_PITCH = 75.0
#: order of the search micro-images; lookup ``r = 4 * a + i`` (a: neighbour, i: size)
NEIGHBOURS = ("up", "down", "left", "right")
#: templates with a standard deviation below this (on [0, 1] samples) are flat
FLAT_STD = 1e-4
_LUMA = (0.299, 0.587, 0.114)


def scaled_template_sizes(pitch: float, sizes=TEMPLATE_SIZES,
                          reference_pitch: float = REFERENCE_PITCH) -> tuple[int, ...]:
    """Template sizes ``p`` scaled to a micro-image of ``pitch`` samples.

    The rule: ``p' = odd(p * pitch / reference_pitch)``, the nearest odd
    integer, at least 3, and each size at least 2 more than the previous one
    so that the sizes stay distinct.  At ``pitch = 75`` this is the thesis's
    {7, 11, 15, 23}.

    Examples
    --------
    >>> scaled_template_sizes(75)
    (7, 11, 15, 23)
    >>> scaled_template_sizes(28)
    (3, 5, 7, 9)
    >>> scaled_template_sizes(150)
    (15, 23, 31, 47)
    """
    scale = float(pitch) / float(reference_pitch)
    out: list[int] = []
    for p in sizes:
        v = float(p) * scale
        odd = 2 * int(math.floor((v - 1) / 2 + 0.5)) + 1
        odd = max(3, odd)
        if out and odd <= out[-1]:
            odd = out[-1] + 2
        out.append(odd)
    return tuple(out)


def ncc(template: np.ndarray, search: np.ndarray) -> float:
    """NCC of two same-sized patches exactly as printed in thesis Eq. 9-11.

    ``NCC = 1/n sum (P^T - mean(P^T)) (P^S - mean(P^S)) / (sigma(P^T) sigma(P^S))``
    with the means of Eq. 10 and the standard deviations of Eq. 11, which
    divide by ``n - 1``.  The result is therefore ``(n - 1) / n`` times the
    Pearson correlation coefficient (which is what
    :func:`skimage.feature.match_template` returns): a constant factor per
    template size, kept for fidelity; it lies in ``[-(n-1)/n, (n-1)/n]``.

    Returns NaN when the template is flat (``sigma < FLAT_STD``) and 0 when
    only the search patch is.

    Examples
    --------
    >>> a = np.array([[0.0, 1.0], [2.0, 3.0]])
    >>> round(ncc(a, 2 * a + 1), 6)
    0.75
    """
    t = np.asarray(template, np.float64).ravel()
    s = np.asarray(search, np.float64).ravel()
    if t.shape != s.shape:
        raise ValueError("template and search patch must have the same size")
    n = t.size
    st = t.std(ddof=1)
    ss = s.std(ddof=1)
    if not st >= FLAT_STD:
        return float("nan")
    if not ss >= FLAT_STD:
        return 0.0
    return float(np.sum((t - t.mean()) * (s - s.mean())) / (n * st * ss))


def _luma_weights(channels: int) -> np.ndarray:
    """BT.601 luma weights for RGB, the channel mean otherwise."""
    if channels == 3:
        return np.asarray(_LUMA, np.float64)
    return np.full(channels, 1.0 / channels)


def luminance(lf: LightField) -> np.ndarray:
    """The ``(L, K, n_y, n_x)`` float32 luminance the NCC is computed on.

    Gray data as is; RGB with the ITU-R BT.601 luma weights; any other
    channel count by the channel mean.  (The similarity kernel computes the
    same values on the fly, only where the lookups read.)
    """
    data = lf.data
    if data.ndim == 4:
        return np.asarray(data, dtype=np.float32)
    w = _luma_weights(data.shape[-1])
    return (data.astype(np.float64) @ w).astype(np.float32)


#: row offsets of the four neighbours of each ring (see :func:`_neighbour_deltas`)
_RING_ROWS = {1: (-1, 1, 0, 0), 2: (-1, 1, -1, 1)}


def _neighbour_deltas(camera, ring: int = 1) -> np.ndarray:
    """Centre-to-centre vectors ``Delta`` (image x, y) of up, down, left, right.

    ``ring=2`` (hexagonal grids): the four second-ring neighbours one row up
    or down and one and a half pitches aside, ``sqrt(3)`` pitches away:
    up-left, down-right, up-right, down-left.  On a camera with three lens
    types they are of the reference's own type (SPEC §2).
    """
    px, py = camera.pitch_x, camera.pitch_y
    if ring == 2:
        grid = np.array([[-1.5 * px, -py], [1.5 * px, py], [1.5 * px, -py], [-1.5 * px, py]])
    elif camera.grid == "hex":
        grid = np.array([[-px / 2, -py], [px / 2, py], [-px, 0.0], [px, 0.0]])
    else:
        grid = np.array([[0.0, -py], [0.0, py], [-px, 0.0], [px, 0.0]])
    t = math.radians(camera.rotation)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return grid @ rot.T


def neighbours(lf: LightField, ring: int = 1) -> np.ndarray:
    """Index ``(l', k')`` of the up, down, left and right neighbour of each micro-image.

    ``ring=2``: the second-ring neighbours of a hexagonal grid instead
    (:func:`_neighbour_deltas`).

    Returns
    -------
    (L, K, 4, 2) int32 array
        ``[l, k, a] = (l', k')`` for neighbour ``a`` in :data:`NEIGHBOURS`,
        or ``(-1, -1)`` where that neighbour is not a complete micro-image.
        The neighbour is the micro-image whose centre is nearest
        ``c_k + Delta_a`` among the candidates of the adjacent row (or of the
        same row for left and right), accepted within a quarter pitch.
    """
    c = np.asarray(lf.centres, np.float64)
    L, K = lf.grid_shape
    cam = lf.camera
    deltas = _neighbour_deltas(cam, ring)
    tol = 0.25 * min(cam.pitch_x, cam.pitch_y)
    reach = ring   # columns searched either side
    padded = np.full((L + 2, K + 2 * reach, 2), np.inf)
    padded[1:-1, reach:reach + K] = c
    ll, kk = np.meshgrid(np.arange(L), np.arange(K), indexing="ij")
    out = np.full((L, K, 4, 2), -1, np.int32)
    for a, dl in enumerate(_RING_ROWS[ring]):
        target = c + deltas[a]
        best = np.full((L, K), np.inf)
        best_k = np.zeros((L, K), np.intp)
        for dk in range(-reach, reach + 1):
            if dl == 0 and dk == 0:
                continue
            cand = padded[1 + dl:1 + dl + L, reach + dk:reach + dk + K]
            with np.errstate(invalid="ignore"):
                dist = np.hypot(*(cand - target).transpose(2, 0, 1))
            better = dist < best
            best = np.where(better, dist, best)
            best_k = np.where(better, dk, best_k)
        ok = best < tol
        out[..., a, 0] = np.where(ok, ll + dl, -1)
        out[..., a, 1] = np.where(ok, kk + best_k, -1)
    return out


class LookupGeometry(NamedTuple):
    """Where the templates and search patches of the lookups lie (same for all micro-images).

    Lookup ``r = len(sizes) * a + i`` uses neighbour ``NEIGHBOURS[a]`` and
    template size ``sizes[i]``; sample indices are ``(u, v)`` into a
    micro-image's ``n_y x n_x`` box.
    """

    #: template sizes ``p``
    sizes: tuple
    #: (R, 3) int64: ``(u0, v0, p)``, top-left sample and size of each template
    template: np.ndarray
    #: (R, Q, 2) int64 and float64: whole and fractional part (u, v) of the
    #: search patch's displacement ``-q e`` (upright) or ``+q e`` (inverted)
    shift_int: np.ndarray
    shift_frac: np.ndarray
    #: (R, Q) bool: the search patch (with its bilinear footprint) lies inside
    #: the neighbour's sample box
    valid: np.ndarray
    #: (4, 4) int64: ``(u_lo, v_lo, u_hi, v_hi)`` (inclusive) of all samples the
    #: search patches read in each neighbour
    search_box: np.ndarray
    #: (4,) int64: the same for the templates in the reference
    template_box: np.ndarray
    #: (4,) int64 per neighbour: 0 or 1 when every search runs along u or v by
    #: whole samples (one sample per unit of q) and the templates are
    #: concentric, so that the fast line kernel applies; -1 otherwise
    line_axis: np.ndarray
    #: (4,) int64 per neighbour: +1 or -1, the sign of that run
    line_dir: np.ndarray


def lookup_geometry(lf: LightField, pov=(0.0, 0.0), template_sizes=None,
                    ring: int = 1) -> LookupGeometry:
    """Positions of the templates and search patches of the lookups (§4.2.2.1).

    The grid is regular, so this is computed once for all micro-images; see
    the module docstring for the rules.  ``ring=2``: the lookups into the
    second-ring neighbours (:func:`_neighbour_deltas`), whose search patch
    moves ``sqrt(3)`` samples per unit of ``q``, so that ``q`` is still the
    patch size.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> lf = light_field(np.zeros((150, 150), np.float32), Camera(pitch_x=75))
    >>> g = lookup_geometry(lf)
    >>> g.sizes, g.template[0].tolist(), g.valid.shape
    ((7, 11, 15, 23), [34, 34, 7], (16, 35))
    """
    ny, nx = lf.samples
    cam = lf.camera
    pov = (float(pov[0]), float(pov[1]))
    if not (math.isfinite(pov[0]) and math.isfinite(pov[1])):
        raise InputError(f"PoV must be finite, got {pov}")
    if abs(pov[0]) > nx / 2 or abs(pov[1]) > ny / 2:
        raise InputError(f"PoV {pov} lies outside the micro-image (|x| <= {nx / 2:g}, "
                         f"|y| <= {ny / 2:g}); choose a smaller --pov")
    if template_sizes is None:
        sizes = scaled_template_sizes(min(nx, ny))
    else:
        try:
            sizes = tuple(int(p) for p in template_sizes)
        except (TypeError, ValueError):
            raise InputError(f"template sizes must be integers, got {template_sizes!r}") from None
        if not sizes or min(sizes) < 2:
            raise InputError(f"template sizes must be integers >= 2, got {template_sizes!r}")
    if max(sizes) > min(nx, ny) - 2:
        raise InputError(f"micro-images of {nx}x{ny} samples are too small for template "
                         f"sizes {sizes}; give smaller template sizes")
    inverted = cam.inverted
    ox, oy = cam.patch_offset(pov)
    sgn = 1.0 if inverted else -1.0
    mu = np.asarray(cam.mu, np.float64)
    e = _neighbour_deltas(cam, ring) / mu
    n_s = len(sizes)
    R = 4 * n_s
    qcap = max(nx, ny)
    template = np.zeros((R, 3), np.int64)
    shift_int = np.zeros((R, qcap, 2), np.int64)
    shift_frac = np.zeros((R, qcap, 2), np.float64)
    valid = np.zeros((R, qcap), bool)
    lo = np.zeros((R, qcap, 2), np.int64)
    hi = np.zeros((R, qcap, 2), np.int64)
    q = np.arange(qcap, dtype=np.float64)
    for a in range(4):
        for i, p in enumerate(sizes):
            r = n_s * a + i
            u0 = int(math.floor((nx - 1) / 2 + ox - (p - 1) / 2 + 0.5))
            v0 = int(math.floor((ny - 1) / 2 + oy - (p - 1) / 2 + 0.5))
            u0 = min(max(u0, 0), nx - p)
            v0 = min(max(v0, 0), ny - p)
            template[r] = (u0, v0, p)
            s = sgn * q[:, None] * e[a][None, :]
            whole = np.floor(s + 1e-9)
            frac = s - whole
            frac[frac < 1e-9] = 0.0
            shift_int[r] = whole.astype(np.int64)
            shift_frac[r] = frac
            lo[r] = (u0, v0) + shift_int[r]
            hi[r] = lo[r] + p - 1 + (frac > 0)
            valid[r] = ((lo[r] >= 0) & (hi[r] <= (nx - 1, ny - 1))).all(axis=1)
    if not valid.any():  # pragma: no cover - excluded by the size check above
        raise InputError(f"micro-images of {nx}x{ny} samples leave no room to search")
    Q = int(np.flatnonzero(valid.any(axis=0))[-1]) + 1
    search_box = np.zeros((4, 4), np.int64)
    for a in range(4):
        rs = slice(n_s * a, n_s * (a + 1))
        v = valid[rs]
        if v.any():
            search_box[a, :2] = lo[rs][v].min(axis=0)
            search_box[a, 2:] = hi[rs][v].max(axis=0)
    template_box = np.concatenate([template[:, :2].min(axis=0),
                                   (template[:, :2] + template[:, 2:3] - 1).max(axis=0)])
    shift_int, shift_frac, valid = shift_int[:, :Q], shift_frac[:, :Q], valid[:, :Q]
    centre2 = 2 * template[:, :2] + template[:, 2:3] - 1          # twice the template centre
    concentric = bool(np.all(template[:, 2] % 2 == 1) and np.all(centre2 == centre2[0]))
    line_axis = np.full(4, -1, np.int64)
    line_dir = np.ones(4, np.int64)
    qs = np.arange(Q)
    for a in range(4):
        rs = slice(n_s * a, n_s * (a + 1))
        v = valid[rs]
        if not concentric or (shift_frac[rs][v] != 0).any():
            continue
        for axis in (0, 1):
            for d in (1, -1):
                run = shift_int[rs][..., axis] == d * qs
                still = shift_int[rs][..., 1 - axis] == 0
                if np.all((run & still)[v]):
                    line_axis[a], line_dir[a] = axis, d
    return LookupGeometry(sizes, template, shift_int, shift_frac, valid,
                          search_box, template_box, line_axis, line_dir)


def similarity_map(lf: LightField, pov=(0.0, 0.0), template_sizes=None,
                   ring: int = 1) -> np.ndarray:
    """The similarity map ``Sim(k, l, r, q)`` of thesis Eq. 12 (§4.2.2.1).

    For every micro-image, the NCC (Eq. 9-11) between the template at its
    centre + PoV and the search patch at disparity ``q`` in each of its four
    neighbours, for each template size: 16 series of ``Q`` values.  Values lie
    in ``[-1, 1]`` (see :func:`ncc` for the ``(n - 1) / n`` factor of the
    printed equation); NaN where the lookup does not exist (missing border
    neighbour, flat template, search patch beyond the neighbour).

    Parameters
    ----------
    lf : LightField
        The 4D view of the pre-processed image (gray or RGB; the NCC uses luma).
    pov : (x, y), optional
        Point of view in micro-image samples, upright frame, ``(0, 0)`` = centre.
    template_sizes : sequence of int, optional
        The template sizes ``p``; default the thesis's {7, 11, 15, 23} scaled
        to the micro-image size (:func:`scaled_template_sizes`).
    ring : {1, 2}
        1: the four adjacent neighbours (the thesis's); 2, hexagonal grids
        only: the four second-ring neighbours ``sqrt(3)`` pitches away
        (beyond the thesis: on a three-type multi-focus camera they are of the
        reference's own lens type, so both patches are equally blurred;
        docs/rpbe.md T4).

    Returns
    -------
    (L, K, 4 * len(template_sizes), Q) float32 array
        ``sim[l, k, r, q]``; lookup ``r = len(sizes) * a + i`` is neighbour
        ``NEIGHBOURS[a]`` with template size ``sizes[i]``.

    Notes
    -----
    The module docstring lists the choices made where the thesis is open.

    Compiled (Cython with OpenMP, ``holo2d.patches._similarity``), parallel
    over micro-images, the same numbers for any thread count; the
    luma is computed on the fly, only inside the boxes the lookups read.
    A resampled (hexagonal, fractional, rotated) grid's 4D samples are made
    a band of micro-image rows at a time (:meth:`LightField.data_bands`),
    each micro-image's series from the same samples.  Where a neighbour's searches run along u or v by whole samples (square
    and unrotated grids; the left/right neighbours of a hexagonal one) the
    four concentric templates share their products (``T S`` is summed once
    per ring of the largest template) and the window sums of ``S`` come from
    integral images; other neighbours (hexagonal diagonals, rotated grids)
    use a direct bilinear kernel.  Both agree with the straightforward NumPy
    version ``similarity_map_reference`` (tests/_reference.py) to
    float32 rounding.

    Examples
    --------
    >>> from holo2d.camera import Camera, light_field
    >>> rng = np.random.default_rng(0)
    >>> lf = light_field(rng.random((150, 150), np.float32), Camera(pitch_x=30))
    >>> similarity_map(lf).shape
    (5, 5, 16, 15)
    """
    weights = np.ascontiguousarray(_luma_weights(lf.channels), np.float64)
    if ring not in (1, 2) or (ring == 2 and lf.camera.grid != "hex"):
        raise InputError(f"ring must be 1, or 2 on a hexagonal grid; got {ring!r} on a "
                         f"{lf.camera.grid} grid")
    geometry = _kernel_geometry(lf, pov, template_sizes, ring)
    nbr, rest = geometry[0], geometry[1:]
    valid = geometry[4]   # (R, Q): one series of Q lookups per template and neighbour
    L, K = lf.grid_shape
    out = np.empty((L, K) + valid.shape, np.float32)
    # a band of micro-image rows at a time, with the rows above and below that its neighbours
    # lie in (one row either way, in both rings; a resampled grid's samples are never all in
    # memory); the kernel reads any strided 4D view (an aligned grid's view of the raw,
    # uncopied, comes as one band)
    for l0, l1, h0, data in lf.data_bands(_BAND_BYTES, halo=1):
        data = data if data.ndim == 5 else data[..., None]
        if data.dtype != np.float32:
            data = data.astype(np.float32)
        if l0 == 0 and l1 == L:
            _similarity.similarity(data, weights, nbr, *rest, FLAT_STD ** 2, out,
                                   threads.num_threads())
            continue
        h1 = h0 + data.shape[0]
        band_nbr = nbr[h0:h1].copy()
        band_nbr[..., 0] = np.where(band_nbr[..., 0] >= 0, band_nbr[..., 0] - h0, -1)
        band_nbr[:l0 - h0] = -1            # the halo rows: their own lookups are not made
        band_nbr[l1 - h0:] = -1
        band_out = np.empty((h1 - h0, K) + valid.shape, np.float32)
        _similarity.similarity(data, weights, band_nbr, *rest, FLAT_STD ** 2, band_out,
                               threads.num_threads())
        out[l0:l1] = band_out[l0 - h0:l1 - h0]
    return out


#: 4D samples resampled at a time for :func:`similarity_map` (a band of micro-image rows)
_BAND_BYTES = 32 << 20


#: the kernel's geometry arguments of the last few grids (a video's frames share one)
_GEOMETRY: dict = {}


def _kernel_geometry(lf: LightField, pov, template_sizes, ring: int = 1) -> tuple:
    """:func:`neighbours` and :func:`lookup_geometry` as the compiled kernel takes them:
    ``(nbr, template, shift_int, shift_frac, valid, n_sizes, search_box, template_box,
    line_axis, line_dir)``.

    They depend on the grid, the PoV and the template sizes only, so the
    frames of a sequence share them: kept for the last few grids (the
    default template sizes only), read-only.
    """
    key = None
    if template_sizes is None:
        key = (lf.camera, lf.samples, lf.centres.tobytes(), tuple(float(p) for p in pov), ring)
        try:
            if key in _GEOMETRY:
                return _GEOMETRY[key]
        except TypeError:   # a camera with unhashable fields: computed every time
            key = None
    geo = lookup_geometry(lf, pov, template_sizes, ring)
    c = np.ascontiguousarray
    args = (c(neighbours(lf, ring), np.int32), c(geo.template, np.int64), c(geo.shift_int, np.int64),
            c(geo.shift_frac, np.float64), c(geo.valid).view(np.uint8), len(geo.sizes),
            c(geo.search_box, np.int64), c(geo.template_box, np.int64),
            c(geo.line_axis, np.int64), c(geo.line_dir, np.int64))
    for a in args:
        if isinstance(a, np.ndarray):
            a.flags.writeable = False
    if key is not None:
        while len(_GEOMETRY) >= 4:
            _GEOMETRY.pop(next(iter(_GEOMETRY)))
        _GEOMETRY[key] = args
    return args
