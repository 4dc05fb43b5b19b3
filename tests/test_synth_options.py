"""Options of the synthetic camera: grids, apertures, vignetting, defocus, noise, Bayer."""
import numpy as np
import pytest

from holo2d.camera import Camera
from holo2d.synth import BAYER_PATTERN, Layer, Scene, default_shape, render_raw, synthesize


def flat_scene(value=0.5, m=8.0, channels=1):
    shape = (500, 500) if channels == 1 else (500, 500, channels)
    tex = np.full(shape, value, np.float32)
    return Scene((Layer(tex, m, origin=(-50, -50)),), "flat")


@pytest.mark.parametrize("camera", [
    Camera(pitch_x=36, grid="hex"),
    Camera(pitch_x=36, rotation=6.0, offset_x=25.3, offset_y=31.1),
    Camera(pitch_x=34.6, grid="hex", rotation=-4.0, inverted=True),
    Camera(pitch_x=38.0, pitch_y=33.0, rotation=2.5),
], ids=["hex", "rotated", "hex-rotated-fractional", "elliptical-rotated"])
def test_grids_place_micro_images_at_camera_centres(camera):
    """Circular micro-images (aperture) of a flat scene are centred where the camera says."""
    shape = default_shape(camera, (5, 5))
    raw = render_raw(flat_scene(1.0), camera, shape, supersample=8, aperture=0.7)
    centres = camera.centres(shape).reshape(-1, 2)
    assert len(centres) >= 9
    r = 0.45 * min(camera.pitch_x, camera.pitch_y)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]] + 0.5
    for cx, cy in centres:
        win = (np.abs(xx - cx) < r) & (np.abs(yy - cy) < r)
        w = raw * win
        got = ((w * xx).sum() / w.sum(), (w * yy).sum() / w.sum())
        np.testing.assert_allclose(got, (cx, cy), atol=0.02)
    # and the lit area is the ellipse of the aperture
    ax = 0.7 * camera.pitch_x / 2
    ay = 0.7 * (camera.pitch_y / np.sqrt(3) if camera.grid == "hex" else camera.pitch_y / 2)
    cx, cy = centres[len(centres) // 2]
    win = (np.abs(xx - cx) < r) & (np.abs(yy - cy) < r)
    assert abs(raw[win].sum() - np.pi * ax * ay) / (np.pi * ax * ay) < 0.01


def test_vignetting_and_aperture_profile():
    cam = Camera(pitch_x=36)
    shape = (108, 108)
    clean = render_raw(flat_scene(0.8), cam, shape, supersample=8)
    vig = render_raw(flat_scene(0.8), cam, shape, supersample=8, vignetting=0.6, aperture=0.9)
    np.testing.assert_allclose(clean, 0.8, atol=1e-6)
    yy, xx = np.mgrid[0:108, 0:108] + 0.5
    gx = (xx % 36 - 18) / 18
    gy = (yy % 36 - 18) / 18
    rho2 = gx ** 2 + gy ** 2
    inside = rho2 < 0.85 ** 2
    np.testing.assert_allclose(vig[inside], 0.8 * (1 - 0.6 * rho2[inside]), atol=0.01)
    assert np.all(vig[rho2 > 0.95 ** 2] == 0)


def test_defocus_blurs_away_from_focus():
    cam = Camera(pitch_x=36)
    sharp = synthesize("plane", camera=cam, patch_size=8)
    same = synthesize("plane", camera=cam, patch_size=8, defocus=0.5, focus=8)
    np.testing.assert_array_equal(same.raw, sharp.raw)
    blurred = synthesize("plane", camera=cam, patch_size=8, defocus=0.5, focus=12)

    def energy(a):
        return float(np.mean(np.abs(np.diff(a, axis=1))))

    assert energy(blurred.raw) < 0.8 * energy(sharp.raw)
    # the ground truth stays all-in-focus
    np.testing.assert_array_equal(blurred.gt(), sharp.gt())
    assert blurred.metadata["render"]["focus"] == 12


@pytest.mark.parametrize("noise,poisson,value", [(0.02, None, 0.5), (0.0, 800.0, 0.4), (0.01, 2000.0, 0.6)])
def test_noise_has_the_requested_variance(noise, poisson, value):
    cam = Camera(pitch_x=36)
    shape = (360, 360)
    scene = flat_scene(value)
    clean = render_raw(scene, cam, shape)
    noisy = render_raw(scene, cam, shape, noise=noise, poisson=poisson, rng=7)
    want = noise ** 2 + (value / poisson if poisson else 0.0)
    got = float(np.var(noisy.astype(np.float64) - clean))
    assert abs(got - want) / want < 0.05
    assert abs(float(np.mean(noisy - clean))) < 3 * np.sqrt(want / noisy.size) + 1e-4


def test_bayer_mosaic_samples_the_right_channel():
    rgb = synthesize("three_planes")
    mosaic = synthesize("three_planes", bayer=True)
    assert mosaic.raw.shape == rgb.raw.shape[:2]
    assert BAYER_PATTERN == "RGGB" and mosaic.metadata["bayer_pattern"] == "RGGB"
    r = rgb.raw
    np.testing.assert_array_equal(mosaic.raw[0::2, 0::2], r[0::2, 0::2, 0])
    np.testing.assert_array_equal(mosaic.raw[0::2, 1::2], r[0::2, 1::2, 1])
    np.testing.assert_array_equal(mosaic.raw[1::2, 0::2], r[1::2, 0::2, 1])
    np.testing.assert_array_equal(mosaic.raw[1::2, 1::2], r[1::2, 1::2, 2])
    assert mosaic.gt().shape == rgb.gt().shape  # the GT stays RGB


def test_same_seed_same_bytes():
    kw = dict(noise=0.01, poisson=500.0, bayer=True)
    a = synthesize("random", seed=11, **kw)
    b = synthesize("random", seed=11, **kw)
    c = synthesize("random", seed=12, **kw)
    assert a.raw.tobytes() == b.raw.tobytes()
    assert a.gt().tobytes() == b.gt().tobytes()
    assert a.raw.tobytes() != c.raw.tobytes()
    n1 = synthesize("plane", seed=1, noise=0.01)
    n2 = synthesize("plane", seed=2, noise=0.01)
    assert n1.raw.tobytes() != n2.raw.tobytes()


def test_raw_bytes_do_not_depend_on_the_thread_count():
    """SPEC §6 for the simulator: the render kernel is compiled without fast-math (no
    reassociation, no contraction), and each sensor row is summed by one thread."""
    import numba
    from holo2d.camera import Camera
    cam = Camera(pitch_x=21.5, grid="hex", rotation=0.7)
    before = numba.get_num_threads()
    try:
        raws = []
        for n in (1, min(2, numba.config.NUMBA_NUM_THREADS)):
            numba.set_num_threads(n)
            raws.append(synthesize("three_planes", camera=cam, seed=3, aperture=0.9,
                                   vignetting=0.3).raw.tobytes())
    finally:
        numba.set_num_threads(before)
    assert raws[0] == raws[1]


def test_gray_scenes():
    s = synthesize("periodic", gray=True)
    assert s.raw.ndim == 2 and s.gt().ndim == 2
    assert s.raw.std() > 0.05


def test_metadata_records_every_option():
    s = synthesize("slanted", camera=Camera(pitch_x=36, inverted=True), seed=4, noise=0.01,
                   vignetting=0.2, border=6, gray=True)
    m = s.metadata
    assert m["scene"] == "slanted" and m["seed"] == 4 and m["border"] == 6
    assert m["render"]["noise"] == 0.01 and m["render"]["vignetting"] == 0.2
    assert m["scene_options"] == {"gray": True}
    assert m["camera"] == s.camera.to_dict() and m["camera"]["inverted"] is True
    assert m["grid_shape"] == list(s.patch_map().shape)
    import json
    json.dumps(m)  # JSON-able
