"""hiq, the no-reference extraction-quality index, and the self-detected seam index (thesis §7.2.2)."""
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from skimage import data

from holo2d.errors import InputError
from holo2d.metrics import hiq, hiq_features, periodic_seam, seam_index
from holo2d.metrics.hiq import FEATURE_NAMES, load_model
from holo2d.metrics.seam import detect_period

ROOT = Path(__file__).resolve().parents[1]


def _tiles(img, pitch, shift, seed=0):
    """``img`` re-tiled from patches each taken ``+-shift`` px off: seams at ``pitch``."""
    rng = np.random.default_rng(seed)
    n_r, n_c = (img.shape[0] - 2 * shift) // pitch, (img.shape[1] - 2 * shift) // pitch
    rows = []
    for r in range(n_r):
        row = []
        for c in range(n_c):
            dy, dx = rng.integers(-shift, shift + 1, 2)
            y, x = shift + r * pitch + dy, shift + c * pitch + dx
            row.append(img[y:y + pitch, x:x + pitch])
        rows.append(np.hstack(row))
    return np.vstack(rows)


@pytest.fixture(scope="module")
def photo():
    return data.astronaut()[40:360, 40:440].astype(np.float64) / 255.0


def test_detect_period_finds_a_fractional_pitch():
    n = 1200
    x = np.arange(n)
    pulses = (np.abs(((x - 5.0) / 27.6 + 0.5) % 1 - 0.5) * 27.6 < 0.6).astype(float)
    profile = pulses + np.random.default_rng(1).normal(0, 0.2, n) + np.linspace(0, 3, n)
    period, prominence = detect_period(profile)
    assert period == pytest.approx(27.6, abs=0.1)
    assert prominence > 20
    _, flat = detect_period(np.random.default_rng(2).normal(0, 1, n))
    assert flat < 20


def test_periodic_seam_finds_the_pitch_without_a_camera(photo):
    tiles = _tiles(photo, 20, 3)
    s = periodic_seam(tiles)
    assert s["pitch_x"] == pytest.approx(20, abs=0.2)
    assert s["pitch_y"] == pytest.approx(20, abs=0.2)
    assert s["index"] > 1.5
    assert periodic_seam(photo)["index"] < 1.1


def test_periodic_seam_agrees_with_the_camera_seam_index(photo):
    from types import SimpleNamespace
    tiles = _tiles(photo, 20, 3)
    cam = SimpleNamespace(pitch_x=20.0, pitch_y=20.0, offset_x=10.0, offset_y=10.0,
                          rotation=0.0, grid="square")
    known = seam_index(tiles, cam, tiles.shape)
    found = periodic_seam(tiles)
    assert found["pitch_x"] == pytest.approx(20, abs=0.02)
    assert found["index"] == pytest.approx(known, rel=0.05)


def test_features_have_their_names_and_the_model_matches(photo):
    f = hiq_features(photo)
    assert f.shape == (len(FEATURE_NAMES),) and np.isfinite(f).all()
    tiles = _tiles(photo, 20, 3)
    seam = hiq_features(tiles)[FEATURE_NAMES.index("seam_index")]
    gray = np.floor(tiles * 255 + 0.5).mean(axis=2) / 255        # hiq's gray (8-bit levels)
    assert seam == pytest.approx(np.log(periodic_seam(gray)["index"]), rel=1e-6)
    assert seam > np.log(1.5) and f[FEATURE_NAMES.index("seam_index")] < np.log(1.1)
    model = load_model()
    assert [str(n) for n in model["names"]] == list(FEATURE_NAMES)
    assert model["feature"].max() < len(FEATURE_NAMES)
    assert model["feature"].shape == model["threshold"].shape == model["value"].shape


def test_hiq_prefers_sharp_over_strong_blur_and_seamless_over_tiled(photo):
    """A photograph rates above itself blurred by 3-4 px, and above its own re-tiling.

    Between 0.7 and 2 px of uniform blur the order is not kept (a limit
    docs/metrics.md names: the training set holds extractions, whose blur is
    never uniform), so only the strong blurs are asserted.
    """
    sharp = hiq(photo)
    for sigma in (3.0, 4.0):
        assert sharp > hiq(gaussian_filter(photo, (sigma, sigma, 0))) + 0.05
    assert hiq(photo[:300, :380]) > hiq(_tiles(photo, 20, 3)[:300, :380])


def test_hiq_sees_doubled_edges(photo):
    ghost = 0.5 * (photo[:, 6:] + photo[:, :-6])
    assert hiq(photo[:, 3:-3]) > hiq(ghost)


@pytest.mark.parametrize("shift, sigma", [(3, 1.5), (5, 0.0), (12, 1.0)])
def test_cepstrum_finds_an_echo_at_its_shift(photo, shift, sigma):
    """An echo ``I(x) + a I(x - s)`` adds ``log|1 + a exp(-iws)|^2`` to the log spectrum.

    Its cepstrum is ``a`` at quefrency ``s`` and ``-a^2 / 2`` at ``2 s`` (the
    series of ``log(1 + z)``), however blurred the image, near its blur's width too.
    """
    from holo2d.metrics.hiq import _cepstrum
    g = gaussian_filter(photo.mean(axis=2), sigma) if sigma else photo.mean(axis=2)
    a = 0.6
    echo = g[:, shift:] + a * g[:, :-shift]
    added = _cepstrum(echo, 1, 26) - _cepstrum(g[:, shift:], 1, 26)
    assert added[shift] == pytest.approx(a, abs=0.03)
    if 2 * shift < 26:
        assert added[2 * shift] == pytest.approx(-a ** 2 / 2, abs=0.03)
    others = np.setdiff1d(np.arange(2, 25), [shift, 2 * shift, 3 * shift])
    assert np.abs(added[others]).max() < 0.1
    # no echo along the other axis
    other = _cepstrum(echo, 0, 26) - _cepstrum(g[:, shift:], 0, 26)
    assert np.abs(other[2:25]).max() < 0.1


