"""Rendering multi-focus raws (SPEC §2 lens_types, docs/rpbe.md "Multi-focus cameras")."""
import math

import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.errors import InputError
from holo2d.render.lens_types import type_weights
from holo2d.render.projection import project_blend, project_blend_edges

TYPES = [{"offset": (i, 0), "focus_patch": f} for i, f in enumerate((6, 9, 12))]


@pytest.fixture(scope="module")
def lf():
    raw = np.random.default_rng(3).random((200, 260, 3), np.float32)
    return light_field(raw, Camera(pitch_x=32, grid="hex", lens_types=TYPES))


def test_unit_weights_leave_the_kernel_byte_identical(lf):
    ps = np.full(lf.grid_shape, 8.0)
    ps[::2] = 7.3
    ref = project_blend(lf, ps, aperture=0.4, return_weights=True, return_variance=True)
    one = project_blend(lf, ps, aperture=0.4, return_weights=True, return_variance=True,
                        micro_weights=np.ones(lf.grid_shape))
    for a, b in zip(ref, one):
        assert a.tobytes() == b.tobytes()
    edge = np.zeros(lf.grid_shape, bool)
    edge[:, 2:4] = True
    e0 = project_blend_edges(lf, ps, ps - 1, ps + 1, edge, aperture=0.4)
    e1 = project_blend_edges(lf, ps, ps - 1, ps + 1, edge, aperture=0.4,
                             micro_weights=np.ones((3,) + lf.grid_shape))
    assert e0.tobytes() == e1.tobytes()


def test_weights_scale_each_micro_image(lf):
    ps = 8.0
    keep = lf.lens_types == 0
    masked = project_blend(lf, ps, aperture=0.7, micro_images=keep)
    zeroed = project_blend(lf, ps, aperture=0.7, micro_weights=keep.astype(float))
    np.testing.assert_array_equal(masked, zeroed)
    # a common factor cancels in the weighted mean (Eq. 27-28)
    w = np.where(keep, 1.0, 0.25)
    a = project_blend(lf, ps, aperture=0.7, micro_weights=w)
    b = project_blend(lf, ps, aperture=0.7, micro_weights=4 * w)
    np.testing.assert_allclose(a, b, atol=1e-6)
    # and a down-weighted micro-image moves the mean towards the others
    full = project_blend(lf, ps, aperture=0.7)
    assert np.abs(a - masked).mean() < np.abs(full - masked).mean()
    with pytest.raises(InputError, match="micro_weights"):
        project_blend(lf, ps, micro_weights=-w)
    with pytest.raises(InputError, match="micro_weights"):
        project_blend(lf, ps, micro_weights=np.ones((2, 2)))


def test_type_weights_favour_the_type_focused_at_the_patch_size(lf):
    t = lf.lens_types
    w = type_weights(lf, 9.0)
    assert np.all(w[t == 1] == 1.0) and np.all(w[t != 1] < 0.012)
    # half way between two foci both are equally sharp, the third far less
    w = type_weights(lf, 7.5)
    assert np.all(w[t == 0] == 1.0) and np.all(w[t == 1] == 1.0) and np.all(w[t == 2] < 0.012)
    assert math.isclose(float(type_weights(lf, 6.5)[t == 1][0]), math.exp(-0.5 * 2 ** 2))


@pytest.fixture(scope="module")
def far_plane():
    """A plane at patch size 4, beyond the nearest focus (6): every type is blurred
    (by 2, 5 and 8 samples), through the multi-focus camera and one ideal lens type."""
    from holo2d.preprocess import preprocess
    from holo2d.synth import synthesize

    cam = Camera(pitch_x=32, grid="hex")
    opts = dict(micro_images=(10, 8), seed=5, aperture=0.9, patch_size=4.0)
    multi = synthesize("plane", camera=cam.replace(lens_types=TYPES), **opts)
    ideal = synthesize("plane", camera=cam, **opts)
    return (light_field(preprocess(multi.raw, multi.camera), multi.camera),
            light_field(preprocess(ideal.raw, ideal.camera), ideal.camera), multi.patch_map())


def test_same_type_lookups_find_the_depth_beyond_the_foci(far_plane):
    """The second-ring neighbours (sqrt(3) pitches) are of the reference's type, equally
    blurred: their lookups find M = 4 where the adjacent, differently blurred ones fail
    (measured: median error 0.006 against 0.19 samples, mean 0.03 against 1.09)."""
    from holo2d.patches import estimator, similarity_map
    from holo2d.render.lens_types import same_type_ring, with_same_type_lookups
    from holo2d.render.rpbe import subpixel_patch_sizes

    lf, lfi, truth = far_plane
    assert same_type_ring(lf) and not same_type_ring(lfi)

    def error(theta):
        q = subpixel_patch_sizes(theta)[0][1:-1, 1:-1]
        return np.nanmedian(np.abs(q - 4.0)), np.nanmean(np.abs(q - 4.0))

    near = similarity_map(lf)
    med1, mean1 = error(estimator(near))
    med2, mean2 = error(estimator(similarity_map(lf, ring=2)))
    assert med2 < 0.05 < 0.1 < med1 and mean2 < 0.1 < 0.5 < mean1, (med1, mean1, med2, mean2)
    # through one ideal lens type the second ring agrees with the first
    assert error(estimator(similarity_map(lfi, ring=2)))[0] < 0.05
    # merged into the estimator where asked, unchanged elsewhere
    theta = estimator(near)
    where = np.zeros(lf.grid_shape, bool)
    where[:, :5] = True
    merged = with_same_type_lookups(lf, near, theta, where)
    Q = theta.shape[-1]
    np.testing.assert_array_equal(merged[~where][:, :Q], theta[~where])
    assert error(merged)[1] < mean1
    with pytest.raises(InputError, match="ring"):
        similarity_map(light_field(np.zeros((96, 96), np.float32), Camera(pitch_x=32)), ring=2)


