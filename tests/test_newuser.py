"""What a new user hits: exposure, output size, early checks, overwriting, flip,
messages, the patch-map picture and the comfortable anaglyph."""
import logging
import time

import numpy as np
import pytest

from holo2d import api
from holo2d.camera import Camera
from holo2d.io import read_image, write_image
from holo2d.methods import DEFAULT
from holo2d.output import patch_map_image


@pytest.fixture
def raw(tmp_path):
    rng = np.random.default_rng(0)
    p = tmp_path / "raw.png"
    write_image(p, rng.random((60, 90, 3)).astype(np.float32), bits=16)
    return p


SSPBE = ["--pitch", 15, "--method", "sspbe", "--patch", 4, "-q"]


def _err(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# ------------------------------------------------------------------ exposure
def test_dim_raw_is_scaled_to_its_white_point_and_raw_keeps_it(cli, tmp_path, caplog):
    rng = np.random.default_rng(1)
    dim = (rng.random((60, 90)) * 0.04).astype(np.float32)     # 4 % of the range used
    p = tmp_path / "dim.png"
    write_image(p, dim, bits=16)
    stored = read_image(p)
    wp = float(np.percentile(stored, 99.9))
    with caplog.at_level(logging.INFO, logger="holo2d"):
        assert cli(["extract", p, "-o", tmp_path / "a.png", *SSPBE[:-1], "-v", "--bits", "16",
                    "--stereo", 2]) == 0
    assert any(f"scaled by {1 / wp:.2f} to its white point" in r.getMessage() for r in caplog.records)
    assert cli(["extract", p, "-o", tmp_path / "r.png", *SSPBE, "--bits", "16",
                "--exposure", "raw", "--stereo", 2]) == 0
    lf = api.prepare(stored, Camera(pitch_x=15))
    for side, pov in (("left", (-1, 0)), ("right", (1, 0))):
        plain = api.render(lf, "sspbe", patch=4, pov=pov).image
        np.testing.assert_allclose(read_image(tmp_path / f"r_{side}.png"), plain, atol=1 / 65535)
        # the same gain for both views
        np.testing.assert_allclose(read_image(tmp_path / f"a_{side}.png"),
                                   np.clip(plain / wp, 0, 1), atol=2e-4)


def test_one_gain_for_every_frame_of_a_sequence(cli, tmp_path):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(4)
    for i in range(2):     # the second frame twice as bright: the first frame's gain for both
        write_image(frames / f"f{i}.png", (rng.random((60, 90)) * 0.04 * (1 + i)).astype(np.float32),
                    bits=16)
    out = tmp_path / "out"
    assert cli(["extract", frames, "-o", out, *SSPBE, "--bits", "16", "--flip", "h"]) == 0
    wp = np.percentile(read_image(frames / "f0.png"), 99.9)
    for i in range(2):
        lf = api.prepare(read_image(frames / f"f{i}.png"), Camera(pitch_x=15))
        expect = np.clip(api.render(lf, "sspbe", patch=4).image / wp, 0, 1)[:, ::-1]
        np.testing.assert_allclose(read_image(out / f"f{i}.png"), expect, atol=2e-4)


def test_raw_using_its_range_is_not_scaled(raw):
    from holo2d.preprocess import exposure_gain
    assert exposure_gain(read_image(raw)) == 1.0
    assert exposure_gain(np.full((4, 4), 0.1, np.float32)) == pytest.approx(10.0)


# ------------------------------------------------------------------ output size
@pytest.mark.parametrize("method,patch", [("ave", None), ("vsbe", None), ("sspe", 4),
                                          ("sspbe", 4), ("dapbe", None)])
def test_default_size_is_native_and_never_taller_than_the_raw(cli, raw, tmp_path, method, patch):
    out = tmp_path / "o.png"
    args = ["extract", raw, "-o", out, "--pitch", 15, "--method", method, "-q"]
    assert cli(args + (["--patch", patch] if patch else [])) == 0
    lf = api.prepare(read_image(raw), Camera(pitch_x=15))
    native = {"ave": 4, "vsbe": 12, "sspe": 16, "sspbe": 60, "dapbe": 60}[method]
    assert read_image(out).shape[0] == min(native, 60)
    assert read_image(out).shape[0] <= lf.shape[0]
    assert cli(args + (["--patch", patch] if patch else []) + ["--height", 30, "-y"]) == 0
    assert read_image(out).shape[0] == 30


def test_native_taller_than_the_raw_is_scaled_to_the_raw():
    from holo2d import methods
    methods.register("_tall", description="a test method")(lambda lf, *, pov=(0.0, 0.0), out_height=None:
                                                           np.ones((240, 360), np.float32))
    try:
        lf = api.prepare(np.random.default_rng(2).random((60, 90)).astype(np.float32),
                         Camera(pitch_x=15))
        assert api.render(lf, "_tall").image.shape == (60, 90)
        assert api.render(lf, "_tall", height=120).image.shape == (120, 180)
    finally:
        del methods.REGISTRY["_tall"]


# ------------------------------------------------------------------ early checks
def test_method_options_are_checked_before_reading(cli, tmp_path, capsys):
    missing = tmp_path / "nope.png"   # never read: the option check comes first
    api.get_method("sspbe")           # the method modules imported (numba: a cold process's cost)
    t0 = time.perf_counter()
    assert cli(["extract", missing, "-o", tmp_path / "o.png", "--method", "sspbe"]) == 2
    assert time.perf_counter() - t0 < 1.0
    assert _err(capsys) == ("holo2d: error: method 'sspbe' needs a patch size; give --patch M "
                            f"(the focus plane, in samples) or use --method {DEFAULT}")
    assert cli(["extract", missing, "-o", tmp_path / "o.png", "--patch", 4]) == 2
    assert _err(capsys) == (f"holo2d: error: method '{DEFAULT}' chooses its own patch sizes; "
                            "drop --patch")


# ------------------------------------------------------------------ warnings
def test_one_uncertainty_rule():
    cam = Camera(pitch_x=40.6, inverted=True)
    assert api.uncertainty_warning(cam, 0.95) is None
    assert api.uncertainty_warning(cam, 0.89) == (
        "warning: the detected micro-lens grid is uncertain (confidence 0.89): pitch 40.600 x "
        "40.600 px, square, inverted; check it with 'holo2d calibrate RAW --json' or give "
        "--pitch / --camera")


def test_calibrate_and_extract_warn_alike(cli, raw, tmp_path, caplog, monkeypatch):
    import types

    import holo2d.calibrate
    import holo2d.cli_calibrate
    cam = Camera(pitch_x=15)

    def fake(image, **kw):
        return types.SimpleNamespace(camera=cam, confidence=0.89, diagnostics={},
                                     to_dict=lambda: {"confidence": 0.89})
    monkeypatch.setattr(holo2d.calibrate, "calibrate", fake)
    monkeypatch.setattr(holo2d.cli_calibrate, "calibrate", fake)
    expected = api.uncertainty_warning(cam, 0.89)
    for args in (["calibrate", raw], ["extract", raw, "-o", tmp_path / "o.png", "--method", "ave"]):
        caplog.clear()
        with caplog.at_level(logging.WARNING):
            assert cli(args) == 0
        warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
        assert warnings[:1] == [expected], (args[0], warnings)


# ------------------------------------------------------------------ overwriting
def test_overwrite_rule_for_images_and_patch_maps(cli, raw, tmp_path, capsys):
    out = tmp_path / "o.png"
    out.write_bytes(b"old")
    assert cli(["extract", raw, "-o", out, *SSPBE]) == 2
    assert _err(capsys) == (f"holo2d: error: '{out}' already exists; holo2d does not overwrite "
                            "it unless told: give --overwrite (-y) to replace it, or choose "
                            "another output name")
    assert out.read_bytes() == b"old"
    assert cli(["extract", raw, "-o", out, *SSPBE, "-y"]) == 0
    assert read_image(out).shape == (60, 90, 3)
    pm = tmp_path / "pm.npy"
    pm.write_bytes(b"old")
    new = tmp_path / "n.png"
    assert cli(["extract", raw, "-o", new, "--pitch", 15, "--method", "dapbe", "-q",
                "--patch-map", tmp_path / "pm.png"]) == 2
    assert "pm.npy' already exists" in _err(capsys)
    assert not new.exists() and pm.read_bytes() == b"old"


def test_overwrite_rule_for_a_saved_camera(cli, raw, tmp_path, capsys):
    toml = tmp_path / "cam.toml"
    toml.write_text("old")
    out = tmp_path / "o.png"
    assert cli(["extract", raw, "-o", out, *SSPBE, "--save-camera", toml]) == 2
    assert _err(capsys).startswith(f"holo2d: error: '{toml}' already exists; holo2d does not "
                                   "overwrite it unless told")
    assert not out.exists() and toml.read_text() == "old"
    assert cli(["extract", raw, "-o", out, *SSPBE, "--save-camera", toml, "-y"]) == 0
    assert Camera.load(toml).pitch_x == 15


def test_overwrite_rule_for_sequence_folders(cli, tmp_path, capsys):
    frames = tmp_path / "frames"
    frames.mkdir()
    rng = np.random.default_rng(3)
    for i in range(2):
        write_image(frames / f"f{i}.png", rng.random((30, 45)).astype(np.float32))
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("old")
    args = ["extract", frames, "-o", out, "--pitch", 15, "--method", "ave", "-q"]
    assert cli(args) == 2
    assert _err(capsys).startswith(f"holo2d: error: '{out}' already exists; holo2d does not "
                                   "overwrite it unless told")
    assert (out / "keep.txt").exists()
    assert cli(args + ["-y"]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["f0.png", "f1.png"]
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ------------------------------------------------------------------ flip, messages
def test_flip(cli, raw, tmp_path):
    assert cli(["extract", raw, "-o", tmp_path / "a.png", *SSPBE]) == 0
    assert cli(["extract", raw, "-o", tmp_path / "h.png", *SSPBE, "--flip", "h"]) == 0
    assert cli(["extract", raw, "-o", tmp_path / "v.png", *SSPBE, "--flip", "v"]) == 0
    a = read_image(tmp_path / "a.png")
    np.testing.assert_array_equal(read_image(tmp_path / "h.png"), a[:, ::-1])
    np.testing.assert_array_equal(read_image(tmp_path / "v.png"), a[::-1])


def test_click_error_has_no_doubled_punctuation(cli, raw, tmp_path, capsys):
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--pitch", "abc"]) == 2
    assert _err(capsys) == ("holo2d: error: Invalid value for '--pitch': 'abc' is not a valid "
                            "float; see 'holo2d extract --help'")


def test_camera_file_error_names_the_file(cli, raw, tmp_path, capsys):
    toml = tmp_path / "cam.toml"
    toml.write_text("pitch_x = -2.0\n")
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--camera", toml, "--method", "ave"]) == 2
    line = _err(capsys)
    assert line.startswith(f"holo2d: error: camera file '{toml}': pitch_x must be a positive"), line
    assert not (tmp_path / "o.png").exists()


def test_help_documents_size_rule(cli, capsys):
    assert cli(["extract", "--help"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "Default: the method's native resolution, never taller than the raw" in text
    assert "--height 1080 is the thesis's test condition" in text


# ------------------------------------------------------------------ patch map picture
def test_patch_map_png_is_colour_at_output_size(cli, raw, tmp_path):
    out = tmp_path / "o.png"
    assert cli(["extract", raw, "-o", out, "--pitch", 15, "--method", "dapbe", "-q",
                "--patch-map", tmp_path / "pm.png"]) == 0
    img, pic = read_image(out), read_image(tmp_path / "pm.png")
    assert pic.shape == img.shape[:2] + (3,)
    nums = np.load(tmp_path / "pm.npy")
    lf = api.prepare(read_image(raw), Camera(pitch_x=15))
    np.testing.assert_allclose(nums, api.render(lf, "dapbe", patch_map=True).patch_map, rtol=1e-6)
    # the map part: one flat colour per micro-image, the viridis colour of its value
    expect = patch_map_image(nums, img.shape[:2])
    np.testing.assert_allclose(pic, expect, atol=1 / 255 + 1e-6)
    assert np.ptp(pic[..., 0] - pic[..., 1]) > 0.1     # coloured, not grey


def test_patch_map_image_scale_and_colours():
    from matplotlib import colormaps
    pm = np.array([[3.0, 6.0], [9.0, np.nan]])
    img = patch_map_image(pm, (100, 80))
    assert img.shape == (100, 80, 3)
    np.testing.assert_allclose(img[10, 10], colormaps["viridis"](0.0)[:3], atol=1e-6)
    np.testing.assert_allclose(img[10, 60], colormaps["viridis"](0.5)[:3], atol=1e-6)
    np.testing.assert_allclose(img[70, 10], colormaps["viridis"](1.0)[:3], atol=1e-6)
    assert (img[70, 60] == 0).all()                       # NaN: black
    bar = img[-12:]                                       # the scale: the ramp, min to max
    np.testing.assert_allclose(bar[6, 40], colormaps["viridis"](40 / 79)[:3], atol=0.02)


def test_patch_map_other_suffix_refused(cli, raw, tmp_path, capsys):
    assert cli(["extract", raw, "-o", tmp_path / "o.png", "--pitch", 15, "--patch-map",
                tmp_path / "pm.txt"]) == 2
    assert _err(capsys) == f"holo2d: error: --patch-map must end in .npy or .png, got '{tmp_path / 'pm.txt'}'"


# ------------------------------------------------------------------ anaglyph
def _disparity(a, b):
    """Global horizontal shift ``d`` with ``a[:, x] ~ b[:, x - d]`` over the central half."""
    h, w = a.shape
    ys, xs = slice(h // 4, 3 * h // 4), np.arange(w // 4, 3 * w // 4)
    ds = np.arange(-w // 5, w // 5 + 1)
    cost = [np.abs(a[ys][:, xs] - b[ys][:, xs - d]).mean() for d in ds]
    return int(ds[int(np.argmin(cost))])


def test_anaglyph_zero_parallax_on_a_synthetic_scene(cli, tmp_path, caplog):
    from holo2d.synth import synthesize
    syn = synthesize("plane")
    p = tmp_path / "raw.png"
    write_image(p, syn.raw, bits=16)
    syn.camera.save(tmp_path / "cam.toml")
    base = ["extract", p, "--camera", tmp_path / "cam.toml", "--method", "sspbe", "--patch", 6,
            "--stereo", 8, "--anaglyph", "-q"]
    with caplog.at_level(logging.INFO, logger="holo2d"):
        assert cli(base + ["-o", tmp_path / "z.png", "-v"]) == 0
    assert any("to put the main subject at zero parallax" in r.getMessage() for r in caplog.records)
    assert cli(base + ["-o", tmp_path / "n.png", "--no-zero-parallax"]) == 0
    z, n = read_image(tmp_path / "z_anaglyph.png"), read_image(tmp_path / "n_anaglyph.png")
    w = n.shape[1]
    before = _disparity(n[..., 0], n[..., 1])
    after = _disparity(z[..., 0], z[..., 1])
    assert abs(before) > 0.03 * w          # the raw pair: strongly off the screen plane
    assert abs(after) < 0.01 * w           # the comfortable one


def test_zero_parallax_shift_exact():
    from holo2d.synth.catalogue import sample_image
    t = sample_image("astronaut").mean(-1)[:200]
    for d in (17, -9, 0):
        left, right = t[:, 40:340], t[:, 40 + d:340 + d]
        assert api.zero_parallax_shift(left, right) == d
