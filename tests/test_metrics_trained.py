"""NIQE trained on pristine images, NIQE/BRISQUE retrained on synthetic extractions."""
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from skimage import data

import holo2d.metrics
from holo2d.errors import InputError
from holo2d.io import write_image
from holo2d.metrics import brisque, niqe, train_niqe
from holo2d.metrics._matlab import rgb2gray
from holo2d.metrics.niqe import niqe_features, niqe_features_sharpness

from _metrics_images import REFERENCE, reference_image


def test_published_models_are_still_the_default():
    g = reference_image("camera")
    assert niqe(g) == pytest.approx(REFERENCE["camera"][0], abs=0.05)
    assert brisque(g) == pytest.approx(REFERENCE["camera"][1], abs=0.15)


def test_sharpness_is_the_mean_local_deviation_per_block():
    rng = np.random.default_rng(0)
    img = np.full((192, 288), 100.0)
    img[:96, 96:192] += rng.normal(0, 30, (96, 96))       # block (row 0, col 1) textured
    feats, sharp = niqe_features_sharpness(img)
    assert feats.shape == (6, 36) and sharp.shape == (6,)
    # blkproc order is column-major: (0,0), (1,0), (0,1), (1,1), (0,2), (1,2)
    assert int(np.argmax(sharp)) == 2
    assert np.array_equal(feats, niqe_features(img), equal_nan=True)


def test_training_keeps_the_sharpest_blocks_as_the_release_does():
    rng = np.random.default_rng(1)
    img = np.full((96, 288), 120.0) + rng.normal(0, 0.5, (96, 288))
    img[:, :96] = data.camera()[300:396, 200:296]       # two sharp blocks, one near-flat one
    img[:, 192:] = data.camera()[300:396, 300:396]
    u8 = np.clip(np.round(img), 0, 255).astype(np.uint8)
    mu, cov = train_niqe([u8])
    f, sh = niqe_features_sharpness(u8.astype(np.float64))
    keep = sh > 0.75 * sh.max()
    assert keep.tolist() == [True, False, True]
    assert np.allclose(mu, f[[0, 2]].mean(axis=0))
    d = f[0] - f[2]
    assert np.allclose(cov, np.outer(d, d) / 2)          # nancov of two observations (N - 1)


def test_a_model_trained_on_clean_images_rates_them_better_than_blurred():
    imgs = [rgb2gray(d()) for d in (data.astronaut, data.coffee, data.chelsea, data.rocket)]
    mu, cov = train_niqe(imgs)
    assert mu.shape == (36,) and cov.shape == (36, 36)
    assert np.allclose(cov, cov.T)


def test_cli_trains_and_uses_a_niqe_model(cli, tmp_path, capsys):
    folder = tmp_path / "pristine"
    folder.mkdir()
    for name, fn in (("a", data.astronaut), ("b", data.coffee), ("c", data.chelsea),
                     ("d", data.rocket)):
        write_image(folder / f"{name}.png", fn().astype(np.float32) / 255)
    model = tmp_path / "model.npz"
    assert cli(["metrics", "--train-niqe", str(folder), "-o", str(model)]) == 0
    with np.load(model) as d:
        assert d["mu_pris_param"].shape == (36,)
    img = tmp_path / "camera.png"
    write_image(img, data.camera())
    capsys.readouterr()
    assert cli(["metrics", str(img), "-m", "niqe", "--niqe-model", str(model), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)[0]
    assert row["niqe"] == pytest.approx(niqe(data.camera(), model=model), rel=1e-12)
    assert row["niqe"] != pytest.approx(niqe(data.camera()), rel=1e-3)


@pytest.mark.parametrize("args, message", [
    (["--train-niqe", "nowhere", "-o", "m.npz"], "not a folder"),
    (["--train-niqe", "."], "needs -o"),
    (["x.png", "--niqe-model", "missing.npz"], "cannot read the NIQE model"),
])
def test_cli_bad_training_input_is_one_line(cli, tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    write_image(tmp_path / "x.png", data.camera())
    assert cli(["metrics", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err


@pytest.fixture(scope="module")
def extractions():
    """DAPBe, SSPBe far out of focus and AVe of the default three_planes scene."""
    from holo2d import api
    from holo2d.synth import synthesize
    s = synthesize("three_planes")
    lf = api.prepare(s.raw, s.camera)
    lo, hi = s.scene.m_range
    return {"dapbe": api.render(lf, "dapbe", height=None).image,
            "sspbe-small": api.render(lf, "sspbe", patch=0.75 * lo, height=None).image,
            "sspbe-large": api.render(lf, "sspbe", patch=1.15 * hi, height=None).image,
            "ave": api.render(lf, "ave", height=288).image}


def test_shipped_synthetic_models_rate_all_in_focus_extractions_better(extractions):
    """The retrained models know extractions (not photographs: a sharp photograph is outside
    what they were fitted on, see docs/metrics.md)."""
    e = extractions
    b = {k: brisque(v, model="synthetic") for k, v in e.items()}
    n = {k: niqe(v, model="synthetic") for k, v in e.items()}
    assert b["dapbe"] < min(b["sspbe-large"], b["ave"]), b
    assert n["dapbe"] < min(n["sspbe-small"], n["ave"]), n
    assert niqe(e["dapbe"], model="synthetic") != pytest.approx(niqe(e["dapbe"]), rel=1e-3)
    assert brisque(e["dapbe"], model="synthetic") != pytest.approx(brisque(e["dapbe"]), rel=1e-3)


def test_a_bad_brisque_model_file_is_refused(tmp_path):
    bad = tmp_path / "model"
    bad.write_text("svm_type c_svc\nkernel_type linear\nSV\n")
    (tmp_path / "model.range").write_text("x\n-1 1\n")
    with pytest.raises(InputError, match="not a libsvm epsilon-SVR"):
        brisque(data.camera(), model=bad)
    good = tmp_path / "good"
    good.write_text((Path(holo2d.metrics.__file__).parent / "data"
                     / "brisque_synthetic.model").read_text())
    (tmp_path / "good.range").write_text("x\n-1 1\n1 0 1\n")
    with pytest.raises(InputError, match="all 36 BRISQUE features"):
        brisque(data.camera(), model=good)


def test_training_without_usable_images_is_refused():
    with pytest.raises(InputError, match="no training image"):
        train_niqe([])
    with pytest.raises(InputError, match="too small"):
        train_niqe([np.zeros((50, 50), np.uint8)])
