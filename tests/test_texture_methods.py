"""AVe, VSBe, SSPe, SSPBe on hand-made light fields (exact values)."""
import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from _reference import project_blend_reference
from holo2d.render.projection import project_blend
from holo2d.render.texture import _upsample_bicubic, ave, focal_stack, patch_samples, sspbe, sspe, vsbe


def _raw(shape=(45, 60, 3), seed=0):
    return np.random.default_rng(seed).random(shape).astype(np.float32)


@pytest.mark.parametrize("pov", [(0, 0), (2, -1), (-3, 3)])
def test_ave_is_exact_raw_sample(pov):
    img = _raw()
    cam = Camera(pitch_x=15)
    out = ave(light_field(img, cam), pov=pov)
    assert out.shape == (3, 4, 3)
    for l in range(3):
        for k in range(4):
            # centre sample of micro-image (k, l) is pixel 15k + 7; PoV adds (u, v)
            np.testing.assert_array_equal(out[l, k], img[15 * l + 7 + pov[1], 15 * k + 7 + pov[0]])


def test_ave_inverted_reads_mirrored_pov():
    img = _raw()
    out = ave(light_field(img, Camera(pitch_x=15, inverted=True)), pov=(2, 1))
    np.testing.assert_array_equal(out[1, 2], img[15 + 7 - 1, 30 + 7 - 2])


def test_vsbe_drift_zero_is_mean_of_upsampled_views():
    img = _raw((60, 60))
    lf = light_field(img, Camera(pitch_x=12))
    out = vsbe(lf, views=3, drift=0)
    views = [_upsample_bicubic(ave(lf, pov=(dx, dy))[..., None].astype(np.float64), 3)[..., 0]
             for dy in (-1, 0, 1) for dx in (-1, 0, 1)]
    np.testing.assert_allclose(out, np.clip(np.mean(views, axis=0), 0, 1), atol=1e-6)
    assert out.shape == (15, 15)


def test_vsbe_drift_moves_views_by_eq5():
    img = _raw((60, 60))
    lf = light_field(img, Camera(pitch_x=12))
    a = vsbe(lf, views=2, drift=2)
    b = vsbe(lf, views=2, drift=0)
    assert a.shape == b.shape and not np.allclose(a, b)


def test_sspe_tiles_centre_patches():
    img = _raw((45, 60))
    lf = light_field(img, Camera(pitch_x=15))
    out = sspe(lf, patch=5)
    assert out.shape == (15, 20)
    # tile (k=2, l=1) is pixels 15k+5..15k+9 x 15l+5..15l+9
    np.testing.assert_array_equal(out[5:10, 10:15], img[20:25, 35:40])


def test_sspe_inverted_patches_are_flipped():
    img = _raw((45, 60))
    up = sspe(light_field(img, Camera(pitch_x=15)), patch=5)
    inv = sspe(light_field(img, Camera(pitch_x=15, inverted=True)), patch=5)
    np.testing.assert_array_equal(inv[5:10, 10:15], up[5:10, 10:15][::-1, ::-1])


def test_patch_even_size_interpolates_half_sample():
    yy, xx = np.mgrid[0:45, 0:60].astype(np.float32)
    ramp = (xx + 0.5) / 100
    p = patch_samples(light_field(ramp, Camera(pitch_x=15)), 4)
    # centre 7.5 -> samples at 6, 7, 8, 9 (index space) = x 6.5..9.5 shifted by -0.5
    np.testing.assert_allclose(p[0, 0, 0], (np.arange(4) + 6.0) / 100, atol=1e-6)


def test_patch_leaving_micro_image_refused():
    lf = light_field(_raw((45, 60)), Camera(pitch_x=15))
    with pytest.raises(InputError, match="leaves the micro-image"):
        patch_samples(lf, 9, pov=(5, 0))


@pytest.mark.parametrize("cam", [Camera(pitch_x=12), Camera(pitch_x=12, inverted=True),
                                 Camera(pitch_x=11.6, rotation=1.5), Camera(pitch_x=12, grid="hex")])
