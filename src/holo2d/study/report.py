"""The study report: the thesis's tables for any set of scored extractions.

Given score records (one per extracted image) :func:`build_study` computes,
with no I/O,

* the raw-score table of thesis Table 6.5 (each metric's extractions, best first),
* the normalised tables of Tables 6.6-6.9 (per method; min-max over the whole
  set, thesis §5.2, 1 = best for every metric, MOS / 4),
* the correlation table of Table 6.10: Pearson and Spearman of every NR
  metric (NIQE, BRISQUE, AQI, and holo2d's ``hiq`` where the records have
  it) against each reference score (MOS where the
  records have one; SSIM and PSNR against ground truth for synthetic sets),
  per method and overall, with p-values and bootstrap 95 % intervals,
* a ranking of the methods by PSNR and SSIM where ground truth exists,

and :func:`write_report` writes them as CSV and JSON, PNG plots and one
self-contained HTML page (plots embedded as base64).

Record format: a dict with ``image`` (id), ``method``, ``niqe``, ``brisque``,
``aqi`` and optionally ``hiq``, ``scene`` (default: ``image``), ``param`` (patch size,
focus plane, ...; ``None`` for all-in-focus methods), ``file``, ``psnr``,
``ssim``, ``mos`` (0-4 ACR scale).  A missing or ``None`` score is ``NaN``
and left out of the statistics that need it.

Sign convention: correlations are computed on quality-oriented scores
(:data:`holo2d.study.stats.QUALITY_SIGN`: NIQE and BRISQUE negated), so a
positive value means that the metric agrees with the reference.  The
thesis's Table 6.10 prints NIQE and BRISQUE with the opposite sign (see
:func:`holo2d.study.thesis.recompute_table_6_10`).
"""
from __future__ import annotations

import base64
import csv
import io
import json
import math
import os
from importlib import resources
from pathlib import Path

import numpy as np

from holo2d.errors import InputError
from holo2d.io import atomic_write
from holo2d.study.stats import QUALITY_SIGN, correlation, minmax_normalise

NR_METRICS = ("niqe", "brisque", "aqi", "hiq")
#: correlations on fewer pairs are reported as "n too small" instead of a number
MIN_N = 4
FR_METRICS = ("psnr", "ssim")
#: reference scores, in order of preference
REFERENCES = ("mos", "ssim", "psnr")
SCORE_KEYS = NR_METRICS + FR_METRICS + ("mos",)
RECORD_KEYS = ("image", "scene", "method", "param", "file") + SCORE_KEYS
METRIC_NAMES = {"niqe": "NIQE", "brisque": "BRISQUE", "aqi": "AQI", "hiq": "hiq", "psnr": "PSNR",
                "ssim": "SSIM", "mos": "MOS"}

CONVENTIONS = {
    "orientation": "Correlations use quality-oriented scores: NIQE and BRISQUE are negated "
                   "(lower is better), AQI, hiq, PSNR, SSIM and MOS are used as they are, so a "
                   "positive correlation means the metric agrees with the reference. The "
                   "thesis's Table 6.10 prints NIQE and BRISQUE with the opposite sign.",
    "normalisation": "Normalised tables (thesis Tables 6.6-6.9): min-max over the whole set "
                     "(thesis §5.2), NIQE and BRISQUE inverted, so 1 is the best of the set "
                     "for every metric; MOS divided by 4 (the 0-4 ACR scale).",
    "spearman": "Spearman: Pearson's formula (thesis Eq. 32) on ranks, tied values "
                "given their average rank (scipy.stats.spearmanr).",
    "bootstrap": "95 % intervals: percentile intervals of paired bootstrap resamples of the "
                 "(reference, metric) pairs, seeded numpy Generator; resamples with a "
                 "constant score are dropped.",
    "p_values": "Two-sided p-values of scipy.stats.pearsonr / spearmanr (H0: no correlation).",
}


# --------------------------------------------------------------------------- records

def _number(value, what):
    if value is None or value == "":
        return math.nan
    if isinstance(value, bool):
        raise InputError(f"{what} is {value!r}; scores must be numbers")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} is {value!r}, not a number; give a number or "
                         "leave it empty") from None


