"""DAPBe after automatic calibration vs DAPBe with the true geometry: at most 0.3 dB apart."""
import pytest

import holo2d
from holo2d.calibrate import calibrate
from holo2d.camera import Camera
from holo2d.synth import synthesize

from _calibrate_cases import dapbe_psnr, on_true_origin


@pytest.mark.parametrize("camera", [Camera(pitch_x=36.0, inverted=True),
                                    Camera(pitch_x=35.3, rotation=0.8),
                                    Camera(pitch_x=40.6, inverted=True, rotation=-1.5),
                                    Camera(pitch_x=33.7, grid="hex", inverted=True, rotation=0.9)],
                         ids=["36-inverted", "35.3-rotated", "40.6-inverted-rotated", "33.7-hex-inverted-rotated"])
def test_dapbe_after_calibration_within_0_3_db(camera):
    s = synthesize("three_planes", camera=camera, micro_images=(20, 15))
    detected = calibrate(s.raw).camera
    assert detected.inverted == camera.inverted and detected.grid == camera.grid
    with_true, with_detected = dapbe_psnr(s, [s.camera, on_true_origin(detected, s.camera)])
    assert with_detected >= with_true - 0.3, (with_true, with_detected)


def test_extract_without_geometry_uses_calibration(tmp_path, cli, capsys):
    s = synthesize("three_planes", camera=Camera(pitch_x=36.0, inverted=True), micro_images=(20, 15))
    holo2d.write_image(tmp_path / "raw.png", s.raw, bits=16)
    assert cli(["extract", tmp_path / "raw.png", "-o", tmp_path / "o.png", "--height", 120,
                "--save-camera", tmp_path / "cam.toml", "-q"]) == 0
    cam = Camera.load(tmp_path / "cam.toml")
    assert abs(cam.pitch_x - 36.0) < 0.05 and cam.inverted
    assert holo2d.read_image(tmp_path / "o.png").shape[0] == 120


@pytest.mark.parametrize("m", [5.0, 7.0, 9.0])
@pytest.mark.parametrize("inverted", [False, True], ids=["upright", "inverted"])
def test_a_wrong_detection_is_never_silent(m, inverted, caplog):
    """On a raw of only 12 x 9 micro-images of one plane the detection can fail; then it says so.

    Either the grid is right (pitch within 0.05 px, inversion right), or the
    detection is refused (InputError), or ``extract`` warns that it is uncertain.
    """
    import logging

    from holo2d.api import UNCERTAIN, detect_camera
    from holo2d.errors import InputError
    s = synthesize("plane", camera=Camera(pitch_x=36.0, inverted=inverted), micro_images=(12, 9),
                   patch_size=m, seed=0, supersample=2)
    try:
        cal = calibrate(s.raw)
    except InputError:
        return
    right = abs(cal.camera.pitch_x - 36.0) <= 0.05 and cal.camera.inverted == inverted
    with caplog.at_level(logging.WARNING, logger="holo2d"):
        detect_camera(s.raw)
    warned = any("the detected micro-lens grid is uncertain" in r.getMessage() for r in caplog.records)
    assert warned == (cal.confidence < UNCERTAIN)
    assert right or warned, (cal.camera, cal.confidence)
