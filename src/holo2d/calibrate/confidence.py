"""The confidence of a calibration: how clearly the image shows the grid found.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate._params import _FEW_CELLS, _PEAK_MIN, _RIVAL_CLOSE, _RIVAL_MARGIN, _RIVAL_MIN
from holo2d.calibrate.lattice import _first_shell, _recip, _related
from holo2d.calibrate.spectra import _dtft_peaks


def _confidence(diag, shifts) -> float:
    """A number in [0, 1] from the independent evidence (see :class:`Calibration`).

    The geometric mean of: the height of the dominant lattice peak (4 to 8),
    the prominence of the lens period in the cut map (1.0 to 1.3), the
    number of lens harmonics the refinement used in its weakest direction
    (1 to 6), and the height and agreement of the neighbour-disparity peaks;
    times ``sqrt(n / _FEW_CELLS)`` where the complete micro-images are only
    ``n < _FEW_CELLS`` rows or columns (a single plane seen by 12 x 9 of
    them gave wrong pitches with all four high).
    """
    c_grid = float(np.clip((diag["dominant"]["peak"] - _PEAK_MIN) / 4.0, 0.05, 1.0))
    scale = diag["lens_scale"]
    prom = scale.get("prominence", float("nan"))
    if scale.get("evidence") == "white image" or not np.isfinite(prom):
        c_lens = 1.0
    else:
        c_lens = float(np.clip((scale.get("prominence_total", prom) - 1.0) / 0.3, 0.05, 1.0))
    c_fit = float(np.clip(min(x["harmonics"] for x in diag["refine"]["directions"]) / 6.0, 0.05, 1.0))
    c_inv = float(np.clip(np.mean([pk for _, pk in shifts]) / 0.4, 0.05, 1.0))
    if len({bool(sft > 0) for sft, _ in shifts}) > 1:
        c_inv *= 0.3
    c_few = math.sqrt(min(1.0, min(diag["micro_images"]) / _FEW_CELLS))
    c_family = diag["family"]["factor"]
    if "pitch_x" in diag.get("given", ()):
        c_lens = c_family = 1.0         # the lens scale is the user's
    return float((c_grid * c_lens * c_fit * c_inv * c_family) ** 0.2 * c_few)


def _supports(features, Bs) -> list:
    """How clearly ``features`` repeat on each lattice of reciprocal basis in ``Bs``.

    The SNR (:func:`holo2d.calibrate.spectra._dtft_peaks`, all lattices in one
    batch per feature) of every first-shell vector of each ``B`` in each
    feature; per feature and lattice the smallest over its shell (a lattice
    is shown only where *all* its first-shell harmonics are), per lattice the
    largest over the features.
    """
    shells = [[B @ np.asarray(n, float) for n in _first_shell(B)] for B in Bs]
    flat = [g for shell in shells for g in shell]
    best = np.zeros(len(Bs))
    for F in features:
        snr = [s for _, _, s in _dtft_peaks(np.ascontiguousarray(F, np.float32), flat, iters=1)]
        k = 0
        for i, shell in enumerate(shells):
            best[i] = max(best[i], float(min(snr[k:k + len(shell)])))
            k += len(shell)
    return [float(b) for b in best]


def _rivals(lines, ell_w, A: np.ndarray, grid: str) -> dict:
    """The lens lattice ``A`` (block px of the refinement) against the lattices it is
    mistaken for (:func:`holo2d.calibrate.lattice._related`), on the lens-locked features.

    A lattice explains the boundary lines, the edge maps and the intensity
    where all its first-shell harmonics stand out (:func:`_support`); the
    lens grid is the coarsest lattice that does (a finer one shows only
    some of the harmonics, e.g. the second shell of circular micro-images
    whose first harmonic nearly vanishes; a coarser one adds harmonics the
    image lacks).  Returns ``{"support": s, "rivals": [(factor, turn,
    basis, support, area ratio, decides, holds), ...]}``: ``decides`` where
    the rival's harmonics are not all ``A``'s own and cannot be the content
    repeat, ``holds`` where it is coarser and holds ``A``'s lattice.
    """
    feats = [ell_w]
    for k in (1, 0):
        maps = [x[k] for x in lines if x[k] is not None]
        if maps:
            feats.append(np.sum(maps, axis=0))
    area = abs(float(np.linalg.det(A)))
    h, w = ell_w.shape
    rivals = []
    for f, turn, R in _related(A, grid):
        short = min(float(np.linalg.norm(R[:, 0])), float(np.linalg.norm(R[:, 1])))
        if short < 2.5 or 3 * short > min(h, w):
            continue
        # a rival decides only where its harmonics are not A's own (a finer lattice whose
        # reciprocal lattice lies in A's shows them all) and cannot be the content repeat
        # (which has the lens grid's directions at p +- M: a scale of the same turn)
        m = A.T @ _recip(R)
        decides = bool(np.abs(m - np.round(m)).max() > 1e-6 and (turn != 0.0 or f == 2.0))
        # a coarser lattice holding A's (all A's harmonics are among its own)
        m2 = R.T @ _recip(A)
        holds = bool(np.abs(m2 - np.round(m2)).max() < 1e-6 and f > 1.0)
        rivals.append((f, turn, R, abs(float(np.linalg.det(R))) / area, decides, holds))
    # the first shells are low frequencies: block-averaged features serve (cheap)
    k = max(1, int(min(min(float(np.linalg.norm(r[2][:, i])) for i in (0, 1)) for r in rivals) / 5.0)) if rivals else 1
    if k > 1:
        feats = [F[:F.shape[0] // k * k, :F.shape[1] // k * k].reshape(F.shape[0] // k, k, F.shape[1] // k, k)
                 .mean(axis=(1, 3)) for F in feats]
    # a rival whose harmonics are all those of a coarser lattice holding A's is explained by
    # that superstructure (the lens types of a multi-focus array): it decides nothing
    holding = [r[2] for r in rivals if r[5] and r[1]]
    for n, r in enumerate(rivals):
        if r[4] and not r[5]:
            for H in holding:
                m3 = H.T @ _recip(r[2])
                if np.abs(m3 - np.round(m3)).max() < 1e-6:
                    rivals[n] = r[:4] + (False, False)
                    break
    s = _supports(feats, [_recip(A * (1.0 / k))] + [_recip(r[2] * (1.0 / k)) for r in rivals])
    out = {"support": s[0], "rivals": [(f, turn, R, si, ar, dec, holds)
                                       for (f, turn, R, ar, dec, holds), si in zip(rivals, s[1:])]}
    return out


def _family_factor(family: dict) -> float:
    """Confidence factor of the lens lattice against its rivals (:func:`_rivals`).

    The smaller of: the margin of its support over the best deciding
    rival's, but a turned coarser one holding it (judged by the dark gaps,
    :func:`holo2d.calibrate.pipeline._gaps_on`: a multi-focus array's lens types form one) (``log(margin) / log(_RIVAL_MARGIN)``, 1 from that margin on),
    and its own support (``(s - 3) / 9``: a lattice twice too coarse shows
    none of its odd harmonics, about 1).
    """
    s = family["support"]
    best = max([r[3] for r in family["rivals"] if r[5] and not (r[6] and r[1])], default=0.0)
    margin = s / max(best, 1.0)
    c_margin = math.log(max(margin, 1e-9)) / math.log(_RIVAL_MARGIN)
    return float(np.clip(min(c_margin, (s - 3.0) / 9.0), 0.05, 1.0))


def _close(family: dict, holds: bool):
    s = family["support"]
    close = [r for r in family["rivals"] if r[5] and r[6] == holds and r[3] >= max(_RIVAL_MIN, _RIVAL_CLOSE * s)]
    return max(close, key=lambda r: r[3]) if close else None


def _ambiguity(family: dict):
    """A rival neither finer nor coarser than the lens lattice (no lattice holds the other)
    that explains the image about as well, or None: the image cannot settle between them."""
    return _close(family, False)


def _coarser_rival(family: dict):
    """A coarser lattice holding the lens lattice whose own harmonics stand out about as
    clearly, or None: the lens lattice found is then too fine (the coarser one is the grid)."""
    return _close(family, True)