def test_kernel_equals_reference_scatter(cam):
    img = _raw((96, 120, 3), seed=3)
    lf = light_field(img, cam)
    ps = np.random.default_rng(4).uniform(3, 5, lf.grid_shape)
    a = project_blend(lf, ps, pov=(1.0, -0.5), out_height=50)
    b = project_blend_reference(lf, ps, pov=(1.0, -0.5), out_height=50)
    np.testing.assert_allclose(a, b, atol=2e-6)


def test_constant_image_stays_constant_and_covers():
    lf = light_field(np.full((60, 90), 0.3, np.float32), Camera(pitch_x=15, inverted=True))
    img, w = project_blend(lf, 5.5, out_height=30, return_weights=True)
    np.testing.assert_allclose(img, 0.3, atol=1e-6)
    assert (w > 0).all()


def test_focal_stack_equals_single_renders():
    lf = light_field(_raw((45, 60)), Camera(pitch_x=15))
    stack = dict(focal_stack(lf, [3.0, 4.5]))
    np.testing.assert_array_equal(stack[4.5], sspbe(lf, patch=4.5))


def test_aperture_blurs_more():
    lf = light_field(_raw((90, 120)), Camera(pitch_x=15))
    sharp = project_blend(lf, 4.0, aperture=0.5)
    soft = project_blend(lf, 4.0, aperture=2.0)
    assert np.abs(np.diff(soft, axis=1)).mean() < np.abs(np.diff(sharp, axis=1)).mean()


def test_pixel_patch_size_equals_scalar_and_variance_is_zero_in_focus():
    lf = light_field(_raw((60, 90, 3)), Camera(pitch_x=15))
    a = project_blend(lf, 4.5, out_height=30)
    b, var = project_blend(lf, None, out_height=30, pixel_patch_size=np.full((30, 45), 4.5),
                           return_variance=True)
    np.testing.assert_array_equal(a, b)
    assert var.shape == (30, 45) and (var >= 0).all()
    # a constant scene is photo-consistent at any depth
    flat = light_field(np.full((60, 90), 0.4, np.float32), Camera(pitch_x=15))
    _, v = project_blend(flat, 4.0, out_height=30, return_variance=True)
    assert v.max() < 1e-6


def test_eq20_pov_moves_a_point_by_pov_times_mu_over_ps():
    # one bright sample at c_k + pov + d lands at P = c_k + d * mu / PS (Eq. 20)
    img = np.zeros((150, 150), np.float32)
    cam = Camera(pitch_x=15)
    k, l, pov, d, ps = 4, 5, (2, -3), (1, 2), 5.0
    cx, cy = cam.centre(k, l)
    img[int(cy + pov[1] + d[1]), int(cx + pov[0] + d[0])] = 1.0
    out, w = project_blend(light_field(img, cam), ps, pov=pov, return_weights=True)
    yy, xx = np.mgrid[0:150, 0:150] + 0.5
    own = (np.abs(xx - cx) < 7.5) & (np.abs(yy - cy) < 7.5)  # micro-image k's own cell
    peak = np.unravel_index(np.argmax(np.where(own, out * w, 0)), out.shape)
    assert abs(peak[1] + 0.5 - (cx + d[0] * 15 / ps)) <= 1.5
    assert abs(peak[0] + 0.5 - (cy + d[1] * 15 / ps)) <= 1.5


# --- the scatter kernel (one patch size per micro-image) against the reference and the gather

_GRIDS = [Camera(pitch_x=12), Camera(pitch_x=12, inverted=True), Camera(pitch_x=11.6, rotation=1.5),
          Camera(pitch_x=13.3, rotation=-3, inverted=True), Camera(pitch_x=12, grid="hex"),
          Camera(pitch_x=12, grid="hex", inverted=True), Camera(pitch_x=12, pitch_y=10.5, offset_x=7.2)]


def _gather(lf, ps, pov=(0.0, 0.0), out_height=None, aperture=1.0, want_var=False):
    from holo2d.render.projection import _patch_array, _render, output_shape
    return _render(lf, _patch_array(lf, ps), np.zeros((0, 0)), pov, output_shape(lf, out_height),
                   aperture, want_var, gather=True)


