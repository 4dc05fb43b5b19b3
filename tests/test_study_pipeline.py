"""The study pipeline (holo2d.study.pipeline): methods over a dataset, scores, report, cache.

The main fixture is a small synthetic study: 6 small scenes (10 x 8
micro-images, pitch 36), outputs at 192 lines (two NIQE blocks), at most 2
focus planes per scene, 2 worker processes.
"""
import csv
import json
import re
import shutil

import numpy as np
import pytest

from holo2d import metrics
from holo2d.errors import InputError
from holo2d.io import read_image
from holo2d.study.pipeline import (FocusPlane, discover, extraction_plan, focus_planes,
                                   run_study, vsbe_drift)

SCENES = ("plane", "three_planes", "slanted", "smooth", "periodic", "random")
from holo2d.methods import DEFAULT
from holo2d.study.pipeline import DEFAULT_METHODS

THESIS_METHODS = ("dapbe", "ave", "vsbe", "sspe", "sspbe")
#: the thesis's methods, with holo2d's default method beside DAPBe where it is another one
METHODS = DEFAULT_METHODS
HEIGHT = 192


def _csv(path):
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "report"
    result = run_study("synth:" + ",".join(SCENES), out, planes=2, height=HEIGHT, workers=2,
                       n_boot=200, seed=0)
    return out, result


# --------------------------------------------------------------------------- focus planes

def test_focus_planes_are_the_layers_of_a_layered_scene():
    v = [6.1] * 52 + [9.4] * 19 + [13.0] * 9
    planes = focus_planes(v)
    assert [p.m for p in planes] == [6.1, 9.4, 13.0]
    assert [round(p.share, 4) for p in planes] == [0.65, 0.2375, 0.1125]
    assert [p.m for p in focus_planes(v, max_planes=2)] == [6.1, 9.4]
    assert [p.m for p in focus_planes([10.0] * 80)] == [10.0]


def test_focus_planes_spread_along_a_continuous_ramp():
    v = np.linspace(6.0, 13.0, 200)
    ms = sorted(p.m for p in focus_planes(v))
    assert 3 <= len(ms) <= 5
    assert min(np.diff(ms)) >= 1.0          # planes at least one tolerance apart
    assert sum(p.share for p in focus_planes(v)) >= 0.9 or len(ms) == 5


def test_focus_planes_leave_out_small_elements_and_bad_values():
    v = [8.0] * 97 + [14.0] * 3 + [np.nan, -1.0, 0.0]
    assert [p.m for p in focus_planes(v)] == [8.0]          # 3 % < min_share
    assert [p.m for p in focus_planes(v, min_share=0.01, coverage=1.0)] == [8.0, 14.0]
    with pytest.raises(InputError, match="no valid patch size"):
        focus_planes([np.nan, 0.0])
    with pytest.raises(InputError, match=">= 1"):
        focus_planes([8.0], max_planes=0)


def test_extraction_plan_per_method():
    planes = [FocusPlane(6.1, 0.6, 6.1, 6.1), FocusPlane(6.4, 0.2, 6.4, 6.4),
              FocusPlane(12.5, 0.2, 12.5, 12.5)]
    plan = extraction_plan(THESIS_METHODS, planes, vsbe_views=5)
    tags = [t for _, _, _, t in plan]
    assert tags == ["dapbe", "ave", "vsbe-d1", "vsbe-d0", "sspe-M6", "sspe-M12",
                    "sspbe-M6.1", "sspbe-M6.4", "sspbe-M12.5"]
    vsbe = [(p, o) for m, p, o, _ in plan if m == "vsbe"]
    assert vsbe == [(6.1, {"views": 5, "drift": 1}), (12.5, {"views": 5, "drift": 0})]
    assert vsbe_drift(5.0, 5) == 1 and vsbe_drift(2.5, 5) == 2 and vsbe_drift(11.0, 5) == 0


# --------------------------------------------------------------------------- the study