def test_doubled_edges_raise_the_edge_echo_against_lag_one(photo):
    """``a(l) / a(1)`` of the gradient magnitude: a second edge 3 px away holds it up."""
    from holo2d.metrics.hiq import _edge_echo_features
    g = gaussian_filter(photo.mean(axis=2), 1.0)
    near_x, far_x, near_y, far_y = _edge_echo_features(g[:, 3:])
    d_near_x, _, d_near_y, _ = _edge_echo_features(0.5 * (g[:, 3:] + g[:, :-3]))
    assert d_near_x > near_x + 0.1
    assert d_near_y == pytest.approx(near_y, abs=0.05)      # nothing doubled vertically


@pytest.fixture(scope="module")
def extractions():
    """DAPBe, SSPBe at five patch sizes and AVe of the default three_planes scene, and its truth.

    The training scenes use other cameras, sizes and seeds (hiq_scenes.json).
    """
    from holo2d import api
    from holo2d.synth import synthesize
    s = synthesize("three_planes")
    lf = api.prepare(s.raw, s.camera)
    lo, hi = s.scene.m_range
    out = {"dapbe": api.render(lf, "dapbe", height=None).image,
           "ave": api.render(lf, "ave", height=288).image}
    for m in (0.75 * lo, lo, 0.5 * (lo + hi), hi, 1.15 * hi):
        out[f"sspbe-M{m:.1f}"] = api.render(lf, "sspbe", patch=m, height=None).image
    return out, s.gt()


def test_hiq_ranks_extractions_as_ssim_does(extractions):
    from scipy.stats import spearmanr
    from holo2d.metrics import ssim
    images, gt = extractions
    names = list(images)
    h = [hiq(images[n]) for n in names]
    s = [ssim(images[n], gt) for n in names]
    assert spearmanr(h, s).statistic >= 0.85, dict(zip(names, zip(h, s)))
    assert names[int(np.argmax(h))] == "dapbe"


def test_gray_and_rgb_uint8_and_float_agree(photo):
    u8 = np.round(photo * 255).astype(np.uint8)
    assert hiq(u8) == hiq(u8.astype(np.float64) / 255.0)
    gray = u8[..., 0]
    assert hiq(gray) == hiq(np.repeat(gray[..., None], 3, axis=2))


@pytest.mark.parametrize("image, message", [
    (np.zeros((20, 40)), "too small"),
    (np.full((64, 64), 0.5), "constant"),
    (np.full((64, 64, 3), np.nan), "NaN"),
])
def test_bad_input_is_one_line(image, message):
    with pytest.raises(InputError, match=message) as exc:
        hiq(image)
    assert "\n" not in str(exc.value)


def _train_tool():
    spec = importlib.util.spec_from_file_location("train_retrained_iqa",
                                                  ROOT / "tools" / "train_retrained_iqa.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_shipped_scene_list_is_the_one_the_training_script_derives():
    tool = _train_tool()
    shipped = json.loads((ROOT / "src/holo2d/metrics/data/hiq_scenes.json").read_text())
    assert shipped["master_seed"] == tool.MASTER_SEED
    assert shipped["scenes"] == tool.scene_list()
    assert len({s["id"] for s in shipped["scenes"]}) == len(shipped["scenes"])


def test_svr_fit_recovers_a_known_model():
    tool = _train_tool()
    rng = np.random.default_rng(0)
    xs = rng.uniform(-1, 1, size=(80, 2))
    ys = 10 * np.sin(2 * xs[:, 0]) + 5 * xs[:, 1]
    svr = tool.svr_fit(xs, ys, c=1000.0, eps=0.1, gamma=1.0)
    d2 = np.sum((svr["sv"][None] - xs[:, None]) ** 2, axis=2)
    pred = np.exp(-svr["gamma"] * d2) @ svr["coef"] - svr["rho"]
    assert np.abs(pred - ys).max() < 0.5         # the epsilon tube, plus the solver's tolerance


def test_cli_hiq_key_in_json_and_csv(cli, tmp_path, capsys, photo):
    from holo2d.io import read_image, write_image
    paths = []
    for i, img in enumerate((gaussian_filter(photo, (1, 1, 0)), gaussian_filter(photo, (3, 3, 0)))):
        p = tmp_path / f"img{i}.png"
        write_image(p, img.astype(np.float32))
        paths.append(str(p))
    capsys.readouterr()
    assert cli(["metrics", *paths, "-m", "hiq", "--json", "-j", "2"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [set(r) for r in rows] == [{"file", "hiq"}] * 2
    assert rows[0]["hiq"] == hiq(read_image(paths[0])) and rows[0]["hiq"] > rows[1]["hiq"]
    assert cli(["metrics", paths[0], "-m", "hiq", "-m", "niqe", "--csv"]) == 0
    header, row = capsys.readouterr().out.splitlines()
    assert header == "file,hiq,niqe" and float(row.split(",")[1]) == rows[0]["hiq"]
