"""Calibration: API, command line, bad input, lattice algebra."""
import json
import math

import numpy as np
import pytest

from holo2d.calibrate import Calibration, calibrate
from holo2d.calibrate.candidates import _comb_snr, _edge_map, _ranked, _rival_scales
from holo2d.calibrate.lattice import (_camera_params, _canonical, _directions, _lattice, _parallel, _recip,
                                      _reduce)
from holo2d.calibrate.refine import _combine, _regularise
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.io import read_image, write_image

from _calibrate_cases import errors

SPEC_KEYS = {"pitch_x", "pitch_y", "offset_x", "offset_y", "rotation", "grid", "inverted", "crop", "rotate180"}


@pytest.fixture(scope="module")
def raw():
    """A small hexagonal, inverted, rotated raw and its true camera."""
    from holo2d.synth import synthesize

    cam = Camera(pitch_x=23.37, grid="hex", inverted=True, rotation=1.3, offset_x=7.1, offset_y=15.2)
    s = synthesize("plane", camera=cam, shape=(560, 728), seed=3, supersample=2)
    return s.raw, s.camera


@pytest.fixture(scope="module")
def cal(raw):
    return calibrate(raw[0])


@pytest.fixture(scope="module")
def raw_file(raw, tmp_path_factory):
    path = tmp_path_factory.mktemp("cal") / "raw.png"
    write_image(path, raw[0], bits=16)
    return path


def test_calibrate_finds_the_grid(raw, cal):
    image, true = raw
    assert isinstance(cal, Calibration)
    e = errors(cal.camera, true)
    assert e["grid"] and e["inverted"], cal.camera
    assert e["pitch"] <= 0.02 and e["rotation"] <= 0.05 and e["offset"] <= 0.3, e
    assert 0.0 <= cal.confidence <= 1.0 and cal.confidence > 0.5
    json.dumps(cal.diagnostics)          # diagnostics are JSON-able


def test_crop_is_the_window_of_complete_micro_images(raw, cal):
    image, _ = raw
    cam = cal.camera
    up, down, left, right = cam.crop
    h, w = image.shape[:2]
    inner = (h - up - down, w - left - right)
    cam.validate(image.shape)
    c = cam.centres(inner)
    # every complete micro-image's cell lies in the cropped image, and the crop
    # removes less than a pitch (plus a pixel) on each side
    assert c[..., 0].min() - cam.pitch_x / 2 >= -1 and c[..., 1].min() - cam.pitch_y / 2 >= -1
    assert c[..., 0].max() + cam.pitch_x / 2 <= inner[1] + 1
    assert c[..., 1].max() + cam.pitch_y / 2 <= inner[0] + 1
    assert max(cam.crop) <= max(cam.pitch_x, cam.pitch_y) + 1


def test_to_dict_has_the_spec_keys_and_confidence(cal):
    d = cal.to_dict()
    assert set(d) == SPEC_KEYS | {"confidence", "lens_types", "lens_types_confidence"}
    assert d["lens_types"] == []                 # a one-type raw (SPEC §2 lens_types)
    assert Camera.from_dict(d).grid == "hex"


def test_same_input_same_output(raw, cal):
    again = calibrate(raw[0].copy())
    assert again.camera == cal.camera and again.confidence == cal.confidence


def test_integer_and_gray_inputs_agree(raw):
    image, true = raw
    gray = image.mean(axis=2)
    as_uint16 = np.round(gray * 65535).astype(np.uint16)
    c1, c2 = calibrate(gray).camera, calibrate(as_uint16).camera
    assert abs(c1.pitch_x - c2.pitch_x) < 1e-3 and abs(c1.rotation - c2.rotation) < 1e-3
    assert errors(c1, true)["pitch"] <= 0.02


def test_white_image_gives_the_lens_grid():
    """A white (flat-field) image: vignetting only, no content."""
    from holo2d.synth import synthesize

    cam = Camera(pitch_x=18.6, rotation=-0.8, offset_x=5.0, offset_y=11.0)
    white = (0.2 + _vignette(cam, (480, 624))).astype(np.float32)
    raw = synthesize("three_planes", camera=cam, shape=(480, 624), seed=2, supersample=2).raw
    cal = calibrate(raw, white=white)
    e = errors(cal.camera, cam)
    assert e["grid"] and e["pitch"] <= 0.02 and e["rotation"] <= 0.05 and e["offset"] <= 0.3, e


