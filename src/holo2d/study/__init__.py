"""The evaluation study (thesis chapters 5-6): statistics, the thesis's tables, the report.

Public names are loaded on first use, so that ``holo2d study --help`` does not
import SciPy and matplotlib.
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "mos_ci": "stats", "bt500_screening": "stats", "category_shares": "stats",
    "acr_category": "stats", "correlation": "stats", "minmax_normalise": "stats",
    "to_acr_scale": "stats", "QUALITY_SIGN": "stats",
    "read_votes": "votes", "summarise_votes": "votes",
    "recompute_table_6_10": "thesis", "recompute_table_6_4": "thesis",
    "thesis_tables": "thesis",
    "build_study": "report", "write_report": "report", "read_scores": "report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'holo2d.study' has no attribute {name!r}")
    return getattr(importlib.import_module(f"holo2d.study.{module}"), name)
