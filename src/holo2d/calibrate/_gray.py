"""The gray, block-averaged image that the calibration stages share (numpy only).
"""
from __future__ import annotations

import numpy as np


def _block_gray(a: np.ndarray, b: int) -> np.ndarray:
    """Gray image block-averaged by ``b`` (float32), fast on large RGB arrays.

    Block ``(i, j)`` covers pixels ``[b i, b i + b) x [b j, b j + b)``, so a
    continuous position in the result is ``1 / b`` times the position in
    the input (SPEC §1: pixel centres at ``i + 0.5``; block ``i``'s centre
    at ``b (i + 0.5)``).
    """
    h, w = a.shape[:2]
    c = 1 if a.ndim == 2 else a.shape[2]
    hh, ww = h // b, w // b
    if a.dtype != np.float32:
        a = a[:hh * b, :ww * b].astype(np.float32)
    a = np.ascontiguousarray(a[:hh * b])
    rows = a.reshape(hh, b, w * c).sum(axis=1) if b > 1 else a.reshape(hh, w * c)
    rows = rows[:, :ww * b * c].reshape(hh, ww, b * c)
    return rows @ np.full(b * c, 1.0 / (b * b * c), np.float32)
