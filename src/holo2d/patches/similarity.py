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

import numba
import numpy as np

from holo2d.camera import LightField
from holo2d.errors import InputError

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


def _neighbour_deltas(camera) -> np.ndarray:
    """Centre-to-centre vectors ``Delta`` (image x, y) of up, down, left, right."""
    px, py = camera.pitch_x, camera.pitch_y
    if camera.grid == "hex":
        grid = np.array([[-px / 2, -py], [px / 2, py], [-px, 0.0], [px, 0.0]])
    else:
        grid = np.array([[0.0, -py], [0.0, py], [-px, 0.0], [px, 0.0]])
    t = math.radians(camera.rotation)
    rot = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return grid @ rot.T


def neighbours(lf: LightField) -> np.ndarray:
    """Index ``(l', k')`` of the up, down, left and right neighbour of each micro-image.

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
    deltas = _neighbour_deltas(cam)
    tol = 0.25 * min(cam.pitch_x, cam.pitch_y)
    padded = np.full((L + 2, K + 2, 2), np.inf)
    padded[1:-1, 1:-1] = c
    ll, kk = np.meshgrid(np.arange(L), np.arange(K), indexing="ij")
    out = np.full((L, K, 4, 2), -1, np.int32)
    for a, dl in enumerate((-1, 1, 0, 0)):
        target = c + deltas[a]
        best = np.full((L, K), np.inf)
        best_k = np.zeros((L, K), np.intp)
        for dk in (-1, 0, 1):
            if dl == 0 and dk == 0:
                continue
            cand = padded[1 + dl:1 + dl + L, 1 + dk:1 + dk + K]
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


def lookup_geometry(lf: LightField, pov=(0.0, 0.0), template_sizes=None) -> LookupGeometry:
    """Positions of the templates and search patches of the lookups (§4.2.2.1).

    The grid is regular, so this is computed once for all micro-images; see
    the module docstring for the rules.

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
    e = _neighbour_deltas(cam) / mu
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


#: no fast-math: reassociation made a freshly compiled kernel and its cached
#: copy disagree in the last bits, which moved patch sizes (SPEC §6: same
#: input, same output)
_FASTMATH = False


@numba.njit(cache=True)
def _luma_box(data, l, k, weights, box, out):  # pragma: no cover - compiled
    """Luma of micro-image (l, k) inside ``box`` (u_lo, v_lo, u_hi, v_hi) into ``out``."""
    C = data.shape[4]
    for v in range(box[1], box[3] + 1):
        for u in range(box[0], box[2] + 1):
            acc = 0.0
            for c in range(C):
                acc += weights[c] * data[l, k, v, u, c]
            out[v - box[1], u - box[0]] = acc


@numba.njit(cache=True)
def _store(out, l, k, r, q, n, st, ss_t, s1, s2, flat_var):  # pragma: no cover - compiled
    """Eq. 9 with Eq. 11's sigmas, ``(1/n) sum / (sigma_T sigma_S)``, from the sums."""
    ss_s = s2 - s1 * s1 / n
    if ss_s <= flat_var * (n - 1):
        out[l, k, r, q] = 0.0
    else:
        out[l, k, r, q] = (n - 1) / n * st / math.sqrt(ss_t * ss_s)


@numba.njit(cache=True, fastmath=_FASTMATH)
def _template_stats(tbuf, template, r, tu, tv):  # pragma: no cover - compiled
    """Mean (Eq. 10) and sum of squared deviations (Eq. 11) of template ``r``."""
    u0 = template[r, 0] - tu
    v0 = template[r, 1] - tv
    p = template[r, 2]
    n = p * p
    mean = 0.0
    for j in range(p):
        for i in range(p):
            mean += tbuf[v0 + j, u0 + i]
    mean /= n
    ss = 0.0
    for j in range(p):
        for i in range(p):
            d = tbuf[v0 + j, u0 + i] - mean
            ss += d * d
    return mean, ss


