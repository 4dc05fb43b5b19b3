"""Calibration: each stage on its own, circular micro-images, the aperture model,
a given pitch as a prior, and the confidence against rival lattices."""
import math

import numpy as np
import pytest

from holo2d.calibrate import calibrate
from holo2d.calibrate.aperture import aperture_model
from holo2d.calibrate.candidates import _fundamental
from holo2d.calibrate.confidence import _ambiguity, _coarser_rival, _family_factor
from holo2d.calibrate.inversion import _neighbour_shift
from holo2d.calibrate.lattice import _camera_params, _coarser, _first_shell, _lattice, _recip, _related
from holo2d.calibrate.offset import _symmetry
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.synth import synthesize

from _calibrate_cases import errors


# ------------------------------------------------------------------ candidate lattices
def test_coarser_lattices_of_a_hexagonal_second_shell():
    """The lattice sqrt(3) finer and turned 30 degrees has the lens grid sqrt(3) above it."""
    fine = _lattice(32 / math.sqrt(3), 16.0, -30.0, "hex")
    (name3, C3, extra3), (name2, C2, extra2) = _coarser(fine, "hex")
    assert np.allclose(_camera_params(C3, "hex"), (32.0, 16 * math.sqrt(3), 0.0), atol=1e-9)
    assert len(extra3) == 3 and np.allclose([1 / np.linalg.norm(g) for g in extra3], 16 * math.sqrt(3))
    assert np.allclose(_camera_params(C2, "hex")[:2], (64 / math.sqrt(3), 32.0))
    (_, S2, _), _ = _coarser(_lattice(20.0, 20.0, 45.0, "square"), "square")
    assert np.allclose(_camera_params(S2, "square"), (20 * math.sqrt(2), 20 * math.sqrt(2), 0.0), atol=1e-9)


def test_related_lattices_have_the_hexagonal_scale_factors():
    A = _lattice(32.0, 16 * math.sqrt(3), 0.0, "hex")
    got = sorted(round(_camera_params(R, "hex")[0] / 32.0, 4) for _, _, R in _related(A, "hex"))
    r3 = math.sqrt(3)
    assert got == sorted(round(f, 4) for f in (r3 / 2, 2 / r3, r3 / 2, 2 / r3, 0.5, 2.0, r3, 1 / r3))


def _spectrum_with(peaks, T=256):
    """A whitened spectrum (fftshifted) of Gaussian noise with peaks of given heights."""
    Lw = np.random.default_rng(0).normal(0.0, 0.5, (T, T)).astype(np.float32)
    c = T // 2
    for g, height in peaks:
        for s in (1, -1):
            Lw[int(round(c + s * g[1] * T)), int(round(c + s * g[0] * T))] = height
    return Lw


@pytest.mark.parametrize("first_shell", [True, False], ids=["first-shell-seen", "no-first-shell"])
def test_fundamental_takes_the_coarser_lattice_only_where_its_peaks_are(first_shell):
    true = _lattice(32.0, 16 * math.sqrt(3), 0.0, "hex")
    fine = _lattice(32 / math.sqrt(3), 16.0, -30.0, "hex")
    B, Bt = _recip(fine), _recip(true)
    second = [B @ np.array(n, float) for n in _first_shell(B)]
    first = [Bt @ np.array(n, float) for n in _first_shell(Bt)]
    peaks = [(g, 9.0) for g in second] + ([(g, 7.0) for g in first] if first_shell else [])
    A, grid, strength, _ = _fundamental(_spectrum_with(peaks), (fine, "hex", 9.0, 16.0))
    px = _camera_params(A, grid)[0]
    assert px == pytest.approx(32.0 if first_shell else 32 / math.sqrt(3), rel=1e-9)


# ------------------------------------------------------------------ circular micro-images
@pytest.fixture(scope="module")
def circular():
    """Hexagonal circular micro-images (radius 0.95 of half the pitch) with dark gaps: the
    disc's first harmonic nearly vanishes, the second shell is the strongest lattice."""
    cam = Camera(pitch_x=32.0, grid="hex", offset_x=9.3, offset_y=20.1, rotation=0.6)
    s = synthesize("three_planes", camera=cam, micro_images=(26, 20), aperture=0.95, seed=8, supersample=2)
    return s, calibrate(s.raw)


def test_circular_hexagonal_micro_images_give_the_lens_grid(circular):
    s, cal = circular
    e = errors(cal.camera, s.camera)
    assert e["grid"] and e["inverted"], cal.camera
    assert e["pitch"] <= 0.02 and e["rotation"] <= 0.05 and e["offset"] <= 0.3, e