def test_study_writes_images_caches_and_report(study):
    out, result = study
    recs = result["records"]
    assert {r["scene"] for r in recs} == set(SCENES)
    assert result["computed"] == list(SCENES) and result["skipped"] == []
    assert result["height"] == HEIGHT
    for scene in SCENES:
        mine = [r for r in recs if r["scene"] == scene]
        count = {m: sum(r["method"] == m for r in mine) for m in METHODS}
        assert count["dapbe"] == 1 and count["ave"] == 1 and count[DEFAULT] == 1
        for m in ("vsbe", "sspe", "sspbe"):
            assert 1 <= count[m] <= 2
        assert (out / "cache" / f"{scene}.json").is_file()
        assert (out / "images" / f"{scene}-gt.png").is_file()
    for r in recs:
        img = read_image(out / r["file"])
        assert img.shape[:2] == (HEIGHT, 240)             # aspect 360/288 of the raw
        assert (out / r["file"]).read_bytes()[24] == 8    # PNG bit depth: 8
        assert np.isfinite([r[k] for k in ("niqe", "brisque", "aqi", "hiq", "psnr",
                                           "ssim")]).all()
    for name in ("report.html", "scores.csv", "normalised.csv", "table_6_5.csv",
                 "correlations.csv", "ranking.csv", "study.json", "extractions.csv",
                 "plots/scores_per_method.png", "plots/scatter_ssim.png"):
        assert (out / name).is_file(), name
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "Tables 5.7/5.8 form" in html and "Table 6.10 form" in html
    ext = {row["image"]: row for row in _csv(out / "extractions.csv")}
    assert ext["plane"]["planes"] == "10 (100%)" and ext["plane"]["n_planes"] == "1"
    assert ext["three_planes"]["planes"].startswith("6.1 (65%) 9.4 (24%)")
    assert all(row["focus_source"] == "synthetic ground truth" for row in ext.values())


def test_default_methods_keep_dapbe_and_add_the_default_beside_it():
    assert METHODS[0] == "dapbe" and set(THESIS_METHODS) <= set(METHODS)
    if DEFAULT not in THESIS_METHODS:
        assert METHODS == ("dapbe", DEFAULT) + THESIS_METHODS[1:]
    else:
        assert METHODS == THESIS_METHODS


def test_dapbe_ranks_first_against_ground_truth(study):
    out, result = study
    ranking = {row["method"]: row for row in _csv(out / "ranking.csv")}
    assert set(ranking) == set(METHODS)
    table = ", ".join(f"{m}: PSNR {float(r['psnr_mean']):.2f} dB, SSIM {float(r['ssim_mean']):.3f}"
                      for m, r in ranking.items())
    # first of the thesis's methods (the default all-in-focus method may come before it)
    thesis = sorted(THESIS_METHODS, key=lambda m: int(ranking[m]["rank_ssim"]))
    assert thesis[0] == "dapbe", table
    thesis = sorted(THESIS_METHODS, key=lambda m: int(ranking[m]["rank_psnr"]))
    assert thesis[0] == "dapbe", table
    first = min(ranking, key=lambda m: int(ranking[m]["rank_ssim"]))
    assert first in ("dapbe", DEFAULT), table
    # the HTML shows the same ranking
    html = (out / "report.html").read_text(encoding="utf-8")
    ranked = html[html.index('id="ranking"'):]
    assert re.search(r'<td class="l">(\w+)</td>', ranked).group(1) == first


def test_nr_metrics_correlated_with_ssim_per_method(study):
    out, result = study
    corr = json.loads((out / "study.json").read_text(encoding="utf-8"))["correlations"]
    recs = result["records"]
    for ref in ("ssim", "psnr"):
        for metric in ("niqe", "brisque", "aqi", "hiq"):
            for group in METHODS + ("overall",):
                cell = [c for c in corr if (c["reference"], c["metric"], c["method"])
                        == (ref, metric, group)]
                assert len(cell) == 1, (ref, metric, group)
                n = len(recs) if group == "overall" else sum(r["method"] == group for r in recs)
                assert cell[0]["n"] == n
                for key in ("pearson", "pearson_p", "spearman", "spearman_p"):
                    assert cell[0][key] is not None and np.isfinite(cell[0][key]), (cell, key)
                assert cell[0]["pearson_ci_low"] <= cell[0]["pearson"] <= cell[0]["pearson_ci_high"]
    rows = _csv(out / "correlations.csv")
    assert {(r["reference"], r["method"]) for r in rows} == {
        (ref, g) for ref in ("ssim", "psnr") for g in METHODS + ("overall",)}


