"""The ray-traced raw renderer against the SPEC §3 renderer's geometry, and its lens model."""
import numpy as np
import pytest

from holo2d import api
from holo2d.camera import Camera
from holo2d.errors import InputError
from holo2d.metrics import ssim
from holo2d.output import condition
from holo2d.synth import synthesize
from holo2d.synth.layers import Layer, Scene
from holo2d.synth.raytrace import complete_extent, trace_ground_truth, trace_raw
from holo2d.synth.render import render_raw


@pytest.fixture(scope="module", params=[("square", False), ("hex", True)], ids=["square", "hex-inverted"])
def pair(request):
    grid, inverted = request.param
    cam = Camera(pitch_x=24, grid=grid, inverted=inverted)
    s = synthesize("three_planes", camera=cam, seed=3, micro_images=(10, 8), supersample=3)
    traced = trace_raw(s.scene, s.camera, s.raw.shape, rays=16, rng=1)
    spec = render_raw(s.scene, s.camera, s.raw.shape, supersample=4)
    return s, traced, spec


def test_same_scene_gives_about_the_same_raw(pair):
    """Through a pinhole the two renderers implement the same mapping: differences are edges' anti-aliasing."""
    _, traced, spec = pair
    diff = np.abs(traced - spec)
    assert diff.mean() < 0.03
    assert np.percentile(diff, 90) < 0.05
    shifted = np.abs(traced[:, 2:] - spec[:, :-2]).mean()       # a wrong geometry is much further off
    assert shifted > 2.5 * diff.mean()


def test_ground_truth_matches_and_the_methods_recover_the_scene(pair):
    s, traced, spec = pair
    lf = api.prepare(traced, s.camera)
    x0, y0, x1, y1 = lf.extent
    assert complete_extent(s.camera, traced.shape) == pytest.approx(lf.extent)
    height = int(round(y1 - y0))
    gt = trace_ground_truth(s.scene, s.camera, traced.shape, height)
    gt_spec = condition(s.gt(out_height=height), height, (x1 - x0) / (y1 - y0), "crop")
    assert gt.shape == gt_spec.shape
    assert np.abs(gt - gt_spec).mean() < 0.02
    lf_spec = api.prepare(spec, s.camera)
    for method in ("rpbe", "dapbe"):
        got = ssim(api.render(lf, method, height=height).image, gt)
        ref = ssim(api.render(lf_spec, method, height=height).image, gt_spec)
        assert got > 0.5 and got == pytest.approx(ref, abs=0.1), (method, got, ref)
    # the all-in-focus methods beat the single-view average on the traced raw too
    ave = ssim(api.render(lf, "ave", height=height).image, gt)
    assert ssim(api.render(lf, "rpbe", height=height).image, gt) > ave + 0.15


def _plane(m, seed=0):
    tex = np.random.default_rng(seed).random((200, 260)).astype(np.float32)
    return Layer(tex, m)


def test_thin_lens_blurs_away_from_its_focus_only():
    cam = Camera(pitch_x=30)
    shape = (180, 240)
    for m, blurred in ((8.0, False), (14.0, True)):
        scene = Scene((_plane(m),))
        pin = trace_raw(scene, cam, shape, rays=9, focus=8.0)
        lens = trace_raw(scene, cam, shape, rays=9, focus=8.0, lens_radius=0.6)
        hf = lambda a: np.abs(np.diff(a[:, 5:25], axis=1)).mean()   # inside one micro-image column
        ratio = hf(lens) / hf(pin)
        assert (ratio < 0.8) if blurred else (ratio > 0.9), (m, ratio)


def test_field_stop_and_vignetting():
    cam = Camera(pitch_x=30)
    scene = Scene((Layer(np.full((60, 60), 0.8, np.float32), 9.0),))
    img = trace_raw(scene, cam, (90, 90), rays=4, aperture="circle", aperture_size=0.8,
                    vignetting=0.5)
    assert img[15, 15] > 0.6 and img[0, 0] == 0.0          # centre lit, corner outside the disc
    assert img[15, 15] > img[15, 26] > 0                    # falls off towards the rim
    sq = trace_raw(scene, cam, (90, 90), rays=4, aperture="square", aperture_size=0.8)
    assert sq[3, 15] > 0.6 and sq[1, 15] == 0.0


def test_hex_cells_are_voronoi_cells():
    """A sample belongs to the nearest lens: on a hex grid the cell boundary lies half-way."""
    from holo2d.synth.raytrace import _nearest_centre
    cam = Camera(pitch_x=20, grid="hex")
    rng = np.random.default_rng(0)
    x, y = rng.uniform(20, 180, 2000), rng.uniform(20, 160, 2000)
    cx, cy = _nearest_centre(cam, x, y)
    k, l = np.meshgrid(np.arange(-2, 14), np.arange(-2, 14))
    gx, gy = cam.centre(k.ravel(), l.ravel())
    d = (x[:, None] - gx[None]) ** 2 + (y[:, None] - gy[None]) ** 2
    j = d.argmin(axis=1)
    assert np.allclose(cx, gx[j]) and np.allclose(cy, gy[j])


def test_bad_camera_and_options_are_one_line():
    scene = Scene((_plane(9.0),))
    with pytest.raises(InputError, match="crop"):
        trace_raw(scene, Camera(pitch_x=20, crop=(1, 0, 0, 0)), (60, 60))
    with pytest.raises(InputError, match="aperture"):
        trace_raw(scene, Camera(pitch_x=20), (60, 60), aperture="hexagon")