def test_aperture_radius_is_detected_on_circular_micro_images(circular):
    s, cal = circular
    assert cal.camera.aperture_radius == pytest.approx(0.95 * 16.0, abs=0.3)
    prof = cal.camera.vignetting
    assert len(prof) == 9 and min(prof) > 0.8 and max(prof) <= 1.0     # no vignetting rendered
    d = cal.to_dict()
    assert d["aperture_radius"] == cal.camera.aperture_radius and len(d["vignetting"]) == 9


def test_aperture_profile_follows_the_vignetting_and_no_gap_gives_none():
    cam = Camera(pitch_x=30.0, offset_x=11.0, offset_y=4.0)
    s = synthesize("random", camera=cam, micro_images=(16, 12), aperture=0.85, vignetting=0.4, seed=1,
                   supersample=2)
    radius, prof, info = aperture_model(s.raw, s.camera)
    assert radius == pytest.approx(0.85 * 15.0, abs=0.3), info
    # the renderer's gain, 1 - 0.4 rho^2 with rho = r / 15, relative to the centre
    expect = [1 - 0.4 * (rho * radius / 15.0) ** 2 for rho in np.linspace(0, 1, 9)]
    assert np.allclose(prof[:-1], expect[:-1], atol=0.05), (prof, expect)
    flat = synthesize("random", camera=cam, micro_images=(16, 12), vignetting=0.4, seed=1, supersample=2)
    assert aperture_model(flat.raw, flat.camera)[:2] == (None, ())


# ------------------------------------------------------------------ a given pitch is a prior
def test_a_given_pitch_holds_and_the_rest_is_detected():
    cam = Camera(pitch_x=29.4, inverted=True, rotation=1.2, offset_x=8.2, offset_y=21.7)
    s = synthesize("three_planes", camera=cam, micro_images=(22, 16), seed=4, supersample=2)
    cal = calibrate(s.raw, given={"pitch": 29.4})
    assert cal.camera.pitch_x == 29.4 and cal.camera.pitch_y == 29.4
    e = errors(cal.camera, s.camera)
    assert e["inverted"] and e["grid"] and e["rotation"] <= 0.05 and e["offset"] <= 0.3, e
    assert cal.diagnostics["given"] == ["pitch_x"] and "pitch_y" not in cal.diagnostics["detected"]
    assert {"offset_x", "rotation", "grid", "inverted"} <= set(cal.diagnostics["detected"])
    held = calibrate(s.raw, given={"pitch": 29.4, "rotation": 0.0, "inverted": False})
    assert held.camera.rotation == 0.0 and not held.camera.inverted


def test_a_given_prior_is_checked():
    img = np.zeros((100, 100), np.float32)
    with pytest.raises(InputError, match="unknown camera keys"):
        calibrate(img, given={"pich": 3})
    with pytest.raises(InputError, match="offset_y"):
        calibrate(img, given={"pitch": 10, "offset_x": 3.0})


# ------------------------------------------------------------------ offset and inversion
def test_symmetry_finds_the_axis_of_a_comb():
    w = 400
    x = np.arange(w) + 0.5
    axis, p = 7.3, 20.0
    comb = np.exp(-(((x - axis + p / 2) % p - p / 2) / 1.5) ** 2)
    F = np.tile(comb, (60, 1)).astype(np.float32)
    F = (F - F.mean()) * np.hanning(w)[None, :].astype(np.float32)
    theta, q = _symmetry(F, np.array([1 / p, 0.0]), 6)
    assert abs((theta * p - axis + p / 2) % p - p / 2) < 0.05, theta * p      # on the peaks
    assert q > 1.0


@pytest.mark.parametrize("inverted", [False, True])
def test_neighbour_shift_sign_is_the_inversion(inverted):
    cam = Camera(pitch_x=24.0, inverted=inverted)
    s = synthesize("plane", camera=cam, micro_images=(14, 11), seed=2, supersample=2, patch_size=6.0)
    shifts = _neighbour_shift(s.raw, s.camera)
    assert all((sft > 0) == inverted for sft, _ in shifts), shifts
    assert all(abs(abs(sft) - 6.0) < 1.5 for sft, _ in shifts), shifts


# ------------------------------------------------------------------ confidence against rivals
def _family(support, rivals):
    return {"support": support, "rivals": [(f, t, None, s, 1.0, d, h) for f, t, s, d, h in rivals]}


