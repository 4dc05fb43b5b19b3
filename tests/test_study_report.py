"""The study report (holo2d.study.report) and the ``holo2d study`` command."""
import base64
import csv
import importlib.util
import json

import numpy as np
import pytest
from scipy import stats as st

from holo2d.cli import main
from holo2d.errors import InputError
from holo2d.study.report import build_study, read_scores, write_report
from holo2d.study.stats import correlation, mos_ci
from holo2d.study.thesis import THESIS_METHODS, recompute_table_6_10, thesis_tables

METHODS = ("dapbe", "sspbe", "sspe", "vsbe")
SIGN = {"niqe": -1, "brisque": -1, "aqi": 1, "psnr": 1, "ssim": 1, "mos": 1}


def synthetic_records(n_scenes=6, seed=0):
    """Scores of a synthetic set: DAPBe best by construction, texture methods at 1-3 planes."""
    rng = np.random.default_rng(seed)
    records = []
    for s in range(n_scenes):
        for rank, method in enumerate(METHODS):
            params = [None] if method == "dapbe" else [5.0 + p for p in range(1 + (s + rank) % 3)]
            for param in params:
                q = 1.0 - 0.2 * rank + rng.normal(0, 0.05)
                records.append({
                    "image": f"scene{s}_{method}_{param}", "scene": f"scene{s}",
                    "method": method, "param": param, "file": f"out/scene{s}/{method}_{param}.png",
                    "niqe": float(8 - 3 * q + rng.normal(0, 0.4)),
                    "brisque": float(60 - 30 * q + rng.normal(0, 5)),
                    "aqi": float(1e-3 * q + rng.normal(0, 2e-4)),
                    "psnr": float(20 + 10 * q), "ssim": float(np.clip(0.5 + 0.45 * q, 0, 1)),
                })
    return records


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    records = synthetic_records()
    return records, out, write_report(records, out, n_boot=300, seed=3)