@numba.njit(cache=True, fastmath=_FASTMATH)
def _integral(buf, hh, ww, i1, i2):  # pragma: no cover - compiled
    """Integral images of ``buf[:hh, :ww]`` and of its squares (row/column 0 stay 0)."""
    for y in range(hh):
        row1 = 0.0
        row2 = 0.0
        for x in range(ww):
            val = np.float64(buf[y, x])
            row1 += val
            row2 += val * val
            i1[y + 1, x + 1] = i1[y, x + 1] + row1
            i2[y + 1, x + 1] = i2[y, x + 1] + row2


@numba.njit(cache=True, fastmath=_FASTMATH)
def _general_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template, shift_int, shift_frac,
                     valid, box, tbuf, tu, tv, tmean, tss, nbuf, i1, i2, zt, flat_var,
                     out):  # pragma: no cover - compiled
    """The lookups of one neighbour, any displacement (bilinear where it is fractional)."""
    Q = valid.shape[1]
    _luma_box(data, ln, kn, weights, box, nbuf)
    _integral(nbuf, box[3] - box[1] + 1, box[2] - box[0] + 1, i1, i2)
    for s in range(n_sizes):
        r = r_lo + s
        u0 = template[r, 0]
        v0 = template[r, 1]
        p = template[r, 2]
        n = p * p
        mean = tmean[s]
        ss_t = tss[s]
        if ss_t <= flat_var * (n - 1):
            continue
        for j in range(p):
            for i in range(p):
                zt[j, i] = tbuf[v0 - tv + j, u0 - tu + i] - mean
        for q in range(Q):
            if not valid[r, q]:
                continue
            su = u0 + shift_int[r, q, 0] - box[0]
            sv = v0 + shift_int[r, q, 1] - box[1]
            fu = shift_frac[r, q, 0]
            fv = shift_frac[r, q, 1]
            st = 0.0
            if fu == 0.0 and fv == 0.0:
                for j in range(p):
                    for i in range(p):
                        st += zt[j, i] * nbuf[sv + j, su + i]
                s1 = i1[sv + p, su + p] - i1[sv, su + p] - i1[sv + p, su] + i1[sv, su]
                s2 = i2[sv + p, su + p] - i2[sv, su + p] - i2[sv + p, su] + i2[sv, su]
            else:
                du = 1 if fu > 0.0 else 0
                dv = 1 if fv > 0.0 else 0
                w00 = (1.0 - fu) * (1.0 - fv)
                w01 = fu * (1.0 - fv)
                w10 = (1.0 - fu) * fv
                w11 = fu * fv
                s1 = 0.0
                s2 = 0.0
                for j in range(p):
                    for i in range(p):
                        x = (w00 * nbuf[sv + j, su + i] + w01 * nbuf[sv + j, su + i + du]
                             + w10 * nbuf[sv + j + dv, su + i]
                             + w11 * nbuf[sv + j + dv, su + i + du])
                        s1 += x
                        s2 += x * x
                        st += zt[j, i] * x
            _store(out, l, k, r, q, n, st, ss_t, s1, s2, flat_var)


