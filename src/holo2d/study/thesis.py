"""The thesis's own analysis, recomputed from its printed tables (thesis §6.1-§6.2).

``data/thesis_tables.json`` holds Tables 6.1-6.3 (MOS and epsilon), 6.4
(category shares), 6.5 (raw NIQE, AQI, BRISQUE), 6.6-6.9 (normalised scores
per method) and 6.10 (printed correlations), transcribed from
``../shared/thesis/thesis.txt`` by ``tools/transcribe_thesis_tables.py``.
:func:`recompute_table_6_10` recomputes Table 6.10 from Tables 6.6-6.9;
``docs/study.md`` compares the result with the print cell by cell.
"""
from __future__ import annotations

import json
from functools import lru_cache
from importlib import resources

import numpy as np

from holo2d.errors import InputError
from holo2d.study.stats import category_shares, correlation, minmax_normalise

#: the thesis's methods in the order of Tables 6.6-6.10
THESIS_METHODS = ("DAPBe", "SSPBe", "SSPe", "VSBe")
#: the NR metrics of Table 6.10, in its order
THESIS_METRICS = ("aqi", "niqe", "brisque")
#: the extraction missing from Table 6.9 (but in Tables 6.3 and 6.5)
OMITTED_VSBE_KEY = "Dino2|VSBe|Figure Front"
#: the extraction missing from Tables 6.1-6.3 (but in Tables 6.5 and 6.7)
OMITTED_SSPBE_KEY = "Composition1|SSPBe|Hood"
ORIENTATIONS = ("thesis", "quality")


@lru_cache(maxsize=1)
def _tables():
    text = resources.files("holo2d.study").joinpath("data/thesis_tables.json").read_text(
        encoding="utf-8")
    return json.loads(text)


def thesis_tables():
    """The transcribed tables (a fresh copy of the package data ``thesis_tables.json``)."""
    return json.loads(json.dumps(_tables()))


def normalised_rows(method, include_omitted=False):
    """Rows of the thesis's Tables 6.6-6.9 for one method.

    Parameters
    ----------
    method : {"DAPBe", "SSPBe", "SSPe", "VSBe"}
    include_omitted : bool
        For VSBe, add the Dino2 "Figure Front" extraction that Table 6.9 leaves
        out, normalised from its Table 6.5 scores with the limits of the 52
        printed rows (so its AQI and BRISQUE fall slightly below 0), MOS
        0.00 / 4 from Table 6.3.

    Returns
    -------
    list of dict
        ``label, scene, focus, key, mos, aqi, niqe, brisque``: MOS / 4, and
        the metrics min-max normalised with 1 = best for all (NIQE and
        BRISQUE inverted), as printed.
    """
    tables = _tables()["tables_6_6_to_6_9"]
    if method not in tables:
        raise InputError(f"unknown thesis method {method!r}; use one of {', '.join(tables)}")
    rows = [dict(r) for r in tables[method]["rows"]]
    if include_omitted and method == "VSBe":
        rows.append(omitted_vsbe_row())
    return rows


def omitted_vsbe_row():
    """Table 6.9's missing row (Dino2, VSBe, Figure Front), normalised as the others.

    The limits are the minimum and maximum of Table 6.5 over the 52 rows of
    Tables 6.6-6.9, the only limits that reproduce the printed normalised
    values (Plane129-VSBe-Plane has BRISQUE 0.000, so the maximum is its
    94.82, not this row's 102.48).
    """
    t = _tables()
    raw = {r["key"]: r for r in t["table_6_5"]}
    keys = [r["key"] for m in THESIS_METHODS for r in t["tables_6_6_to_6_9"][m]["rows"]]
    row = raw[OMITTED_VSBE_KEY]
    mos = {r["key"]: r["mos"] for r in t["table_6_1_to_6_3"]}[OMITTED_VSBE_KEY]
    out = {"label": "Dino2 - VSBe - Figure Front (omitted from Table 6.9)",
           "scene": row["scene"], "focus": row["focus"], "key": OMITTED_VSBE_KEY,
           "mos": mos / 4}
    for metric in THESIS_METRICS:
        values = np.array([raw[k][metric] for k in keys])
        out[metric] = float(minmax_normalise([row[metric]], lower_is_better=metric != "aqi",
                                             lo=values.min(), hi=values.max())[0])
    return out


