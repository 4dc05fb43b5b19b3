"""``holo2d study``: the evaluation study of thesis chapters 5-6 from the command line.

Three uses, in order of precedence:

* ``holo2d study --thesis-tables``: Table 6.10 recomputed from the thesis's
  own Tables 6.6-6.9, beside the printed values;
* ``holo2d study --votes VOTES.csv [--scores SCORES] [-o REPORT_DIR]``: MOS,
  confidence intervals, BT.500 screening and Table 6.4 grouping from ACR
  votes; with scores, their correlation with the metrics (and the full
  report with ``-o``);
* ``holo2d study DATASET -o REPORT_DIR``: run every method over a dataset and
  write the report, through :func:`holo2d.study.pipeline.run_study` (the
  pipeline half of the study, a separate module).
"""
from __future__ import annotations

import importlib
import importlib.util
import inspect
import json
import math
from pathlib import Path

import click

from holo2d.cli import common_options
from holo2d.errors import InputError

PIPELINE_MODULE = "holo2d.study.pipeline"


@click.command("study")
@click.argument("dataset", required=False, type=click.Path(path_type=Path))
@click.option("-o", "--output", "out_dir", type=click.Path(path_type=Path),
              help="Report folder (HTML, CSV, JSON, plots).")
@click.option("--thesis-tables", is_flag=True,
              help="Print Table 6.10 recomputed from the thesis's Tables 6.6-6.9.")
@click.option("--votes", type=click.Path(path_type=Path),
              help="ACR votes CSV: subject,image,vote[,excluded][,method].")
@click.option("--scale", type=click.Choice(["auto", "1-5", "0-4"]), default="auto",
              show_default=True, help="Scale of the votes.")
@click.option("--no-screening", is_flag=True, help="Keep every subject (no ITU-R BT.500 screening).")
@click.option("--scores", type=click.Path(path_type=Path),
              help="Scores to correlate with the MOS: JSON list or CSV of records "
                   "(image, method, niqe, brisque, aqi[, param, file, psnr, ssim]).")
@click.option("--orientation", type=click.Choice(["thesis", "quality"]), default="thesis",
              show_default=True,
              help="--thesis-tables sign: as the thesis (NIQE/BRISQUE lower = better, not "
                   "inverted) or quality (every metric higher = better).")
@click.option("--n-boot", type=click.IntRange(0, 1_000_000), default=2000, show_default=True,
              help="Bootstrap resamples of the 95 % intervals.")
@click.option("--seed", type=int, default=0, show_default=True, help="Bootstrap seed.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of a table.")
@click.option("--workers", type=click.IntRange(1, 256), default=None,
              help="DATASET: images processed in parallel (default min(2, cpu)).")
@click.option("--planes", type=click.IntRange(1, 5), default=5, show_default=True,
              help="DATASET: at most this many focus planes per image for the texture methods.")
@click.option("--height", type=click.IntRange(96, 100_000), default=None,
              help="DATASET: output height (default 1080, or the smallest image's own "
                   "height when lower, at least 192).")
@common_options
def study_command(dataset, out_dir, thesis_tables, votes, scale, no_screening, scores,
                  orientation, n_boot, seed, as_json, workers, planes, height):
    """The evaluation study of the thesis (chapters 5-6), rerunnable.

    \b
    Examples:
      holo2d study --thesis-tables
      holo2d study --votes votes.csv
      holo2d study --votes votes.csv --scores scores.json -o report/
      holo2d study scenes/ -o report/
      holo2d study synth:plane,three_planes,slanted,smooth,periodic,random -o report/
      holo2d study scenes/ -o report/ --votes votes.csv
    """
    if thesis_tables:
        _print_thesis_tables(orientation, n_boot, seed, as_json, out_dir)
        return
    if dataset is not None:
        if out_dir is None:
            raise InputError("holo2d study DATASET needs -o REPORT_DIR; give the report folder")
        run_pipeline(dataset, out_dir, n_boot=n_boot, seed=seed, workers=workers,
                     planes=planes, height=height, votes=votes, vote_scale=scale,
                     screening=not no_screening)
        click.echo(f"report written to {out_dir / 'report.html'}")
        return
    if votes is not None:
        _votes(votes, scale, not no_screening, scores, out_dir, n_boot, seed, as_json)
        return
    if scores is not None:
        if out_dir is None:
            raise InputError("--scores without --votes writes a report: give -o REPORT_DIR")
        from holo2d.study.report import read_scores, write_report
        write_report(read_scores(scores), out_dir, n_boot=n_boot, seed=seed)
        click.echo(f"report written to {out_dir / 'report.html'}")
        return
    raise InputError("nothing to do: give DATASET -o REPORT_DIR, --votes FILE or "
                     "--thesis-tables (see holo2d study --help)")