@numba.njit(cache=True, fastmath=_FASTMATH)
def _line_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template, valid, box, axis,
                  direction, line, i1, i2, tref, tmean, tss, acc, ring_of, qreach, flat_var,
                  out):  # pragma: no cover - compiled
    """The lookups of one neighbour whose searches run along one axis by whole samples.

    The neighbour's search box is copied so that the search always runs along
    the rows of ``line`` toward increasing index (transposed for a vertical
    search, mirrored for a negative one), and the concentric templates share
    their products: ``acc[s, q]`` sums ``(T - mean_ref) S(. + q)`` over the
    ring of samples that belong to size ``s`` and not to the smaller ones, for
    every ``q`` the sizes containing the ring reach (``qreach[s]``).  A
    template's sum is then the sum of its rings, made zero-mean with the
    window sum of ``S`` (integral images):
    ``sum (T - mean_p) S = sum (T - mean_ref) S - (mean_p - mean_ref) sum S``.
    """
    Q = valid.shape[1]
    C = data.shape[4]
    bu0, bv0, bu1, bv1 = box[0], box[1], box[2], box[3]
    if axis == 0:
        nc, na = bv1 - bv0 + 1, bu1 - bu0 + 1
    else:
        nc, na = bu1 - bu0 + 1, bv1 - bv0 + 1
    # line[c, x] <- luma[v, u]: one affine index map, no branch in the loop
    ldc = line.shape[1]
    if axis == 0:
        step_v, step_u = ldc, direction
    else:
        step_v, step_u = direction, ldc
    off = 0 if direction > 0 else na - 1
    flat = line.reshape(-1)
    for v in range(bv0, bv1 + 1):
        row = off + (v - bv0) * step_v
        if C == 1:
            for u in range(bu0, bu1 + 1):
                flat[row + (u - bu0) * step_u] = data[ln, kn, v, u, 0]
        else:
            for u in range(bu0, bu1 + 1):
                val = 0.0
                for ch in range(C):
                    val += weights[ch] * data[ln, kn, v, u, ch]
                flat[row + (u - bu0) * step_u] = val
    _integral(line, nc, na, i1, i2)
    c_lo = bv0 if axis == 0 else bu0
    a_lo = bu0 if axis == 0 else bv0
    a_hi = bu1 if axis == 0 else bv1
    rb = r_lo + n_sizes - 1
    u0 = template[rb, 0]
    v0 = template[rb, 1]
    P = template[rb, 2]
    h = (P - 1) // 2
    ref_mean = tmean[n_sizes - 1]
    for s in range(n_sizes):
        for q in range(Q):
            acc[s, q] = 0.0
    for j in range(P):
        for i in range(P):
            s = ring_of[max(abs(j - h), abs(i - h))]
            qm = qreach[s]
            if axis == 0:
                c = v0 + j - c_lo
                al = u0 + i
            else:
                c = u0 + i - c_lo
                al = v0 + j
            base = al - a_lo if direction > 0 else a_hi - al
            t = tref[j, i]
            arow = acc[s]
            lrow = line[c, base:base + qm]
            for q in range(qm):
                arow[q] += t * lrow[q]
    for s in range(n_sizes):
        r = r_lo + s
        p = template[r, 2]
        n = p * p
        ss_t = tss[s]
        if ss_t <= flat_var * (n - 1):
            continue
        if axis == 0:
            c0 = template[r, 1] - c_lo
            a0 = template[r, 0]
        else:
            c0 = template[r, 0] - c_lo
            a0 = template[r, 1]
        x_start = a0 - a_lo if direction > 0 else a_hi - (a0 + p - 1)
        dm = tmean[s] - ref_mean
        for q in range(Q):
            if not valid[r, q]:
                continue
            st = 0.0
            for z in range(s + 1):
                st += acc[z, q]
            x0 = x_start + q
            s1 = i1[c0 + p, x0 + p] - i1[c0, x0 + p] - i1[c0 + p, x0] + i1[c0, x0]
            s2 = i2[c0 + p, x0 + p] - i2[c0, x0 + p] - i2[c0 + p, x0] + i2[c0, x0]
            _store(out, l, k, r, q, n, st - dm * s1, ss_t, s1, s2, flat_var)


