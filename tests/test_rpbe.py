"""RPBe, the default all-in-focus method (issue 15), against synthetic ground truth."""
import functools
import types

import numpy as np
import pytest

import holo2d
from holo2d.aperture import mean_micro_image, radial_gain, radial_profile
from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.preprocess import preprocess
from holo2d.render.dapbe import dapbe
from holo2d.render.projection import nearest_micro_image, output_grid, project_blend
from holo2d.render.rpbe import (edge_candidates, regularise_patch_sizes, rpbe,
                                subpixel_patch_sizes)
from holo2d.synth import synthesize


def psnr(a, b, border=3):
    a = np.asarray(a, np.float64)[border:-border, border:-border]
    b = np.asarray(b, np.float64)[border:-border, border:-border]
    return 10 * np.log10(1.0 / np.mean((a - b) ** 2))


@functools.lru_cache(maxsize=None)
def scene(name, grid="hex", inverted=False, aperture=0.9, micro_images=(20, 16), pitch=24.0,
          **opts):
    cam = Camera(pitch_x=pitch, grid=grid, inverted=inverted)
    s = synthesize(name, camera=cam, micro_images=micro_images, seed=11,
                   aperture=aperture, **dict(opts))
    lf = light_field(preprocess(s.raw, s.camera), s.camera)
    return s, lf


@pytest.mark.parametrize("inverted", [False, True])
def test_rpbe_beats_dapbe_on_circular_hex_micro_images(inverted):
    s, lf = scene("three_planes", inverted=inverted)
    gt = s.gt()
    res = rpbe(lf, return_intermediates=True)
    gain = psnr(res.image, gt) - psnr(dapbe(lf), gt)
    assert gain >= 2.0, gain
    # the patch sizes are right to a fraction of a sample where one layer fills the centre
    true = s.patch_map()
    assert np.median(np.abs(res.patch_map - true)) < 0.35


def test_rpbe_on_square_multi_depth_and_a_single_plane():
    s, lf = scene("three_planes", grid="square", aperture=0.0, pitch=28.0, micro_images=(18, 14))
    gt = s.gt()
    assert psnr(rpbe(lf), gt) >= psnr(dapbe(lf), gt) + 1.0
    s, lf = scene("plane", grid="square", aperture=0.0, pitch=28.0, micro_images=(14, 10))
    gt = s.gt()
    assert psnr(rpbe(lf), gt) >= psnr(dapbe(lf), gt) - 0.2


def test_rpbe_is_the_default_everywhere():
    assert holo2d.methods.DEFAULT == "rpbe"
    s, lf = scene("plane", grid="square", aperture=0.0, pitch=28.0, micro_images=(14, 10))
    img = holo2d.extract(s.raw, s.camera, height=None, fit="none")
    np.testing.assert_array_equal(img, rpbe(light_field(preprocess(s.raw, s.camera), s.camera)))
    # the thesis's DAPBe keeps its module and its function
    import holo2d.dapbe as m
    assert isinstance(m, types.ModuleType) and m.dapbe is dapbe
    assert holo2d.dapbe is m


def test_subpixel_peak_is_the_parabola_vertex():
    q0 = 5.3
    qs = np.arange(12.0)
    theta = np.exp(-0.5 * ((qs - q0) / 1.5) ** 2)[None, None, :]
    q, conf, ok = subpixel_patch_sizes(theta)
    assert ok[0, 0] and abs(q[0, 0] - q0) < 0.05
    assert conf[0, 0] > 0.5
    # a slope (maximum at the end of the range) is no peak
    _, _, ok = subpixel_patch_sizes(qs[None, None, :])
    assert not ok[0, 0]


def test_regularise_fills_unreliable_and_keeps_depth_edges():
    q = np.where(np.arange(8)[None, :] < 4, 6.0, 11.0) * np.ones((6, 1))
    conf = np.full(q.shape, 0.5)
    ok = np.ones(q.shape, bool)
    noisy = q.copy()
    noisy[2, 1] = 13.0          # an outlier inside the far layer
    conf[4, 6] = 0.0            # an unreliable micro-image (flat) inside the near one
    noisy[4, 6] = 2.0
    out, reliable = regularise_patch_sizes(noisy, conf, ok)
    np.testing.assert_allclose(out, q)
    assert not reliable[4, 6] and reliable[2, 1]


def test_radial_gain_from_the_raw_finds_the_dark_gaps():
    s, lf = scene("plane", grid="hex", aperture=0.75, pitch=24.0, micro_images=(16, 12),
                  vignetting=0.4)
    g, step, gmin = radial_gain(lf)
    r = np.arange(g.size) * step
    radius = 0.75 * 12
    assert np.all(g[r < 0.5 * radius] > 0.85)
    assert np.all(g[r > radius + 1.5] < gmin)
    assert np.all(np.diff(g) <= 1e-12)             # a lens darkens outwards only
    prof = radial_profile(mean_micro_image(lf), step)
    assert np.nanmax(prof) > 0
    # a camera with an aperture model is used as it is
    cam = s.camera.replace(aperture_radius=radius, vignetting=(1.0, 0.5))
    g2, _, _ = radial_gain(light_field(preprocess(s.raw, cam), cam))
    np.testing.assert_allclose(g2, cam.aperture_gain(np.arange(g2.size) * step, 0.0))


def test_lens_gain_and_reference_leave_the_thesis_kernel_unchanged_when_neutral():
    s, lf = scene("plane", grid="hex", aperture=0.0, pitch=24.0, micro_images=(12, 10))
    plain = project_blend(lf, 6.0, aperture=0.5)
    ones = project_blend(lf, 6.0, aperture=0.5, lens_gain=(np.ones(200), 0.25, 0.3))
    np.testing.assert_array_equal(plain, ones)
    wide = project_blend(lf, 6.0, aperture=0.5, reference=plain, tau=1e6)
    np.testing.assert_allclose(wide, plain, atol=1e-6)
    with pytest.raises(InputError):
        project_blend(lf, 6.0, reference=plain)          # no tau


def test_nearest_micro_image_matches_brute_force():
    for cam in (Camera(pitch_x=13.3, grid="hex", rotation=1.5), Camera(pitch_x=11.7, pitch_y=12.2)):
        lf = light_field(np.zeros((140, 170), np.float32), cam)
        shape = (57, 71)
        idx = nearest_micro_image(lf, shape)
        xs, ys = output_grid(lf, shape)
        X, Y = np.meshgrid(xs, ys)
        c = lf.centres.reshape(-1, 2)
        d = (c[None, None, :, 0] - X[..., None]) ** 2 + (c[None, None, :, 1] - Y[..., None]) ** 2
        np.testing.assert_array_equal(idx, d.argmin(axis=-1))


def test_edge_candidates_only_near_depth_steps():
    s, lf = scene("plane", grid="square", aperture=0.0, pitch=28.0, micro_images=(14, 10))
    pm = np.full(lf.grid_shape, 7.0)
    lo, hi = edge_candidates(lf, pm, (60, 84))
    assert np.isnan(lo).all()
    pm[:, 7:] = 10.0
    lo, hi = edge_candidates(lf, pm, (60, 84))
    at = ~np.isnan(lo)
    assert at.any() and not at[:, :25].any()
    assert set(np.unique(lo[at])) == {7.0} and set(np.unique(hi[at])) == {10.0}


def test_rpbe_refuses_micro_images_too_small_naming_the_methods_that_can():
    lf = light_field(np.random.default_rng(0).random((60, 60), np.float32), Camera(pitch_x=6))
    with pytest.raises(InputError, match="sspbe|ave"):
        rpbe(lf)
