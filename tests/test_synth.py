"""Geometry of the synthetic camera (SPEC §3-§4): the renderer is pinned, not just run."""
import math

import numpy as np
import pytest

from holo2d.camera import Camera, light_field
from holo2d.preprocess import preprocess
from holo2d.synth import (SCENES, Layer, Scene, default_shape, extent,
                          ground_truth, patch_size_map, render_raw, synthesize)


def psnr(a, b):
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return 10 * math.log10(1.0 / mse)


def blob_scene(x0, y0, m, shape, sigma=6.0, pad=300):
    """A single plane of patch size m, black but for a Gaussian light at X = (x0, y0)."""
    h, w = shape
    ys, xs = np.mgrid[0:h + 2 * pad, 0:w + 2 * pad] + 0.5 - pad
    tex = np.exp(-((xs - x0) ** 2 + (ys - y0) ** 2) / (2 * sigma ** 2)).astype(np.float32)
    return Scene((Layer(tex, m, origin=(-pad, -pad)),), "blob")


def centroid(img, cx, cy, r):
    """Intensity centroid (continuous coords) of img in the box of half-size r around (cx, cy)."""
    x0, x1 = int(math.floor(cx - r)), int(math.ceil(cx + r))
    y0, y1 = int(math.floor(cy - r)), int(math.ceil(cy + r))
    win = img[y0:y1, x0:x1].astype(np.float64)
    yy, xx = np.mgrid[y0:y1, x0:x1] + 0.5
    return (win * xx).sum() / win.sum(), (win * yy).sum() / win.sum()


CAMERAS = [
    Camera(pitch_x=36),
    Camera(pitch_x=36, inverted=True),
    Camera(pitch_x=35.5),
    Camera(pitch_x=35.5, inverted=True),
    Camera(pitch_x=37.25, pitch_y=34.5, inverted=True),
    Camera(pitch_x=36, grid="hex"),
    Camera(pitch_x=36, rotation=4.0, offset_x=30, offset_y=20),
    Camera(pitch_x=35.3, grid="hex", rotation=-3.0, inverted=True),
]


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: f"{c.grid}-{c.pitch_x:g}x{c.pitch_y:.4g}"
                         f"-r{c.rotation:g}-{'inv' if c.inverted else 'up'}")
def test_point_light_lands_at_mapped_position(camera):
    """A light at X appears in micro-image k at s = c_k + M (X - c_k) / mu, mirrored if inverted."""
    m = 10.0
    shape = default_shape(camera, (6, 6))
    X = np.array([101.3, 96.7])
    scene = blob_scene(*X, m, shape)
    raw = render_raw(scene, camera, shape, supersample=8)
    mu = np.array(camera.mu)
    sign = -1 if camera.inverted else 1
    sigma_s = 6.0 * m / mu.min()
    checked = 0
    for c in camera.centres(shape).reshape(-1, 2):
        s = c + sign * m * (X - c) / mu
        # only where the blob lies well inside the cell (4 sigma clear of its edges)
        g = s - c
        if np.any(np.abs(g) + 4.5 * sigma_s > np.array([camera.pitch_x, camera.pitch_y]) / 2 - 1):
            continue
        got = centroid(raw, *s, 4.5 * sigma_s)
        np.testing.assert_allclose(got, s, atol=0.05)
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("inverted", [False, True])
def test_feature_moves_by_exactly_m_between_neighbours(inverted):
    """Same content, shifted by M samples, in horizontal and vertical neighbours (upright:
    k+1 shows at u - M what k shows at u; inverted: at u + M)."""
    cam = Camera(pitch_x=36, inverted=inverted)
    m = 8
    s = synthesize("plane", camera=cam, patch_size=m, micro_images=(4, 4))
    raw, p = s.raw, 36
    shift = p + (m if inverted else -m)
    for k in range(3):
        lo = k * p + (0 if inverted else m)
        hi = (k + 1) * p - (m if inverted else 0)
        cols = np.arange(lo, hi)
        np.testing.assert_allclose(raw[:, cols + shift], raw[:, cols], atol=2e-6)
        np.testing.assert_allclose(raw[cols + shift, :], raw[cols, :], atol=2e-6)
        # and not by any other shift
        if cols.max() + shift + 1 < raw.shape[1]:
            assert np.abs(raw[:, cols + shift + 1] - raw[:, cols]).mean() > 1e-3