def test_report_numbers_equal_direct_metric_calls(study):
    out, result = study
    from holo2d.synth import synthesize

    rows = _csv(out / "scores.csv")
    assert len(rows) == len(result["records"])
    gts = {}
    for row in rows:
        image = read_image(out / row["file"])
        scene = row["scene"]
        if scene not in gts:
            gts[scene] = read_image(out / "images" / f"{scene}-gt.png")
        direct = {"niqe": metrics.niqe(image), "brisque": metrics.brisque(image),
                  "aqi": metrics.aqi(image), "hiq": metrics.hiq(image),
                  "psnr": metrics.psnr(image, gts[scene]),
                  "ssim": metrics.ssim(image, gts[scene])}
        for key, value in direct.items():
            # equal up to the last digit or so: a numba kernel (AQI) loaded from numba's
            # cache may round differently in the last bit from one compiled in this process
            assert float(row[key]) == pytest.approx(value, rel=1e-12, abs=0), (row["image"], key)
    # the reference is the ground truth at the output size (16-bit PNG of Synthetic.gt)
    gt = synthesize("three_planes").gt(out_height=HEIGHT)
    assert np.abs(gts["three_planes"] - gt).max() <= 0.5 / 65535 + 1e-7
    # Table 6.5 form holds the same values
    t65 = {(r["metric"], r["image"]): float(r["value"]) for r in _csv(out / "table_6_5.csv")}
    for row in rows:
        assert t65[("ssim", row["image"])] == float(row["ssim"])


def test_rerun_skips_done_images_and_resumes(study, tmp_path):
    out, first = study
    caches = {p.name: p.stat().st_mtime_ns for p in (out / "cache").iterdir()}
    images = {p.name: p.stat().st_mtime_ns for p in (out / "images").iterdir()}
    again = run_study("synth:" + ",".join(SCENES), out, planes=2, height=HEIGHT, workers=1,
                      n_boot=200, seed=0, plots=False)
    assert again["computed"] == [] and again["skipped"] == list(SCENES)
    assert {p.name: p.stat().st_mtime_ns for p in (out / "cache").iterdir()} == caches
    assert {p.name: p.stat().st_mtime_ns for p in (out / "images").iterdir()} == images
    key = ("image", "method", "niqe", "brisque", "aqi", "hiq", "psnr", "ssim")
    assert [[r[k] for k in key] for r in again["records"]] == \
        [[r[k] for k in key] for r in first["records"]]

    # an interrupted study (one image's cache missing) resumes with that image only
    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    (copy / "cache" / "smooth.json").unlink()
    (copy / "images" / "periodic-dapbe.png").unlink()      # an output lost: redo its image
    resumed = run_study("synth:" + ",".join(SCENES), copy, planes=2, height=HEIGHT, workers=1,
                        n_boot=0, plots=False)
    assert resumed["computed"] == ["smooth", "periodic"]
    assert (copy / "images" / "periodic-dapbe.png").is_file()
    assert [r["image"] for r in resumed["records"]] == [r["image"] for r in first["records"]]
    # images from the cache are unchanged; redone ones give the same numbers, except the
    # two methods that search patch sizes by NCC (DAPBe and the default, RPBe): the NCC
    # kernel (holo2d.patches.similarity, fastmath) gives slightly different numbers when
    # numba compiles it in this process than when it loads it from numba's cache, as the
    # workers may have done (and AQI's kernel can differ in the last bit)
    from holo2d.methods import DEFAULT
    for a, b in zip(resumed["records"], first["records"]):
        redone = a["scene"] in ("smooth", "periodic")
        if redone and a["method"] in ("dapbe", DEFAULT):
            assert np.isfinite([a[k] for k in key[2:]]).all()
        elif redone:
            assert [a[k] for k in key[2:]] == pytest.approx([b[k] for k in key[2:]], rel=1e-12)
        else:
            assert [a[k] for k in key] == [b[k] for k in key], a["image"]


# --------------------------------------------------------------------------- folders, votes, CLI

