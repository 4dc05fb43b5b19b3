"""RPBe, the default all-in-focus method, against synthetic ground truth."""
import functools

import numpy as np
import pytest

import holo2d
from holo2d.aperture import mean_micro_image, radial_gain, radial_profile
from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.preprocess import preprocess
from holo2d.render.dapbe import dapbe
from holo2d.render.projection import project_blend
from holo2d.render.rpbe import (choose_by_consistency, edge_patch_maps, regularise_patch_sizes,
                                rpbe, subpixel_patch_sizes)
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
    # the thesis's DAPBe is a function at the top level, as holo2d.rpbe is
    assert holo2d.dapbe is dapbe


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


@pytest.mark.parametrize("grid", ["hex", "square"])
def test_mean_micro_image_is_the_mean_over_the_micro_images(grid):
    """The compiled row sums against NumPy's float64 mean, RGB and gray (and the same bytes
    for 1 and 3 threads: tests/test_compiled_patches.py)."""
    s, lf = scene("three_planes", grid=grid, aperture=0.8, pitch=22.5, micro_images=(9, 7))
    gray = light_field(lf.image.mean(-1).astype(np.float32), lf.camera)
    want = lf.data.mean(axis=(0, 1), dtype=np.float64).mean(-1)
    np.testing.assert_allclose(mean_micro_image(lf), want, rtol=1e-12)
    np.testing.assert_allclose(mean_micro_image(gray), gray.data.mean(axis=(0, 1), dtype=np.float64),
                               rtol=1e-12)


def test_a_neutral_lens_gain_leaves_the_thesis_kernel_unchanged():
    s, lf = scene("plane", grid="hex", aperture=0.0, pitch=24.0, micro_images=(12, 10))
    plain, wp, vp = project_blend(lf, 6.0, aperture=0.5, return_weights=True,
                                  return_variance=True)
    ones, wo, vo = project_blend(lf, 6.0, aperture=0.5, lens_gain=(np.ones(200), 0.25, 0.3),
                                 return_weights=True, return_variance=True)
    np.testing.assert_array_equal(plain, ones)
    np.testing.assert_array_equal(wp, wo)
    np.testing.assert_allclose(vp, vo, atol=1e-9)
    # a gain of one half everywhere: same image (corrected), half the weight
    half, wh = project_blend(lf, 6.0, aperture=0.5, lens_gain=(np.full(200, 0.5), 0.25, 0.3),
                             return_weights=True)
    np.testing.assert_allclose(half, 2 * plain, rtol=1e-5)
    np.testing.assert_allclose(wh, 0.5 * wp, rtol=1e-6)


def test_edge_maps_and_the_choice_by_consistency():
    pm = np.full((6, 8), 7.0)
    lo, hi, on = edge_patch_maps(pm)
    assert not on.any() and (lo == pm).all() and (hi == pm).all()
    pm[:, 4:] = 10.0
    lo, hi, on = edge_patch_maps(pm)
    assert on[:, 3:5].all() and not on[:, :3].any() and not on[:, 5:].any()
    assert (lo[on] == 7.0).all() and (hi[on] == 10.0).all()
    a = np.zeros((2, 2, 3), np.float32)
    b = np.ones((2, 2, 3), np.float32)
    var_a = np.array([[0.1, 0.2], [0.3, 0.0]])
    var_b = np.array([[0.2, 0.2], [0.1, 0.0]])
    w = np.ones((2, 2))
    out = choose_by_consistency(a, var_a, w, b, var_b, w)
    # lower variance wins, the front surface (b) on ties
    np.testing.assert_array_equal(out[..., 0], [[0, 1], [1, 1]])


def test_rpbe_depth_edges_earn_their_place():
    s, lf = scene("three_planes", grid="square", aperture=0.0, pitch=28.0, micro_images=(18, 14))
    gt = s.gt()
    assert psnr(rpbe(lf), gt) >= psnr(rpbe(lf, edges=False), gt) + 0.5


def test_rpbe_refuses_micro_images_too_small_naming_the_methods_that_can():
    lf = light_field(np.random.default_rng(0).random((60, 60), np.float32), Camera(pitch_x=6))
    with pytest.raises(InputError, match="sspbe|ave"):
        rpbe(lf)