def _vignette(cam, shape):
    """A pure vignetting pattern (no content) on the camera's cells."""
    h, w = shape[:2]
    ys, xs = np.mgrid[0:h, 0:w] + 0.5
    t = math.radians(cam.rotation)
    dx, dy = xs - cam.offset_x, ys - cam.offset_y
    gx = (math.cos(t) * dx + math.sin(t) * dy) / cam.pitch_x
    gy = (-math.sin(t) * dx + math.cos(t) * dy) / cam.pitch_y
    rho2 = 4 * ((gx - np.round(gx)) ** 2 + (gy - np.round(gy)) ** 2)
    return 0.7 * np.maximum(0.0, 1 - 0.5 * rho2)


def test_white_image_must_match_the_raw(raw):
    with pytest.raises(InputError, match="white image"):
        calibrate(raw[0], white=np.ones((100, 100), np.float32))


# ------------------------------------------------------------------ command line
def test_cli_json_prints_spec_keys_and_confidence(raw, raw_file, cli, capsys):
    assert cli(["calibrate", raw_file, "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert set(d) == SPEC_KEYS | {"confidence", "lens_types", "lens_types_confidence"}
    assert errors(Camera.from_dict(d), raw[1])["pitch"] <= 0.02


def test_cli_save_camera_round_trips(raw_file, cal, cli, capsys, tmp_path):
    out = tmp_path / "camera.toml"
    assert cli(["calibrate", raw_file, "--save-camera", out]) == 0
    text = capsys.readouterr().out
    assert "pitch" in text and "confidence" in text
    loaded = Camera.load(out)
    # the 16-bit file differs from the float raw by quantisation only
    assert errors(loaded, cal.camera)["pitch"] < 0.01 and loaded.grid == cal.camera.grid
    assert loaded == calibrate(read_image(raw_file)).camera


def test_cli_verbose_logs_the_diagnostics(raw_file, cli, caplog):
    with caplog.at_level("INFO", logger="holo2d"):
        assert cli(["calibrate", raw_file, "--verbose"]) == 0
    assert "calibration diagnostics" in caplog.text


@pytest.mark.parametrize("what", ["photo", "constant", "tiny", "missing", "nan"])
def test_bad_input_is_one_line_and_exit_code_2(what, cli, capsys, tmp_path):
    path = tmp_path / "bad.png"
    if what == "photo":
        from skimage import data
        write_image(path, data.astronaut())
    elif what == "constant":
        write_image(path, np.full((300, 400), 0.4, np.float32))
    elif what == "tiny":
        write_image(path, np.random.default_rng(0).random((20, 24)).astype(np.float32))
    elif what == "nan":
        path = tmp_path / "bad.tif"
        import tifffile
        a = np.random.default_rng(0).random((200, 200)).astype(np.float32)
        a[5, 5] = np.nan
        tifffile.imwrite(path, a)
    assert cli(["calibrate", path, "--json"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("holo2d: error:") and "\n" not in err and "Traceback" not in err


@pytest.mark.parametrize("name", ["camera", "coffee", "brick", "grass", "checkerboard"])
def test_photos_without_a_lens_grid_are_refused(name):
    from skimage import data
    with pytest.raises(InputError, match="no micro-lens grid"):
        calibrate(getattr(data, name)())


def test_constant_and_tiny_arrays_are_refused():
    with pytest.raises(InputError, match="constant"):
        calibrate(np.zeros((200, 300), np.float32))
    with pytest.raises(InputError, match="too small"):
        calibrate(np.random.default_rng(0).random((30, 400)))
    with pytest.raises(InputError, match="gray"):
        calibrate(np.zeros((200, 300, 5), np.float32))


# ------------------------------------------------------------------ lattice algebra
@pytest.mark.parametrize("grid", ["square", "hex"])
def test_canonical_basis_round_trips_camera_parameters(grid):
    rng = np.random.default_rng(7)
    for _ in range(50):
        px, rot = rng.uniform(8, 90), rng.uniform(-40, 40) if grid == "square" else rng.uniform(-29, 29)
        py = px * (math.sqrt(3) / 2 if grid == "hex" else rng.uniform(0.9, 1.1))
        A = _lattice(px, py, rot, grid)
        # any other basis of the same lattice
        U = np.array([[1, int(rng.integers(-2, 3))], [0, 1]]) @ np.array([[1, 0], [int(rng.integers(-2, 3)), 1]])
        A2 = A @ U * rng.choice([-1, 1])
        got = _camera_params(_canonical(A2, grid), grid)
        assert np.allclose(got, (px, py, rot), atol=1e-6), (got, (px, py, rot))


def test_reduce_gives_the_shortest_basis():
    A = _lattice(20.0, 20.0, 10.0, "square") @ np.array([[1, 5], [0, 1]])
    R = _reduce(A)
    assert np.allclose(sorted(np.linalg.norm(R, axis=0)), [20.0, 20.0])


def test_parallel_reciprocal_vector_periods():
    A = _lattice(30.0, 30.0 * math.sqrt(3) / 2, 0.0, "hex")
    g, _ = _parallel(_recip(A), A[:, 0])
    assert math.isclose(1 / np.linalg.norm(g), 15.0)      # half the pitch along a row
    A = _lattice(30.0, 25.0, 0.0, "square")
    g, _ = _parallel(_recip(A), A[:, 1])
    assert math.isclose(1 / np.linalg.norm(g), 25.0)


# ------------------------------------------------------------------ refinement helpers
def test_combine_trusts_the_consistent_feature():
    """Harmonic estimates that agree outweigh ones that scatter (content leakage)."""
    rng = np.random.default_rng(1)
    g = np.array([0.04, 0.001])
    tight = [g * (1 + 2e-5 * rng.standard_normal()) for _ in range(8)]
    loose = [g * (1.004 + 3e-3 * rng.standard_normal()) for _ in range(8)]
    w = [float(n * n) for n in range(1, 9)]
    got, weight, used = _combine([tight, loose], [w, w])
    assert np.linalg.norm(got - g) / np.linalg.norm(g) < 2e-4
    assert used >= 12 and weight > 0
    assert _combine([[], []], [[], []]) is None


def _found(px, py, grid, se=1e-4):
    A = _lattice(px, py, 0.7, grid)
    B = _recip(A)
    return B, [(*_parallel(B, v), 1.0 / se ** 2) for v in _directions(A, grid)]


@pytest.mark.parametrize("grid", ["square", "hex"])
def test_regularise_merges_equal_pitches_and_keeps_measured_ellipses(grid):
    k = math.sqrt(3) / 2 if grid == "hex" else 1.0
    B, found = _found(30.0, 30.0 * k * 1.0002, grid)
    got = _camera_params(_canonical(_recip(_regularise(B, found, grid, [{} for _ in found])), grid), grid)
    assert math.isclose(got[1], got[0] * k, rel_tol=1e-9) and abs(got[0] - 30.0) < 0.01
    assert abs(got[2] - 0.7) < 0.01
    B, found = _found(30.0, 27.0, grid)
    got = _camera_params(_canonical(_recip(_regularise(B, found, grid, [{} for _ in found])), grid), grid)
    assert abs(got[0] - 30.0) < 1e-6 and abs(got[1] - 27.0) < 1e-6


def test_ranked_prefers_the_coarser_of_two_harmonic_lattices():
    def cand(p, evidence, grid="square"):
        return {"A1": _lattice(p, p, 0.0, grid), "b": 1, "grid": grid, "evidence": evidence}
    fine, coarse = cand(12.0, 5.0), cand(24.1, 4.5)
    assert _ranked([fine, coarse])[0] is coarse            # the comb at p also scores at p / 2
    strong = cand(12.0, 7.0)
    assert _ranked([strong, coarse])[0] is strong          # unless the finer one is much stronger
    other = cand(17.0, 4.9)
    assert _ranked([other, cand(24.0, 4.0)])[0]["evidence"] == 4.9   # 24 / 17 is no harmonic


def test_edge_map_sees_steps_across_its_direction_only():
    img = np.full((40, 40), 0.2, np.float32)
    img[:, 20:] = 0.8                                  # a vertical boundary
    across = _edge_map(img, np.array([1.0, 0.0]))
    along = _edge_map(img, np.array([0.0, 1.0]))
    assert across[:, 19:21].min() > 0.5 and along.max() == 0.0


def test_rival_scales_keeps_near_equal_peaks_best_first():
    ts = np.arange(0.6, 2.0, 0.001)
    score = (1.0 + 3.0 * np.exp(-((ts - 1.17) / 0.004) ** 2) + 2.9 * np.exp(-((ts - 1.54) / 0.004) ** 2)
             + 2.0 * np.exp(-((ts - 0.8) / 0.004) ** 2) + 2.95 * np.exp(-((ts - 1.185) / 0.004) ** 2))
    got = [round(float(ts[k]), 2) for k in _rival_scales(ts, score)]
    assert got == [1.17, 1.54]    # 1.185 is within 3 % of the best, 0.8 far below it
    rising = score + np.clip(ts - 1.6, 0.0, None) * 20.0      # 8.0 at the end of the range
    assert [round(float(ts[k]), 2) for k in _rival_scales(ts, rising)] == [1.17, 1.54]


def test_comb_snr_prefers_the_true_period_to_a_rival_its_half_and_its_double():
    """Lines of boundaries every 30 samples (with noise and a weaker comb at 39.5)."""
    rng = np.random.default_rng(0)
    h, w = 420, 540
    yy, xx = np.mgrid[0:h, 0:w] + 0.5
    comb = lambda x, p: np.exp(-(((x + 0.5 * p) % p - 0.5 * p) / 1.2) ** 2)   # noqa: E731
    maps = [comb(xx, 30.0) + 0.6 * comb(xx, 39.5) + 0.3 * rng.standard_normal((h, w)),
            comb(yy, 30.0) + 0.6 * comb(yy, 39.5) + 0.3 * rng.standard_normal((h, w))]
    maps = [m.astype(np.float32) for m in maps]
    units = [np.array([1.0, 0.0]), np.array([0.0, 1.0])]
    snr = {d: _comb_snr(maps, maps, [(u, d) for u in units]) for d in (30.0, 39.5, 15.0, 60.0)}
    assert snr[30.0] > max(snr[39.5], snr[15.0], snr[60.0]), snr


def test_combine_bias_floor_keeps_a_consistent_but_biased_feature_from_dominating():
    """A feature whose harmonics agree with each other but not with the truth (the log intensity)."""
    g = np.array([0.04, 0.0])
    good = [g * (1 + 1e-4 * k) for k in (-1, 1, -1, 1)]          # scatter 1e-4, unbiased
    biased = [g * (1.002 + 1e-6 * k) for k in (-1, 1, -1, 1)]   # scatter 1e-6, biased 2e-3
    w = [1.0, 4.0, 9.0, 16.0]
    plain = _combine([good, biased], [w, w])[0]
    floored = _combine([good, biased], [w, w], [0.0, 5e-4])[0]
    assert abs(plain[0] / g[0] - 1) > 9e-4                          # the biased one dominates
    assert abs(floored[0] / g[0] - 1) < 0.3 * abs(plain[0] / g[0] - 1)


def test_ranked_puts_the_chosen_first_and_the_rest_by_evidence():
    def cand(p, evidence):
        return {"A1": _lattice(p, p, 0.0, "square"), "b": 1, "grid": "square", "evidence": evidence}
    fine, coarse, other = cand(12.0, 5.0), cand(24.1, 4.5), cand(17.0, 4.8)
    assert _ranked([fine, other, coarse]) == [coarse, fine, other]
    assert _ranked([other, fine]) == [fine, other]


def test_calibrate_falls_back_on_the_next_candidate(monkeypatch):
    """Where the refinement of the first candidate finds no lens harmonics, the next is tried."""
    import holo2d.calibrate.pipeline as cal_mod
    from holo2d.synth import synthesize

    s = synthesize("three_planes", camera=Camera(pitch_x=31.3), shape=(750, 980))
    real = cal_mod._refined
    calls = []

    def first_fails(src, cand, lens=True, coarse=False):
        calls.append(cand["family"])
        if len(calls) == 1:
            raise InputError("no lens harmonics (test)")
        return real(src, cand, lens, coarse)

    fake = [(_lattice(13.7, 13.7, 0.0, "square"), "square", 9.0)]
    monkeypatch.setattr(cal_mod, "_refined", first_fails)
    monkeypatch.setattr(cal_mod, "_dominant_lattice", lambda a, f=cal_mod._dominant_lattice: f(a) + fake)
    cal = cal_mod.calibrate(s.raw)           # without the fallback: InputError
    assert calls[0] != calls[1] and cal.diagnostics["tries"] == 2
    # the fake lattice's lens scale is half the grid; its coarser rival (twice it) shows the
    # harmonics it lacks, and is refined once more (a third call)
    assert len(calls) == 3 and cal.diagnostics["family"]["switched_to"][0] == 2.0
    assert abs(cal.camera.pitch_x - 31.3) < 0.02
