"""Depth of field (SPEC §3 last bullet, thesis §7.2.1) against the simulator's ground truth."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from holo2d import api
from holo2d.errors import InputError
from holo2d.metrics.full_reference import psnr
from holo2d.render.dof import depth_of_field, disc_blur, disc_rows, pixel_patch_sizes
from holo2d.render.rpbe import rpbe
from holo2d.synth import ground_truth, synthesize


def _disc_kernel(diameter):
    """The disc of :func:`disc_rows` as an explicit 2D kernel (runs with fractional ends)."""
    half, weight = disc_rows(diameter)
    n = len(half)
    reach = int(np.ceil(half.max())) + 1
    k = np.zeros((n, 2 * reach + 1))
    xs = np.arange(-reach, reach + 1)
    for i, (hw, w) in enumerate(zip(half, weight)):
        # pixel x covers [x - 0.5, x + 0.5) around the output pixel's centre
        k[i] = w * np.clip(np.minimum(xs + 0.5, hw) - np.maximum(xs - 0.5, -hw), 0, None)
    return k / k.sum()


@pytest.fixture(scope="module")
def three_planes():
    s = synthesize("three_planes", seed=7)
    lf = api.prepare(s.raw, s.camera)
    return s, lf, rpbe(lf, return_intermediates=True)


@pytest.mark.parametrize("diameter", [2.0, 3.7, 7.0])
def test_disc_blur_is_the_disc_convolution(diameter):
    img = np.random.default_rng(1).random((40, 50)).astype(np.float32)
    ref = ndimage.convolve(img.astype(np.float64), _disc_kernel(diameter), mode="nearest")
    np.testing.assert_allclose(disc_blur(img, diameter), ref, atol=2e-5)


def test_disc_blur_keeps_mass_and_small_discs_are_identity():
    img = np.zeros((41, 41), np.float32)
    img[20, 20] = 1
    for d in (0.0, 0.7, 1.0):
        assert np.array_equal(disc_blur(img, d), img)
    out = disc_blur(img, 9.0)
    assert abs(out.sum() - 1) < 1e-5
    r = np.hypot(*np.mgrid[-20:21, -20:21])
    assert out[r > 5.2].max() == 0 and out[r < 3.5].min() > 0.9 * out.max()


def test_wide_disc_subsampled_blur_matches_the_exact_one():
    from holo2d.render.dof import _blur_planes
    img = ndimage.gaussian_filter(np.random.default_rng(2).random((120, 130, 2)), (2, 2, 0))
    img = img.astype(np.float32)
    exact = disc_blur(img, 30.0)
    assert psnr(np.clip(_blur_planes(img, 30.0), 0, 1), np.clip(exact, 0, 1)) > 40


def test_ground_truth_sharp_at_zero_aperture_and_on_the_focused_layer(three_planes):
    s, _, _ = three_planes
    gt = s.gt()
    assert np.array_equal(s.dof_gt(focus=9.0, aperture=0.0), gt)
    pix = s.patch_map(per="pixel")
    m_front = float(np.nanmax(pix))
    blurred = s.dof_gt(focus=m_front, aperture=3.0)
    # the focused front layer, away from its outline by more than the background's disc
    # radius, is the all-in-focus image; the background is not
    d_back = 3.0 * (m_front - np.nanmin(pix))
    front = ndimage.binary_erosion(np.abs(pix - m_front) < 1e-6, iterations=int(d_back / 2) + 2)
    assert front.sum() > 200
    np.testing.assert_allclose(blurred[front], gt[front], atol=1e-5)
    back = ndimage.binary_erosion(pix < m_front - 3, iterations=3)
    assert np.abs(blurred[back] - gt[back]).mean() > 0.02


@pytest.mark.parametrize("name,seed", [("three_planes", 4), ("slanted", 6)])
def test_rendering_from_the_true_depth_is_the_ground_truth(name, seed):
    s = synthesize(name, seed=seed)
    gt, pix = s.gt(), s.patch_map(per="pixel")
    lo, hi = s.metadata["m_range"]
    for focus in (lo, hi):
        for a in (2.0, 4.0):
            ref = s.dof_gt(focus, a)
            out = depth_of_field(gt, pix, focus, a)
            # behind a blurred front the reference shows the hidden background, which no
            # rendering from the all-in-focus image can know: a margin, not equality
            assert psnr(out, ref) > psnr(gt, ref) + 4, (focus, a)
            if focus == hi:        # the front in focus: nothing hidden shows
                assert psnr(out, ref) > 35, (focus, a)


@pytest.mark.parametrize("name,seed", [("three_planes", 7), ("random", 11)])
def test_rendering_from_rpbe_within_2db_of_the_all_in_focus_psnr(name, seed, three_planes):
    if name == "three_planes":
        s, lf, res = three_planes
    else:
        s = synthesize(name, seed=seed)
        lf = api.prepare(s.raw, s.camera)
        res = rpbe(lf, return_intermediates=True)
    base = psnr(res.image, s.gt())
    pm = pixel_patch_sizes(lf, res.patch_map, res.image.shape[:2])
    lo, hi = s.metadata["m_range"]
    for focus in (lo, hi):
        for a in (1.0, 2.0, 4.0):
            ref = s.dof_gt(focus, a)
            out = depth_of_field(res.image, pm, focus, a)
            assert psnr(out, ref) >= base - 2.0, (focus, a)
        # where the aperture spreads the scene's depth range over 16 samples or more (not
        # for random-11: 8 samples, of the order of the blur that a patch-size error
        # makes), the rendering is clearly nearer the reference than the sharp image is
        if (hi - lo) * a >= 16:
            assert psnr(out, ref) > psnr(res.image, ref) + 1.0, focus


def test_no_halo_a_sharp_front_is_left_as_it_is(three_planes):
    s, lf, res = three_planes
    pm = pixel_patch_sizes(lf, res.patch_map, res.image.shape[:2])
    front = pm == pm.max()
    out = depth_of_field(res.image, pm, float(pm.max()), 4.0)
    np.testing.assert_allclose(out[front], res.image[front], atol=1e-5)


def test_output_height_scales_the_disc(three_planes):
    s, lf, res = three_planes
    lo, hi = s.metadata["m_range"]
    h = res.image.shape[0] // 2
    small = rpbe(lf, patch_map=res.patch_map, out_height=h)
    pm = pixel_patch_sizes(lf, res.patch_map, small.shape[:2])
    ref = s.dof_gt(hi, 3.0, out_height=h)
    out = depth_of_field(small, pm, hi, 3.0, scale=h / res.image.shape[0])
    assert psnr(out, ref) >= psnr(small, ground_truth(s.scene, s.camera, s.shape, out_height=h)) - 2


def test_bad_input():
    img = np.zeros((10, 10), np.float32)
    with pytest.raises(InputError, match="does not match"):
        depth_of_field(img, np.zeros((5, 5)), 1.0, 1.0)
    with pytest.raises(InputError, match="aperture"):
        depth_of_field(img, np.ones((10, 10)), 1.0, -1.0)


def test_extract_focus_dof_command_line(tmp_path, three_planes):
    import subprocess
    import sys

    from holo2d.io import read_image, write_image
    from holo2d.render.dof import render_dof

    s, lf, res = three_planes
    write_image(tmp_path / "raw.png", s.raw, bits=16)
    s.camera.save(tmp_path / "cam.toml")
    out = tmp_path / "dof.png"
    cmd = [sys.executable, "-m", "holo2d", "extract", str(tmp_path / "raw.png"), "-o", str(out),
           "--camera", str(tmp_path / "cam.toml"), "--exposure", "raw", "--focus", "12",
           "--dof", "2.5", "-q"]
    run = subprocess.run(cmd, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    lf16 = api.prepare(read_image(tmp_path / "raw.png"), s.camera)
    r16 = rpbe(lf16, return_intermediates=True)
    want = render_dof(lf16, r16.image, r16.patch_map, 12.0, 2.5)
    got = read_image(out)
    assert got.shape == want.shape
    assert np.abs(got - want).max() <= 1 / 255 + 1e-6
    assert psnr(got, r16.image) < 35          # it is blurred
    bad = subprocess.run(cmd[:-3] + ["--method", "sspbe", "--patch", "9", "--dof", "2", "-y"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "patch-size map" in bad.stderr and not bad.stderr.count("\n") > 1


@pytest.mark.parametrize("aperture", [1.0, 4.0])
def test_windowed_layers_give_the_whole_image_blur(three_planes, aperture, monkeypatch):
    """Each layer blurred in its row-band windows = blurred over the whole image.

    To float rounding: the blur's running sums start at the window's edge
    (1 ulp on under 1 % of the pixels where the wide discs are subsampled).
    """
    import holo2d.render.dof as dof

    s, lf, res = three_planes
    pm = pixel_patch_sizes(lf, res.patch_map, res.image.shape[:2])
    windowed = depth_of_field(res.image, pm, float(pm.min()), aperture)
    whole = lambda own, d, f=1, band=None: [((0, own.shape[0], 0, own.shape[1]),  # noqa: E731
                                             (0, own.shape[0], 0, own.shape[1]))]
    monkeypatch.setattr(dof, "layer_windows", whole)
    d = np.abs(windowed - depth_of_field(res.image, pm, float(pm.min()), aperture))
    assert d.max() <= 2.5e-7 and (d > 0).mean() < 0.01


def test_nearest_micro_image_is_the_nearest_centre(three_planes):
    from scipy.spatial import cKDTree

    from holo2d.render.projection import output_grid

    _, lf, res = three_planes
    pm = np.arange(np.prod(lf.grid_shape), dtype=np.float64).reshape(lf.grid_shape)
    shape = (97, 131)
    got = pixel_patch_sizes(lf, pm, shape, refine=False).astype(np.int64)
    xs, ys = output_grid(lf, shape)
    pts = np.stack(np.meshgrid(xs, ys), -1).reshape(-1, 2)
    c = lf.centres.reshape(-1, 2)
    d_got = np.hypot(*(c[got.ravel()] - pts).T)
    d_best, _ = cKDTree(c).query(pts)
    np.testing.assert_allclose(d_got, d_best, atol=1e-9)
