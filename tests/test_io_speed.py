"""Outside the kernels: the faster reading, conversion, exposure, optics test and
writing give the results of the straightforward computations they replace."""
import imagecodecs
import numpy as np
import pytest

from holo2d import api
from holo2d.errors import InputError
from holo2d.io import CHUNK, encode_image, quantise, read_image, to_float
from holo2d.preprocess import WHITE_SAMPLES, exposure_gain, linear_percentile, white_point
from holo2d.render import plenoptic1
from holo2d.render.plenoptic1 import (P1_MAX_SAMPLES, SCORE_MICRO_IMAGES, detect_optics,
                                      optics_score, score_subset)
from holo2d.synth import synthesize
from holo2d.synth.plenoptic1 import plenoptic1_raw


def _old_to_float(a):
    return a.astype(np.float32) / np.float32(np.iinfo(a.dtype).max)


def _old_quantise(a, bits):
    top = 255 if bits == 8 else 65535
    s = np.multiply(a, np.float32(top), dtype=np.float32)
    np.clip(s, 0.0, top, out=s)
    np.rint(s, out=s)
    return s.astype(np.uint8 if bits == 8 else np.uint16)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16])
@pytest.mark.parametrize("shape", [(37, 53), (37, 53, 3), (1, 1), (300, 1201, 3)])
def test_png_decoded_into_float_is_the_plain_conversion(tmp_path, dtype, shape):
    rng = np.random.default_rng(3)
    a = rng.integers(0, np.iinfo(dtype).max + 1, shape).astype(dtype)
    a.flat[0], a.flat[-1] = np.iinfo(dtype).max, 0
    p = tmp_path / "a.png"
    p.write_bytes(imagecodecs.png_encode(a))
    b = read_image(p)
    assert b.dtype == np.float32 and b.shape == shape and b.flags.c_contiguous
    np.testing.assert_array_equal(b, _old_to_float(a))   # bit for bit
    np.testing.assert_array_equal(to_float(a), _old_to_float(a))


def test_png_with_alpha_or_palette_still_reads(tmp_path):
    rng = np.random.default_rng(4)
    rgba = rng.integers(0, 65536, (9, 13, 4)).astype(np.uint16)
    p = tmp_path / "a.png"
    p.write_bytes(imagecodecs.png_encode(rgba))
    np.testing.assert_array_equal(read_image(p), _old_to_float(rgba[..., :3]))


def test_to_float_of_floats_clips_refuses_and_copies():
    a = np.array([[-0.5, 0.25], [1.5, 1.0]], np.float64)
    b = to_float(a)
    assert b.dtype == np.float32
    np.testing.assert_array_equal(b, np.clip(a, 0, 1).astype(np.float32))
    c = np.array([[0.0, 0.5]], np.float32)
    d = to_float(c)
    d[0, 0] = 1.0
    assert c[0, 0] == 0.0                                 # a new array, never the input
    for bad in (np.nan, np.inf, -np.inf):
        with pytest.raises(InputError, match="NaN or infinite"):
            to_float(np.array([[0.0, bad]], np.float32))