@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A dataset folder: one ``holo2d synth`` scene folder and one raw with its own TOML."""
    from holo2d.cli import main

    root = tmp_path_factory.mktemp("dataset")
    try:
        main(["synth", "three_planes", "-o", str(root / "scene")])
    except SystemExit as exc:
        assert exc.code == 0
    shutil.copy(root / "scene" / "raw.png", root / "loose.png")
    shutil.copy(root / "scene" / "camera.toml", root / "loose.toml")
    return root


def test_folder_dataset(folder, tmp_path):
    items = discover(folder)
    assert [(i.id, i.kind) for i in items] == [("loose", "file"), ("scene", "file")]
    scene = items[1]
    assert scene.camera.endswith("camera.toml") and scene.gt.endswith("gt.png")
    assert scene.patch_map.endswith("patch_map.npy") and items[0].gt is None

    out = tmp_path / "r"
    result = run_study(folder, out, planes=1, workers=1, n_boot=0, plots=False)
    assert result["height"] == 288                      # the X plane of 8 micro-images of 36
    recs = {r["image"]: r for r in result["records"]}
    assert np.isfinite(recs["scene-dapbe"]["psnr"]) and np.isnan(recs["loose-dapbe"]["psnr"])
    ext = {row["image"]: row for row in result["images"]}
    assert ext["scene"]["focus_source"] == "ground-truth patch-size map"
    assert ext["loose"]["focus_source"] == "DAPBe patch-size map"
    assert ext["scene"]["planes"] == "6.1 (65%)"
    # the ground truth of the folder is gt.png conditioned to the output size
    gt = read_image(out / "images" / "scene-gt.png")
    assert gt.shape == read_image(out / recs["scene-dapbe"]["file"]).shape

    # votes: MOS per output, correlations against it; the rerun reuses the cache
    rng = np.random.default_rng(0)
    lines = ["subject,image,vote"]
    for s in range(6):
        for name, rec in recs.items():
            base = 4 if rec["method"] == "dapbe" else 2
            lines.append(f"s{s},{name}.png,{int(np.clip(base + rng.integers(-1, 2), 1, 5))}")
    votes = tmp_path / "votes.csv"
    votes.write_text("\n".join(lines) + "\n", encoding="utf-8")
    again = run_study(folder, out, planes=1, workers=1, n_boot=0, plots=False, votes=votes,
                      vote_scale="1-5")
    assert again["computed"] == []
    assert all(np.isfinite(r["mos"]) for r in again["records"])
    study_json = json.loads((out / "study.json").read_text(encoding="utf-8"))
    assert "mos" in study_json["references"] and (out / "mos.csv").is_file()


def test_cli_study_dataset(folder, tmp_path, capsys, cli):
    run_cli = cli
    out = tmp_path / "r"
    code = run_cli(["study", folder, "-o", out, "--planes", "1", "--workers", "1",
                    "--n-boot", "0", "-q"])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "report written to" in captured.out and (out / "report.html").is_file()
    code = run_cli(["study", "synth:plane,nosuch", "-o", out])
    err = capsys.readouterr().err
    assert code == 2 and "unknown synthetic scene 'nosuch'" in err and err.count("\n") == 1


# --------------------------------------------------------------------------- bad input

def test_bad_datasets(tmp_path):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match="holds no raw image") as exc:
        run_study(empty, out)
    assert "\n" not in str(exc.value)
    (empty / "raw.png").write_bytes(b"")
    with pytest.raises(InputError, match="has no camera file"):
        run_study(empty, out)
    from holo2d.camera import Camera
    from holo2d.io import write_image
    write_image(empty / "raw.png", np.random.default_rng(0).random((20, 20)).astype(np.float32))
    Camera(pitch_x=36).save(empty / "camera.toml")
    for height in (None, 192):
        with pytest.raises(InputError, match=r"image 'empty' \(.*raw.png\): pitch 36") as exc:
            run_study(empty, out, height=height, workers=1)
        assert "\n" not in str(exc.value)
    with pytest.raises(InputError, match="unknown synthetic scene 'tree'"):
        run_study("synth:plane,tree", out)
    with pytest.raises(InputError, match="no synthetic scene named"):
        run_study("synth:", out)
    with pytest.raises(InputError, match="named twice"):
        run_study(["plane", "plane"], out)
    with pytest.raises(InputError, match="does not exist"):
        run_study(tmp_path / "missing", out)
    with pytest.raises(InputError, match="planes must be 1-5"):
        run_study("synth:plane", out, planes=6)
    with pytest.raises(InputError, match="unknown method"):
        run_study("synth:plane", out, methods=["sspbe", "magic"])
    with pytest.raises(InputError, match="NIQE needs 96 rows"):
        run_study("synth:plane", out, height=64)
    assert not (out / "report.html").exists()