def _read_csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def test_report_files(report):
    _, out, result = report
    names = {p.relative_to(out).as_posix() for p in result["files"]}
    assert names == {"scores.csv", "normalised.csv", "table_6_5.csv", "correlations.csv",
                     "ranking.csv", "study.json", "report.html", "plots/scores_per_method.png",
                     "plots/scatter_ssim.png", "plots/scatter_psnr.png"}
    for p in result["files"]:
        assert p.is_file() and p.stat().st_size > 0
    assert (out / "plots/scatter_ssim.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_scores_csv_and_json_equal_the_inputs(report):
    records, out, _ = report
    rows = _read_csv(out / "scores.csv")
    assert len(rows) == len(records)
    for rec, row in zip(records, rows):
        for key in ("image", "scene", "method", "file"):
            assert row[key] == rec[key]
        assert row["param"] == ("" if rec["param"] is None else repr(rec["param"]))
        for key in ("niqe", "brisque", "aqi", "psnr", "ssim"):
            assert float(row[key]) == rec[key]              # exact round trip
    data = json.loads((out / "study.json").read_text())
    for rec, row in zip(records, data["records"]):
        for key in ("niqe", "brisque", "aqi", "psnr", "ssim"):
            assert row[key] == rec[key]
    # read_scores reads the report's own CSV back to the same numbers
    again = read_scores(out / "scores.csv")
    for rec, row in zip(records, again):
        assert row["method"] == rec["method"]
        assert all(row[k] == rec[k] for k in ("niqe", "brisque", "aqi", "psnr", "ssim"))


def test_normalised_scores_are_minmax_over_the_set(report):
    records, out, result = report
    for key in ("niqe", "brisque", "aqi", "psnr", "ssim"):
        v = np.array([r[key] for r in records])
        expect = (v - v.min()) / (v.max() - v.min())
        expect = 1 - expect if SIGN[key] < 0 else expect
        got = [r[f"norm_{key}"] for r in result["study"]["records"]]
        assert got == pytest.approx(expect, abs=1e-12)
    rows = _read_csv(out / "normalised.csv")
    assert len(rows) == len(records)
    assert {r["method"] for r in rows} == set(METHODS)


def test_correlations_equal_direct_recomputation(report):
    records, out, result = report
    rows = _read_csv(out / "correlations.csv")
    assert len(rows) == 2 * 3 * (len(METHODS) + 1)          # ssim, psnr x 3 NR x groups
    for row in rows:
        group = records if row["method"] == "overall" else \
            [r for r in records if r["method"] == row["method"]]
        x = np.array([r[row["reference"]] for r in group])
        y = SIGN[row["metric"]] * np.array([r[row["metric"]] for r in group])
        assert int(row["n"]) == len(group)
        assert float(row["pearson"]) == pytest.approx(st.pearsonr(x, y).statistic, abs=1e-12)
        assert float(row["pearson_p"]) == pytest.approx(st.pearsonr(x, y).pvalue, rel=1e-9)
        assert float(row["spearman"]) == pytest.approx(st.spearmanr(x, y).statistic, abs=1e-12)
        c = correlation(x, y, n_boot=300, seed=3)
        assert float(row["pearson_ci_low"]) == pytest.approx(c.pearson_ci[0])
        assert float(row["spearman_ci_high"]) == pytest.approx(c.spearman_ci[1])
    # every NR metric agrees with SSIM on this set, per method too (quality orientation)
    overall = [r for r in rows if r["method"] == "overall" and r["reference"] == "ssim"]
    assert all(float(r["pearson"]) > 0.5 for r in overall)


def test_ranking_by_ground_truth(report):
    records, out, result = report
    ranking = result["study"]["ranking"]
    assert [r["method"] for r in ranking] == list(METHODS)    # DAPBe first by construction
    assert ranking[0]["rank_psnr"] == 1 and ranking[0]["rank_ssim"] == 1
    for row in ranking:
        mine = [r for r in records if r["method"] == row["method"]]
        assert row["psnr_mean"] == pytest.approx(np.mean([r["psnr"] for r in mine]))
        assert row["ssim_mean"] == pytest.approx(np.mean([r["ssim"] for r in mine]))
        best = [max(r["ssim"] for r in mine if r["scene"] == s) for s in {r["scene"] for r in mine}]
        assert row["ssim_best_mean"] == pytest.approx(np.mean(best))
    assert _read_csv(out / "ranking.csv")[0]["method"] == "dapbe"


def test_table_6_5_form_is_best_first(report):
    _, out, _ = report
    rows = _read_csv(out / "table_6_5.csv")
    niqe = [float(r["value"]) for r in rows if r["metric"] == "niqe"]
    aqi = [float(r["value"]) for r in rows if r["metric"] == "aqi"]
    assert niqe == sorted(niqe) and aqi == sorted(aqi, reverse=True)


def test_html_is_self_contained(report):
    _, out, _ = report
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count("data:image/png;base64,") == 3
    png = (out / "plots/scores_per_method.png").read_bytes()
    assert base64.b64encode(png).decode() in html
    assert "http://" not in html and "https://" not in html and "<script" not in html
    assert "Table 6.10 form" in html and "dapbe" in html


def test_report_reproduces_the_thesis_tables(tmp_path):
    """Table 6.5 scores + MOS through the report = Tables 6.6-6.9 and Table 6.10 (quality sign)."""
    t = thesis_tables()
    raw = {r["key"]: r for r in t["table_6_5"]}
    records = []
    for method in THESIS_METHODS:
        for row in t["tables_6_6_to_6_9"][method]["rows"]:
            r = raw[row["key"]]
            records.append({"image": row["key"], "scene": row["scene"], "method": method,
                            "param": row["focus"], "niqe": r["niqe"], "brisque": r["brisque"],
                            "aqi": r["aqi"], "mos": row["mos"] * 4})
    study = build_study(records, n_boot=0)
    assert study["references"] == ["mos"]
    printed = {row["key"]: row for m in THESIS_METHODS
               for row in t["tables_6_6_to_6_9"][m]["rows"]}
    for method, rows in study["normalised"].items():
        for row in rows:
            for key in ("mos", "aqi", "niqe", "brisque"):
                assert abs(row[key] - printed[row["image"]][key]) < 0.002
    expect = {(r["method"], r["metric"]): r for r in
              recompute_table_6_10(orientation="quality", source="raw")}
    for c in study["correlations"]:
        e = expect[c["method"], c["metric"]]
        assert c["pearson"] == pytest.approx(e["pearson"], abs=1e-12)
        assert c["spearman"] == pytest.approx(e["spearman"], abs=1e-12)


def test_records_are_checked():
    with pytest.raises(InputError, match="no 'method'"):
        build_study([{"image": "a", "niqe": 1}])
    with pytest.raises(InputError, match="not a number"):
        build_study([{"image": "a", "method": "m", "niqe": "high"}])
    with pytest.raises(InputError, match="appears twice"):
        build_study([{"image": "a", "method": "m", "niqe": 1}] * 2)
    with pytest.raises(InputError, match="no NIQE, BRISQUE or AQI"):
        build_study([{"image": "a", "method": "m", "psnr": 30}])
    with pytest.raises(InputError, match="no score records"):
        build_study([])
    # missing scores are NaN and left out, not invented
    study = build_study([{"image": str(i), "method": "m", "niqe": v, "aqi": 1.0 * i,
                          "mos": None if i == 0 else i % 3}
                         for i, v in enumerate([3.0, None, 2.0, 5.0, 1.0])], n_boot=0)
    c = {x["metric"]: x for x in study["correlations"] if x["method"] == "overall"}
    assert c["niqe"]["n"] == 3 and c["aqi"]["n"] == 4


def test_read_scores_errors(tmp_path):
    p = tmp_path / "s.json"
    p.write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        read_scores(p)
    p.write_text('{"a": 1}')
    with pytest.raises(InputError, match="holds a JSON dict"):
        read_scores(p)
    p.write_text('[{"file": "x/img7.png", "method": "m", "niqe": 3}]')
    assert read_scores(p)[0]["image"] == "img7"
    with pytest.raises(InputError, match="not found"):
        read_scores(tmp_path / "none.json")


# --------------------------------------------------------------------------- the command line

def run(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    out = capsys.readouterr()
    return exc.value.code, out.out, out.err


def test_cli_thesis_tables(capsys):
    code, out, _ = run(["study", "--thesis-tables", "--n-boot", "100"], capsys)
    assert code == 0
    assert "Sign convention" in out and "average" in out and "row order" in out
    line = next(x for x in out.splitlines() if x.startswith("DAPBe    NIQE"))
    assert line.split()[2:7] == ["0.80", "0.67*", "0.80", "0.84", "0.84"]
    code, out, _ = run(["study", "--thesis-tables", "--json", "--n-boot", "0"], capsys)
    data = json.loads(out)
    assert len(data["from_tables_6_6_to_6_9"]) == 15 and data["orientation"] == "thesis"


def _votes_panel(tmp_path, records):
    rng = np.random.default_rng(11)
    lines = ["subject,image,vote"]
    truth = {}
    for r in records:
        truth[r["image"]] = 1 + 4 * (r["ssim"] - 0.4) / 0.6
    for s in range(12):
        for image, q in truth.items():
            vote = int(np.clip(np.round(q + rng.normal(0, 0.5)), 1, 5))
            lines.append(f"subj{s},{image},{'' if (s + len(image)) % 17 == 0 else vote}")
    for image in truth:                                       # a random voter
        lines.append(f"noise,{image},{rng.integers(1, 6)}")
    path = tmp_path / "votes.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_cli_votes_with_scores_writes_the_report(tmp_path, capsys):
    records = synthetic_records(n_scenes=3, seed=1)
    scores = tmp_path / "scores.json"
    scores.write_text(json.dumps(records))
    votes = _votes_panel(tmp_path, records)
    out_dir = tmp_path / "rep"
    code, out, err = run(["study", "--votes", str(votes), "--scores", str(scores), "-o",
                          str(out_dir), "--n-boot", "100"], capsys)
    assert code == 0, err
    assert "rejected noise" in out and "Table 6.4" in out
    rows = {r["image"]: r for r in _read_csv(out_dir / "scores.csv")}
    mos = {r["image"]: r for r in _read_csv(out_dir / "mos.csv")}
    # the report's MOS is the mean of the screened votes, on 0-4
    table = {}
    for line in votes.read_text().splitlines()[1:]:
        s, image, vote = line.split(",")
        if s != "noise" and vote:
            table.setdefault(image, []).append(int(vote) - 1)
    for image, v in table.items():
        assert float(rows[image]["mos"]) == pytest.approx(np.mean(v))
        r = mos_ci(np.array(v, float)[:, None])
        assert float(mos[image]["ci_high"]) == pytest.approx(r.ci_high[0])
    corr = _read_csv(out_dir / "correlations.csv")
    assert {r["reference"] for r in corr} == {"mos", "ssim", "psnr"}


def test_cli_votes_alone_and_errors(tmp_path, capsys):
    votes = tmp_path / "v.csv"
    votes.write_text("subject,image,vote,method\na,i1,5,x\nb,i1,4,x\na,i2,1,y\nb,i2,2,y\n")
    code, out, _ = run(["study", "--votes", str(votes)], capsys)
    assert code == 0 and "no subject rejected" in out
    code, out, _ = run(["study", "--votes", str(votes), "--json"], capsys)
    data = json.loads(out)["votes"]
    assert data["shares"]["x"]["Excellent"] == 1.0          # MOS 3.5 on 0-4
    votes.write_text("subject,image,vote\na,i1,nine\n")
    code, _, err = run(["study", "--votes", str(votes)], capsys)
    assert code == 2 and err.count("\n") == 1 and "line 2" in err
    code, _, err = run(["study"], capsys)
    assert code == 2 and "nothing to do" in err


def test_cli_dataset_hands_over_to_the_pipeline(tmp_path, monkeypatch, capsys):
    import sys
    import types

    calls = []
    fake = types.ModuleType("holo2d.study.pipeline")
    fake.run_study = lambda dataset, out_dir, seed=0: calls.append((dataset, out_dir, seed))
    monkeypatch.setitem(sys.modules, "holo2d.study.pipeline", fake)
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: object())
    code, _, err = run(["study", str(tmp_path), "-o", str(tmp_path / "r"), "--seed", "4"], capsys)
    assert code == 0, err
    assert calls == [(tmp_path, tmp_path / "r", 4)]
    code, _, err = run(["study", str(tmp_path)], capsys)
    assert code == 2 and "-o REPORT_DIR" in err
