"""Stage 5: the grid offset (a micro-image centre) from the symmetry of the lens boundaries.
"""
from __future__ import annotations

import numpy as np

from holo2d.calibrate._params import _PHASE_AGREE
from holo2d.calibrate.lattice import _first_shell, _recip
from holo2d.calibrate.spectra import _RING, _dtft, _subpixel, _windowed


def _symmetry(Fw: np.ndarray, g: np.ndarray, nmax: int):
    """Where a lattice-periodic pattern along g is symmetric, and how clearly.

    With ``Z_n`` the DTFT at ``n g`` (harmonics with an SNR above 4), a
    pattern symmetric about ``g . x = theta`` has every ``Z_n exp(2 pi i n
    theta)`` real, so ``S(theta) = sum |Z_n|^2 cos(2 (arg Z_n + 2 pi n
    theta))`` peaks at its two symmetry points (a period apart by half); the
    one nearer the maximum of the fold ``sum |Z_n| cos(arg Z_n + 2 pi n
    theta)`` is returned.  All harmonics count and no phase is unwrapped.

    Returns (theta in [0, 1), quality ``Q^4 * harmonics`` with ``Q = S / sum
    |Z_n|^2`` in [-1, 1]); theta is None without two usable harmonics.
    """
    h, w = Fw.shape
    ring = np.array([_RING[0], 0.0, _RING[1]])
    grids = [(n * g[0] + ring * 0.25 / w, n * g[1] + ring * 0.25 / h) for n in range(1, nmax + 1)]
    zs, ns = [], []
    for n, z in zip(range(1, nmax + 1), _dtft(Fw, grids)):
        a = np.abs(z) ** 2
        if a[1, 1] > 4.0 * (a.sum() - a[1, 1]) / 8:
            zs.append(z[1, 1])
            ns.append(n)
    if len(zs) < 2:
        return None, 0.0
    zs, ns = np.array(zs), np.array(ns, float)
    th = np.arange(0.0, 1.0, 1.0 / (40 * ns.max()))
    ph = np.angle(zs)[None, :] + 2 * np.pi * np.outer(th, ns)
    S = (np.abs(zs) ** 2 * np.cos(2 * ph)).sum(axis=1)
    fold = (np.abs(zs) * np.cos(ph)).sum(axis=1)

    def peak(f):
        i = int(np.argmax(f))
        d = _subpixel(np.concatenate([f[-1:], f, f[:1]])[None, :], 0, i + 1)[1]
        return float((th[i] + d * (th[1] - th[0])) % 1.0)

    t_sym, t_fold = peak(S), peak(fold)
    cands = [t_sym, (t_sym + 0.5) % 1.0]
    best = min(cands, key=lambda t: abs((t - t_fold + 0.5) % 1.0 - 0.5))
    q = float(S.max() / (np.abs(zs) ** 2).sum())
    return best, max(q, 0.0) ** 4 * len(ns)


def _offset(lines, ell_w, B: np.ndarray, grid: str, prefer_intensity: bool = False):
    """A micro-image centre (block px) from the boundary lines and the intensity.

    ``lines`` holds per neighbour direction ``(cut lines, edge map, n,
    nmax)``: two windowed images of the lens boundaries facing it (the
    gradient inside the strips of the cut map, and :func:`_edge_map`).  The
    symmetry points (:func:`_symmetry`) give the phase of the centres: the
    boundaries lie half a pitch from the centres on square grids; on
    hexagonal grids, along a neighbour direction, the boundaries repeat at
    half the pitch and include the projections of the centres; the
    intensity (vignetting, borders) is brightest at the centres.  One
    feature serves all directions: of the two boundary images the one with
    the clearer symmetry (summed quality), the intensity only where they are
    missing, or with ``prefer_intensity`` where it is clearer still; of
    the three directions of a hexagonal grid its two clearest.  Where the
    two boundary features disagree in a direction by more than
    ``_PHASE_AGREE`` of a period, the one nearer the intensity's reading
    is taken there.  On
    hexagonal grids this fixes the centre up to a third of the lattice
    (centre or one of two hexagon vertices); the first-shell phases decide
    (the ring of boundaries is weakest, the intensity strongest, at the
    centre).  Returns (centre, the feature used), or (None, None).
    """
    per = {"cuts": [], "edges": [], "intensity": []}
    for Fc, Fe, n, nmax in lines:
        g = B @ np.asarray(n, float)
        for name, F in (("cuts", Fc), ("edges", Fe), ("intensity", ell_w)):
            t, q = _symmetry(F, g, nmax) if F is not None else (None, 0.0)
            if t is not None and name != "intensity" and grid == "square":
                t = (t + 0.5) % 1.0
            per[name].append((g, t, q, len(per[name])))
    # two directions fix the centre: per feature its two clearest (any two of the three
    # hexagonal ones are independent; a square grid needs both of its two)
    usable = {}
    for k, v in per.items():
        v = sorted((x for x in v if x[1] is not None), key=lambda x: -x[2])[:2]
        if len(v) == 2:
            usable[k] = v
    if not usable:
        return None, None
    quality = {k: sum(x[2] for x in v) for k, v in usable.items()}
    boundary = [k for k in ("edges", "cuts") if k in usable]
    name = max(boundary, key=quality.get) if boundary else "intensity"
    if name != "intensity" and "intensity" in usable and prefer_intensity:
        name = "intensity" if quality["intensity"] > quality[name] else name
    used = name

    def gap(a, b):
        return abs((a - b + 0.5) % 1.0 - 0.5)

    eqs = []
    for g, t, _, j in usable[name]:
        # where the two boundary features disagree in a direction, the intensity (the
        # third, independent reading) decides between them
        other = per["cuts" if name == "edges" else "edges"][j][1] if name != "intensity" else None
        t_int = per["intensity"][j][1]
        if (other is not None and t_int is not None and gap(t, other) > _PHASE_AGREE
                and gap(other, t_int) < gap(t, t_int)):
            t = other
        eqs.append((g, t))
    G = np.array([g for g, _ in eqs[:2]])
    c0 = np.linalg.solve(G, np.array([t for _, t in eqs[:2]]))
    if grid == "square":
        return c0, used
    A = _recip(B)
    by_lines = used != "intensity"
    k = 0 if used == "cuts" else 1
    total = sum(x[k] for x in lines) if by_lines else ell_w
    shell = [B @ np.asarray(k, float) for k in _first_shell(B)]
    zs = [complex(z[0, 0]) for z in _dtft(total, [(g[:1], g[1:]) for g in shell])]
    cands = [c0 + k * (A[:, 0] + A[:, 1]) / 3 for k in range(3)]
    val = [sum(np.real(z * np.exp(2j * np.pi * (g @ c))) for z, g in zip(zs, shell)) for c in cands]
    return cands[int(np.argmin(val) if by_lines else np.argmax(val))], used


def _centre(F: np.ndarray, B: np.ndarray, centre_phase: float):
    """A micro-image centre from the phases of F at the reciprocal basis vectors.

    F is lattice-periodic with a cell pattern symmetric about the centre,
    whose first-shell Fourier coefficients have phase ``centre_phase`` (0:
    bright centres, as vignetting and dark borders give), so
    ``g . c = (centre_phase - arg F(g)) / 2 pi (mod 1)``.
    """
    Fw = _windowed(F)
    G = B.T
    th = []
    for z in _dtft(Fw, [(g[:1], g[1:]) for g in G]):
        th.append(((centre_phase - np.angle(complex(z[0, 0]))) / (2 * np.pi)) % 1.0)
    return np.linalg.solve(G, np.array(th))