def normalise_records(records):
    """Check score records and bring them to one form.

    Parameters
    ----------
    records : iterable of dict
        See the module docstring.

    Returns
    -------
    list of dict
        Every key of :data:`RECORD_KEYS` present; scores as ``float``
        (``NaN`` = missing), ``param`` as given (``None`` if absent).
        Extra keys are kept.
    """
    out = []
    for i, rec in enumerate(records):
        if not isinstance(rec, dict):
            raise InputError(f"score record {i + 1} is not an object; give a list of "
                             "objects with image, method, niqe, brisque, aqi")
        for key in ("image", "method"):
            if rec.get(key) in (None, ""):
                raise InputError(f"score record {i + 1} has no {key!r}; every record names "
                                 "its image and method")
        r = dict(rec)
        r["image"], r["method"] = str(rec["image"]), str(rec["method"])
        r["scene"] = str(rec.get("scene") or rec["image"])
        r["param"] = rec.get("param")
        r["file"] = "" if rec.get("file") is None else str(rec["file"])
        for key in SCORE_KEYS:
            r[key] = _number(rec.get(key), f"{key} of record {i + 1} ({r['image']})")
        out.append(r)
    if not out:
        raise InputError("no score records; the study needs at least one scored image")
    keys = [(r["image"], r["method"], str(r["param"]), r["file"]) for r in out]
    if len(set(keys)) != len(keys):
        dup = next(k for k in keys if keys.count(k) > 1)
        raise InputError(f"score record for image {dup[0]!r}, method {dup[1]!r}, param "
                         f"{dup[2]} appears twice; give each extraction once")
    return out


def label(record):
    """The name of a record in every table and plot: its image id.

    The study names each output once (``three_planes-vsbe-d0``, the stem of
    its file); the same name is used in the tables, the CSV and JSON files and
    the thumbnails, so that a row can be found everywhere.
    """
    return record["image"]


def _column(records, key):
    return np.array([r[key] for r in records], dtype=float)


def _present(records, key):
    return bool(np.any(np.isfinite(_column(records, key))))


# --------------------------------------------------------------------------- the numbers

def build_study(records, n_boot=2000, seed=0, confidence=0.95):
    """Every number of the study report, from score records (no I/O).

    Parameters
    ----------
    records : iterable of dict
        Score records (module docstring).
    n_boot : int
        Bootstrap resamples for the correlation intervals (0 = none).
    seed : int
        Seed of the bootstrap generator.
    confidence : float
        Level of the bootstrap intervals.

    Returns
    -------
    dict
        ``records`` (with ``label`` and ``norm_<score>`` added), ``metrics``
        and ``references`` present, ``methods`` (first-appearance order),
        ``raw_tables`` (Table 6.5 form), ``normalised`` (Tables 6.6-6.9 form),
        ``correlations`` (Table 6.10 form), ``ranking`` (by PSNR/SSIM, empty
        without ground truth), ``conventions`` and ``settings``.
    """
    recs = normalise_records(records)
    metrics = [m for m in SCORE_KEYS if _present(recs, m)]
    if not any(m in metrics for m in NR_METRICS):
        raise InputError("the records hold no NIQE, BRISQUE or AQI score; score the images "
                         "with holo2d metrics first")
    references = [m for m in REFERENCES if m in metrics]
    methods = list(dict.fromkeys(r["method"] for r in recs))

    for r in recs:
        r["label"] = label(r)
    for key in metrics:
        if key == "mos":
            norm = minmax_normalise(_column(recs, key), lo=0.0, hi=4.0)
        else:
            norm = minmax_normalise(_column(recs, key), lower_is_better=QUALITY_SIGN[key] < 0)
        for r, v in zip(recs, norm):
            r[f"norm_{key}"] = float(v)

    raw_tables = {}
    for key in metrics:
        rows = [r for r in recs if np.isfinite(r[key])]
        rows.sort(key=lambda r: -QUALITY_SIGN[key] * r[key])
        raw_tables[key] = [{"rank": i + 1, "label": r["label"], "image": r["image"],
                            "method": r["method"], "value": r[key]}
                           for i, r in enumerate(rows)]

    sort_key = references[0] if references else None
    normalised = {}
    for method in methods:
        rows = [r for r in recs if r["method"] == method]
        if sort_key:
            rows.sort(key=lambda r: (np.nan_to_num(r[sort_key], nan=-np.inf), r["label"]))
        normalised[method] = [{"label": r["label"], "image": r["image"],
                               **{key: r[f"norm_{key}"] for key in metrics}} for r in rows]

    correlations = []
    for ref in references:
        for metric in NR_METRICS:
            if metric not in metrics:
                continue
            for group in methods + ["overall"]:
                rows = recs if group == "overall" else [r for r in recs if r["method"] == group]
                x = QUALITY_SIGN[ref] * _column(rows, ref)
                y = QUALITY_SIGN[metric] * _column(rows, metric)
                c = correlation(x, y, n_boot=n_boot, confidence=confidence, seed=seed)
                correlations.append({"reference": ref, "metric": metric, "method": group,
                                     **c.as_dict()})

    ranking = _ranking(recs, methods) if any(m in metrics for m in FR_METRICS) else []
    return {"records": recs, "metrics": metrics, "references": references,
            "methods": methods, "raw_tables": raw_tables, "normalised": normalised,
            "correlations": correlations, "ranking": ranking, "conventions": CONVENTIONS,
            "settings": {"n_boot": int(n_boot), "seed": int(seed), "confidence": confidence}}