@pytest.mark.parametrize("bits", [8, 16])
@pytest.mark.parametrize("shape", [(5, 7), (2 * CHUNK // 900 + 3, 300, 3), (3, CHUNK + 5)])
def test_quantise_in_chunks_is_the_one_pass_rounding(bits, shape):
    rng = np.random.default_rng(5)
    a = rng.uniform(-0.1, 1.1, shape).astype(np.float32)
    top = 255 if bits == 8 else 65535
    k = rng.integers(0, top, a.size // 3)                 # ties: half-way between two levels
    a.flat[::3] = ((k + 0.5) / top).astype(np.float32)
    a.flat[1::5] = np.float32(np.arange(a.flat[1::5].size) % (top + 1)) / np.float32(top)
    # float32 C-contiguous: the compiled one pass; a view: NumPy's steps in chunks
    np.testing.assert_array_equal(quantise(a, bits), _old_quantise(a, bits))
    view = a[::-1, ::2]                                   # not contiguous
    np.testing.assert_array_equal(quantise(view, bits), _old_quantise(view, bits))
    for bad in (np.nan, np.inf, -np.inf, np.float32(1e38)):   # 1e38 * 65535 overflows
        b = a.copy()
        b[-1, -1] = bad
        with pytest.raises(InputError, match="NaN or infinite"):
            quantise(b, bits)
        with pytest.raises(InputError, match="NaN or infinite"):
            quantise(b[::-1], bits)


def test_png_output_is_lossless():
    rng = np.random.default_rng(6)
    img = rng.random((40, 50, 3)).astype(np.float32)
    for bits in (8, 16):
        data = encode_image(img, ".png", bits)
        np.testing.assert_array_equal(imagecodecs.png_decode(data), _old_quantise(img, bits))


def test_linear_percentile_is_numpys():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 10, 999, 1000, 1001, 12345):
        for dtype in (np.float32, np.float64):
            v = (rng.integers(0, 4096, n) / 65535).astype(dtype)
            for q in (0.0, 12.5, 50.0, 99.9, 100.0, float(rng.uniform(0, 100))):
                assert linear_percentile(v, q) == float(np.percentile(v, q)), (n, dtype, q)


def test_white_point_and_gain_are_the_subsampled_percentile():
    rng = np.random.default_rng(8)
    raw = (rng.integers(0, 4096, (2000, 1500, 3)) / 65535).astype(np.float32)   # 12 bits
    step = raw.size // WHITE_SAMPLES
    assert step == 9
    wp = float(np.percentile(raw.reshape(-1)[::11], 99.9))    # 9, 10 share a factor with 6
    assert white_point(raw) == wp
    assert exposure_gain(raw) == exposure_gain(raw, white=wp) == 1.0 / wp
    small = raw[:100, :500]
    assert white_point(small) == float(np.percentile(small, 99.9))
    assert exposure_gain(np.full((4, 4), 0.8, np.float32)) == 1.0
    # every channel is read: a raw bright in its blue channel only has a bright white point
    rgb = np.zeros((1000, 1000, 3), np.float32)
    rgb[..., 2] = 0.9
    assert rgb.size // WHITE_SAMPLES == 3 and white_point(rgb) == pytest.approx(0.9)


def _full_score(lf):
    """The score on every micro-image (the former optics_score)."""
    d = plenoptic1._gray(lf)
    d = d.reshape(-1, d.shape[2] * d.shape[3])
    m = d.mean(1)
    keep = m > 0.25 * np.median(m)
    n = d[keep] / m[keep, None]
    p = np.median(n, axis=0)
    spread = float(((p - p.mean()) ** 2).sum())
    return float(np.median(((n - p) ** 2).sum(1) / spread))


def test_score_subset_is_evenly_spread_and_bounded():
    rows, cols = score_subset((300, 500), (15, 15))
    assert rows[0] == 0 and rows[-1] == 299 and cols[0] == 0 and cols[-1] == 499
    assert rows.size * cols.size <= SCORE_MICRO_IMAGES
    assert np.ptp(np.diff(rows)) <= 1 and np.ptp(np.diff(cols)) <= 1
    assert rows.size * cols.size >= 0.9 * SCORE_MICRO_IMAGES
    r, c = score_subset((8, 10), (36, 36))                   # a small grid: all of it
    np.testing.assert_array_equal(r, np.arange(8))
    np.testing.assert_array_equal(c, np.arange(10))
    r, c = score_subset((300, 500), (75, 75))                # large micro-images: fewer
    assert 200 <= r.size * c.size <= 300


def test_optics_score_on_the_subset_decides_as_the_full_one():
    syn = plenoptic1_raw(shift=0.3, noise=0.005, micro_images=(48, 64))
    lf = api.prepare(syn.raw, syn.camera)
    assert lf.grid_shape[0] * lf.grid_shape[1] > SCORE_MICRO_IMAGES
    full, sub = _full_score(lf), optics_score(lf)
    assert sub == pytest.approx(full, rel=0.1)
    assert detect_optics(lf) == ("p1", sub)
    syn2 = synthesize("three_planes")                         # a whole (small) grid: the same
    lf2 = api.prepare(syn2.raw, syn2.camera)
    assert optics_score(lf2) == _full_score(lf2)


def test_wide_micro_images_are_plenoptic2_without_a_score(monkeypatch):
    syn = synthesize("smooth")
    lf = api.prepare(syn.raw, syn.camera)
    assert max(lf.samples) > P1_MAX_SAMPLES
    monkeypatch.setattr(plenoptic1, "optics_score", lambda lf: pytest.fail("score computed"))
    kind, score = detect_optics(lf)
    assert kind == "p2" and np.isnan(score)


@pytest.mark.parametrize("shape", [(0, 5), (4, 0, 3), (4, 5, 4), (4, 5, 1, 1), (7,)])
@pytest.mark.parametrize("suffix", [".png", ".tif", ".bmp"])
def test_an_image_that_is_neither_gray_nor_rgb_is_refused_in_one_line(shape, suffix):
    with pytest.raises(InputError, match="gray .H, W. or RGB .H, W, 3."):
        encode_image(np.zeros(shape, np.float32), suffix)


def test_a_raw_read_ahead_is_the_decoded_file_and_anything_unusual_is_left_to_read_image(tmp_path):
    """The command line reads and decodes a PNG raw while it loads its modules (cli._read_ahead)."""
    from holo2d.cli import _read_ahead
    a = np.random.default_rng(10).integers(0, 65536, (30, 41, 3)).astype(np.uint16)
    p = tmp_path / "raw.png"
    p.write_bytes(imagecodecs.png_encode(a))
    ahead = _read_ahead(p)
    image, data = ahead()
    assert data is None and image.dtype == np.float32
    np.testing.assert_array_equal(image, read_image(p))   # the very values of read_image
    assert ahead() == (None, None)                        # handed over, not kept (memory)
    # a PNG layout that read_float leaves to imagecodecs (palette): its bytes, for read_image
    pal = tmp_path / "pal.png"
    from PIL import Image
    Image.fromarray(a[..., 0].astype(np.uint8)).convert("P").save(pal)
    image, data = _read_ahead(pal)()
    assert image is None and data == pal.read_bytes()
    np.testing.assert_array_equal(read_image(pal, data=data), read_image(pal))
    # a cut file: its bytes, and read_image names the problem
    cut = tmp_path / "cut.png"
    cut.write_bytes(p.read_bytes()[:200])
    image, data = _read_ahead(cut)()
    assert image is None and data == cut.read_bytes()
    with pytest.raises(InputError, match="not a valid or complete"):
        read_image(cut, data=data)
    (tmp_path / "raw.tif").write_bytes(b"II*\x00")
    for other in (tmp_path / "missing.png", tmp_path, tmp_path / "raw.tif"):
        assert _read_ahead(other)() == (None, None)