@pytest.mark.parametrize("cam", _GRIDS)
@pytest.mark.parametrize("pov, out_height, aperture", [((0, 0), None, 1.0), ((-3, 2.5), 37, 0.5),
                                                       ((2, 1), 130, 2.0)])
def test_scatter_equals_reference_on_every_grid(cam, pov, out_height, aperture):
    img = _raw((96, 120, 3), seed=5)
    lf = light_field(img, cam)
    ps = np.random.default_rng(6).uniform(1.5, 9, lf.grid_shape)
    for p in (ps, 4.0):
        a = project_blend(lf, p, pov=pov, out_height=out_height, aperture=aperture)
        b = project_blend_reference(lf, p, pov=pov, out_height=out_height, aperture=aperture)
        assert np.abs(a - b).max() <= 1e-5


@pytest.mark.parametrize("cam", _GRIDS[::2])
@pytest.mark.parametrize("channels", [None, 1, 2, 3, 4])
def test_scatter_equals_gather_weights_and_variance(cam, channels):
    shape = (96, 120) if channels is None else (96, 120, channels)
    lf = light_field(_raw(shape, seed=7), cam)
    ps = np.random.default_rng(8).uniform(2, 8, lf.grid_shape)
    img, w, var = project_blend(lf, ps, pov=(1.5, -1.0), out_height=60, return_weights=True,
                                return_variance=True)
    g_img, g_w, g_var = _gather(lf, ps, pov=(1.5, -1.0), out_height=60, want_var=True)
    assert w.shape == var.shape == (60, img.shape[1]) and (w > 0).mean() > 0.9
    np.testing.assert_allclose(w, g_w, rtol=1e-6)
    np.testing.assert_allclose(img, g_img[..., 0] if channels is None else g_img, atol=1e-6)
    np.testing.assert_allclose(var, g_var, atol=1e-6)
    only_img = project_blend(lf, ps, pov=(1.5, -1.0), out_height=60)
    np.testing.assert_array_equal(only_img, img)  # the variance path gives the same image
    if channels is not None and channels > 1:
        ref = project_blend_reference(lf, ps, pov=(1.5, -1.0), out_height=60)
        assert np.abs(img - ref).max() <= 1e-5


@pytest.mark.parametrize("cam", _GRIDS[::3])
def test_an_rgb_render_is_its_three_gray_renders_to_the_bit(cam):
    # RGB rows are interpolated four columns at a time from 16-byte loads (all rows but the
    # image's last), gray ones one sample at a time: the same expressions, the same bits
    rgb = _raw((96, 120, 3), seed=16)
    ps = np.random.default_rng(17).uniform(2, 8, light_field(rgb[..., 0], cam).grid_shape)
    for kw in ({}, {"lens_gain": (np.linspace(1.0, 0.2, 30), 0.25, 0.3)}):
        whole = project_blend(light_field(rgb, cam), ps, pov=(0.5, -1.0), out_height=70, **kw)
        for c in range(3):
            gray = project_blend(light_field(np.ascontiguousarray(rgb[..., c]), cam), ps,
                                 pov=(0.5, -1.0), out_height=70, **kw)
            np.testing.assert_array_equal(whole[..., c], gray)


def test_the_kernel_clips_as_numpy_does():
    from holo2d.render.projection import project_blend_edges
    # a bright raw under a strong lens-gain correction: many pixels over full scale
    raw = np.clip(_raw((96, 120, 3), seed=18) + 0.6, 0, 1).astype(np.float32)
    raw[40:50, 30:70] = np.nan   # NaN stays NaN, as numpy.clip leaves it
    lf = light_field(raw, Camera(pitch_x=12, grid="hex"))
    rng = np.random.default_rng(19)
    ps = rng.uniform(2, 8, lf.grid_shape)
    edge = rng.random(lf.grid_shape) < 0.4
    kw = dict(out_height=80, lens_gain=(np.linspace(1.0, 0.3, 30), 0.25, 0.3))
    for render in (lambda **k: project_blend(lf, ps, **kw, **k),
                   lambda **k: project_blend_edges(lf, ps, ps - 1, ps + 1, edge, **kw, **k)):
        free = render()
        assert np.nanmax(free) > 1.05 and np.isnan(free).any()
        np.testing.assert_array_equal(render(clip=True), np.clip(free, 0.0, 1.0))