def _ranking(recs, methods):
    """Methods ranked by mean PSNR and mean SSIM against ground truth (1 = best).

    Two means per metric: over all of a method's outputs (every focus plane),
    and over scenes of the method's best output per scene (the best focus
    plane, as a user who picks it would get).
    """
    rows = []
    for method in methods:
        mine = [r for r in recs if r["method"] == method]
        row = {"method": method, "n": len(mine), "scenes": len({r["scene"] for r in mine})}
        for key in FR_METRICS:
            values = _column(mine, key)
            ok = np.isfinite(values)
            row[f"{key}_mean"] = float(values[ok].mean()) if ok.any() else math.nan
            row[f"{key}_std"] = float(values[ok].std(ddof=1)) if ok.sum() > 1 else math.nan
            best = []
            for scene in dict.fromkeys(r["scene"] for r in mine):
                v = _column([r for r in mine if r["scene"] == scene], key)
                if np.isfinite(v).any():
                    best.append(np.nanmax(v))
            row[f"{key}_best_mean"] = float(np.mean(best)) if best else math.nan
        rows.append(row)
    for key in FR_METRICS:
        order = sorted(range(len(rows)),
                       key=lambda i: -np.nan_to_num(rows[i][f"{key}_mean"], nan=-np.inf))
        for place, i in enumerate(order):
            finite = np.isfinite(rows[i][f"{key}_mean"])
            rows[i][f"rank_{key}"] = place + 1 if finite else None
    rows.sort(key=lambda r: (r["rank_ssim"] or 10 ** 9, r["rank_psnr"] or 10 ** 9))
    return rows


# --------------------------------------------------------------------------- writing

def _clean(value):
    """JSON-safe copy: NaN and infinities become ``null``, numpy scalars Python numbers."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _csv_bytes(rows, columns):
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        out = []
        for c in columns:
            v = row.get(c)
            if isinstance(v, float):
                v = "" if not math.isfinite(v) else repr(v)
            out.append("" if v is None else v)
        w.writerow(out)
    return buf.getvalue().encode("utf-8")


def write_report(records, out_dir, n_boot=2000, seed=0, confidence=0.95,
                 title="holo2d evaluation study", votes_summary=None, plots=True,
                 extractions=None):
    """Write the study report into a folder.

    Files (``out_dir`` is created if needed; existing files are replaced,
    each atomically):

    * ``scores.csv``: one row per record, raw and normalised scores;
    * ``normalised.csv``: Tables 6.6-6.9 form, one block per method;
    * ``table_6_5.csv``: Table 6.5 form, each metric best first;
    * ``correlations.csv``: Table 6.10 form, per reference, metric and method;
    * ``ranking.csv``: methods by PSNR / SSIM (only with ground truth);
    * ``mos.csv``: MOS, CI and screening (only with ``votes_summary``);
    * ``extractions.csv``: focus planes and extractions per image, thesis
      Tables 5.7/5.8 form (only with ``extractions``);
    * ``study.json``: every number above, the conventions and settings;
    * ``plots/scores_per_method.png``, ``plots/scatter_<reference>.png``;
    * ``report.html``: all of it on one self-contained page.

    Parameters
    ----------
    records : iterable of dict
        Score records (module docstring).
    out_dir : str or Path
        Report folder.
    n_boot, seed, confidence
        Bootstrap settings of the correlation intervals.
    title : str
        Title of the HTML page.
    votes_summary : dict, optional
        From :func:`holo2d.study.votes.summarise_votes`, shown and saved too.
    plots : bool
        Draw the plots (matplotlib, Agg backend).
    extractions : list of dict, optional
        One row per holoscopic image (image, focus planes, extractions per
        method), from :func:`holo2d.study.pipeline.run_study`; shown and saved too.

    Returns
    -------
    dict
        ``{"study": <build_study result>, "files": [paths written]}``.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"report folder {out} is a file; give a folder path")
    study = build_study(records, n_boot=n_boot, seed=seed, confidence=confidence)
    (out / "plots").mkdir(parents=True, exist_ok=True)
    files = []

    def put(name, data):
        path = out / name
        atomic_write(path, data)
        os.chmod(path, 0o644)             # a report is for reading (mkstemp makes 0600)
        files.append(path)

    recs, metrics = study["records"], study["metrics"]
    extra = sorted({k for r in recs for k in r} - set(RECORD_KEYS) - {"label"}
                   - {f"norm_{m}" for m in SCORE_KEYS})
    score_cols = list(RECORD_KEYS[:5]) + metrics + [f"norm_{m}" for m in metrics] + extra
    put("scores.csv", _csv_bytes(recs, score_cols))
    put("normalised.csv", _csv_bytes(
        [{"method": m, **row} for m, rows in study["normalised"].items() for row in rows],
        ["method", "label", "image"] + metrics))
    put("table_6_5.csv", _csv_bytes(
        [{"metric": k, **row} for k, rows in study["raw_tables"].items() for row in rows],
        ["metric", "rank", "label", "image", "method", "value"]))
    corr_cols = ["reference", "metric", "method", "n", "pearson", "pearson_p",
                 "pearson_ci_low", "pearson_ci_high", "spearman", "spearman_p",
                 "spearman_ci_low", "spearman_ci_high", "n_boot"]
    put("correlations.csv", _csv_bytes(study["correlations"], corr_cols))
    if study["ranking"]:
        put("ranking.csv", _csv_bytes(study["ranking"], list(study["ranking"][0])))
    if votes_summary:
        put("mos.csv", _csv_bytes(votes_summary["images"], list(votes_summary["images"][0])))
    if extractions:
        put("extractions.csv", _csv_bytes(extractions, list(extractions[0])))

    images = {}
    if plots:
        for name, png in _plots(study).items():
            put(f"plots/{name}.png", png)
            images[name] = base64.b64encode(png).decode("ascii")
    payload = {**study, "votes": votes_summary}
    if extractions:
        payload["extractions"] = extractions
    put("study.json", (json.dumps(_clean(payload), indent=1, ensure_ascii=False) + "\n")
        .encode("utf-8"))
    put("report.html", _html(study, images, title, votes_summary, extractions).encode("utf-8"))
    return {"study": study, "files": files}