def recompute_table_6_10(orientation="thesis", ties="average", include_omitted=False,
                         source="normalised", n_boot=0, seed=0):
    """Table 6.10 (Spearman and Pearson of MOS vs AQI, NIQE, BRISQUE) from Tables 6.6-6.9.

    Pearson is thesis Eq. 32; Spearman the same on ranks.  X is the
    normalised MOS, Y the metric, per method (the four tables) and overall
    (all rows pooled; the thesis prints no overall row).

    Sign convention.  Tables 6.6-6.9 print every metric with 1 = best (NIQE
    and BRISQUE inverted, ``(max - x) / (max - min)``), but the printed
    Table 6.10 correlates MOS with NIQE and BRISQUE in their *own* direction
    (lower = better), i.e. with ``1 - column``: only then do its signs come
    out (DAPBe NIQE Pearson +0.84; with the printed column it is -0.84).
    ``orientation="thesis"`` reproduces that; ``orientation="quality"``
    correlates the columns as printed (higher = better for every metric, the
    convention of holo2d's reports), which flips the sign of every NIQE and
    BRISQUE cell.  Pearson and Spearman are invariant to the affine
    normalisation, so the raw Table 6.5 scores give the same values up to
    rounding.

    Ties.  MOS values tie genuinely (multiples of 1/32 from 32 subjects);
    their ranks are always averaged, as thesis §6.2 states.  Metric values
    tie only through rounding: to 3 decimals in Tables 6.6-6.9, fewer of
    them at the 4-5 significant digits of Table 6.5 (``source="raw"``).
    ``ties="average"`` averages them too (``scipy.stats.spearmanr``);
    ``ties="row-order"`` breaks them by the order of the rows in the printed
    table, as unrounded scores would break them one way or the other.  With
    ``source="raw"``, ``include_omitted=True`` and ``ties="row-order"`` all
    twelve printed Spearman values are reproduced (``docs/study.md``).

    Parameters
    ----------
    orientation : {"thesis", "quality"}
    ties : {"average", "row-order"}
        Tie handling of the metric ranks.
    include_omitted : bool
        Add the VSBe row that Table 6.9 leaves out (:func:`omitted_vsbe_row`);
        the printed VSBe values were computed with it.
    source : {"normalised", "raw"}
        ``"normalised"``: the columns of Tables 6.6-6.9 as printed (3 decimals).
        ``"raw"``: the Table 6.5 scores of the same extractions (NIQE and
        BRISQUE negated for ``orientation="quality"``); same Pearson values up
        to rounding, fewer rounding ties.
    n_boot, seed : int
        Bootstrap resamples and seed of the 95 % intervals (0 = none).

    Returns
    -------
    list of dict
        One row per method (then ``"overall"``) and metric: ``method, metric,
        n, spearman, pearson``, their p-values and intervals (see
        :class:`holo2d.study.stats.Correlation`), and ``printed_spearman``,
        ``printed_pearson`` (``None`` for the overall rows).
    """
    if orientation not in ORIENTATIONS:
        raise InputError(f"unknown orientation {orientation!r}; use thesis or quality")
    if source not in ("normalised", "raw"):
        raise InputError(f"unknown source {source!r}; use normalised or raw")
    printed = _tables()["table_6_10"]
    raw = {r["key"]: r for r in _tables()["table_6_5"]}
    groups = [(m, normalised_rows(m, include_omitted)) for m in THESIS_METHODS]
    groups.append(("overall", [r for _, rows in groups for r in rows]))
    out = []
    for method, rows in groups:
        mos = np.array([r["mos"] for r in rows])
        for metric in THESIS_METRICS:
            # the thesis's direction first, so that row-order ties mean the same in both
            if source == "raw":
                y = np.array([raw[r["key"]][metric] for r in rows])
            else:
                y = np.array([r[metric] for r in rows])
                if metric != "aqi":
                    y = 1.0 - y
            c = correlation(mos, y, n_boot=n_boot, seed=seed, y_ties=ties).as_dict()
            if orientation == "quality" and metric != "aqi":
                c = _negated(c)
            p = printed.get(method, {}).get(metric, {})
            out.append({"method": method, "metric": metric, **c,
                        "printed_spearman": p.get("spearman"),
                        "printed_pearson": p.get("pearson")})
    return out


def _negated(c):
    """A correlation row for the negated metric: coefficients and intervals change sign."""
    out = dict(c)
    for name in ("pearson", "spearman"):
        out[name] = -c[name]
        out[f"{name}_ci_low"], out[f"{name}_ci_high"] = -c[f"{name}_ci_high"], -c[f"{name}_ci_low"]
    return out


def recompute_table_6_4():
    """Table 6.4 (ACR category shares per method) from the thesis's MOS tables.

    Uses the 52 MOS of Tables 6.1-6.3 plus Composition1-SSPBe-Hood, which
    those tables leave out but Table 6.7 gives (0.422 x 4 = 1.69): Table 6.4's
    SSPBe percentages count 17 images, so it was counted.

    Returns
    -------
    dict
        As :func:`holo2d.study.stats.category_shares`, methods in
        Table 6.4's order.
    """
    t = _tables()
    rows = [(r["method"], r["mos"]) for r in t["table_6_1_to_6_3"]]
    hood = next(r for r in t["tables_6_6_to_6_9"]["SSPBe"]["rows"]
                if r["key"] == OMITTED_SSPBE_KEY)
    rows.append(("SSPBe", round(hood["mos"] * 4, 2)))
    shares = category_shares([m for _, m in rows], [g for g, _ in rows])
    return {m: shares[m] for m in t["table_6_4"]}