def sspe_tiling(raw_pre, camera, m, pov=(0, 0)):
    """SSPe at the true integer M: the M x M patch at c_k + pov (c_k - pov when inverted),
    turned upright, tiled: the output has M pixels per micro-image."""
    lf = light_field(raw_pre, camera)
    L, K = lf.grid_shape
    ny, nx = lf.samples
    px, py = pov
    if camera.inverted:
        px, py = -px, -py
    u0 = int(round((nx - m) / 2 + px))
    v0 = int(round((ny - m) / 2 + py))
    patches = lf.data[:, :, v0:v0 + m, u0:u0 + m]
    if camera.inverted:
        patches = patches[:, :, ::-1, ::-1]
    out = patches.swapaxes(1, 2).reshape((L * m, K * m) + lf.data.shape[4:])
    return out


@pytest.mark.parametrize("inverted", [False, True])
@pytest.mark.parametrize("pov", [(0, 0), (4, -3)])
def test_sspe_tiling_reproduces_ground_truth(inverted, pov):
    cam = Camera(pitch_x=36, inverted=inverted)
    m = 10
    s = synthesize("plane", camera=cam, patch_size=m)
    tiled = sspe_tiling(preprocess(s.raw, s.camera), cam, m, pov)
    L, K = s.patch_map().shape
    gt = s.gt(pov=pov, out_height=L * m)
    assert gt.shape == tiled.shape == (L * m, K * m, 3)
    assert psnr(tiled, gt) >= 35
    # and the GT of another PoV is clearly different (the PoV is honoured)
    other = s.gt(pov=(-pov[0] - 3, -pov[1] + 2), out_height=L * m)
    assert psnr(tiled, other) < 30


def test_ground_truth_shapes_and_extent():
    s = synthesize("three_planes")
    h, w = s.shape
    assert s.gt().shape == (h, w, 3)
    assert extent(s.camera, s.shape) == (0.0, 0.0, float(w), float(h))
    g = s.gt(out_height=100)
    assert g.shape == (100, round(100 * w / h), 3)
    # area averaging preserves the mean
    assert abs(float(g.mean()) - float(s.gt().mean())) < 2e-3
    pm = s.patch_map()
    assert pm.shape == light_field(s.raw, s.camera).grid_shape
    assert set(np.unique(np.round(pm, 6))) <= {round(l.patch_size, 6) for l in s.scene.layers}
    pix = s.patch_map(per="pixel")
    assert pix.shape == (h, w)
    # the per-micro-image map is the per-pixel map at the centres
    c = s.camera.centres(s.shape)
    np.testing.assert_array_equal(pm, pix[(c[..., 1]).astype(int), (c[..., 0]).astype(int)])


@pytest.mark.parametrize("inverted", [False, True])
def test_micro_image_patch_map_is_the_gt_map_at_the_centres(inverted):
    """Per micro-image: the M the GT of that PoV shows at X = c_k (centres on pixel centres)."""
    cam = Camera(pitch_x=36, offset_x=18.5, offset_y=18.5, inverted=inverted)
    s = synthesize("three_planes", camera=cam)
    x0, y0, _, _ = extent(cam, s.shape)
    c = cam.centres(s.shape)
    col = (c[..., 0] - 0.5 - math.ceil(x0 - 0.5)).astype(int)
    row = (c[..., 1] - 0.5 - math.ceil(y0 - 0.5)).astype(int)
    for pov in [(0, 0), (5, -4), (-7, 6)]:
        pm, pix = s.patch_map(pov=pov), s.patch_map(pov=pov, per="pixel")
        np.testing.assert_array_equal(pm, pix[row, col])
    assert (s.patch_map(pov=(5, -4)) != s.patch_map()).any()


def test_ground_truth_fractional_extent():
    cam = Camera(pitch_x=35.5)
    s = synthesize("plane", camera=cam, micro_images=(5, 4))
    x0, y0, x1, y1 = extent(cam, s.shape)
    lf = light_field(s.raw, cam)
    assert lf.extent == (x0, y0, x1, y1)
    # the GT holds the pixels whose centres lie inside the extent
    nw = math.ceil(x1 - 0.5) - math.ceil(x0 - 0.5)
    nh = math.ceil(y1 - 0.5) - math.ceil(y0 - 0.5)
    assert s.gt().shape[:2] == (nh, nw)
    assert s.gt(out_height=71).shape[:2] == (71, round(71 * (x1 - x0) / (y1 - y0)))
    assert s.patch_map(per="pixel").shape == (nh, nw)


def test_layers_occlude_front_first():
    """Where the front layer covers X, the raw shows it: a layer hidden behind an opaque
    front layer never shows."""
    cam = Camera(pitch_x=36)
    shape = (144, 144)
    red = np.zeros((400, 400, 3), np.float32)
    red[..., 0] = 1
    blue = np.zeros_like(red)
    blue[..., 2] = 1
    scene = Scene((Layer(red, 12.0, origin=(-128, -128)), Layer(blue, 6.0, origin=(-128, -128))))
    raw = render_raw(scene, cam, shape)
    assert np.allclose(raw[..., 2], 0) and np.allclose(raw[..., 0], 1)
    assert np.allclose(ground_truth(scene, cam, shape)[..., 0], 1)
    assert np.all(patch_size_map(scene, cam, shape) == 12.0)


