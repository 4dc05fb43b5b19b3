"""Plenoptic 1.0 raws: detection, refocusing, the command line, lfm_guv."""
import json
import logging

import numpy as np
import pytest

from holo2d import api
from holo2d.camera import Camera
from holo2d.io import read_image, write_image
from holo2d.render.plenoptic1 import (P1_THRESHOLD, detect_optics, estimate_shift, optics_score,
                                      refocus)
from holo2d.synth import synthesize
from holo2d.synth.plenoptic1 import plenoptic1_raw

from conftest import REAL_DATA


def _psnr(a, b, border=3):
    a, b = a[border:-border, border:-border], b[border:-border, border:-border]
    return 10 * np.log10(1.0 / np.mean((a - b) ** 2))


@pytest.fixture(scope="module")
def p1_raws():
    return {d: plenoptic1_raw(shift=d, noise=0.005) for d in (0.0, 0.3, -0.25)}


def test_synthetic_plenoptic1_is_detected(p1_raws):
    for syn in p1_raws.values():
        kind, score = detect_optics(api.prepare(syn.raw, syn.camera))
        assert kind == "p1" and score < P1_THRESHOLD


@pytest.mark.parametrize("scene", ["three_planes", "plane", "smooth", "periodic"])
def test_synthetic_plenoptic2_is_not(scene):
    syn = synthesize(scene)
    assert optics_score(api.prepare(syn.raw, syn.camera)) > 10 * P1_THRESHOLD


def test_central_view_is_the_scene_in_focus():
    syn = plenoptic1_raw(shift=0.0)
    lf = api.prepare(syn.raw, syn.camera)
    # AVe at PoV (0, 0): one sample per micro-image, the centre one (odd pitch: exact)
    np.testing.assert_allclose(api.render(lf, "ave").image, syn.gt, atol=1e-6)


@pytest.mark.parametrize("shift", [0.0, 0.3, -0.25])
def test_refocus_finds_the_shift_and_recovers_the_scene(p1_raws, shift):
    syn = p1_raws[shift]
    lf = api.prepare(syn.raw, syn.camera)
    assert estimate_shift(lf) == pytest.approx(shift, abs=0.02)
    res = refocus(lf, return_intermediates=True)
    assert res.image.shape == syn.gt.shape
    good = _psnr(res.image, syn.gt)
    assert good > 25.0
    if shift:
        # focused on the micro-lens plane instead: clearly worse
        assert _psnr(refocus(lf, shift=0.0), syn.gt) < good - 4.0


def test_cli_picks_refocus_for_a_dim_plenoptic1_raw(cli, tmp_path, caplog):
    syn = plenoptic1_raw(shift=0.3, gain=0.05, noise=0.002)
    raw = tmp_path / "p1.png"
    write_image(raw, syn.raw, bits=16)
    syn.camera.save(tmp_path / "cam.toml")
    out = tmp_path / "o.png"
    with caplog.at_level(logging.INFO, logger="holo2d"):
        assert cli(["extract", raw, "-o", out, "--camera", tmp_path / "cam.toml", "-v"]) == 0
    msgs = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("optics: plenoptic 1.0 detected") for m in msgs), msgs
    assert any(m.startswith("method: refocus (") for m in msgs), msgs
    img = read_image(out)
    assert img.shape == syn.gt.shape                       # native: one pixel per micro-lens
    assert np.percentile(img, 99.5) >= 0.9                 # exposure: scaled to the white point
    wp = np.percentile(read_image(raw), 99.9)
    assert _psnr(np.clip(img * wp / 0.05, 0, 1), syn.gt) > 24.0
    # --optics p2 overrides: DAPBe's default, at the raw's size
    assert cli(["extract", raw, "-o", tmp_path / "p2.png", "--camera", tmp_path / "cam.toml",
                "--optics", "p2", "-q"]) == 0
    assert read_image(tmp_path / "p2.png").shape[0] == syn.raw.shape[0]