# --------------------------------------------------------------------------- the pipeline hook

def run_pipeline(dataset, out_dir, **options):
    """Hand ``DATASET -o REPORT_DIR`` to :func:`holo2d.study.pipeline.run_study`.

    The pipeline (running the methods over a dataset) is a separate module.
    It is called as ``run_study(dataset, out_dir, **options)`` with the
    options its signature accepts (``n_boot``, ``seed``, ``workers``,
    ``planes``, ``height``, ``votes``, ``vote_scale``, ``screening``).

    Raises
    ------
    InputError
        If ``holo2d.study.pipeline`` is not installed.
    """
    if importlib.util.find_spec(PIPELINE_MODULE) is None:
        raise InputError("the study pipeline (holo2d.study.pipeline) is not available in this "
                         "installation; use --thesis-tables, --votes or --scores -o instead")
    run_study = importlib.import_module(PIPELINE_MODULE).run_study
    params = inspect.signature(run_study).parameters
    if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        options = {k: v for k, v in options.items() if k in params}
    return run_study(dataset, out_dir, **options)


# --------------------------------------------------------------------------- --thesis-tables

def _thesis_tables(orientation, n_boot, seed):
    """Table 6.10 recomputed: the JSON payload, the notes, and the rows as text cells."""
    from holo2d.study.thesis import recompute_table_6_10

    plain = recompute_table_6_10(orientation=orientation, n_boot=n_boot, seed=seed)
    best = recompute_table_6_10(orientation=orientation, ties="row-order",
                                include_omitted=True, source="raw", n_boot=0)
    payload = {"orientation": orientation, "from_tables_6_6_to_6_9": plain, "reproduction": best}
    sign = ("thesis: MOS against AQI as printed and against NIQE and BRISQUE in their own "
            "direction (lower = better; 1 - the inverted columns of Tables 6.6-6.9), which "
            "is what gives the printed signs. A positive NIQE/BRISQUE value means the metric "
            "disagrees with the viewers."
            if orientation == "thesis" else
            "quality: every metric with higher = better (the columns of Tables 6.6-6.9 as "
            "printed); NIQE and BRISQUE cells have the opposite sign of the print.")
    notes = [
        "Table 6.10 recomputed from the thesis's Tables 6.6-6.9 (Pearson = Eq. 32; "
        "Spearman = Eq. 32 on ranks)",
        f"Sign convention: {sign}",
        "A: Tables 6.6-6.9 as printed (VSBe 13 rows), tied ranks averaged "
        "(scipy.stats.spearmanr).",
        "B: Table 6.5 scores of the same rows plus the VSBe row Table 6.9 omits (Dino2, "
        "Figure Front; 14 rows), MOS ties averaged, the metric ties left by rounding broken "
        "in row order.",
        "* = differs from the printed value at 2 decimals"
        + ("" if orientation == "thesis" else
           " (NIQE/BRISQUE: from minus the printed value, the print's quality-oriented sign)")
        + ".  See docs/study.md.",
    ]
    header = ["method", "metric", "Spearman", "A", "B", "Pearson", "A", "B", "p (A)",
              "95% CI of A (Pearson)"]
    rows = []
    for a, b in zip(plain, best):
        ps, pp = a["printed_spearman"], a["printed_pearson"]
        flip = -1 if orientation == "quality" and a["metric"] != "aqi" else 1
        cs, cp = (None, None) if ps is None else (flip * ps, flip * pp)
        rows.append([a["method"], a["metric"].upper(), _cell(ps), _cell(a["spearman"], cs),
                     _cell(b["spearman"], cs), _cell(pp), _cell(a["pearson"], cp),
                     _cell(b["pearson"], cp), _cell(a["pearson_p"], digits=3),
                     "[" + _cell(a["pearson_ci_low"]) + ", " + _cell(a["pearson_ci_high"]) + "]"])
    footer = ("overall = all rows pooled (not in the thesis).  95% CI: paired bootstrap, "
              f"{n_boot} resamples, seed {seed}.")
    return payload, notes, header, rows, footer