# --------------------------------------------------------------------------- plots

#: metrics whose values span orders of magnitude between scenes: log axes
LOG_METRICS = ("aqi",)
#: panels per row of the plots
PANELS_PER_ROW = 3


def _log_ok(values):
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    return v.size > 0 and bool((v > 0).all())


def _grid(fig, n):
    """``n`` axes in rows of at most :data:`PANELS_PER_ROW` (the extra cells hidden)."""
    cols = min(n, PANELS_PER_ROW)
    rows = -(-n // cols)
    axes = fig.subplots(rows, cols, squeeze=False).ravel()
    for ax in axes[n:]:
        ax.set_visible(False)
    return axes[:n]


def _figures(study):
    """The report's matplotlib figures, by name (:func:`_plots` draws them as PNG).

    Panels come in rows of at most three, so that a page shows them at a
    readable size; AQI (whose values differ by orders of magnitude between
    scenes) is drawn on a log axis; titles are two short lines.
    """
    import matplotlib
    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    recs, methods, metrics = study["records"], study["methods"], study["metrics"]
    colours = {m: f"C{i % 10}" for i, m in enumerate(methods)}
    out = {}

    cols = min(len(metrics), PANELS_PER_ROW)
    rows = -(-len(metrics) // cols)
    width = max(0.45 * len(methods) + 1.2, 3.4)
    fig = Figure(figsize=(width * cols, 3.6 * rows), layout="constrained")
    axes = _grid(fig, len(metrics))
    rng = np.random.default_rng(0)
    for ax, key in zip(axes, metrics):
        data = [_column([r for r in recs if r["method"] == m], key) for m in methods]
        data = [d[np.isfinite(d)] for d in data]
        ax.boxplot([d if d.size else [np.nan] for d in data], widths=0.5, showfliers=False)
        for i, (m, d) in enumerate(zip(methods, data)):
            ax.scatter(i + 1 + rng.uniform(-0.15, 0.15, d.size), d, s=12, color=colours[m],
                       zorder=3)
        ax.set_xticks(range(1, len(methods) + 1), methods, rotation=30, ha="right")
        if key in LOG_METRICS and _log_ok(np.concatenate(data) if data else []):
            ax.set_yscale("log")
        better = "higher" if QUALITY_SIGN[key] > 0 else "lower"
        ax.set_title(f"{METRIC_NAMES[key]}\n({better} is better)", fontsize=9)
    out["scores_per_method"] = fig

    nr = [m for m in NR_METRICS if m in metrics]
    for ref in study["references"]:
        cols = min(len(nr), PANELS_PER_ROW)
        rows = -(-len(nr) // cols)
        fig = Figure(figsize=(3.6 * cols, 3.6 * rows), layout="constrained")
        axes = _grid(fig, len(nr))
        for ax, key in zip(axes, nr):
            for m in methods:
                mine = [r for r in recs if r["method"] == m]
                ax.scatter(_column(mine, key), _column(mine, ref), s=14, color=colours[m],
                           label=m)
            ax.margins(0.08)
            if key in LOG_METRICS and _log_ok(_column(recs, key)):
                ax.set_xscale("log")
            c = next(c for c in study["correlations"]
                     if c["reference"] == ref and c["metric"] == key and c["method"] == "overall")
            if QUALITY_SIGN[key] < 0:       # better to the right, as the correlation's sign
                ax.invert_xaxis()
                ax.set_xlabel(f"{METRIC_NAMES[key]} (reversed: better to the right)",
                              fontsize=8)
            else:
                ax.set_xlabel(METRIC_NAMES[key], fontsize=8)
            ax.set_ylabel(METRIC_NAMES[ref], fontsize=8)
            stats = ("n too small for a correlation" if c.get("n", 0) < MIN_N else
                     f"r = {_fmt(c['pearson'])}, rho = {_fmt(c['spearman'])}")
            ax.set_title(f"{METRIC_NAMES[key]}: overall {stats}\n(quality-oriented)",
                         fontsize=9)
        axes[-1].legend(fontsize=7, loc="best")
        out[f"scatter_{ref}"] = fig
    return out


def _plots(study):
    """PNG bytes of the plots: scores per method, metric vs. reference scatter."""
    return {name: _png(fig) for name, fig in _figures(study).items()}


def _png(fig):
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


# --------------------------------------------------------------------------- HTML

def _fmt(value, digits=2):
    """A number for a table column: ``digits`` decimals, never scientific notation.

    Values that ``digits`` decimals would show with fewer than two
    significant digits keep two (0.0035 in a 3-decimal column), so that a
    column never mixes notations.
    """
    if value is None:
        return ""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return str(value)
    try:
        v = float(value)
    except (TypeError, ValueError):
        return str(value)
    if not math.isfinite(v):
        return "–"
    if v != 0 and abs(v) < 10 ** (1 - digits):
        return f"{v:.{1 - int(math.floor(math.log10(abs(v))))}f}"
    return f"{v:.{digits}f}"


def _html(study, images, title, votes_summary, extractions=None):
    import jinja2

    text = resources.files("holo2d.study").joinpath("data/report.html.j2").read_text(
        encoding="utf-8")
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined,
                             trim_blocks=True, lstrip_blocks=True)
    env.filters["fmt"] = _fmt
    thumbs = [r for r in study["records"] if r.get("file")]
    return env.from_string(text).render(study=study, images=images, title=title,
                                        names=METRIC_NAMES, votes=votes_summary,
                                        sign=QUALITY_SIGN, extractions=extractions or [],
                                        min_n=MIN_N, thumbs=thumbs)


# --------------------------------------------------------------------------- reading scores

def read_scores(path):
    """Read score records from a JSON list of objects or a CSV with a header.

    The keys are those of the record format (module docstring); a CSV as
    written by :func:`write_report` (``scores.csv``) reads back.  A record
    without ``image`` takes the stem of its ``file``.  Empty cells are
    missing scores.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    list of dict
        Checked by :func:`normalise_records`.
    """
    from holo2d.io import read_text
    path = Path(path)
    text = read_text(path, "scores file", "a JSON or CSV file with score records")
    if path.suffix.lower() == ".json" or text.lstrip().startswith(("[", "{")):
        try:
            records = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"scores file {path} is not valid JSON (line {exc.lineno}: "
                             f"{exc.msg}); give a JSON list of objects") from None
        if isinstance(records, dict) and isinstance(records.get("records"), list):
            records = records["records"]          # a study.json
        if not isinstance(records, list):
            raise InputError(f"scores file {path} holds a JSON {type(records).__name__}; "
                             "give a list of objects")
    else:
        reader = csv.DictReader(io.StringIO(text))
        if not reader.fieldnames:
            raise InputError(f"scores file {path} is empty; give a header and one row per image")
        records = [{k.strip(): (v.strip() if isinstance(v, str) else v)
                    for k, v in row.items() if k is not None} for row in reader]
        for row in records:
            if row.get("param") == "":
                row["param"] = None
    for rec in records:
        if isinstance(rec, dict) and not rec.get("image") and rec.get("file"):
            rec["image"] = Path(str(rec["file"])).stem
    try:
        return normalise_records(records)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None