def test_deconvolution_undoes_a_narrow_type_blur(far_plane):
    """Type 6 (blur 2 samples at M = 4) is Wiener-deconvolved by its disc: its samples
    come half way back to the ideal lens's (measured 0.030 -> 0.015 mean error);
    types 9 and 12 (5 and 8 samples, beyond DECONV_MAX) are left as they are."""
    from holo2d.render.lens_types import DECONV_MAX, deconvolve

    lf, lfi, truth = far_plane
    out = deconvolve(lf, truth)
    sharp = lf.lens_types == 0
    centre = (slice(None), slice(None), slice(8, -8), slice(10, -10))
    before = np.abs(lf.data - lfi.data)[centre].mean(axis=(2, 3, 4))
    after = np.abs(out.data - lfi.data)[centre].mean(axis=(2, 3, 4))
    assert after[sharp].mean() < 0.6 * before[sharp].mean(), (before[sharp].mean(),
                                                              after[sharp].mean())
    assert 5.0 > DECONV_MAX and np.array_equal(out.data[~sharp], lf.data[~sharp])
    kept = deconvolve(lf, truth, skip=sharp)
    assert kept.image.tobytes() == lf.image.tobytes()


def _psnr(a, b, border=4):
    a, b = a[border:-border, border:-border], b[border:-border, border:-border]
    return 10 * math.log10(1.0 / float(np.mean((a.astype(np.float64) - b) ** 2)))


def test_rpbe_uses_the_lens_types_of_a_multi_focus_raw():
    """A small held-out scene (benchmarks/bench_multifocus.py at 14 x 12 micro-images):
    seed 23 gives 22.27 dB ignoring the types, 23.37 with the type weights alone (T1-T2),
    24.50 with deconvolution, same-type matching and the median too (T3-T5), 25.31 through
    one ideal lens type (a gap of 0.81 dB)."""
    from holo2d.preprocess import preprocess
    from holo2d.render.rpbe import rpbe
    from holo2d.synth import synthesize

    opts = dict(micro_images=(14, 12), seed=23, aperture=0.9)
    cam = Camera(pitch_x=32, grid="hex")
    multi = synthesize("random", camera=cam.replace(lens_types=TYPES), **opts)
    ideal = synthesize("random", camera=cam, **opts)
    gt = multi.gt()
    lf = light_field(preprocess(multi.raw, multi.camera), multi.camera)
    lfi = light_field(preprocess(ideal.raw, ideal.camera), ideal.camera)
    ignore = _psnr(rpbe(lf, lens_types=False), gt)
    types = _psnr(rpbe(lf), gt)
    weights_only = _psnr(rpbe(lf, type_deconvolve=False, type_same=False, type_smooth=0), gt)
    ceiling = _psnr(rpbe(lfi), gt)
    assert types > ignore + 1.6, (ignore, types)
    assert types > weights_only + 0.7, (weights_only, types)
    assert types > ceiling - 1.2, (types, ceiling)
    # a one-type camera renders as before: lens_types=None is lens_types=False there
    assert rpbe(lfi).tobytes() == rpbe(lfi, lens_types=False).tobytes()
    with pytest.raises(InputError, match="lens_types"):
        rpbe(lfi, lens_types=True)


def test_sspbe_and_dapbe_take_the_lens_types_as_an_option(lf):
    from holo2d.render.dapbe import dapbe
    from holo2d.render.texture import focal_stack, sspbe

    plain = sspbe(lf, patch=9.0, aperture=0.7)
    typed = sspbe(lf, patch=9.0, aperture=0.7, lens_types=True)
    ref = project_blend(lf, 9.0, aperture=0.7, micro_weights=type_weights(lf, 9.0))
    assert typed.tobytes() == ref.tobytes() and plain.tobytes() != typed.tobytes()
    (m, img), = focal_stack(lf, [9.0], aperture=0.7, lens_types=True)
    assert img.tobytes() == typed.tobytes()
    # DAPBe stays the thesis's unless asked
    d = dapbe(lf, return_intermediates=True)
    assert d.image.tobytes() == project_blend(lf, d.patch_map).tobytes()
    dt = dapbe(lf, lens_types=True, patch_map=d.patch_map)
    assert dt.tobytes() == project_blend(lf, d.patch_map,
                                         micro_weights=type_weights(lf, d.patch_map)).tobytes()