def _thesis_html(notes, header, rows, footer) -> str:
    """Table 6.10 recomputed, as one self-contained HTML page."""
    from html import escape

    head = "".join(f"<th>{escape(h)}</th>" for h in header)
    body = "\n".join("<tr>" + "".join(f'<td{" class=l" if i < 2 else ""}>{escape(c)}</td>'
                                      for i, c in enumerate(r)) + "</tr>" for r in rows)
    paras = "\n".join(f"<p>{escape(n)}</p>" for n in notes[1:])
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Table 6.10 recomputed</title>
<style>body{{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:.2em .5em;text-align:right;
white-space:nowrap}}td.l{{text-align:left}}</style></head><body>
<h1>{escape(notes[0])}</h1>
{paras}
<table><thead><tr>{head}</tr></thead><tbody>
{body}
</tbody></table>
<p>{escape(footer)}</p>
</body></html>
"""


def _print_thesis_tables(orientation, n_boot, seed, as_json, out_dir=None):
    payload, notes, header, rows, footer = _thesis_tables(orientation, n_boot, seed)
    if out_dir is not None:
        from holo2d.io import atomic_write

        out = Path(out_dir)
        if out.exists() and not out.is_dir():
            raise InputError(f"report folder {out} is a file; give a folder path")
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "table_6_10.json",
                     (json.dumps(_clean(payload), indent=1) + "\n").encode("utf-8"))
        atomic_write(out / "table_6_10.html",
                     _thesis_html(notes, header, rows, footer).encode("utf-8"))
        click.echo(f"Table 6.10 written to {out / 'table_6_10.html'} and "
                   f"{out / 'table_6_10.json'}")
        return
    if as_json:
        click.echo(json.dumps(_clean(payload), indent=1))
        return
    widths = [8, 8, 8, 7, 7, 8, 7, 7, 7, 22]
    lines = notes + ["", " ".join(h.ljust(w) if i < 2 else h.rjust(w)
                                  for i, (h, w) in enumerate(zip(header, widths)))]
    for r in rows:
        lines.append(" ".join(c.ljust(w) if i < 2 else c.rjust(w)
                              for i, (c, w) in enumerate(zip(r, widths))))
    lines += ["", footer]
    click.echo("\n".join(lines))


def _cell(value, printed=None, digits=2):
    if value is None:
        return "-"
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    text = f"{value:.{digits}f}"
    if printed is not None and round(value, 2) != printed:
        text += "*"
    return text


def _clean(value):
    from holo2d.study.report import _clean as clean
    return clean(value)


# --------------------------------------------------------------------------- --votes

def _votes(path, scale, screen, scores_path, out_dir, n_boot, seed, as_json):
    from holo2d.study.votes import read_votes, summarise_votes

    votes = read_votes(path, scale=scale)
    records = None
    methods = {}
    if scores_path is not None:
        from holo2d.study.report import read_scores
        records = read_scores(scores_path)
        for rec in records:
            methods.setdefault(_vote_image(rec, votes.images), rec["method"])
        methods.pop(None, None)
    summary = summarise_votes(votes, methods={**votes.methods, **methods}, screen=screen)
    result = {"votes": summary}
    if records is not None:
        mos = {r["image"]: r["mos"] for r in summary["images"]}
        joined = []
        for rec in records:
            image = _vote_image(rec, votes.images)
            joined.append({**rec, "mos": mos.get(image)})
        if not any(r["mos"] is not None for r in joined):
            raise InputError(f"no scored image of {scores_path} appears in {path}; the votes' "
                             "image column must match the scores' image (or file name)")
        if out_dir is not None:
            from holo2d.study.report import write_report
            written = write_report(joined, out_dir, n_boot=n_boot, seed=seed,
                                   votes_summary=summary)
            result["correlations"] = written["study"]["correlations"]
        else:
            from holo2d.study.report import build_study
            result["correlations"] = build_study(joined, n_boot=n_boot, seed=seed)[
                "correlations"]
        result["correlations"] = [c for c in result["correlations"] if c["reference"] == "mos"]
    if as_json:
        click.echo(json.dumps(_clean(result), indent=1, ensure_ascii=False))
        return
    click.echo(_votes_text(summary, result.get("correlations"), n_boot, seed))
    if out_dir is not None and records is not None:
        click.echo(f"\nreport written to {out_dir / 'report.html'}")


def _vote_image(record, images):
    """The votes' image id that names a score record (image, file name or file stem)."""
    names = set(images)
    for candidate in (record.get("image"), Path(str(record.get("file") or "")).name,
                      Path(str(record.get("file") or "")).stem):
        if candidate and str(candidate) in names:
            return str(candidate)
    return None


