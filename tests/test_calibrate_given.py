"""Calibration with given geometry: used as given, never re-detected; the offset of a given
lattice is one fit over the whole image; a contradicted pitch is warned about and still used.

The scene: a square grid of pitch 33 with 30 x 22 micro-images centred at 16.5 + 33 k, on a
slanted surface (the patch size, hence the content repeat, changes across the image), so that
an offset read on content correlation moves while the lens boundaries do not."""

import pytest

from holo2d.calibrate.exact import centre_error
from holo2d.calibrate import calibrate
from holo2d.calibrate.fit import fit_lattice
from holo2d.camera import Camera
from holo2d.synth import synthesize

PITCH, COLS, ROWS = 33.0, 30, 22




@pytest.fixture(scope="module", params=[False, True], ids=["upright", "inverted"])
def slant(request):
    cam = Camera(pitch_x=PITCH, offset_x=PITCH / 2, offset_y=PITCH / 2, inverted=request.param)
    s = synthesize("slanted", camera=cam, shape=(int(ROWS * PITCH), int(COLS * PITCH)), supersample=2,
                   seed=4, m_range=(5.0, 15.0), noise=0.01)
    return s.raw, cam


def test_a_given_pitch_keeps_every_centre_and_every_column(slant):
    raw, true = slant
    cal = calibrate(raw, given={"pitch": PITCH})
    cam = cal.camera
    assert cam.pitch_x == cam.pitch_y == PITCH
    assert centre_error(cam, true, raw.shape[:2]) <= 0.15
    assert cal.diagnostics["micro_images"] == [COLS, ROWS]
    assert cam.inverted == true.inverted


def test_from_the_raw_alone_every_centre_and_every_column(slant):
    raw, true = slant
    cal = calibrate(raw)
    assert centre_error(cal.camera, true, raw.shape[:2]) <= 0.15
    assert cal.diagnostics["micro_images"] == [COLS, ROWS]


def test_a_given_lattice_is_not_re_detected_and_the_offset_is_one_fit(slant):
    raw, true = slant
    cal = calibrate(raw, given={"pitch": PITCH, "grid": "square", "rotation": 0.0, "inverted": true.inverted})
    d = cal.diagnostics
    cam = cal.camera
    assert (cam.pitch_x, cam.pitch_y, cam.rotation, cam.grid) == (PITCH, PITCH, 0.0, "square")
    assert d["offset_from"] == "lattice fit" and "dominant" not in d and "refine" not in d
    assert d["detected"] == ["offset_x", "offset_y", "aperture_radius", "vignetting"]
    assert centre_error(cam, true, raw.shape[:2]) <= 0.25
    assert d["micro_images"] == [COLS, ROWS]
    assert cal.confidence >= 0.9 and "contradicted" not in d


def test_the_whole_geometry_given_detects_nothing_of_it(slant):
    raw, true = slant
    given = {"pitch": PITCH, "grid": "square", "rotation": 0.0, "offset_x": 16.5, "offset_y": 16.5,
             "inverted": true.inverted}
    cal = calibrate(raw, given=given)
    assert cal.diagnostics["offset_from"] == "given"
    assert centre_error(cal.camera, true, raw.shape[:2]) < 1e-9


def test_a_contradicted_pitch_is_reported_and_still_used(slant):
    raw, true = slant
    cal = calibrate(raw, given={"pitch": PITCH * 1.05, "grid": "square", "rotation": 0.0})
    bad = cal.diagnostics["contradicted"]
    assert cal.camera.pitch_x == PITCH * 1.05
    assert bad["pitch_x"] == pytest.approx(PITCH * 1.05, abs=1e-3)
    assert bad["measured"] == pytest.approx(PITCH, abs=0.05)
    assert cal.confidence < 0.9


def test_fit_lattice_finds_the_centre_on_circular_hexagonal_micro_images():
    """Discs with dark gaps (the spectrum changes sign between shells): the half-lattice and
    vertex points are told from the centre by the signs known at the first shell."""
    true = Camera(pitch_x=32.0, grid="hex", offset_x=13.7, offset_y=9.2, inverted=True)
    s = synthesize("three_planes", camera=true, shape=(420, 640), supersample=1, seed=2,
                   aperture=0.92, vignetting=0.2, noise=0.01)
    r = fit_lattice(s.raw, 32.0, true.pitch_y, 0.0, "hex", lattice="held")
    got = true.replace(offset_x=r["offset"][0], offset_y=r["offset"][1])
    # a wrong symmetry point (half-lattice, vertex) is 8 px or more off; on 20 x 17 micro-images
    # the fit's offset is good to about 0.3 px (0.03 px on 40 x 31 of them)
    assert centre_error(got, true, s.raw.shape[:2]) <= 0.35
    assert r["coherence"] > 0.5 and r["sign_margin"] > 0.5


def test_extract_honours_rotation_0_and_detects_nothing_of_a_whole_geometry(slant, cli, tmp_path, caplog):
    raw, true = slant
    from holo2d.io import write_image
    path = tmp_path / "raw.png"
    write_image(path, raw)
    with caplog.at_level("INFO", logger="holo2d"):
        assert cli(["extract", path, "-o", tmp_path / "o.png", "--pitch", PITCH, "--grid", "square",
                    "--rotation", 0, "--offset", "16.5,16.5", "--inverted" if true.inverted else "--upright",
                    "--save-camera", tmp_path / "cam.toml", "--height", 40, "-v"]) == 0
    assert "detected: nothing" in caplog.text and "rotation 0.0" in caplog.text
    assert "calibration" not in caplog.text and "detected camera" not in caplog.text
    cam = Camera.load(tmp_path / "cam.toml")
    assert (cam.pitch_x, cam.rotation, cam.offset_x, cam.offset_y) == (PITCH, 0.0, 16.5, 16.5)