def test_refocus_takes_shift_and_refuses_patch(cli, tmp_path, capsys):
    syn = plenoptic1_raw(micro_images=(12, 10))
    raw = tmp_path / "p1.png"
    write_image(raw, syn.raw, bits=16)
    syn.camera.save(tmp_path / "cam.toml")
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--camera", tmp_path / "cam.toml",
                "--method", "refocus", "--shift", 0.0, "--exposure", "raw", "-q"]) == 0
    lf = api.prepare(syn.raw, syn.camera)
    np.testing.assert_allclose(read_image(tmp_path / "o.png"), refocus(lf, shift=0.0),
                               atol=1 / 255)
    # --shift without --method: the plenoptic 1.0 method is chosen, and takes it
    assert cli(["extract", raw, "-o", tmp_path / "s.png", "--camera", tmp_path / "cam.toml",
                "--shift", 0.0, "--exposure", "raw", "-q"]) == 0
    np.testing.assert_array_equal(read_image(tmp_path / "s.png"), read_image(tmp_path / "o.png"))
    assert cli(["extract", raw, "-o", tmp_path / "p.png", "--method", "refocus", "--patch", 4]) == 2
    assert capsys.readouterr().err.strip() == ("holo2d: error: method 'refocus' chooses its own "
                                               "patch sizes; drop --patch")


LFM = REAL_DATA / "lfm_guv"
GEORGIEV = REAL_DATA / "georgiev_253a"


@pytest.mark.skipif(not (LFM / "source.json").exists(),
                    reason=f"real test data not found at {LFM} (set HOLO2D_REAL_DATA)")
def test_lfm_guv_with_no_options_is_visible(cli, tmp_path, caplog):
    src = json.loads((LFM / "source.json").read_text())
    out = tmp_path / "guv.png"
    with caplog.at_level(logging.INFO, logger="holo2d"):
        assert cli(["extract", LFM / src["file"], "-o", out, "-v"]) == 0
    msgs = [r.getMessage() for r in caplog.records]
    assert any(m.startswith("optics: plenoptic 1.0 detected") for m in msgs), msgs
    assert any(m.startswith("method: refocus (") for m in msgs), msgs
    assert any("to its white point" in m for m in msgs), msgs
    img = read_image(out)
    assert np.percentile(img, 99.5) >= 0.3
    assert img.shape[0] <= src["height"]
    # the vesicle is a ring (refocused on it): the radial profile around the centroid of
    # its brightest pixels peaks well away from the centre, far above the inside
    h, w = img.shape
    yy, xx = np.mgrid[:h, :w]
    top = img >= np.percentile(img, 90)
    r = np.hypot(yy - yy[top].mean(), xx - xx[top].mean())
    profile = np.array([img[(r >= k) & (r < k + 1)].mean() for k in range(int(0.45 * h))])
    assert 0.2 * h <= int(np.argmax(profile)) <= 0.45 * h, profile
    assert profile.max() > 1.5 * profile[:2].mean(), profile


@pytest.mark.skipif(not (GEORGIEV / "source.json").exists(),
                    reason=f"real test data not found at {GEORGIEV} (set HOLO2D_REAL_DATA)")
def test_georgiev_is_plenoptic2():
    src = json.loads((GEORGIEV / "source.json").read_text())
    cam = Camera(pitch_x=src["pitch_x"], pitch_y=src["pitch_y"], offset_x=src["offset_x"],
                 offset_y=src["offset_y"], rotation=src["rotation_deg"], inverted=src["inverted"])
    # a crop of its top left, whose smooth content scores like plenoptic 1.0 (0.18): the
    # micro-image size decides
    raw = read_image(GEORGIEV / src["file"])[:1200, :1200]
    lf = api.prepare(raw, cam)
    assert optics_score(lf) < P1_THRESHOLD
    assert detect_optics(lf)[0] == "p2"