def test_family_factor_needs_a_margin_over_the_deciding_rivals():
    r3 = math.sqrt(3)
    clear = _family(120.0, [(r3, 30.0, 1.0, True, True), (0.5, 0.0, 900.0, False, False)])
    assert _family_factor(clear) == 1.0 and _ambiguity(clear) is None    # a finer sub-lattice shows it all
    close = _family(20.0, [(r3 / 2, 30.0, 15.0, True, False)])
    assert _family_factor(close) < 0.2 and _ambiguity(close)[0] == r3 / 2
    assert _coarser_rival(close) is None
    coarser = _family(20.0, [(r3, 30.0, 15.0, True, True)])
    assert _coarser_rival(coarser)[0] == r3 and _ambiguity(coarser) is None
    too_coarse = _family(1.5, [(0.5, 0.0, 40.0, False, False)])             # odd harmonics missing
    assert _family_factor(too_coarse) == 0.05


def test_an_ambiguous_grid_is_one_line_naming_both_and_the_options(circular, monkeypatch):
    import holo2d.calibrate.pipeline as pipeline
    s, cal = circular
    real = pipeline._rivals

    def with_a_close_rival(lines, ell_w, B, grid):
        fam = real(lines, ell_w, B, grid)
        f, t, R, _, ar, _, _ = next(r for r in fam["rivals"] if r[0] == math.sqrt(3) / 2 and r[1] == 30.0)
        fam["rivals"].append((f, t, R, 0.8 * fam["support"], ar, True, False))
        return fam

    monkeypatch.setattr(pipeline, "_rivals", with_a_close_rival)
    with pytest.raises(InputError) as exc:
        calibrate(s.raw)
    msg = str(exc.value)
    assert "\n" not in msg and "ambiguous" in msg and "--pitch 32.0" in msg and "--grid hex" in msg
    assert "27.71" in msg                                      # the rival, sqrt(3) / 2 of the pitch, turned


# ------------------------------------------------------------------ command lines
@pytest.fixture(scope="module")
def circular_file(circular, tmp_path_factory):
    from holo2d.io import write_image
    path = tmp_path_factory.mktemp("circ") / "raw.png"
    write_image(path, circular[0].raw, bits=16)
    return path


def test_calibrate_saves_the_aperture_model_and_takes_a_prior(circular, circular_file, cli, capsys, tmp_path):
    out = tmp_path / "cam.toml"
    assert cli(["calibrate", circular_file, "--save-camera", out]) == 0
    assert "radius" in capsys.readouterr().out
    cam = Camera.load(out)
    assert cam.aperture_radius == pytest.approx(15.2, abs=0.3) and len(cam.vignetting) == 9
    assert cli(["calibrate", circular_file, "--json", "--pitch", 32.0, "--upright"]) == 0
    import json
    d = json.loads(capsys.readouterr().out)
    assert d["pitch_x"] == 32.0 and d["grid"] == "hex" and d["inverted"] is False
    assert errors(Camera.from_dict(d), circular[0].camera)["offset"] <= 0.3


def test_extract_with_a_pitch_alone_detects_offset_and_rotation(circular, circular_file, cli, tmp_path, caplog):
    """--pitch is a prior: the offset is not reset to pitch / 2 nor the rotation to 0."""
    with caplog.at_level("INFO", logger="holo2d"):
        assert cli(["extract", circular_file, "-o", tmp_path / "o.png", "--pitch", 32.0, "--grid", "hex",
                    "--save-camera", tmp_path / "cam.toml", "--height", 60, "-v"]) == 0
    cam = Camera.load(tmp_path / "cam.toml")
    e = errors(cam, circular[0].camera)
    assert cam.pitch_x == 32.0 and e["offset"] <= 0.3 and e["rotation"] <= 0.05, e
    assert cam.aperture_radius == pytest.approx(15.2, abs=0.3)
    assert "camera given: grid, pitch_x; detected: offset_x, offset_y, rotation, inverted" in caplog.text


def test_centres_off_the_discs_are_moved_onto_them(circular):
    """A centre half a boundary period off along one direction (the boundary rings of the
    discs are symmetric there too) shows no dark gap; the discs' own centre does."""
    from holo2d.calibrate.pipeline import _on_the_discs
    s, _ = circular
    A = _lattice(s.camera.pitch_x, s.camera.pitch_y, s.camera.rotation, "hex")
    d = A @ np.array([1 / 3, -1 / 6])                          # a quarter pitch along the rows
    off = s.camera.replace(offset_x=s.camera.offset_x + d[0], offset_y=s.camera.offset_y + d[1])
    assert aperture_model(s.raw, off)[0] is None
    moved, (radius, _, info) = _on_the_discs(s.raw, off)
    assert info["moved_onto_the_discs"] and errors(moved, s.camera)["offset"] <= 0.3
    assert radius == pytest.approx(15.2, abs=0.3)
    assert _on_the_discs(s.raw, off, moveable=False)[0] is off