def _votes_text(summary, correlations, n_boot, seed):
    lines = [f"ACR votes of {summary['source']}: {summary['n_subjects']} subjects, scale "
             f"{summary['scale']} (MOS on 0-4), {summary['n_excluded']} votes marked excluded"
             + (f" (no usable vote: {', '.join(summary['no_usable_vote'])})"
                if summary["no_usable_vote"] else "") + "."]
    rejected = summary["rejected"]
    lines.append("ITU-R BT.500 screening: " + (
        ("rejected " + ", ".join(rejected)) if rejected else "no subject rejected")
        + ("" if summary["screened"] else " (not applied: --no-screening)") + ".")
    lines.append(summary["ci_note"])
    lines.append("")
    lines.append(f"{'image':30} {'method':10} {'n':>3} {'MOS':>5} {'95% CI (t)':>15} "
                 f"{'Eq.30 eps':>9}  category")
    for r in summary["images"]:
        ci = f"[{_cell(r['ci_low'])}, {_cell(r['ci_high'])}]"
        lines.append(f"{r['image'][:30]:30} {(r['method'] or '-')[:10]:10} {r['n']:>3} "
                     f"{_cell(r['mos']):>5} {ci:>15} {_cell(r['epsilon_eq30'], digits=3):>9}  "
                     f"{r['category'] or '-'}")
    if summary["shares"]:
        keys = ["Excellent", "Good", "Fair", "Average and above", "Poor", "Bad",
                "Below average"]
        lines += ["", "ACR categories per method (Table 6.4 form; MOS rounded to the nearest "
                      "category, halves up)",
                  f"{'method':10} {'n':>3} " + " ".join(f"{k:>{max(len(k), 5)}}"
                                                         for k in keys)]
        for m, s in summary["shares"].items():
            lines.append(f"{m[:10]:10} {s['n']:>3} "
                         + " ".join(f"{round(100 * s[k]):>{max(len(k), 5) - 1}}%"
                                    for k in keys))
    if correlations:
        lines += ["", "Correlation with MOS (quality orientation: NIQE and BRISQUE negated, "
                      "so positive = agrees with viewers; Spearman ties averaged; 95% CI "
                      f"paired bootstrap, {n_boot} resamples, seed {seed})",
                  f"{'method':10} {'metric':8} {'n':>3} {'Pearson':>8} {'p':>6} "
                  f"{'95% CI':>15} {'Spearman':>8} {'p':>6} {'95% CI':>15}"]
        for c in correlations:
            lines.append(
                f"{c['method'][:10]:10} {c['metric'].upper():8} {c['n']:>3} "
                f"{_cell(c['pearson']):>8} {_cell(c['pearson_p'], digits=3):>6} "
                f"{'[' + _cell(c['pearson_ci_low']) + ', ' + _cell(c['pearson_ci_high']) + ']':>15} "
                f"{_cell(c['spearman']):>8} {_cell(c['spearman_p'], digits=3):>6} "
                f"{'[' + _cell(c['spearman_ci_low']) + ', ' + _cell(c['spearman_ci_high']) + ']':>15}")
    return "\n".join(lines)