def test_slanted_m_varies_per_sample():
    s = synthesize("slanted")
    pix = s.patch_map(per="pixel")
    assert pix.min() <= 6.0 and pix.max() >= 13.0
    assert np.all(np.diff(pix, axis=1) > 0)  # M grows to the right, continuously
    assert not s.edges().any()  # a continuous surface has no depth edge
    # raw: a sample sees X with X = c + (s - c) mu / M(X): check by rendering a blob on a
    # slanted layer and finding it where the fixed point says
    cam = Camera(pitch_x=36)
    shape = (216, 216)
    base = blob_scene(108.0, 100.0, 1.0, shape)
    lay = base.layers[0]
    xx = lay.origin[0] + np.arange(lay.texture.shape[1]) + 0.5
    mmap = np.broadcast_to((6 + 7 * np.clip(xx / 216, -0.3, 1.3)).astype(np.float32), lay.texture.shape)
    scene = Scene((Layer(lay.texture, mmap, origin=lay.origin),))
    raw = render_raw(scene, cam, shape, supersample=8)
    m = 6 + 7 * 108 / 216
    c = np.array(cam.centre(2, 2))
    s = c + m * (np.array([108.0, 100.0]) - c) / 36
    got = centroid(raw, *s, 6)
    np.testing.assert_allclose(got, s, atol=0.15)


def test_depth_edges_mark_layer_boundaries():
    s = synthesize("three_planes")
    e = s.edges(width=2)
    pix = s.patch_map(per="pixel")
    assert e.shape == pix.shape and 0.005 < e.mean() < 0.2
    # every change of M between neighbours is marked
    dx = np.diff(pix, axis=1) != 0
    assert e[:, :-1][dx].all() and e[:, 1:][dx].all()
    assert s.edges(out_height=50).shape == (50, 62)


@pytest.mark.parametrize("name", list(SCENES))
def test_named_scenes_render(name):
    s = synthesize(name, seed=3)
    assert s.raw.dtype == np.float32 and s.raw.shape == (288, 360, 3)
    assert 0.02 < s.raw.mean() < 0.98 and s.raw.std() > 0.02
    lo, hi = s.scene.m_range
    mu = np.mean(s.camera.mu)
    assert 0.1 <= lo / mu and hi / mu <= 0.4
    assert SCENES[name].description
    pm = s.patch_map()
    assert np.isfinite(pm).all()


def test_random_scene_depends_on_seed():
    a = synthesize("random", seed=1)
    b = synthesize("random", seed=1)
    c = synthesize("random", seed=2)
    assert a.raw.tobytes() == b.raw.tobytes()
    assert a.raw.tobytes() != c.raw.tobytes()


def test_incomplete_border_micro_images_are_cropped_by_camera():
    s = synthesize("three_planes", border=13)
    assert s.shape == (288 + 26, 360 + 26)
    assert s.camera.crop == (13, 13, 13, 13)
    ref = synthesize("three_planes")
    pre = preprocess(s.raw, s.camera)
    np.testing.assert_allclose(pre, ref.raw, atol=1e-6)
    np.testing.assert_allclose(s.gt(), ref.gt(), atol=1e-6)
    # the border holds cut micro-images that continue the grid
    assert s.raw[:13].std() > 0.02


def test_rotate180_camera_renders_the_raw_sensor_image():
    cam = Camera(pitch_x=36, rotate180=True, crop=(2, 4, 6, 8))
    shape = (150, 158)
    scene = SCENES["three_planes"]((144, 144), 36.0)
    raw = render_raw(scene, cam, shape)
    ref = render_raw(scene, cam.replace(rotate180=False, crop=(0, 0, 0, 0)), (144, 144))
    np.testing.assert_allclose(preprocess(raw, cam), ref, atol=1e-6)


def test_bad_input_is_refused():
    from holo2d.errors import InputError
    with pytest.raises(InputError, match="unknown scene"):
        synthesize("nope")
    with pytest.raises(InputError, match="no option"):
        synthesize("plane", colour="blue")
    with pytest.raises(InputError):
        synthesize("plane", supersample=0)
    with pytest.raises(InputError):
        synthesize("plane", noise=-1)
    with pytest.raises(InputError):
        patch_size_map(SCENES["plane"]((72, 72), 36.0), Camera(pitch_x=36), (72, 72), per="row")
    with pytest.raises(InputError):
        Layer(np.zeros((4, 4)), -1.0)
    with pytest.raises(InputError):
        synthesize("plane", gray=True, bayer=True)
