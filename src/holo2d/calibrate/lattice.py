"""Lattice algebra of the calibration: bases, reciprocal bases, the SPEC §2 form.

A lattice is a 2 x 2 basis ``A`` (columns: real-space vectors, px); its
reciprocal basis is ``B = inv(A).T`` (columns, cycles/px), ``a_i . b_j = delta_ij``.
"""
from __future__ import annotations

import math

import numpy as np



def _lattice(px, py, rot, grid) -> np.ndarray:
    """The basis of SPEC §2: ``R(rot) (px, 0)`` and ``R(rot) (0 or px / 2, py)``."""
    t = math.radians(rot)
    R = np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])
    return R @ np.array([[px, px / 2 if grid == "hex" else 0.0], [0.0, py]])


def _recip(A: np.ndarray) -> np.ndarray:
    return np.linalg.inv(A).T


def _reduce(A: np.ndarray) -> np.ndarray:
    """Lagrange-Gauss reduction: the shortest basis of the lattice of ``A``."""
    u, v = A[:, 0].copy(), A[:, 1].copy()
    for _ in range(64):
        if u @ u > v @ v:
            u, v = v, u
        m = round(float(u @ v) / float(u @ u))
        if m == 0:
            break
        v = v - m * u
    return np.column_stack([u, v])


def _first_shell(B: np.ndarray, tol=1.12):
    """Integer coordinates of the shortest reciprocal vectors (one of each +- pair)."""
    out = []
    for n1 in range(-2, 3):
        for n2 in range(-2, 3):
            if (n1, n2) > (0, 0):
                out.append(((n1, n2), float(np.hypot(*(B @ (n1, n2))))))
    shortest = min(n for _, n in out)
    return [k for k, n in out if n <= tol * shortest]


def _canonical(A: np.ndarray, grid: str) -> np.ndarray:
    """The basis in the form of SPEC §2 (row vector nearest the x-axis first)."""
    R = _reduce(A)
    u, v = R[:, 0], R[:, 1]
    cands = [u, v, u + v, u - v]
    if grid == "square":
        short = [u, v]
    else:
        shortest = min(np.linalg.norm(c) for c in cands)
        short = [c for c in cands if np.linalg.norm(c) <= 1.2 * shortest]
    short = [c if c[0] > 0 or (c[0] == 0 and c[1] > 0) else -c for c in short]
    row = min(short, key=lambda c: abs(math.atan2(c[1], c[0])))
    perp = np.array([-row[1], row[0]])
    others = [c for c in cands if abs(c @ perp) > 1e-9 * (row @ row)]
    sec = min(others, key=np.linalg.norm)
    if sec @ perp < 0:
        sec = -sec
    if grid == "hex" and sec @ row < 0:
        sec = sec + row          # odd rows shifted by +p_x / 2
    return np.column_stack([row, sec])


def _camera_params(A: np.ndarray, grid: str):
    """``(pitch_x, pitch_y, rotation_deg)`` of a canonical basis.

    The rotation is the mean of the row vector's angle and the second
    vector's (weighted by their lengths), so a small shear of the measured
    lattice splits evenly.
    """
    row, sec = A[:, 0], A[:, 1]
    t1 = math.atan2(row[1], row[0])
    px = float(np.linalg.norm(row))
    rinv = np.array([[math.cos(t1), math.sin(t1)], [-math.sin(t1), math.cos(t1)]])
    local = rinv @ sec
    py = float(local[1])
    nominal = math.atan2(py, px / 2 if grid == "hex" else 0.0)
    t2 = math.atan2(sec[1], sec[0]) - nominal
    dt = (t2 - t1 + math.pi) % (2 * math.pi) - math.pi
    theta = t1 + dt * py / (px + py)
    return px, py, math.degrees(theta)


def _directions(A: np.ndarray, grid: str):
    """Neighbour vectors of a canonical basis: 2 (square) or 3 (hex)."""
    dirs = [A[:, 0], A[:, 1]]
    if grid == "hex":
        dirs.append(A[:, 1] - A[:, 0])
    return dirs


def _parallel(B: np.ndarray, v: np.ndarray):
    """The shortest reciprocal vector (nearly) parallel to ``v``, and its coordinates.

    Projected on a neighbour direction ``v``, any lattice-periodic pattern
    repeats with period ``1 / |g|`` for this ``g`` (``|v|`` on square grids,
    ``|v| / 2`` on hexagonal ones).
    """
    best, closest = None, None
    nv = float(np.linalg.norm(v))
    for m1 in range(-3, 4):
        for m2 in range(-3, 4):
            g = B @ np.array([m1, m2], float)
            ng = float(np.linalg.norm(g))
            if ng == 0 or g @ v <= 0:
                continue
            sine = abs(g[0] * v[1] - g[1] * v[0]) / (ng * nv)
            if closest is None or sine < closest[2]:
                closest = (g, (m1, m2), sine)
            if sine <= 0.05 and (best is None or ng < best[2] - 1e-12):
                best = (g, (m1, m2), ng)
    best = best or closest     # a strongly sheared basis: the best-aligned vector
    return best[0], best[1]


def _fit_basis(vectors) -> np.ndarray:
    """Least-squares reciprocal basis from ``[(g, (n1, n2), weight), ...]``."""
    rows, rhs, wts = [], [], []
    for g, n, wt in vectors:
        for axis in (0, 1):
            row = np.zeros(4)
            row[2 * axis:2 * axis + 2] = n
            rows.append(row)
            rhs.append(g[axis])
            wts.append(math.sqrt(wt))
    w = np.array(wts)
    sol, *_ = np.linalg.lstsq(np.array(rows) * w[:, None], np.array(rhs) * w, rcond=None)
    return sol.reshape(2, 2)


