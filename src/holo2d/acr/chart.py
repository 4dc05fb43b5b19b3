"""The study page's MOS chart: one row per image, the MOS as a dot, its 95% CI as a bar.

:func:`mos_chart` only computes the geometry (pixels of an SVG drawn by the
``op_study.html`` template, with presentation attributes, which the pages'
Content-Security-Policy allows where inline styles are not).  The axis is the
0-4 MOS scale of the exports (vote - 1); an interval that reaches past it is
drawn to the axis end with an open end (``clipped_low`` / ``clipped_high``).
"""
from __future__ import annotations

__all__ = ["mos_chart"]


def mos_chart(rows, *, width: int = 640, label_w: int = 220, row_h: int = 22,
              top: int = 28) -> dict:
    """Pixel geometry of the MOS/CI chart for ``rows`` of :func:`~holo2d.acr.export.mos_rows`.

    Parameters
    ----------
    rows : list of dict
        ``{"image", "n", "mos", "low", "high"}`` per image (None where undefined).
    width, label_w, row_h, top : int
        Chart width, width of the image-name column, row height and the height
        of the axis labels above the rows, in px.

    Returns
    -------
    dict
        ``width``, ``height``, ``ticks`` (``[(x, label)]``, MOS 0..4), ``x0``/``x1``
        (axis ends) and ``bars``: per image ``y``, ``name``, ``n``, ``x`` of the
        MOS (None without votes), ``lo``/``hi`` of the CI (None without one)
        and whether it was clipped at an axis end.
    """
    x0, x1 = label_w + 10, width - 20

    def x(score):
        return x0 + (x1 - x0) * min(max(score, 0.0), 4.0) / 4.0

    bars = []
    for i, r in enumerate(rows):
        y = top + row_h * i + row_h // 2
        has_ci = r["low"] is not None and r["high"] is not None
        bars.append(dict(
            y=y, name=r["image"], n=r["n"],
            x=None if r["mos"] is None else round(x(r["mos"]), 1),
            lo=round(x(r["low"]), 1) if has_ci else None,
            hi=round(x(r["high"]), 1) if has_ci else None,
            clipped_low=has_ci and r["low"] < 0, clipped_high=has_ci and r["high"] > 4))
    return dict(width=width, height=top + row_h * len(rows) + 8, x0=x0, x1=x1,
                ticks=[(round(x(v), 1), v) for v in range(5)], bars=bars, top=top)