@numba.njit(parallel=True, cache=True)
def _similarity_kernel(data, weights, nbr, template, shift_int, shift_frac, valid, n_sizes,
                       search_box, template_box, line_axis, line_dir, flat_var,
                       out):  # pragma: no cover - compiled
    L, K = data.shape[0], data.shape[1]
    R, Q = valid.shape
    pmax = 0
    for r in range(R):
        pmax = max(pmax, template[r, 2])
    side = 1
    for a in range(4):
        side = max(side, search_box[a, 3] - search_box[a, 1] + 1,
                   search_box[a, 2] - search_box[a, 0] + 1)
    th = template_box[3] - template_box[1] + 1
    tw = template_box[2] - template_box[0] + 1
    tu = template_box[0]
    tv = template_box[1]
    # ring of a sample by its Chebyshev distance from the (concentric) centre
    ring_of = np.zeros(pmax // 2 + 1, np.int64)
    for d in range(pmax // 2 + 1):
        s = n_sizes - 1
        for z in range(n_sizes - 1, -1, -1):
            if (template[z, 2] - 1) // 2 >= d:
                s = z
        ring_of[d] = s
    # how far (q) the samples of each ring are needed, per neighbour
    qreach = np.zeros((4, n_sizes), np.int64)
    for a in range(4):
        for s in range(n_sizes):
            for q in range(Q):
                if valid[n_sizes * a + s, q]:
                    qreach[a, s] = q + 1
        for s in range(n_sizes - 2, -1, -1):
            qreach[a, s] = max(qreach[a, s], qreach[a, s + 1])
    rb = n_sizes - 1
    # buffers are allocated once per chunk of micro-images (not per micro-image)
    n_chunks = min(L * K, 256)
    for chunk in numba.prange(n_chunks):
        tbuf = np.empty((th, tw), np.float64)
        nbuf = np.empty((side, side), np.float64)
        line = np.empty((side, side), np.float32)
        i1 = np.zeros((side + 1, side + 1), np.float64)      # row and column 0 stay 0
        i2 = np.zeros((side + 1, side + 1), np.float64)
        zt = np.empty((pmax, pmax), np.float64)
        tref = np.empty((pmax, pmax), np.float32)
        acc = np.empty((n_sizes, Q), np.float32)
        tmean = np.empty(n_sizes, np.float64)
        tss = np.empty(n_sizes, np.float64)
        for m in range(chunk * (L * K) // n_chunks, (chunk + 1) * (L * K) // n_chunks):
            l = m // K
            k = m - l * K
            for r in range(R):
                for q in range(Q):
                    out[l, k, r, q] = np.nan
            # the templates (the same for the four neighbours): Eq. 10-11 statistics
            _luma_box(data, l, k, weights, template_box, tbuf)
            for s in range(n_sizes):
                tmean[s], tss[s] = _template_stats(tbuf, template, s, tu, tv)
            P = template[rb, 2]
            for j in range(P):
                for i in range(P):
                    tref[j, i] = tbuf[template[rb, 1] - tv + j, template[rb, 0] - tu + i] - tmean[rb]
            for a in range(4):
                ln = nbr[l, k, a, 0]
                kn = nbr[l, k, a, 1]
                if ln < 0:
                    continue
                r_lo = n_sizes * a
                if line_axis[a] >= 0:
                    _line_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template, valid,
                                  search_box[a], line_axis[a], line_dir[a], line, i1, i2, tref,
                                  tmean, tss, acc, ring_of, qreach[a], flat_var, out)
                else:
                    _general_lookups(data, weights, l, k, ln, kn, r_lo, n_sizes, template,
                                     shift_int, shift_frac, valid, search_box[a], tbuf, tu, tv,
                                     tmean, tss, nbuf, i1, i2, zt, flat_var, out)


def similarity_map(lf: LightField, pov=(0.0, 0.0), template_sizes=None) -> np.ndarray:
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

    Returns
    -------
    (L, K, 4 * len(template_sizes), Q) float32 array
        ``sim[l, k, r, q]``; lookup ``r = len(sizes) * a + i`` is neighbour
        ``NEIGHBOURS[a]`` with template size ``sizes[i]``.

    Notes
    -----
    The module docstring lists the choices made where the thesis is open.

    Compiled with numba (``cache=True``), parallel over micro-images; the
    luma is computed on the fly, only inside the boxes the lookups read.
    Where a neighbour's searches run along u or v by whole samples (square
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
    geo = lookup_geometry(lf, pov, template_sizes)
    data = lf.data if lf.data.ndim == 5 else lf.data[..., None]
    if data.dtype != np.float32:
        data = data.astype(np.float32)
    weights = _luma_weights(data.shape[-1])
    nbr = neighbours(lf)
    L, K = lf.grid_shape
    out = np.empty((L, K) + geo.valid.shape, np.float32)
    _similarity_kernel(data, weights, nbr, geo.template, geo.shift_int, geo.shift_frac,
                       geo.valid, len(geo.sizes), geo.search_box, geo.template_box,
                       geo.line_axis, geo.line_dir, FLAT_STD ** 2, out)
    return out
