"""The patch-seam index on hand-built images (holo2d.synth scenes: see test_synth)."""
from types import SimpleNamespace

import numpy as np
import pytest
from skimage import data

from holo2d.errors import InputError
from holo2d.metrics import seam_index
from holo2d.metrics.seam import boundary_cells

CAMERAS = {
    "square": dict(pitch_x=16.0, pitch_y=16.0, offset_x=8.0, offset_y=8.0, rotation=0.0,
                   grid="square"),
    "fractional-rotated": dict(pitch_x=13.7, pitch_y=13.7, offset_x=3.0, offset_y=5.0,
                               rotation=2.5, grid="square"),
    "hex": dict(pitch_x=15.0, pitch_y=15.0 * 3 ** 0.5 / 2, offset_x=7.5, offset_y=6.5,
                rotation=-1.0, grid="hex"),
}


def cam(name, **changes):
    return SimpleNamespace(**{**CAMERAS[name], **changes})


def shifted_tiles(texture, camera, seed=0, max_shift=4):
    """Cut ``texture`` into the grid's cells and shift each cell's content (misaligned patches)."""
    k, l = boundary_cells(texture.shape, camera, texture.shape)
    _, cell = np.unique(np.stack([k.ravel(), l.ravel()]), axis=1, return_inverse=True)
    cell = cell.reshape(k.shape)
    rng = np.random.default_rng(seed)
    n = cell.max() + 1
    choices = np.array([s for s in range(-max_shift, max_shift + 1) if s != 0])
    sy, sx = rng.choice(choices, n), rng.choice(choices, n)
    ii, jj = np.indices(texture.shape)
    h, w = texture.shape
    return texture[(ii + sy[cell]) % h, (jj + sx[cell]) % w]


@pytest.mark.parametrize("texture", ["grass", "gravel"])
@pytest.mark.parametrize("camera", list(CAMERAS))
def test_clean_texture_scores_one(texture, camera):
    img = getattr(data, texture)()
    assert seam_index(img, cam(camera), img.shape) == pytest.approx(1.0, abs=0.05)


@pytest.mark.parametrize("texture", ["grass", "gravel"])
@pytest.mark.parametrize("camera", list(CAMERAS))
def test_misaligned_patches_score_above_1_5(texture, camera):
    img = getattr(data, texture)()
    c = cam(camera)
    tiles = shifted_tiles(img, c)
    right = seam_index(tiles, c, img.shape)
    assert right > 1.5
    # measured on a grid half a pitch away, most seams fall "elsewhere"
    off = cam(camera, offset_x=c.offset_x + c.pitch_x / 2, offset_y=c.offset_y + c.pitch_y / 2)
    assert abs(seam_index(tiles, off, img.shape) - 1) < (right - 1) / 2


def test_positions_scale_to_the_output_size():
    # source 1024x1024 with pitch 24 -> output 512x512 with 12 px patches, boundaries
    # at multiples of 12 px: built here by slicing, independently of boundary_cells
    img = data.gravel().astype(np.float64) / 255
    rng = np.random.default_rng(3)
    out = np.empty_like(img)
    for y0 in range(0, 512, 12):
        for x0 in range(0, 512, 12):
            dy, dx = rng.integers(2, 6, 2) * rng.choice([-1, 1], 2)
            ys = (np.arange(y0, min(y0 + 12, 512)) + dy) % 512
            xs = (np.arange(x0, min(x0 + 12, 512)) + dx) % 512
            out[y0:y0 + 12, x0:x0 + 12] = img[np.ix_(ys, xs)]
    c = SimpleNamespace(pitch_x=24.0, pitch_y=24.0, offset_x=12.0, offset_y=12.0,
                        rotation=0.0, grid="square")
    right = seam_index(out, c, (1024, 1024))
    assert right > 1.5
    assert seam_index(out, c, (512, 512)) < right  # wrong scale: boundaries every 24 px
    assert seam_index(img, c, (1024, 1024)) == pytest.approx(1.0, abs=0.05)


def test_rgb_and_float_and_the_camera_type():
    camera_mod = pytest.importorskip("holo2d.camera")
    rgb = data.astronaut()
    c = camera_mod.Camera(pitch_x=16.0, offset_x=8.0, offset_y=8.0)
    a = seam_index(rgb, c, rgb.shape)  # an image shape (h, w, c) is accepted
    b = seam_index(rgb.astype(np.float32) / 255, cam("square"), rgb.shape[:2])
    assert a == pytest.approx(b, rel=1e-6)


def test_extent_of_the_complete_micro_images():
    camera_mod = pytest.importorskip("holo2d.camera")
    from holo2d.metrics.seam import complete_extent
    # offset 3: a 600 x 520 raw holds complete 16 px micro-images only from x = 11 on
    c = camera_mod.Camera(pitch_x=16.0, offset_x=19.0, offset_y=19.0)
    x0, y0, x1, y1 = complete_extent(c, (520, 600))
    assert (x0, y0) == (11.0, 11.0) and (x1 - x0) % 16 == 0 and x1 <= 600 and y1 <= 520
    tex = data.gravel()[: int(y1 - y0), : int(x1 - x0)]
    tiles = shifted_tiles(tex, SimpleNamespace(pitch_x=16.0, pitch_y=16.0, offset_x=8.0,
                                               offset_y=8.0, rotation=0.0, grid="square"))
    right = seam_index(tiles, c, (520, 600), extent=(x0, y0, x1, y1))
    assert right > 1.5
    assert seam_index(tiles, c, (520, 600)) < right  # the whole-source mapping misses them
    with pytest.raises(InputError, match="extent"):
        seam_index(tiles, c, (520, 600), extent=(5, 5, 5, 9))


@pytest.mark.parametrize("camera, shape, message", [
    (SimpleNamespace(pitch_x=16.0), (512, 512), "lacks"),
    (cam("square", pitch_x=-1.0), (512, 512), "pitch must be > 0"),
    (cam("square", grid="triangle"), (512, 512), "'square' or 'hex'"),
    (cam("square"), (8192, 8192), "at least 2 px per micro-image"),
    (cam("square"), (512, -3), "positive"),
    (cam("square"), "512", "height, width"),
])
def test_bad_camera_or_shape(camera, shape, message):
    with pytest.raises(InputError, match=message):
        seam_index(data.grass(), camera, shape)


def test_constant_image():
    with pytest.raises(InputError, match="constant"):
        seam_index(np.zeros((64, 64)), cam("square"), (64, 64))