def test_partial_blends_merge_into_the_whole_blend():
    from holo2d.render.rpbe import merge_blends
    s, lf = scene("plane", grid="hex", aperture=0.0, pitch=24.0, micro_images=(12, 10))
    pm = np.full(lf.grid_shape, 6.0)
    pm[:, 6:] = 7.5
    mask = np.zeros(lf.grid_shape, bool)
    mask[3:7, 4:9] = True
    kw = dict(aperture=0.4, return_weights=True, return_variance=True)
    img, w, var = project_blend(lf, pm, **kw)
    m_img, m_var, m_w = merge_blends(project_blend(lf, pm, micro_images=~mask, **kw),
                                     project_blend(lf, pm, micro_images=mask, **kw))
    np.testing.assert_allclose(m_img, img, atol=2e-5)
    np.testing.assert_allclose(m_w, w, rtol=1e-5)
    np.testing.assert_allclose(m_var, var, atol=2e-5)


@pytest.mark.parametrize("grid,gray,gain", [("hex", False, True), ("square", True, False)])
def test_one_pass_depth_edge_choice_is_the_merge_and_choice_of_three_partial_blends(grid, gray, gain):
    """project_blend_edges against merge_blends + choose_by_consistency on three
    project_blend partial blends (float32 in between): the same pixels, except
    where the two variances tie within the float32 partial blends' rounding."""
    from holo2d.aperture import radial_gain
    from holo2d.render.projection import project_blend_edges
    from holo2d.render.rpbe import merge_blends
    s, lf = scene("three_planes", grid=grid, aperture=0.9 if gain else 0.0, pitch=28.0,
                  micro_images=(16, 12))
    if gray:
        lf = light_field(lf.image.mean(-1).astype(np.float32), lf.camera)
    res = rpbe(lf, return_intermediates=True)
    lo, hi, on = edge_patch_maps(res.patch_map)
    assert 0.1 < on.mean() < 0.9
    kw = dict(aperture=0.4, lens_gain=radial_gain(lf) if gain else None)
    parts = [project_blend(lf, pm, micro_images=m, return_weights=True, return_variance=True, **kw)
             for pm, m in ((res.patch_map, ~on), (lo, on), (hi, on))]
    m_lo, m_hi = merge_blends(parts[0], parts[1]), merge_blends(parts[0], parts[2])
    want = choose_by_consistency(m_lo[0], m_lo[1], m_lo[2], m_hi[0], m_hi[1], m_hi[2])
    got = project_blend_edges(lf, res.patch_map, lo, hi, on, **kw)
    assert got.shape == want.shape and got.dtype == np.float32
    diff = np.abs(got - want).reshape(got.shape[:2] + (-1,)).max(-1)
    tie = np.abs(m_lo[1] - m_hi[1]) < 1e-6      # float32 cancellation decides these
    assert (diff[~tie] < 1e-5).all()
    assert (diff > 1e-5).mean() < 1e-3
    for n in (1, 3):                              # and the bytes do not depend on the threads
        from holo2d import threads
        with threads.limited(n):
            np.testing.assert_array_equal(project_blend_edges(lf, res.patch_map, lo, hi, on, **kw), got)


def test_one_pass_depth_edge_choice_in_bands_of_rows_is_the_whole_one():
    from holo2d.render.projection import project_blend_edges
    s, lf = scene("three_planes")
    res = rpbe(lf, return_intermediates=True)
    lo, hi, on = edge_patch_maps(res.patch_map)
    whole = project_blend_edges(lf, res.patch_map, lo, hi, on, aperture=0.4)
    h = whole.shape[0]
    bands = [project_blend_edges(lf, res.patch_map, lo, hi, on, aperture=0.4, rows=(r, min(h, r + 7)))
             for r in range(0, h, 7)]
    np.testing.assert_array_equal(np.concatenate(bands), whole)
    # off the edges it is the plain blend
    none = np.zeros(lf.grid_shape, bool)
    np.testing.assert_array_equal(project_blend_edges(lf, res.patch_map, lo, hi, none, aperture=0.4),
                                  project_blend(lf, res.patch_map, aperture=0.4))


def test_the_method_module_table_matches_the_registry():
    from holo2d import methods
    names = methods.names()
    assert set(names) == set(methods.MODULE_OF)
    for name in names:
        assert methods.REGISTRY[name].func.__module__ == methods.MODULE_OF[name], name


def test_prepare_takes_an_owned_image_without_a_copy():
    from holo2d import api
    s, _ = scene("plane", grid="square", aperture=0.0, pitch=28.0, micro_images=(14, 10))
    image = np.ascontiguousarray(s.raw, np.float32)
    kept = image.copy()
    copied = api.prepare(image, s.camera)
    owned = api.prepare(image, s.camera, owned=True)
    assert not np.shares_memory(copied.image, image) and np.shares_memory(owned.image, image)
    np.testing.assert_array_equal(owned.data, copied.data)
    np.testing.assert_array_equal(api.render(owned).image, api.render(copied).image)
    np.testing.assert_array_equal(image, kept)  # never written into