def test_scatter_extreme_patch_sizes_and_output_sizes():
    lf = light_field(_raw((96, 120, 3), seed=9), Camera(pitch_x=12))
    for p, oh in [(0.4, 40), (11.9, 40), (25.0, 96), (3.0, 5), (3.0, 400)]:
        a = project_blend(lf, p, out_height=oh)
        b = project_blend_reference(lf, p, out_height=oh)
        assert np.abs(a - b).max() <= 1e-5, (p, oh)


@pytest.mark.parametrize("serial_pairs", [0, 10**12])  # parallel, serial
def test_scatter_does_not_depend_on_the_thread_count(monkeypatch, serial_pairs):
    from holo2d import threads
    from holo2d.render import projection
    monkeypatch.setattr(projection, "_SERIAL_PAIRS", serial_pairs)
    lf = light_field(_raw((180, 240, 3), seed=10), Camera(pitch_x=12, grid="hex"))
    ps = np.random.default_rng(11).uniform(2, 8, lf.grid_shape)
    with threads.limited(1):
        one = project_blend(lf, ps, out_height=170, return_weights=True, return_variance=True)
    threads.set_num_threads(3)  # more threads than cores: bands still summed in one order
    try:
        many = project_blend(lf, ps, out_height=170, return_weights=True, return_variance=True)
    finally:
        threads.set_num_threads(threads.default_threads())
    for x, y in zip(one, many):
        np.testing.assert_array_equal(x, y)
    ref = project_blend_reference(lf, ps, out_height=170)
    assert np.abs(many[0] - ref).max() <= 1e-5


def test_a_band_of_rows_is_those_rows_of_the_whole_render():
    lf = light_field(_raw((180, 240, 3), seed=12), Camera(pitch_x=12, grid="hex"))
    rng = np.random.default_rng(13)
    ps = rng.uniform(2, 8, lf.grid_shape)
    mask = rng.random(lf.grid_shape) < 0.5
    kw = dict(out_height=170, return_weights=True, return_variance=True, micro_images=mask,
              lens_gain=(np.linspace(1.0, 0.2, 30), 0.25, 0.3))
    whole = project_blend(lf, ps, **kw)
    for rows in ((0, 1), (0, 64), (37, 101), (150, 170)):
        band = project_blend(lf, ps, rows=rows, **kw)
        for x, y in zip(band, whole):
            np.testing.assert_array_equal(x, y[rows[0]:rows[1]])
    for bad in ((-1, 5), (5, 5), (0, 171)):
        with pytest.raises(InputError, match="not a band"):
            project_blend(lf, ps, rows=bad, out_height=170)


def test_a_big_render_in_slices_of_rows_is_the_whole_render(monkeypatch):
    from holo2d.render import projection
    from holo2d.render.projection import project_blend_edges
    lf = light_field(_raw((300, 240, 3), seed=14), Camera(pitch_x=12, grid="hex"))
    rng = np.random.default_rng(15)
    ps = rng.uniform(2, 8, lf.grid_shape)
    edge = rng.random(lf.grid_shape) < 0.4
    kw = dict(out_height=290, return_weights=True, return_variance=True)
    whole = project_blend(lf, ps, **kw)
    whole_edges = project_blend_edges(lf, ps, ps - 1, ps + 1, edge, out_height=290)
    whole_band = project_blend(lf, ps, rows=(10, 250), **kw)
    monkeypatch.setattr(projection, "_TABLE_BYTES", 4096)   # slices of 64 rows, the last shorter
    for x, y in zip(project_blend(lf, ps, **kw), whole):
        np.testing.assert_array_equal(x, y)
    for x, y in zip(project_blend(lf, ps, rows=(10, 250), **kw), whole_band):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(project_blend_edges(lf, ps, ps - 1, ps + 1, edge, out_height=290),
                                  whole_edges)
