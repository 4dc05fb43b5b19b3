"""The study report's layout: plots, names, small-n correlations, contents, files."""
import json

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg

from holo2d.cli import main
from holo2d.study.report import MIN_N, _figures, _fmt, build_study, write_report

METHODS = ("dapbe", "rpbe", "ave", "vsbe", "sspe", "sspbe", "dme")


def _records(per_method=4, seed=0):
    rng = np.random.default_rng(seed)
    recs = []
    for i, m in enumerate(METHODS):
        for k in range(per_method):
            q = rng.uniform(0.4, 0.9)
            scene = f"scene{k}"
            recs.append({"image": f"{scene}-{m}-M{k + 6}", "scene": scene, "method": m,
                         "param": float(k + 6), "file": f"images/{scene}-{m}-M{k + 6}.png",
                         "niqe": float(10 - 8 * q + rng.normal(0, 0.5)),
                         "brisque": float(80 - 60 * q + rng.normal(0, 5)),
                         # AQI of one scene two orders of magnitude above the others
                         "aqi": float((100 if k == 0 else 1) * 1e-3 * q),
                         "hiq": float(q + rng.normal(0, 0.05)),
                         "psnr": float(20 + 10 * q), "ssim": float(q),
                         "mos": float(4 * q)})
    return recs


def _texts_inside(fig):
    """Drawn text (titles, labels, tick labels, legends) that leaves the figure's canvas."""
    FigureCanvasAgg(fig)
    fig.set_dpi(40)                    # extents scale with the figure: a cheaper drawing
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    box = fig.bbox
    bad = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        # the extent of everything the axes drew (ticks outside the view are not drawn)
        e = ax.get_tightbbox(renderer)
        if e.x0 < box.x0 - 1 or e.y0 < box.y0 - 1 or e.x1 > box.x1 + 1 or e.y1 > box.y1 + 1:
            bad.append((ax.get_title(), tuple(round(v) for v in e.extents)))
    for t in fig.texts:
        e = t.get_window_extent(renderer)
        if e.x0 < box.x0 - 1 or e.x1 > box.x1 + 1 or e.y0 < box.y0 - 1 or e.y1 > box.y1 + 1:
            bad.append((t.get_text(), tuple(round(v) for v in e.extents)))
    return bad


def test_plots_have_no_clipped_text():
    figs = _figures(build_study(_records(), n_boot=0))
    assert set(figs) == {"scores_per_method", "scatter_mos", "scatter_ssim", "scatter_psnr"}
    for name, fig in figs.items():
        assert _texts_inside(fig) == [], name


def test_panels_come_in_rows_of_three_and_aqi_is_on_a_log_axis():
    figs = _figures(build_study(_records(), n_boot=0))
    per_method = [ax for ax in figs["scores_per_method"].axes if ax.get_visible()]
    assert len(per_method) == 7                            # niqe brisque aqi hiq psnr ssim mos
    width, height = figs["scores_per_method"].get_size_inches()
    assert width <= 3 * 4.5 and height >= 2 * 3.5         # three columns, three rows
    aqi = next(ax for ax in per_method if ax.get_title().startswith("AQI"))
    assert aqi.get_yscale() == "log"
    scatter = [ax for ax in figs["scatter_ssim"].axes if ax.get_visible()]
    assert [ax.get_xscale() for ax in scatter] == ["linear", "linear", "log", "linear"]


def test_one_name_per_output_everywhere(tmp_path):
    recs = _records()
    res = write_report(recs, tmp_path, n_boot=0, plots=False)
    study = res["study"]
    names = {r["image"] for r in recs}
    assert {r["label"] for r in study["records"]} == names
    assert {row["label"] for rows in study["raw_tables"].values() for row in rows} == names
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    for r in recs:
        assert f'src="{r["file"]}"' in html                # a thumbnail of every rated image
    assert " - dapbe(" not in html


def test_small_n_correlations_say_so(tmp_path):
    recs = _records(per_method=MIN_N - 1)
    write_report(recs, tmp_path, n_boot=0, plots=False)
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    rows = html.count("n too small for a correlation")
    # every per-method row (n = 3) of every reference and metric; the overall rows have 21
    assert rows == 3 * 4 * len(METHODS)
    assert "-1.00" not in html.split('id="correlations"')[1].split('id="per-method"')[0]


def test_contents_list_links_every_section(tmp_path):
    write_report(_records(), tmp_path, n_boot=0, plots=False)
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    for anchor in ("conventions", "correlations", "per-method", "normalised", "raw", "images"):
        assert f'href="#{anchor}"' in html and f'id="{anchor}"' in html, anchor


@pytest.mark.parametrize("value, digits, text", [
    (0.0035313, 3, "0.0035"), (1.2e-5, 2, "0.000012"), (0.25, 3, "0.250"), (-7.309, 2, "-7.31"),
    (0.0, 3, "0.000"), (float("nan"), 2, "–"),
])
def test_numbers_never_in_scientific_notation(value, digits, text):
    assert _fmt(value, digits) == text


def _run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_thesis_tables_written_to_the_report_folder(tmp_path, capsys):
    out = tmp_path / "report"
    code, text, _ = _run(["study", "--thesis-tables", "--n-boot", "0", "-o", str(out)], capsys)
    assert code == 0 and "table_6_10.html" in text
    data = json.loads((out / "table_6_10.json").read_text(encoding="utf-8"))
    code, printed, _ = _run(["study", "--thesis-tables", "--json", "--n-boot", "0"], capsys)
    assert data == json.loads(printed)
    html = (out / "table_6_10.html").read_text(encoding="utf-8")
    assert html.count("<tr>") == 1 + len(data["from_tables_6_6_to_6_9"])
    assert "Sign convention" in html and "DAPBe" in html


def test_table_6_4_headers_are_whole_on_the_command_line(tmp_path, capsys):
    lines = ["subject,image,vote"]
    for s in range(6):
        for i, m in enumerate(("dapbe", "sspbe")):
            for k in range(3):
                lines.append(f"s{s},img{k}-{m},{1 + (s + i + k) % 5}")
    votes = tmp_path / "votes.csv"
    votes.write_text("\n".join(lines) + "\n")
    scores = tmp_path / "scores.json"
    scores.write_text(json.dumps([{"image": f"img{k}-{m}", "method": m, "niqe": 3.0 + k,
                                   "brisque": 20.0 + k, "aqi": 0.001 * (k + 1)}
                                  for m in ("dapbe", "sspbe") for k in range(3)]))
    code, text, err = _run(["study", "--votes", str(votes), "--scores", str(scores)], capsys)
    assert code == 0, err
    header = next(x for x in text.splitlines() if x.startswith("method") and "Excellent" in x)
    assert "Average and above" in header and "Below average" in header
    row = text.splitlines()[text.splitlines().index(header) + 1]
    assert len(row) <= len(header) + 1 and row.rstrip().endswith("%")