def _regular(B: np.ndarray, grid: str, angle: float | None = None) -> np.ndarray:
    """The regular lattice (square, or hex with ``p_y = p_x sqrt(3) / 2``) nearest B.

    The rotation comes from the directions of the first-shell vectors (or
    from ``angle``, the direction in degrees of B's first column) and the
    scale from their mean length: the content repeat of a scene with several
    depths has the lens grid's directions but another scale per direction.
    """
    A = _canonical(_recip(B), grid)
    Bc = _recip(A)
    k = math.sqrt(3) / 2 if grid == "hex" else 1.0
    B0 = _recip(_lattice(1.0, k, 0.0, grid))

    def deviation(g, n):
        g0 = B0 @ np.asarray(n, float)
        d = math.atan2(g[1], g[0]) - math.atan2(g0[1], g0[0])
        return (d + math.pi / 2) % math.pi - math.pi / 2

    shell = _first_shell(Bc)
    rot = float(np.mean([deviation(Bc @ np.asarray(n, float), n) for n in shell]))
    scale = float(np.mean([np.linalg.norm(Bc @ np.asarray(n, float)) / np.linalg.norm(B0 @ np.asarray(n, float))
                           for n in shell]))
    if angle is not None:
        n1 = np.round(np.linalg.solve(Bc, B[:, 0]))
        rot = deviation(np.array([math.cos(math.radians(angle)), math.sin(math.radians(angle))]), n1)
    return _recip(_lattice(1.0 / scale, k / scale, math.degrees(rot), grid))


def _grid_angle(A: np.ndarray, grid: str) -> float:
    """Rotation (degrees) of a lattice, reduced to its symmetry (+-45 square, +-30 hex)."""
    _, _, rot = _camera_params(_canonical(A, grid), grid)
    per = 90.0 if grid == "square" else 60.0
    return (rot + per / 2) % per - per / 2


#: sublattices of the same grid type (integer matrices ``N``, the sublattice basis ``A @ N``),
#: with their scale: a lens grid read on one of its shells looks like the finer lattice
_SUBLATTICES = {
    "hex": (("sqrt(3), turned 30 degrees", np.array([[1, -1], [1, 2]])), ("2", 2 * np.eye(2, dtype=int))),
    "square": (("sqrt(2), turned 45 degrees", np.array([[1, -1], [1, 1]])), ("2", 2 * np.eye(2, dtype=int))),
}


def _coarser(A: np.ndarray, grid: str):
    """The coarser lattices of the same grid type that hold every point of ``A``'s lattice
    in their reciprocal lattice: ``[(name, basis, extra), ...]``.

    ``extra`` are the first-shell reciprocal vectors of the coarser lattice
    (one of each +- pair) that are *not* reciprocal vectors of ``A``: where
    the image has no peak there, the coarser lattice explains nothing more
    than ``A`` does.  For hexagonal grids the index-3 lattice ``sqrt(3)``
    times coarser, turned by 30 degrees (a lens grid of circular
    micro-images whose first harmonic nearly vanishes, a Bessel zero of the
    disc, is read on its second shell: that lattice), and the one twice as
    coarse; for square grids the index-2 one ``sqrt(2)`` times coarser,
    turned by 45 degrees, and twice as coarse.
    """
    A = _canonical(A, grid)
    out = []
    for name, N in _SUBLATTICES[grid]:
        C = _canonical(A @ N, grid)
        Bc = _recip(C)
        extra = []
        for n in _first_shell(Bc):
            g = Bc @ np.asarray(n, float)
            m = A.T @ g                     # coordinates in A's reciprocal basis
            if np.abs(m - np.round(m)).max() > 1e-6:
                extra.append(g)
        out.append((name, C, extra))
    return out


def _related(A: np.ndarray, grid: str):
    """The lattices a lens grid is mistaken for: ``[(factor, turn, basis), ...]``.

    Scaled by ``sqrt(3) / 2``, ``2 / sqrt(3)``, ``1 / 2``, ``2``, ``sqrt(3)``,
    ``1 / sqrt(3)`` (hexagonal grids; the ``sqrt(3)`` family turned by 30
    degrees, where the lattice's shells lie) or ``1 / 2``, ``2``,
    ``sqrt(2)``, ``1 / sqrt(2)`` (square grids, the last two turned by 45
    degrees), and ``sqrt(3) / 2`` / ``2 / sqrt(3)`` of the same turn.  The
    factor multiplies the pitch.  The sub- and super-lattices are built
    exactly (integer matrices on ``A``'s basis, so that an anisotropic or
    sheared ``A`` keeps them nested), the others as regular lattices.
    """
    A = _canonical(A, grid)
    px, py, rot = _camera_params(A, grid)
    N = _SUBLATTICES[grid][0][1].astype(float)
    r3, r2 = math.sqrt(3), math.sqrt(2)
    nested = [(0.5, 0.0, A / 2), (2.0, 0.0, 2 * A),
              ((r3, 30.0) if grid == "hex" else (r2, 45.0)) + (A @ N,),
              ((1 / r3, 30.0) if grid == "hex" else (1 / r2, 45.0)) + (A @ np.linalg.inv(N),)]
    scaled = ((r3 / 2, 30.0), (2 / r3, 30.0), (r3 / 2, 0.0), (2 / r3, 0.0)) if grid == "hex" else \
        ((r3 / 2, 0.0), (2 / r3, 0.0))
    out = [(f, turn, _lattice(px * f, py * f, rot + turn, grid)) for f, turn in scaled]
    return [(f, turn, _canonical(R, grid)) for f, turn, R in out + nested]
