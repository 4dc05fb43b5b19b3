"""The confidence of a calibration: how clearly the image shows the grid found.
"""
from __future__ import annotations

import math

import numpy as np

from holo2d.calibrate._params import _FEW_CELLS, _PEAK_MIN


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
    return float((c_grid * c_lens * c_fit * c_inv) ** 0.25 * c_few)
